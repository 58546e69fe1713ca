//! Lexical checks that run before the parser: size and nesting caps (deeply nested source
//! overflows the parser's stack and aborts the process, which no error handler can catch)
//! and the Python constructs Starlark lacks, each with what to write instead.

use super::{ErrorKind, Limits, ProgramError};

/// One token class of the scan; strings and comments are skipped as a whole.
struct Scan<'a> {
    src: &'a [u8],
    pos: usize,
    line: u32,
    col: u32,
}

impl<'a> Scan<'a> {
    fn new(src: &'a str) -> Self {
        Scan {
            src: src.as_bytes(),
            pos: 0,
            line: 1,
            col: 1,
        }
    }

    fn bump(&mut self) -> Option<u8> {
        let b = *self.src.get(self.pos)?;
        self.pos += 1;
        if b == b'\n' {
            self.line += 1;
            self.col = 1;
        } else {
            self.col += 1;
        }
        Some(b)
    }

    fn peek(&self, k: usize) -> Option<u8> {
        self.src.get(self.pos + k).copied()
    }

    /// Skips a string literal whose opening quote is at `pos`.
    fn skip_string(&mut self) {
        let q = self.peek(0).unwrap_or(b'"');
        let triple = self.peek(1) == Some(q) && self.peek(2) == Some(q);
        let n = if triple { 3 } else { 1 };
        for _ in 0..n {
            self.bump();
        }
        while let Some(b) = self.peek(0) {
            if b == b'\\' {
                self.bump();
                self.bump();
                continue;
            }
            if b == b'\n' && !triple {
                return; // unterminated: the parser reports it
            }
            if b == q && (!triple || (self.peek(1) == Some(q) && self.peek(2) == Some(q))) {
                for _ in 0..n {
                    self.bump();
                }
                return;
            }
            self.bump();
        }
    }
}

/// Python statements and expressions Starlark does not have, with the replacement.
const UNSUPPORTED: &[(&str, &str)] = &[
    (
        "while",
        "`while` loops are not available in Starlark: use a bounded `for i in range(n):` loop (with `break` to stop early)",
    ),
    (
        "try",
        "`try`/`except` is not available in Starlark: test the condition with `if` before the operation that could fail",
    ),
    (
        "except",
        "`try`/`except` is not available in Starlark: test the condition with `if` before the operation that could fail",
    ),
    (
        "finally",
        "`try`/`finally` is not available in Starlark: test the condition with `if`",
    ),
    (
        "raise",
        "`raise` is not available in Starlark: call fail(\"message\") to stop with an error",
    ),
    (
        "class",
        "classes are not available in Starlark: use dicts, tuples and functions",
    ),
    (
        "import",
        "imports are not available (nor needed): get_initial_mode, walk, append_mode and scene are already in scope",
    ),
    ("with", "`with` blocks are not available in Starlark"),
    (
        "global",
        "`global` is not available in Starlark: pass values as arguments and return results",
    ),
    (
        "nonlocal",
        "`nonlocal` is not available in Starlark: pass values as arguments and return results",
    ),
    (
        "yield",
        "generators (`yield`) are not available in Starlark: build and return a list",
    ),
    ("async", "`async` is not available in Starlark"),
    ("await", "`await` is not available in Starlark"),
    (
        "del",
        "`del` is not needed here: build new lists or dicts instead",
    ),
    (
        "is",
        "`is` is not available in Starlark: compare with == or != (for example `x == None`)",
    ),
    (
        "assert",
        "`assert` is not available in Starlark: use `if not cond: fail(\"message\")`",
    ),
];

fn error(kind: ErrorKind, line: u32, col: u32, message: String) -> ProgramError {
    ProgramError {
        kind,
        line: Some(line),
        column: Some(col),
        message,
    }
}

