//! From an LLM reply to a child program: SEARCH/REPLACE patches applied inside the parent's
//! evolve block, or a whole program from one ```python fence. Replies are hostile input:
//! every way they go wrong is an error text for the model, never a panic.

use std::ops::Range;

/// Marks the first line of the mutable region.
pub const START: &str = "EVOLVE-BLOCK-START";
/// Marks the line after the mutable region.
pub const END: &str = "EVOLVE-BLOCK-END";

const SEARCH: &str = "<<<<<<< SEARCH";
const DIVIDER: &str = "=======";
const REPLACE: &str = ">>>>>>> REPLACE";

/// Longest program accepted from a reply, bytes (the plan sandbox bounds what runs; this
/// bounds what the tree stores).
pub const MAX_PROGRAM_BYTES: usize = 64 << 10;

/// The lines of `src` (0-based, end exclusive) strictly between the markers; all lines when
/// the markers are missing or out of order.
pub fn block_lines(lines: &[&str]) -> Range<usize> {
    let start = lines.iter().position(|l| l.contains(START));
    let end = lines.iter().position(|l| l.contains(END));
    match (start, end) {
        (Some(s), Some(e)) if s < e => s + 1..e,
        _ => 0..lines.len(),
    }
}

/// The text of the evolve block (the whole program when it has no markers).
pub fn evolve_block(src: &str) -> String {
    let lines: Vec<&str> = src.lines().collect();
    let r = block_lines(&lines);
    let mut s = lines[r].join("\n");
    s.push('\n');
    s
}

/// One SEARCH/REPLACE block.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Patch {
    /// Lines to find.
    pub search: Vec<String>,
    /// Lines to put in their place.
    pub replace: Vec<String>,
}

/// Whether the reply speaks in patches.
pub fn has_patches(reply: &str) -> bool {
    reply.lines().any(|l| l.trim() == SEARCH)
}

/// The SEARCH/REPLACE blocks of a reply, in order.
pub fn parse_patches(reply: &str) -> Result<Vec<Patch>, String> {
    let mut out = Vec::new();
    let mut lines = reply.lines();
    while let Some(l) = lines.next() {
        if l.trim() != SEARCH {
            continue;
        }
        let n = out.len() + 1;
        let mut search = Vec::new();
        let mut found_divider = false;
        for l in lines.by_ref() {
            if l.trim() == DIVIDER {
                found_divider = true;
                break;
            }
            search.push(l.to_string());
        }
        if !found_divider {
            return Err(format!(
                "patch {n} has no '{DIVIDER}' line after its '{SEARCH}' (was the reply cut off?)"
            ));
        }
        let mut replace = Vec::new();
        let mut closed = false;
        for l in lines.by_ref() {
            if l.trim() == REPLACE {
                closed = true;
                break;
            }
            replace.push(l.to_string());
        }
        if !closed {
            return Err(format!(
                "patch {n} has no closing '{REPLACE}' line (was the reply cut off?)"
            ));
        }
        if search.iter().all(|l| l.trim().is_empty()) {
            return Err(format!(
                "patch {n} has an empty SEARCH part: quote the lines to replace"
            ));
        }
        out.push(Patch { search, replace });
    }
    if out.is_empty() {
        return Err(format!("no complete '{SEARCH}' ... '{REPLACE}' block"));
    }
    Ok(out)
}

/// Where `needle` occurs in `hay` as whole lines: exact matches, else matches that ignore
/// trailing whitespace, else matches that ignore indentation too (LLMs re-indent quotes).
fn find_lines(hay: &[String], needle: &[String]) -> Vec<usize> {
    fn exact(a: &str, b: &str) -> bool {
        a == b
    }
    fn trailing(a: &str, b: &str) -> bool {
        a.trim_end() == b.trim_end()
    }
    fn indented(a: &str, b: &str) -> bool {
        a.trim() == b.trim()
    }
    if needle.len() > hay.len() {
        return vec![];
    }
    for eq in [exact, trailing, indented] {
        let hits: Vec<usize> = (0..=hay.len() - needle.len())
            .filter(|&i| needle.iter().zip(&hay[i..]).all(|(a, b)| eq(a, b)))
            .collect();
        if !hits.is_empty() {
            return hits;
        }
    }
    vec![]
}

