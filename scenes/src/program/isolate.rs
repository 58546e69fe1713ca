//! Running untrusted plan programs in a worker process.
//!
//! The worker (`serve`) reads one request on stdin, caps its own address space, evaluates on a
//! thread with a large stack and writes one reply on stdout. The parent kills it at the
//! wall-clock deadline. A program that asks for more memory than the cap makes the worker
//! abort; the parent reports that as a budget error and carries on.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::{ErrorKind, Limits, ProgramError, RunInfo, evaluate, precheck};
use crate::contact::ContactPlan;
use crate::scene::Scene;

/// How to start a worker: a program and the arguments that make it call [`serve`].
#[derive(Debug, Clone, PartialEq)]
pub struct Worker {
    /// The executable.
    pub program: PathBuf,
    /// Arguments selecting the worker mode.
    pub args: Vec<String>,
}

#[derive(Serialize, Deserialize)]
struct Request {
    scene: Scene,
    source: String,
    limits: Limits,
}

#[derive(Serialize, Deserialize)]
enum Reply {
    Plan(ContactPlan, RunInfo),
    Error(ProgramError),
}

/// Extra wall time the parent allows past the program's budget, for reading the reply.
const STARTUP_GRACE: Duration = Duration::from_millis(250);
/// Longest the worker may take to start and read its request, before the program's clock
/// starts: set-up is not the program's work, but a worker that never gets ready is stopped.
const SETUP_LIMIT: Duration = Duration::from_secs(20);
/// What the worker writes once set up (JSON whitespace, so the reply still parses).
const READY: u8 = b'\n';
/// Longest worker reply read: a plan of `max_helper_modes` modes over a scene's channels fits
/// many times over, and a worker that writes more is not waited on.
const MAX_REPLY_BYTES: usize = 32 << 20;
/// Stack of the evaluation thread: the parser and evaluator recurse with nesting.
const EVAL_STACK_BYTES: usize = 64 << 20;

fn internal(message: String) -> ProgramError {
    ProgramError {
        kind: ErrorKind::Internal,
        line: None,
        column: None,
        message,
    }
}

/// Evaluates a program in a fresh worker process under `limits`.
pub fn evaluate_isolated(
    worker: &Worker,
    scene: &Scene,
    source: &str,
    limits: &Limits,
) -> Result<(ContactPlan, RunInfo), ProgramError> {
    let source = super::without_bom(source);
    // Cheap rejections need no process.
    precheck(source, limits)?;
    let request = serde_json::to_vec(&Request {
        scene: scene.clone(),
        source: source.to_string(),
        limits: *limits,
    })
    .map_err(|e| internal(format!("could not encode the worker request: {e}")))?;

    let mut child = Command::new(&worker.program)
        .args(&worker.args)
        .env_clear()
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| {
            internal(format!(
                "could not start the plan worker {}: {e}",
                worker.program.display()
            ))
        })?;
    let started = Instant::now();
    let mut stdin = child.stdin.take();
    let writer = std::thread::spawn(move || {
        if let Some(s) = stdin.as_mut() {
            // A worker that dies early closes the pipe; its exit status tells why.
            let _ = s.write_all(&request);
        }
    });
    let mut out = child.stdout.take();
    let ready = std::sync::Arc::new(std::sync::OnceLock::new());
    let ready_w = ready.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(o) = out.as_mut() {
            let mut first = [0u8; 1];
            if matches!(o.read(&mut first), Ok(1)) {
                let _ = ready_w.set(Instant::now());
                buf.push(first[0]);
            }
            // One byte past the cap tells an over-long reply from one that fits.
            let _ = o.take(MAX_REPLY_BYTES as u64 + 1).read_to_end(&mut buf);
        }
        buf
    });
    let mut err = child.stderr.take();
    let err_reader = std::thread::spawn(move || {
        let mut buf = Vec::new();
        if let Some(e) = err.as_mut() {
            let _ = e.take(64 * 1024).read_to_end(&mut buf);
        }
        buf
    });

    let mut never_ready = false;
    let status = loop {
        // The program's clock starts when the worker says it is set up.
        let deadline = match ready.get() {
            Some(t) => *t + limits.wall + STARTUP_GRACE,
            None => started + SETUP_LIMIT,
        };
        match child.try_wait() {
            Ok(Some(st)) => break Some(st),
            Ok(None) if Instant::now() >= deadline => {
                never_ready = ready.get().is_none();
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(1)),
            Err(e) => return Err(internal(format!("lost the plan worker: {e}"))),
        }
    };
    let _ = writer.join();
    let stdout = reader.join().unwrap_or_default();
    let stderr = String::from_utf8_lossy(&err_reader.join().unwrap_or_default()).to_string();
    if never_ready {
        return Err(internal(format!(
            "the plan worker did not get ready within {} s",
            SETUP_LIMIT.as_secs()
        )));
    }
    let Some(status) = status else {
        return Err(ProgramError {
            kind: ErrorKind::Budget,
            line: None,
            column: None,
            message: format!(
                "the program ran past its time budget of {} ms and was stopped: an endless loop, or one huge operation such as [0] * 100000000?",
                limits.wall.as_millis()
            ),
        });
    };
    if stdout.len() > MAX_REPLY_BYTES {
        return Err(internal(format!(
            "the plan worker's reply is longer than {} MiB",
            MAX_REPLY_BYTES >> 20
        )));
    }
    if status.success() {
        return match serde_json::from_slice::<Reply>(&stdout) {
            Ok(Reply::Plan(p, info)) => Ok((p, info)),
            Ok(Reply::Error(e)) => Err(e.capped()),
            Err(e) => Err(internal(format!(
                "unreadable reply from the plan worker: {e}"
            ))),
        };
    }
    if stderr.contains("memory allocation of") || stderr.contains("capacity overflow") {
        return Err(memory_error(limits));
    }
    let tail: String = stderr.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
    Err(internal(format!(
        "the plan worker failed ({status}): {tail}"
    )))
}

