//! A seeded fuzz run over LLM replies through the reply parser (issue 50 item 13): generated
//! replies, from random fragments to near-valid patches and fences cut and mangled, against
//! generated parents, through `child` (patches and fences), the judge's `verdict` and the
//! retry prompt. No panic, no hang, errors of bounded length, allocation bounded by the
//! input, and a child that is always within the program cap and keeps the parent's fixed
//! lines.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use scenes::variation::SplitMix64;

use super::*;
use crate::search::{novelty, prompts};

/// Bytes live and their peak, on the current thread (tests run on parallel threads).
struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

fn count(delta: isize) {
    // `try_with`: the thread's slots may be gone while it exits.
    let _ = LIVE.try_with(|l| {
        let v = l.get() + delta;
        l.set(v);
        let _ = PEAK.try_with(|p| p.set(p.get().max(v)));
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded as given.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded as given.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            count(layout.size() as isize);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as given.
        unsafe { System.dealloc(ptr, layout) };
        count(-(layout.size() as isize));
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwarded as given.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            count(new_size as isize - layout.size() as isize);
        }
        p
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

/// The most bytes held at once on this thread while `f` runs, beyond what was held before.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(base));
    let r = f();
    let peak = PEAK.with(Cell::get) - base;
    (r, peak.max(0) as usize)
}

/// Inputs per run: the issue's CI-sized run.
const CASES: usize = 10_000;
/// Bytes of allocation allowed per byte of input (reply and parent), for the worst case of
/// one-byte lines: per line, the reply's lines as `String`s pushed one by one (24 bytes, up to
/// 48 with the `Vec`'s doubling), the parent's as `&str`s collected from an iterator (16, up
/// to 32) and as `String`s (24), and the line hashes (8): 112, rounded up to 128.
const ALLOC_PER_INPUT_BYTE: usize = 128;
/// Allocation allowed whatever the input: the error texts and small vectors.
const ALLOC_SLACK: usize = 64 << 10;
/// Longest error text: the longest template (~250 bytes), a quoted line of 60 characters (up
/// to 4 bytes each) and ten line numbers, with room to spare. The error goes into the next
/// prompt and the node's notes.
const MAX_ERROR_BYTES: usize = 1024;
/// A hang guard, not a speed target: the run takes seconds in a debug build; a quadratic
/// search over a repetitive program took minutes.
const HANG_GUARD: Duration = Duration::from_secs(300);

struct Gen(SplitMix64);

impl Gen {
    fn below(&mut self, n: usize) -> usize {
        (self.0.next_u64() % n.max(1) as u64) as usize
    }

    fn chance(&mut self, p: f64) -> bool {
        self.0.unit() < p
    }

    fn pick<'a>(&mut self, xs: &[&'a str]) -> &'a str {
        xs[self.below(xs.len())]
    }

    /// How many lines: mostly a few, sometimes a thousand, rarely tens of thousands (a
    /// debug build parses about a million lines a second: the run stays at seconds).
    fn lines(&mut self) -> usize {
        match self.below(1000) {
            0..=1 => 5_000 + self.below(20_000),
            2..=49 => 40 + self.below(1_000),
            _ => self.below(40),
        }
    }
}

const FRAGMENTS: [&str; 30] = [
    SEARCH,
    DIVIDER,
    REPLACE,
    "  <<<<<<< SEARCH  ",
    "<<<<<<<SEARCH",
    "=========",
    ">>>>>>> REPLACE extra",
    "```",
    "```python",
    "```py",
    "``` Python3 ",
    "````",
    "~~~",
    "# EVOLVE-BLOCK-START",
    "# EVOLVE-BLOCK-END",
    "# EVOLVE-BLOCK-END EVOLVE-BLOCK-START",
    "walk(plan, 1)",
    "    walk(plan, 1)   ",
    "append_mode(plan, white_box=())",
    "return plan",
    "",
    " ",
    "\t",
    "\r",
    "é\u{0}ß",
    "\u{feff}\u{202e}👍🏽",
    "a\u{301}\u{301}\u{301}",
    "NOT_NOVEL",
    "nOvEl",
    "\u{fffd}ŉ",
];

