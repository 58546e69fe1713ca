//! Plan programs (DESIGN.md section 4): Python-syntax programs that build a contact plan,
//! run with Starlark under step, time, memory, size and nesting budgets.
//!
//! [`evaluate`] runs a program in this process; it closes every hazard except one: a single
//! builtin operation (`[0] * 100000000`) allocates before any budget can stop it, and an
//! allocation the machine cannot serve aborts the process. Untrusted text (LLM replies)
//! therefore goes through [`isolate::evaluate_isolated`], which runs the same code in a
//! worker process with a memory rlimit and a wall-clock kill.

mod api;
mod convert;
mod ctx;
pub mod isolate;
mod precheck;
mod recursion;

use std::borrow::Cow;
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use starlark::PrintHandler;
use starlark::environment::{Globals, GlobalsBuilder, LibraryExtension, Module};
use starlark::eval::Evaluator;
use starlark::syntax::{AstModule, Dialect, DialectTypes};

use crate::contact::ContactPlan;
use crate::scene::Scene;

pub use precheck::precheck;

/// The budgets a program runs under.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Limits {
    /// Largest accepted source, bytes (DESIGN.md: 64 KiB).
    pub max_source_bytes: usize,
    /// Deepest bracket nesting accepted by the pre-parse scan.
    pub max_bracket_depth: usize,
    /// Deepest block (indentation) nesting accepted by the pre-parse scan.
    pub max_block_depth: usize,
    /// Most operations one expression may chain without brackets (and most `elif` branches).
    pub max_expression_chain: usize,
    /// Starlark steps (calls and loop iterations).
    pub max_steps: u64,
    /// Wall-clock budget of one run.
    pub wall: Duration,
    /// Starlark heap cap, bytes.
    pub max_heap_bytes: usize,
    /// Deepest call stack (recursion is rejected before it runs; this bounds what is left).
    pub max_call_depth: usize,
    /// Most modes the helpers will build (far above the rule cap of 400, to bound memory).
    pub max_helper_modes: usize,
    /// Most steps one `walk` call may take.
    pub max_walk_steps: i32,
    /// Address-space cap of the isolated worker process, bytes.
    pub worker_memory_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_source_bytes: 64 * 1024,
            max_bracket_depth: 32,
            max_block_depth: 16,
            max_expression_chain: 64,
            max_steps: 2_000_000,
            wall: Duration::from_millis(500),
            max_heap_bytes: 64 << 20,
            max_call_depth: 40,
            max_helper_modes: 4000,
            max_walk_steps: 200,
            worker_memory_bytes: 512 << 20,
        }
    }
}

/// What kind of failure a program had.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ErrorKind {
    /// Over a size or nesting cap, found before parsing.
    Limit,
    /// Python that Starlark lacks (`while`, f-strings, `try`, classes, imports, recursion).
    Unsupported,
    /// Not valid Starlark.
    Syntax,
    /// Failed while running (a helper refused its arguments, a name is undefined, ...).
    Runtime,
    /// Ran out of steps, time or memory.
    Budget,
    /// Ran, but did not return a valid `contact_mode_seq` dict.
    Output,
    /// The sandbox itself failed (worker could not start or crashed for another reason).
    Internal,
}

/// A failing program: where and why, in words the search turns into feedback.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub struct ProgramError {
    /// The class of failure.
    pub kind: ErrorKind,
    /// 1-based line in the program as submitted, when known.
    pub line: Option<u32>,
    /// 1-based column, when known.
    pub column: Option<u32>,
    /// What went wrong and what to do instead.
    pub message: String,
}

impl std::fmt::Display for ProgramError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(l) if !self.message.starts_with("line ") => {
                write!(f, "line {l}: {}", self.message)
            }
            _ => write!(f, "{}", self.message),
        }
    }
}

/// Longest message a program's error carries, bytes: a program controls the text of its
/// failures (`fail("E" * 30000000)`), and that text becomes feedback, checkpoints and prompts.
pub const MAX_MESSAGE_BYTES: usize = 2048;

/// `text` cut to at most `max` bytes (at a character boundary), ending with a mark that says
/// how much was cut; text within `max` comes back as it is.
pub fn truncated(text: &str, max: usize) -> Cow<'_, str> {
    if text.len() <= max {
        return Cow::Borrowed(text);
    }
    // The mark's length depends on the count it names; 40 bytes bound it for any usize.
    let keep = max.saturating_sub(40);
    let mut cut = keep;
    while !text.is_char_boundary(cut) {
        cut -= 1;
    }
    let mark = format!(" [... {} more bytes cut]", text.len() - cut);
    if cut + mark.len() > max {
        // Too small a cap for the mark: the text alone, cut.
        let mut cut = max;
        while !text.is_char_boundary(cut) {
            cut -= 1;
        }
        return Cow::Owned(text[..cut].to_string());
    }
    Cow::Owned(format!("{}{mark}", &text[..cut]))
}

impl ProgramError {
    /// The error with its message cut to [`MAX_MESSAGE_BYTES`].
    pub fn capped(mut self) -> Self {
        if let Cow::Owned(m) = truncated(&self.message, MAX_MESSAGE_BYTES) {
            self.message = m;
        }
        self
    }
}

/// The Starlark dialect of plan programs: the standard one, plus top-level statements,
/// keyword-only arguments and type annotations (parsed, not checked), which LLMs write.
pub fn dialect() -> Dialect {
    Dialect {
        enable_load: false,
        enable_top_level_stmt: true,
        enable_keyword_only_arguments: true,
        enable_types: DialectTypes::ParseOnly,
        ..Dialect::Standard
    }
}