/// Applies `patches` in order to `parent`; each must match exactly one place, and the lines
/// outside the evolve block must come out unchanged.
pub fn apply_patches(parent: &str, patches: &[Patch]) -> Result<String, String> {
    let orig: Vec<&str> = parent.lines().collect();
    let r = block_lines(&orig);
    let head: Vec<String> = orig[..r.start].iter().map(|s| s.to_string()).collect();
    let tail: Vec<String> = orig[r.end..].iter().map(|s| s.to_string()).collect();
    let mut lines: Vec<String> = orig.iter().map(|s| s.to_string()).collect();
    for (i, p) in patches.iter().enumerate() {
        let n = i + 1;
        let first = p.search.first().map(|s| s.trim()).unwrap_or("");
        let hits = find_lines(&lines, &p.search);
        let at = match hits.as_slice() {
            [] => {
                return Err(format!(
                    "patch {n}: its SEARCH lines (starting '{first}') are not in the program; quote them exactly"
                ));
            }
            [one] => *one,
            many => {
                return Err(format!(
                    "patch {n}: its SEARCH lines (starting '{first}') match {} places (lines {}); quote more lines so that they match one",
                    many.len(),
                    many.iter()
                        .map(|h| (h + 1).to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        };
        lines.splice(at..at + p.search.len(), p.replace.iter().cloned());
        let ok = lines.len() >= head.len() + tail.len()
            && lines[..head.len()] == head[..]
            && lines[lines.len() - tail.len()..] == tail[..];
        if !ok {
            return Err(format!(
                "patch {n} (SEARCH starting '{first}') changes lines outside the {START} / {END} markers; only the lines between them may change"
            ));
        }
    }
    let mut s = lines.join("\n");
    s.push('\n');
    Ok(s)
}

/// A fenced block of a reply.
struct Fence {
    info: String,
    body: String,
}

fn fences(reply: &str) -> Result<Vec<Fence>, String> {
    let mut out = Vec::new();
    let mut open: Option<(String, Vec<&str>)> = None;
    for l in reply.lines() {
        let t = l.trim_start();
        match &mut open {
            None => {
                if let Some(info) = t.strip_prefix("```") {
                    open = Some((info.trim().to_lowercase(), Vec::new()));
                }
            }
            Some((info, body)) => {
                if t.trim_end() == "```" {
                    let mut b = body.join("\n");
                    b.push('\n');
                    out.push(Fence {
                        info: std::mem::take(info),
                        body: b,
                    });
                    open = None;
                } else {
                    body.push(l);
                }
            }
        }
    }
    if open.is_some() {
        return Err(
            "the reply ends inside a code fence (no closing ```): it was cut off; give a shorter reply"
                .into(),
        );
    }
    Ok(out)
}

/// The one program a reply holds in a ```python fence.
pub fn fenced_program(reply: &str) -> Result<String, String> {
    let all = fences(reply)?;
    let python: Vec<&Fence> = all
        .iter()
        .filter(|f| matches!(f.info.as_str(), "python" | "py" | "python3" | "starlark"))
        .collect();
    let chosen = match (python.as_slice(), all.as_slice()) {
        ([one], _) => *one,
        ([], [one]) => one,
        ([], []) => {
            return Err(
                "the reply has no code fence: give the whole program in one ```python block".into(),
            );
        }
        (p, a) => {
            return Err(format!(
                "the reply has {} code fences ({} marked python): give the program in exactly one ```python block",
                a.len(),
                p.len()
            ));
        }
    };
    if chosen.body.trim().is_empty() {
        return Err("the reply's ```python block is empty".into());
    }
    Ok(chosen.body.clone())
}

/// What became of a reply.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Child {
    /// The child's program.
    pub program: String,
    /// How it was read (for the node's notes).
    pub how: String,
}

/// The child program a reply gives for `parent`: patches when the reply has them, otherwise a
/// whole program from its fence (accepted for any mutation type). A fenced program with
/// markers has its evolve block set into the parent's fixed lines, which stay as they were.
pub fn child(parent: &str, reply: &str) -> Result<Child, String> {
    let program = if has_patches(reply) {
        let patches = parse_patches(reply)?;
        Child {
            program: apply_patches(parent, &patches)?,
            how: format!(
                "{} patch{} applied",
                patches.len(),
                if patches.len() == 1 { "" } else { "es" }
            ),
        }
    } else {
        let body = fenced_program(reply)?;
        let lines: Vec<&str> = body.lines().collect();
        let has_markers = lines.iter().any(|l| l.contains(START));
        let plines: Vec<&str> = parent.lines().collect();
        let parent_markers = plines.iter().any(|l| l.contains(START));
        if has_markers && parent_markers {
            let r = block_lines(&lines);
            let pr = block_lines(&plines);
            let mut out: Vec<&str> = plines[..pr.start].to_vec();
            out.extend_from_slice(&lines[r]);
            out.extend_from_slice(&plines[pr.end..]);
            let mut s = out.join("\n");
            s.push('\n');
            let kept = if s == body {
                "whole program"
            } else {
                "whole program; its evolve block set into the parent's fixed lines"
            };
            Child {
                program: s,
                how: kept.into(),
            }
        } else {
            Child {
                program: body,
                how: "whole program".into(),
            }
        }
    };
    if program.program.len() > MAX_PROGRAM_BYTES {
        return Err(format!(
            "the program is {} bytes; the limit is {MAX_PROGRAM_BYTES}",
            program.program.len()
        ));
    }
    Ok(program)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PARENT: &str = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}
# EVOLVE-BLOCK-START
walk(plan, 1)
append_mode(plan, left_ee=(15, 1), right_ee=(17, 1))
append_mode(plan, white_box=())
walk(plan, 1)
# EVOLVE-BLOCK-END
return plan
";

    fn patch(search: &str, replace: &str) -> String {
        format!("Change the walk.\n{SEARCH}\n{search}\n{DIVIDER}\n{replace}\n{REPLACE}\n")
    }

    #[test]
    fn a_patch_inside_the_block_applies() {
        let reply = patch(
            "append_mode(plan, white_box=())\nwalk(plan, 1)",
            "append_mode(plan, white_box=())\nwalk(plan, 3)",
        );
        let c = child(PARENT, &reply).unwrap();
        assert_eq!(
            c.program,
            PARENT.replace("())\nwalk(plan, 1)", "())\nwalk(plan, 3)")
        );
        assert_eq!(c.how, "1 patch applied");
        // Re-indented or trailing-space quotes still match.
        let reply = patch(
            "    append_mode(plan, white_box=())  ",
            "append_mode(plan, white_box=())\nwalk(plan, 2)",
        );
        let c = child(PARENT, &reply).unwrap();
        assert!(
            c.program
                .contains("white_box=())\nwalk(plan, 2)\nwalk(plan, 1)"),
            "{}",
            c.program
        );
    }

    #[test]
    fn patches_outside_the_block_are_refused() {
        let reply = patch("return plan", "return None");
        let e = child(PARENT, &reply).unwrap_err();
        assert!(e.contains("outside the EVOLVE-BLOCK-START"), "{e}");
        // A patch that spans the START marker but keeps it intact applies.
        let reply = patch(
            "# EVOLVE-BLOCK-START\nwalk(plan, 1)\nappend_mode(plan, left_ee=(15, 1), right_ee=(17, 1))",
            "# EVOLVE-BLOCK-START\nwalk(plan, 2)\nappend_mode(plan, left_ee=(15, 1), right_ee=(17, 1))",
        );
        let c = child(PARENT, &reply).unwrap();
        assert!(
            c.program.contains("START\nwalk(plan, 2)\n"),
            "{}",
            c.program
        );
        // One that deletes the marker does not.
        let reply = patch("# EVOLVE-BLOCK-START\nwalk(plan, 1)", "walk(plan, 2)");
        assert!(child(PARENT, &reply).unwrap_err().contains("outside"));
    }

    #[test]
    fn ambiguous_missing_and_cut_off_patches_say_so() {
        let e = child(PARENT, &patch("walk(plan, 1)", "walk(plan, 4)")).unwrap_err();
        assert!(e.contains("match 2 places (lines 3, 6)"), "{e}");
        let e = child(PARENT, &patch("walk(plan, 9)", "walk(plan, 4)")).unwrap_err();
        assert!(e.contains("are not in the program"), "{e}");
        let cut = format!("{SEARCH}\nwalk(plan, 1)\n{DIVIDER}\nwalk(pl");
        let e = child(PARENT, &cut).unwrap_err();
        assert!(e.contains("no closing") && e.contains("cut off"), "{e}");
        let cut = format!("{SEARCH}\nwalk(plan, 1)\n");
        assert!(child(PARENT, &cut).unwrap_err().contains("no '======='"));
        let e = child(PARENT, &patch("", "walk(plan, 4)")).unwrap_err();
        assert!(e.contains("empty SEARCH"), "{e}");
        // Two patches apply in order; the second sees the first's result.
        let two = format!(
            "{}{}",
            patch(
                "append_mode(plan, white_box=())",
                "append_mode(plan, white_box=())\nwalk(plan, 5)"
            ),
            patch("walk(plan, 5)", "walk(plan, 6)")
        );
        let c = child(PARENT, &two).unwrap();
        assert!(
            c.program.contains("walk(plan, 6)\nwalk(plan, 1)"),
            "{}",
            c.program
        );
        assert_eq!(c.how, "2 patches applied");
    }

    #[test]
    fn fences_are_read_as_llms_write_them() {
        let body = "walk(plan, 2)\nreturn plan\n";
        let c = child(
            PARENT,
            &format!("Plan: walk.\n\n```python\n{body}```\nDone."),
        )
        .unwrap();
        assert_eq!(c.program, body);
        // An untagged lone fence is the program; a second, non-python one is ignored.
        assert_eq!(
            child(PARENT, &format!("```\n{body}```")).unwrap().program,
            body
        );
        let mixed = format!("```text\nnotes\n```\n```python\n{body}```");
        assert_eq!(child(PARENT, &mixed).unwrap().program, body);
        let e = child(
            PARENT,
            &format!("```python\n{body}```\n```python\n{body}```"),
        )
        .unwrap_err();
        assert!(e.contains("2 code fences"), "{e}");
        let e = child(PARENT, "I would walk to the box and lift it.").unwrap_err();
        assert!(e.contains("no code fence"), "{e}");
        let e = child(PARENT, "```python\nwalk(plan, 2)\nappend_mo").unwrap_err();
        assert!(e.contains("cut off"), "{e}");
        assert!(
            child(PARENT, "```python\n\n```")
                .unwrap_err()
                .contains("empty")
        );
        let huge = format!("```python\n{}```", "walk(plan, 1)\n".repeat(10_000));
        assert!(child(PARENT, &huge).unwrap_err().contains("limit"));
    }

    #[test]
    fn a_whole_program_keeps_the_parents_fixed_lines() {
        let reply = "```python\nplan = get_initial_mode()\n# EVOLVE-BLOCK-START\nwalk(plan, 7)\n# EVOLVE-BLOCK-END\nreturn None\n```";
        let c = child(PARENT, reply).unwrap();
        let want = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}\n# EVOLVE-BLOCK-START\nwalk(plan, 7)\n# EVOLVE-BLOCK-END\nreturn plan\n";
        assert_eq!(c.program, want);
        assert!(c.how.contains("fixed lines"), "{}", c.how);
        assert_eq!(evolve_block(&c.program), "walk(plan, 7)\n");
        assert_eq!(evolve_block("walk(plan, 1)\n"), "walk(plan, 1)\n");
    }

    #[test]
    fn hostile_text_never_panics() {
        let mut seed = 1u64;
        let pieces = [
            SEARCH,
            DIVIDER,
            REPLACE,
            "```",
            "```python",
            "walk(plan, 1)",
            "",
            "# EVOLVE-BLOCK-END",
            "é\u{0}",
        ];
        for _ in 0..3000 {
            let mut s = String::new();
            for _ in 0..(seed % 9) {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                s.push_str(pieces[(seed >> 33) as usize % pieces.len()]);
                s.push('\n');
            }
            let _ = child(PARENT, &s);
            let _ = child("", &s);
        }
    }
}