/// A parent program: the example, a generated one with or without markers, a repetitive one
/// at the program cap, or nothing.
fn parent(g: &mut Gen) -> String {
    // The repetitive parent at the cap is rare: each costs a debug build tens of ms.
    match g.below(200) {
        0..=49 => super::tests::PARENT.to_string(),
        50..=54 => String::new(),
        55 => {
            // One short line repeated to the cap: every window of it matches every other.
            let line = g.pick(&["a", "walk(plan, 1)", ""]);
            // Room for the four other lines.
            let n = (MAX_PROGRAM_BYTES - 64) / (line.len() + 1);
            let body = format!("{line}\n").repeat(n);
            format!("x\n# {START}\n{body}# {END}\nreturn plan\n")
        }
        _ => {
            let mut s = String::new();
            let markers = g.chance(0.8);
            let (head, block, tail) = (g.below(4), g.lines().min(1_000), g.below(4));
            for i in 0..head {
                s.push_str(&format!("fixed_{i} = {i}\n"));
            }
            if markers {
                s.push_str(&format!("# {START}\n"));
            }
            for i in 0..block {
                match g.below(3) {
                    0 => s.push_str(&format!("walk(plan, {})\n", i % 7)),
                    1 => s.push_str(g.pick(&FRAGMENTS)),
                    _ => s.push_str(&format!("append_mode(plan, left_ee=({i}, 1))\n")),
                }
                s.push('\n');
            }
            if markers {
                s.push_str(&format!("# {END}\n"));
            }
            for i in 0..tail {
                s.push_str(&format!("tail_{i}()\n"));
            }
            s.truncate(s.floor_char_boundary(MAX_PROGRAM_BYTES));
            s
        }
    }
}

/// A few lines of `parent` in a row, sometimes re-indented.
fn quote_of(g: &mut Gen, parent: &str) -> Vec<String> {
    let lines: Vec<&str> = parent.lines().collect();
    if lines.is_empty() {
        return vec!["walk(plan, 1)".into()];
    }
    let at = g.below(lines.len());
    let n = 1 + g.below(4).min(lines.len() - at - 1);
    lines[at..at + n]
        .iter()
        .map(|l| {
            if g.chance(0.2) {
                format!("  {}  ", l.trim())
            } else {
                l.to_string()
            }
        })
        .collect()
}

/// A reply for `parent`.
fn reply(g: &mut Gen, parent: &str) -> String {
    let mut lines: Vec<String> = Vec::new();
    match g.below(20) {
        // Fragments in any order.
        0..=5 => {
            for _ in 0..g.lines() {
                lines.push(g.pick(&FRAGMENTS).to_string());
            }
        }
        // Patches quoting the parent, some replacing with fragments.
        6..=11 => {
            lines.push("I change the walk.".into());
            // Now and then far more patches than a reply may hold.
            let most = if g.chance(0.05) { 500 } else { 4 };
            for _ in 0..1 + g.below(most) {
                lines.push(SEARCH.into());
                lines.extend(quote_of(g, parent));
                lines.push(DIVIDER.into());
                for _ in 0..g.below(4) {
                    lines.push(g.pick(&FRAGMENTS).to_string());
                }
                lines.extend(quote_of(g, parent));
                lines.push(REPLACE.into());
            }
        }
        // A whole program in a fence, with or without markers.
        12..=18 => {
            lines.push(g.pick(&["```python", "```", "```py"]).into());
            for l in parent.lines() {
                if g.chance(0.9) {
                    lines.push(l.into());
                }
                if g.chance(0.1) {
                    lines.push(g.pick(&FRAGMENTS).into());
                }
            }
            for _ in 0..g.lines() / 4 {
                lines.push(format!("walk(plan, {})", g.below(9)));
            }
            lines.push("```".into());
        }
        // Built to be slow: a long quote that misses the repetitive parent only at its end,
        // or one long line.
        _ => {
            lines.push(SEARCH.into());
            let n = parent.lines().count() / 2;
            let line = parent.lines().nth(2).unwrap_or("a");
            lines.extend(std::iter::repeat_n(line.to_string(), n));
            lines.push("no such line".into());
            lines.push(DIVIDER.into());
            // Now and then a line of a megabyte (a reply at the body cap is 8 MiB).
            let long = if g.chance(0.01) { 1 << 20 } else { 1 << 12 };
            lines.push("x".repeat(g.below(long)));
            lines.push(REPLACE.into());
        }
    }
    // Mangled: lines dropped, repeated or swapped for fragments.
    if g.chance(0.5) {
        for _ in 0..1 + g.below(5) {
            let i = g.below(lines.len());
            match g.below(3) {
                0 if !lines.is_empty() => {
                    lines.remove(i);
                }
                1 if !lines.is_empty() => {
                    let l = lines[i].clone();
                    lines.insert(i, l);
                }
                _ => lines.insert(i.min(lines.len()), g.pick(&FRAGMENTS).into()),
            }
        }
    }
    let eol = if g.chance(0.2) { "\r\n" } else { "\n" };
    let mut text = lines.join(eol);
    // Cut off, as a reply at its token limit is.
    if g.chance(0.2) {
        let at = g.below(text.len() + 1);
        text.truncate(text.floor_char_boundary(at));
    }
    text
}