/// Runs the caps and construct checks on raw program text.
pub fn precheck(src: &str, limits: &Limits) -> Result<(), ProgramError> {
    if src.len() > limits.max_source_bytes {
        return Err(ProgramError {
            kind: ErrorKind::Limit,
            line: None,
            column: None,
            message: format!(
                "the program is {} bytes; the limit is {} bytes ({} KiB). Plan programs are short: write loops instead of repeating modes",
                src.len(),
                limits.max_source_bytes,
                limits.max_source_bytes / 1024
            ),
        });
    }
    if let Some(p) = src.find('\0') {
        let line = src[..p].matches('\n').count() as u32 + 1;
        return Err(error(
            ErrorKind::Syntax,
            line,
            1,
            "the program contains a NUL byte".into(),
        ));
    }
    let mut s = Scan::new(src);
    let mut depth = 0usize;
    let mut at_line_start = true;
    let mut indents: Vec<u32> = vec![0];
    let mut prev_word_end = false;
    // Operations chained at each bracket level since the last comma or statement end:
    // `1+1+1...`, `not not ...`, `a if b else c if ...`, `f(1)(1)...` all nest the syntax
    // tree without nesting brackets, and the parser and compiler recurse on that depth.
    let mut chain: Vec<usize> = vec![0];
    let mut elif_runs: Vec<(u32, usize)> = Vec::new();
    let chain_err = |line: u32, col: u32| {
        error(
            ErrorKind::Limit,
            line,
            col,
            format!(
                "an expression chains more than {} operations (column {col}); split it into several statements",
                limits.max_expression_chain
            ),
        )
    };
    macro_rules! bump_chain {
        ($line:expr, $col:expr) => {{
            let last = chain.len() - 1;
            chain[last] += 1;
            if chain[last] > limits.max_expression_chain {
                return Err(chain_err($line, $col));
            }
        }};
    }
    while let Some(b) = s.peek(0) {
        if at_line_start && depth == 0 {
            // Block nesting: the indentation stack of non-blank lines outside brackets.
            let mut width = 0u32;
            while let Some(c) = s.peek(0) {
                match c {
                    b' ' => width += 1,
                    b'\t' => width += 8 - width % 8,
                    _ => break,
                }
                s.bump();
            }
            at_line_start = false;
            match s.peek(0) {
                Some(b'\n') | Some(b'#') | Some(b'\r') | None => continue,
                _ => {}
            }
            while indents.last().is_some_and(|&w| w > width) {
                indents.pop();
            }
            // `elif` chains nest one level per branch.
            let word: &str = {
                let rest = &src[s.pos..];
                let end = rest
                    .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                    .unwrap_or(rest.len());
                &rest[..end]
            };
            elif_runs.retain(|(w, _)| *w <= width);
            match word {
                "if" => {
                    elif_runs.retain(|(w, _)| *w < width);
                    elif_runs.push((width, 0));
                }
                "elif" => {
                    if let Some(run) = elif_runs.iter_mut().find(|(w, _)| *w == width) {
                        run.1 += 1;
                        if run.1 > limits.max_expression_chain {
                            return Err(error(
                                ErrorKind::Limit,
                                s.line,
                                s.col,
                                format!(
                                    "more than {} elif branches in one chain; use a dict or a loop",
                                    limits.max_expression_chain
                                ),
                            ));
                        }
                    }
                }
                _ => {}
            }
            if indents.last().is_some_and(|&w| w < width) {
                indents.push(width);
                if indents.len() - 1 > limits.max_block_depth {
                    return Err(error(
                        ErrorKind::Limit,
                        s.line,
                        s.col,
                        format!(
                            "blocks nest more than {} deep; flatten the program with helper functions or loops",
                            limits.max_block_depth
                        ),
                    ));
                }
            }
            continue;
        }
        match b {
            b'#' => {
                while let Some(c) = s.peek(0) {
                    if c == b'\n' {
                        break;
                    }
                    s.bump();
                }
                prev_word_end = false;
            }
            b'"' | b'\'' => {
                s.skip_string();
                prev_word_end = false;
            }
            b'(' | b'[' | b'{' => {
                bump_chain!(s.line, s.col);
                chain.push(0);
                depth += 1;
                if depth > limits.max_bracket_depth {
                    return Err(error(
                        ErrorKind::Limit,
                        s.line,
                        s.col,
                        format!(
                            "brackets nest more than {} deep (column {}); plan programs never need that",
                            limits.max_bracket_depth, s.col
                        ),
                    ));
                }
                s.bump();
                prev_word_end = false;
            }
            b')' | b']' | b'}' => {
                if chain.len() > 1 {
                    chain.pop();
                }
                depth = depth.saturating_sub(1);
                s.bump();
                prev_word_end = false;
            }
            b'\n' => {
                s.bump();
                at_line_start = true;
                if depth == 0 {
                    chain.clear();
                    chain.push(0);
                }
                prev_word_end = false;
            }
            b'\\' if s.peek(1) == Some(b'\n') => {
                s.bump();
                s.bump();
            }
            b'*' if s.peek(1) == Some(b'*') && prev_word_end => {
                return Err(error(
                    ErrorKind::Unsupported,
                    s.line,
                    s.col,
                    "the power operator `**` is not available in Starlark: multiply (x * x) instead".into(),
                ));
            }
            c if c.is_ascii_alphabetic() || c == b'_' => {
                let (line, col) = (s.line, s.col);
                let start = s.pos;
                while s
                    .peek(0)
                    .is_some_and(|c| c.is_ascii_alphanumeric() || c == b'_')
                {
                    s.bump();
                }
                let word = &src[start..s.pos];
                // String prefixes: f"..." is an f-string; r/b prefixes are fine.
                if matches!(s.peek(0), Some(b'"') | Some(b'\'')) && word.len() <= 2 {
                    if word.to_ascii_lowercase().contains('f') {
                        return Err(error(
                            ErrorKind::Unsupported,
                            line,
                            col,
                            "f-strings are not available in Starlark: use \"%s ... %d\" % (a, b) or \"...\" + str(x)".into(),
                        ));
                    }
                    prev_word_end = false;
                    continue;
                }
                if matches!(word, "and" | "or" | "not" | "if" | "else" | "in" | "lambda") {
                    bump_chain!(line, col);
                }
                // A keyword only counts as a statement keyword where a statement can begin or
                // where Python would use it (`except`), not as a dict key or attribute.
                let prev_char = src[..start].trim_end_matches([' ', '\t']).chars().last();
                let attribute = prev_char == Some('.');
                if !attribute && let Some((_, hint)) = UNSUPPORTED.iter().find(|(k, _)| *k == word)
                {
                    return Err(error(ErrorKind::Unsupported, line, col, hint.to_string()));
                }
                prev_word_end = true;
            }
            c if c.is_ascii_digit() => {
                while s
                    .peek(0)
                    .is_some_and(|c| c.is_ascii_alphanumeric() || c == b'.' || c == b'_')
                {
                    s.bump();
                }
                prev_word_end = true;
            }
            b',' | b':' | b';' => {
                let last = chain.len() - 1;
                chain[last] = 0;
                s.bump();
                prev_word_end = false;
            }
            b'+' | b'-' | b'*' | b'/' | b'%' | b'<' | b'>' | b'=' | b'!' | b'&' | b'|' | b'^'
            | b'~' | b'.' => {
                bump_chain!(s.line, s.col);
                // One operator may be several characters (`==`, `//=`, `->`), but a run such
                // as `- - -1` or `--1` is several unary operators.
                let first = b;
                s.bump();
                for _ in 0..2 {
                    match s.peek(0) {
                        Some(b'=') => {
                            s.bump();
                            break;
                        }
                        Some(c) if c == first && matches!(c, b'/' | b'<' | b'>') => {
                            s.bump();
                        }
                        Some(b'>') if first == b'-' => {
                            s.bump();
                            break;
                        }
                        _ => break,
                    }
                }
                prev_word_end = false;
            }
            _ => {
                prev_word_end = matches!(b, b' ' | b'\t') && prev_word_end;
                s.bump();
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kind(src: &str) -> Option<ErrorKind> {
        precheck(src, &Limits::default()).err().map(|e| e.kind)
    }

    #[test]
    fn keywords_inside_strings_and_comments_are_ignored() {
        assert_eq!(kind("x = 'while try class'  # import this\n"), None);
        assert_eq!(kind("x = \"\"\"\nwhile True:\n\"\"\"\n"), None);
        assert_eq!(kind("d = {'with': 1}\ny = d.get('with')\n"), None);
    }

    #[test]
    fn python_constructs_are_named() {
        assert_eq!(
            kind("while True:\n    pass\n"),
            Some(ErrorKind::Unsupported)
        );
        assert_eq!(kind("x = f'{a}'\n"), Some(ErrorKind::Unsupported));
        assert_eq!(kind("import math\n"), Some(ErrorKind::Unsupported));
        assert_eq!(kind("y = 2 ** 3\n"), Some(ErrorKind::Unsupported));
        // `**kwargs` in a call is Starlark.
        assert_eq!(kind("f(**kw)\n"), None);
    }

    #[test]
    fn nesting_is_capped_before_parsing() {
        for chain in [
            format!("x = {}1\n", "1+".repeat(30000)),
            format!("x = {}1\n", "not ".repeat(15000)),
            format!("x = {}\n", vec!["1"; 5000].join(" if 1 else ")),
            format!("x = f{}\n", "(1)".repeat(20000)),
        ] {
            assert_eq!(kind(&chain), Some(ErrorKind::Limit), "{}", &chain[..40]);
        }
        // Long flat literals are fine: commas end each element's chain.
        assert_eq!(
            kind(&format!("x = [{}]\n", vec!["-1"; 3000].join(", "))),
            None
        );
        let mut elifs = "if x:\n    pass\n".to_string();
        for _ in 0..100 {
            elifs += "elif x:\n    pass\n";
        }
        assert_eq!(kind(&elifs), Some(ErrorKind::Limit));
        let deep = format!("x = {}1{}\n", "[".repeat(5000), "]".repeat(5000));
        let e = precheck(&deep, &Limits::default()).unwrap_err();
        assert_eq!(e.kind, ErrorKind::Limit);
        assert_eq!(
            e.column,
            Some(Limits::default().max_bracket_depth as u32 + 5)
        );
        let mut blocks = String::new();
        for i in 0..40 {
            blocks += &format!("{}if True:\n", " ".repeat(i));
        }
        blocks += &format!("{}pass\n", " ".repeat(40));
        assert_eq!(kind(&blocks), Some(ErrorKind::Limit));
    }
}
