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

/// Most patches read from one reply: each is a search of the whole program, and a reply of a
/// few MB could hold a hundred thousand; an edit that needs more is a whole rewrite.
pub const MAX_PATCHES: usize = 64;

/// Most places a patch's SEARCH lines are looked for (and listed) when they are ambiguous.
const MAX_HITS: usize = 10;

/// Characters of a reply's line quoted back in an error (the error goes into the next prompt
/// and the node's notes).
const QUOTE_CHARS: usize = 60;

/// `s` cut to [`QUOTE_CHARS`] characters, marked when cut.
fn quote(s: &str) -> String {
    let mut q: String = s.chars().take(QUOTE_CHARS).collect();
    if q.len() < s.len() {
        q.push('…');
    }
    q
}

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
        if n > MAX_PATCHES {
            return Err(format!(
                "the reply has more than {MAX_PATCHES} patches: give the whole program in one ```python block instead"
            ));
        }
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

/// Where `needle` occurs in `hay` as whole lines (at most [`MAX_HITS`] + 1 places): exact
/// matches, else matches that ignore trailing whitespace, else matches that ignore indentation
/// too (LLMs re-indent quotes). Windows are compared by a rolling hash of their lines' hashes
/// first, so that a repetitive program and a long near-miss quote cost linear time, not
/// lines × lines.
fn find_lines(hay: &[String], needle: &[String]) -> Vec<usize> {
    fn exact(a: &str) -> &str {
        a
    }
    fn trailing(a: &str) -> &str {
        a.trim_end()
    }
    fn indented(a: &str) -> &str {
        a.trim()
    }
    let m = needle.len();
    if m == 0 || m > hay.len() {
        return vec![];
    }
    // Any odd multiplier spreads the line hashes; wrapping arithmetic is the modulus 2^64.
    const BASE: u64 = 0x9e37_79b9_7f4a_7c15;
    for norm in [exact, trailing, indented] {
        let line = |l: &str| scenes::variation::fnv1a(norm(l).as_bytes());
        let h: Vec<u64> = hay.iter().map(|l| line(l)).collect();
        let target = needle
            .iter()
            .fold(0u64, |a, l| a.wrapping_mul(BASE).wrapping_add(line(l)));
        // BASE^(m-1): the weight of the line that leaves the window.
        let top = (1..m).fold(1u64, |a, _| a.wrapping_mul(BASE));
        let mut w = h[..m]
            .iter()
            .fold(0u64, |a, &x| a.wrapping_mul(BASE).wrapping_add(x));
        let mut hits = Vec::new();
        for i in 0..=hay.len() - m {
            if i > 0 {
                w = w
                    .wrapping_sub(h[i - 1].wrapping_mul(top))
                    .wrapping_mul(BASE)
                    .wrapping_add(h[i + m - 1]);
            }
            if w == target
                && needle
                    .iter()
                    .zip(&hay[i..])
                    .all(|(a, b)| norm(a) == norm(b))
            {
                hits.push(i);
                if hits.len() > MAX_HITS {
                    break;
                }
            }
        }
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
    // The fixed lines, when the parent marks its block (otherwise every line may change).
    let (head, tail) = (&orig[..r.start], &orig[r.end..]);
    let mut lines: Vec<String> = orig.iter().map(|s| s.to_string()).collect();
    for (i, p) in patches.iter().enumerate() {
        let n = i + 1;
        let first = quote(p.search.first().map(|s| s.trim()).unwrap_or(""));
        let hits = find_lines(&lines, &p.search);
        let at = match hits.as_slice() {
            [] => {
                return Err(format!(
                    "patch {n}: its SEARCH lines (starting '{first}') are not in the program; quote them exactly"
                ));
            }
            [one] => *one,
            many => {
                let count = if many.len() > MAX_HITS {
                    format!("more than {MAX_HITS}")
                } else {
                    many.len().to_string()
                };
                return Err(format!(
                    "patch {n}: its SEARCH lines (starting '{first}') match {count} places (lines {}); quote more lines so that they match one",
                    many.iter()
                        .take(MAX_HITS)
                        .map(|h| (h + 1).to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
        };
        lines.splice(at..at + p.search.len(), p.replace.iter().cloned());
        // Checked after every patch, so that the next one searches a program of bounded size.
        let bytes: usize = lines.iter().map(|l| l.len() + 1).sum();
        if bytes > MAX_PROGRAM_BYTES {
            return Err(format!(
                "patch {n} makes the program {bytes} bytes; the limit is {MAX_PROGRAM_BYTES}"
            ));
        }
        // The fixed lines as the child's own markers delimit them: comparing only the first
        // and last lines let a patch slip lines between the END marker and the tail.
        let ok = r.start == 0 || {
            let now: Vec<&str> = lines.iter().map(String::as_str).collect();
            let b = block_lines(&now);
            now[..b.start] == *head && now[b.end..] == *tail
        };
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
mod fuzz;

#[cfg(test)]
mod tests {
    use super::*;

    /// A parent program with its evolve block.
    pub(super) const PARENT: &str =
        "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}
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
}