/// The lines of `program` before and after its evolve block.
fn fixed_lines(program: &str) -> Option<(Vec<&str>, Vec<&str>)> {
    let lines: Vec<&str> = program.lines().collect();
    let r = block_lines(&lines);
    (r.start > 0).then(|| (lines[..r.start].to_vec(), lines[r.end..].to_vec()))
}

/// One case: every property (and whether the reply gave a child), or what broke.
fn check(parent: &str, reply: &str) -> Result<bool, String> {
    let input = parent.len() + reply.len();
    let ((result, verdict, prompt), peak) = peak_during(|| {
        let r = child(parent, reply);
        let v = novelty::verdict(reply);
        let p = r.as_ref().err().map(|e| prompts::retry_turn(e).len());
        (r, v, p)
    });
    // The verdict has no property beyond its return: it must not panic or over-allocate.
    std::hint::black_box(verdict);
    let cap = ALLOC_PER_INPUT_BYTE * input + ALLOC_SLACK;
    if peak > cap {
        return Err(format!(
            "allocated {peak} bytes for {input} bytes of input (cap {cap})"
        ));
    }
    match result {
        Ok(c) => {
            if c.program.len() > MAX_PROGRAM_BYTES {
                return Err(format!("a child of {} bytes", c.program.len()));
            }
            let marked = fixed_lines(parent).is_some();
            if marked
                && c.how.ends_with("applied")
                && fixed_lines(parent) != fixed_lines(&c.program)
            {
                return Err(format!("patches ({}) changed the fixed lines", c.how));
            }
            Ok(true)
        }
        Err(e) => {
            if e.len() > MAX_ERROR_BYTES {
                return Err(format!("an error of {} bytes: {}…", e.len(), quote(&e)));
            }
            // The retry turn is the error and two lines of instructions.
            if prompt.is_some_and(|n| n > MAX_ERROR_BYTES + 200) {
                return Err(format!("a retry prompt of {prompt:?} bytes"));
            }
            Ok(false)
        }
    }
}

#[test]
fn ten_thousand_hostile_replies_parse_within_their_caps() {
    let done = Arc::new(AtomicUsize::new(0));
    let progress = done.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    // On a thread of its own, so that a hang is reported instead of waited out.
    std::thread::spawn(move || {
        let t0 = Instant::now();
        let (mut bytes, mut ok) = (0usize, 0usize);
        for case in 0..CASES {
            let mut g = Gen(SplitMix64::new(0x6675_7a7a ^ case as u64));
            let p = parent(&mut g);
            let r = reply(&mut g, &p);
            bytes += r.len();
            let outcome = std::panic::catch_unwind(|| check(&p, &r))
                .unwrap_or_else(|_| Err("panicked".into()));
            match outcome {
                Ok(gave) => ok += gave as usize,
                Err(e) => {
                    // Small inputs are shown whole, to be kept as a regression case.
                    let show = |t: &str| {
                        if t.len() < 4096 {
                            format!("{t:?}")
                        } else {
                            quote(t)
                        }
                    };
                    let _ = tx.send(Err(format!(
                        "case {case} ({} byte reply, {} byte parent): {e}\nparent: {}\nreply: {}",
                        r.len(),
                        p.len(),
                        show(&p),
                        show(&r)
                    )));
                    return;
                }
            }
            progress.store(case + 1, Ordering::Relaxed);
        }
        let _ = tx.send(Ok((t0.elapsed(), bytes, ok)));
    });
    match rx.recv_timeout(HANG_GUARD) {
        Ok(Ok((dt, bytes, ok))) => {
            println!(
                "{CASES} replies ({:.1} MB) in {:.2} s; {ok} gave a child",
                bytes as f64 / 1e6,
                dt.as_secs_f64()
            );
            // The generator must reach the parser's accepting paths too, not only errors.
            assert!(ok > CASES / 20, "only {ok} replies gave a child");
        }
        Ok(Err(e)) => panic!("{e}"),
        Err(_) => panic!(
            "no end after {HANG_GUARD:?}: case {} hangs",
            done.load(Ordering::Relaxed)
        ),
    }
}
