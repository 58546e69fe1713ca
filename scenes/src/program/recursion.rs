//! Rejects recursion before a program runs (Starlark-rust allows it; the spec and our
//! sandbox do not). Dynamic recursion through function values is bounded by the call depth.

use std::collections::{BTreeMap, BTreeSet};

use starlark::syntax::AstModule;
use starlark::syntax::ast::{AstExpr, AstStmt, ExprP, StmtP};

use super::{ErrorKind, ProgramError};

fn defs<'a>(s: &'a AstStmt, out: &mut Vec<(&'a str, &'a AstStmt, starlark::codemap::Span)>) {
    if let StmtP::Def(d) = &s.node {
        out.push((d.name.node.ident.as_str(), &d.body, s.span));
    }
    s.visit_stmt(|c| defs(c, out));
}

fn idents<'a>(e: &'a AstExpr, out: &mut BTreeSet<&'a str>) {
    if let ExprP::Identifier(id) = &e.node {
        out.insert(id.node.ident.as_str());
    }
    e.visit_expr(|c| idents(c, out));
}

/// Fails when a function can reach itself through the names it references.
pub(crate) fn reject_recursion(ast: &AstModule, off: u32) -> Result<(), ProgramError> {
    let mut all = Vec::new();
    defs(ast.statement(), &mut all);
    let names: BTreeSet<&str> = all.iter().map(|(n, _, _)| *n).collect();
    let mut edges: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    let mut lines: BTreeMap<&str, u32> = BTreeMap::new();
    for (name, body, span) in &all {
        let mut refs = BTreeSet::new();
        body.visit_expr(|e| idents(e, &mut refs));
        // A body that is a single expression statement is visited through its child.
        if let StmtP::Expression(e) = &body.node {
            idents(e, &mut refs);
        }
        edges
            .entry(name)
            .or_default()
            .extend(refs.into_iter().filter(|r| names.contains(r)));
        lines
            .entry(name)
            .or_insert(ast.file_span(*span).resolve_span().begin.line as u32 + 1);
    }
    // Depth-first search for a cycle, reporting its path.
    fn dfs<'a>(
        n: &'a str,
        edges: &BTreeMap<&'a str, BTreeSet<&'a str>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) -> Option<Vec<&'a str>> {
        if let Some(i) = path.iter().position(|p| *p == n) {
            let mut cycle = path[i..].to_vec();
            cycle.push(n);
            return Some(cycle);
        }
        if done.contains(n) {
            return None;
        }
        path.push(n);
        for m in edges.get(n).into_iter().flatten() {
            if let Some(c) = dfs(m, edges, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(n);
        None
    }
    let mut done = BTreeSet::new();
    for n in edges.keys() {
        if let Some(cycle) = dfs(n, &edges, &mut Vec::new(), &mut done) {
            let line = lines
                .get(cycle[0])
                .and_then(|l| l.checked_sub(off))
                .filter(|l| *l >= 1);
            let what = if cycle.len() == 2 {
                format!("{} calls itself", cycle[0])
            } else {
                cycle.join(" -> ")
            };
            return Err(ProgramError {
                kind: ErrorKind::Unsupported,
                line,
                column: None,
                message: format!(
                    "recursion is not allowed in plan programs ({what}); use a for loop"
                ),
            });
        }
    }
    Ok(())
}