/// `text` without a leading UTF-8 byte-order mark (editors on Windows write one; neither
/// Starlark nor TOML accepts it).
pub fn without_bom(text: &str) -> &str {
    text.strip_prefix('\u{feff}').unwrap_or(text)
}

/// Name of the function a plan program defines.
pub const ENTRY: &str = "generate_contact_plan";

/// Program text ready to parse, and how its lines map back to the submitted text.
#[derive(Debug, Clone, PartialEq)]
pub struct Prepared {
    /// A whole module defining `generate_contact_plan(scene)`.
    pub module: String,
    /// Lines added in front of the submitted text (1 when a body was wrapped).
    pub line_offset: u32,
}

/// Accepts a whole module or only the body of `generate_contact_plan(scene)`.
pub fn prepare(src: &str) -> Prepared {
    let is_module = src.lines().any(|l| {
        l.starts_with(&format!("def {ENTRY}(")) || l.starts_with(&format!("def {ENTRY} ("))
    });
    if is_module {
        return Prepared {
            module: src.to_string(),
            line_offset: 0,
        };
    }
    // A body: strip its common indentation, then indent it under the def.
    let indent = src
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.len() - l.trim_start_matches([' ', '\t']).len())
        .min()
        .unwrap_or(0);
    let mut module = format!("def {ENTRY}(scene):\n");
    for l in src.lines() {
        if l.trim().is_empty() {
            module.push('\n');
        } else {
            module.push_str("    ");
            module.push_str(l.get(indent..).unwrap_or(l.trim_start()));
            module.push('\n');
        }
    }
    if src
        .lines()
        .all(|l| l.trim().is_empty() || l.trim_start().starts_with('#'))
    {
        module.push_str("    pass\n");
    }
    Prepared {
        module,
        line_offset: 1,
    }
}

/// The globals every plan program sees: Starlark's standard library, `print` (discarded:
/// LLMs print while reasoning, and a program has no output but its plan) and the helpers.
pub fn globals() -> Globals {
    GlobalsBuilder::extended_by(&[LibraryExtension::Print])
        .with(api::plan_api)
        .build()
}

struct DiscardPrint;

impl PrintHandler for DiscardPrint {
    fn println(&self, _text: &str) -> starlark::Result<()> {
        Ok(())
    }
}

/// What a successful run returns besides the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// Starlark steps used.
    pub steps: u64,
    /// Wall time of parse and run, microseconds.
    pub micros: u64,
}

/// Runs a plan program in this process. Only for trusted text: see the module docs.
///
/// Deep recursion in the parser and evaluator scales with nesting, which the pre-parse
/// caps bound; callers that raise those caps should run this on a thread with a big stack.
pub fn evaluate(
    scene: &Scene,
    src: &str,
    limits: &Limits,
) -> Result<(ContactPlan, RunInfo), ProgramError> {
    evaluate_uncapped(scene, src, limits).map_err(ProgramError::capped)
}

fn evaluate_uncapped(
    scene: &Scene,
    src: &str,
    limits: &Limits,
) -> Result<(ContactPlan, RunInfo), ProgramError> {
    let t0 = Instant::now();
    let src = without_bom(src);
    precheck(src, limits)?;
    let prepared = prepare(src);
    let off = prepared.line_offset;
    let ast = AstModule::parse("program.py", prepared.module.clone(), &dialect())
        .map_err(|e| convert::starlark_error(ErrorKind::Syntax, &e, off))?;
    recursion::reject_recursion(&ast, off)?;
    let globals = globals();
    let ctx = ctx::Ctx::new(scene, limits);
    let (plan, steps) = Module::with_temp_heap(|module| {
        // On the frozen heap, the scene is read-only to the program. Building it is set-up,
        // not the program's work: the program's clock starts after it.
        let sv = convert::frozen_scene(module.frozen_heap(), scene).to_value();
        let deadline = Instant::now() + limits.wall;
        let mut eval = Evaluator::new(&module);
        eval.extra = Some(&ctx);
        eval.set_print_handler(&DiscardPrint);
        let setup = |e: anyhow::Error| ProgramError {
            kind: ErrorKind::Internal,
            line: None,
            column: None,
            message: format!("could not set a budget: {e}"),
        };
        eval.set_max_tick_count(limits.max_steps).map_err(setup)?;
        eval.set_max_callstack_size(limits.max_call_depth)
            .map_err(setup)?;
        eval.set_max_heap_size(limits.max_heap_bytes)
            .map_err(setup)?;
        eval.set_check_cancelled(Box::new(move || Instant::now() > deadline));
        if let Err(e) = eval.eval_module(ast, &globals) {
            return Err(convert::run_error(
                &e,
                off,
                limits,
                eval.get_total_tick_count(),
            ));
        }
        let f = module.get(ENTRY).ok_or_else(|| ProgramError {
            kind: ErrorKind::Output,
            line: None,
            column: None,
            message: format!("the program does not define {ENTRY}(scene); write only its body, or a module that defines it"),
        })?;
        let out = match eval.eval_function(f, &[sv], &[]) {
            Ok(v) => v,
            Err(e) => {
                return Err(convert::run_error(
                    &e,
                    off,
                    limits,
                    eval.get_total_tick_count(),
                ));
            }
        };
        let plan = convert::plan_from_value(scene, out, &ctx, off)?;
        Ok((plan, eval.get_total_tick_count()))
    })?;
    Ok((
        plan,
        RunInfo {
            steps,
            micros: t0.elapsed().as_micros() as u64,
        },
    ))
}