fn memory_error(limits: &Limits) -> ProgramError {
    ProgramError {
        kind: ErrorKind::Budget,
        line: None,
        column: None,
        message: format!(
            "the program asked for more memory than the sandbox allows ({} MiB): a huge list or string such as [0] * 100000000?",
            limits.worker_memory_bytes >> 20
        ),
    }
}

fn cap_address_space(bytes: u64) {
    let lim = libc::rlimit {
        rlim_cur: bytes as libc::rlim_t,
        rlim_max: bytes as libc::rlim_t,
    };
    // SAFETY: setrlimit reads a valid, initialised struct; failure only leaves the cap off,
    // and the parent's wall-clock kill still bounds the run.
    unsafe {
        libc::setrlimit(libc::RLIMIT_AS, &lim);
    }
}

/// The worker side: one request on stdin, one reply on stdout. Returns the exit code.
pub fn serve() -> i32 {
    let mut input = Vec::new();
    if std::io::stdin().read_to_end(&mut input).is_err() {
        return 3;
    }
    let req: Request = match serde_json::from_slice(&input) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("plan worker: bad request: {e}");
            return 3;
        }
    };
    drop(input);
    cap_address_space(req.limits.worker_memory_bytes);
    // Set up: from here on the time is the program's.
    {
        let mut so = std::io::stdout().lock();
        if so.write_all(&[READY]).and_then(|_| so.flush()).is_err() {
            return 3;
        }
    }
    let req_limits = req.limits;
    let handle = std::thread::Builder::new()
        .name("plan-eval".into())
        .stack_size(EVAL_STACK_BYTES)
        .spawn(move || evaluate(&req.scene, &req.source, &req.limits));
    let reply = match handle.map(|h| h.join()) {
        Ok(Ok(Ok((plan, info)))) => Reply::Plan(plan, info),
        Ok(Ok(Err(e))) => Reply::Error(e),
        Ok(Err(payload)) => {
            let msg = payload
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            // Allocation failures under the memory cap surface as panics in some builtins,
            // and Starlark refuses a single value past 4 GiB with one.
            if [
                "capacity overflow",
                "memory allocation",
                "allocation failed",
                "out of memory",
                "AlignedSize must not exceed",
            ]
            .iter()
            .any(|m| msg.contains(m))
            {
                Reply::Error(memory_error(&req_limits))
            } else {
                Reply::Error(internal(format!(
                    "the evaluator panicked on this program: {msg}"
                )))
            }
        }
        Err(e) => Reply::Error(internal(format!(
            "could not start the evaluation thread: {e}"
        ))),
    };
    let out = serde_json::to_vec(&reply).unwrap_or_default();
    let mut so = std::io::stdout().lock();
    if so.write_all(&out).and_then(|_| so.flush()).is_err() {
        return 3;
    }
    0
}
