//! `plugin:LIB.so`: a backend in a shared library, through a small versioned C ABI.
//!
//! ABI version 1. The library exports three functions:
//!
//! ```c
//! uint32_t motiondisco_plugin_abi(void);                 /* returns 1 */
//! char *motiondisco_plugin_call(const char *request);    /* JSON in, JSON out (UTF-8, NUL-terminated) */
//! void motiondisco_plugin_free(char *reply);             /* frees what _call returned */
//! ```
//!
//! Requests are `{"abi": 1, "op": "model"}`, `{"abi": 1, "op": "complete", "request":
//! REQUEST}` (REQUEST as `types::Request` serialises) and `{"abi": 1, "op": "embed", "texts":
//! [..]}`. Replies are `{"model": ".."}`, `{"text": "..", "model": "..", "input_tokens": n,
//! "output_tokens": n, "cost_usd": x}`, `{"embeddings": [[..], ..]}`, or `{"error": ".."}`
//! (`{"error": "unsupported"}` for an op the plugin does not offer). `_call` may be called
//! from several threads at once. `backends/plugin-example` is a plugin in Rust.
//!
//! With a [`Host`] (the binary's hidden `__plugin-host LIB` subcommand) the library is loaded
//! in child processes that speak the same ABI inside them, one JSON request and one JSON reply
//! per line on their stdin and stdout: a plugin that crashes ends its host and fails one
//! call, and the next call starts a new host. Without one it is loaded in this process.

use std::ffi::{CStr, CString, c_char};
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde_json::{Value, json};

use crate::backend::{Backend, BoxFuture, Counters, Error, Event, Stats};
use crate::clip;
use crate::types::{Request, Response, Usage, check_cost};

/// The ABI version this build speaks.
pub const PLUGIN_ABI: u32 = 1;

/// Largest reply read from a plugin, bytes (as an HTTP body, `http::MAX_BODY_BYTES`).
pub const MAX_REPLY_BYTES: usize = crate::http::MAX_BODY_BYTES;

type AbiFn = unsafe extern "C" fn() -> u32;
type CallFn = unsafe extern "C" fn(*const c_char) -> *mut c_char;
type FreeFn = unsafe extern "C" fn(*mut c_char);

/// How to start a plugin host: a program and the arguments before the library's path that
/// make it call [`serve`].
#[derive(Clone, Debug, PartialEq)]
pub struct Host {
    /// The executable.
    pub program: PathBuf,
    /// Arguments selecting the host mode.
    pub args: Vec<String>,
}

/// A library loaded in this process, and its entry points (valid while `_lib` lives).
pub struct Library {
    call: CallFn,
    free: FreeFn,
    _lib: libloading::Library,
}

impl Library {
    /// Loads `path` and checks its ABI version.
    pub fn open(path: &Path) -> Result<Self, String> {
        // SAFETY: loading runs the library's initialisers; a plugin is code the user chose to
        // run, like the binary itself.
        let lib = unsafe { libloading::Library::new(path) }.map_err(|e| e.to_string())?;
        // SAFETY: the symbols are looked up with the ABI's signatures; a library exporting
        // them with other signatures breaks the ABI contract documented above.
        let (abi, call, free) = unsafe {
            let abi: AbiFn = *lib
                .get::<AbiFn>(b"motiondisco_plugin_abi\0")
                .map_err(|e| format!("no motiondisco_plugin_abi ({e})"))?;
            let call: CallFn = *lib
                .get::<CallFn>(b"motiondisco_plugin_call\0")
                .map_err(|e| format!("no motiondisco_plugin_call ({e})"))?;
            let free: FreeFn = *lib
                .get::<FreeFn>(b"motiondisco_plugin_free\0")
                .map_err(|e| format!("no motiondisco_plugin_free ({e})"))?;
            (abi, call, free)
        };
        // SAFETY: a function of no arguments returning an integer, per the ABI.
        let version = unsafe { abi() };
        if version != PLUGIN_ABI {
            return Err(format!(
                "ABI version {version}, this build speaks {PLUGIN_ABI}"
            ));
        }
        Ok(Library {
            call,
            free,
            _lib: lib,
        })
    }

    /// One round trip through the C ABI.
    pub fn call(&self, request: &Value) -> Result<Value, String> {
        let c = CString::new(request.to_string()).map_err(|e| format!("request has a NUL: {e}"))?;
        // SAFETY: `c` is a valid NUL-terminated string for the duration of the call.
        let p = unsafe { (self.call)(c.as_ptr()) };
        if p.is_null() {
            return Err("motiondisco_plugin_call returned NULL".into());
        }
        // SAFETY: the ABI says `p` is a NUL-terminated string owned by the plugin until freed.
        let reply = unsafe { CStr::from_ptr(p) };
        let n = reply.to_bytes().len();
        let parsed = if n > MAX_REPLY_BYTES {
            Err(format!(
                "the reply is {n} bytes; replies are capped at {MAX_REPLY_BYTES}"
            ))
        } else {
            let text = reply.to_string_lossy();
            serde_json::from_str(&text)
                .map_err(|e| format!("reply is not JSON ({e}): {}", clip(&text)))
        };
        // SAFETY: `p` came from this plugin's `_call` and is freed exactly once.
        unsafe { (self.free)(p) };
        parsed
    }
}

/// The host side: loads `lib`, says whether it loaded (`{"host": "ready"}` or `{"error":
/// ..}`) and answers one request per stdin line until stdin closes. Returns the exit code.
pub fn serve(lib: &Path) -> i32 {
    let Some(mut out) = protocol_out() else {
        return 3;
    };
    let mut say = |v: &Value| writeln!(out, "{v}").and_then(|()| out.flush()).is_ok();
    let l = match Library::open(lib) {
        Ok(l) => l,
        Err(e) => {
            say(&json!({ "error": e }));
            return 2;
        }
    };
    if !say(&json!({"host": "ready"})) {
        return 3;
    }
    let mut input = std::io::stdin().lock();
    let mut line = Vec::new();
    loop {
        line.clear();
        // The parent writes what it serialised; the cap only bounds a broken parent.
        match (&mut input)
            .take(MAX_REPLY_BYTES as u64 + 1)
            .read_until(b'\n', &mut line)
        {
            Ok(0) => return 0,
            Ok(_) => {}
            Err(_) => return 3,
        }
        let reply = serde_json::from_slice::<Value>(&line)
            .map_err(|e| format!("the host got a request that is not JSON: {e}"))
            .and_then(|r| l.call(&r))
            .unwrap_or_else(|e| json!({ "error": e }));
        if !say(&reply) {
            return 3;
        }
    }
}

/// The replies' channel: the host's stdout, moved to a descriptor of its own, with the
/// plugin's stdout sent to stderr so that what a plugin prints cannot break the protocol.
#[cfg(unix)]
fn protocol_out() -> Option<std::fs::File> {
    use std::os::fd::FromRawFd;
    // SAFETY: dup and dup2 on the process's own standard descriptors; the new descriptor is
    // owned by the returned File alone.
    unsafe {
        let fd = libc::dup(1);
        if fd < 0 || libc::dup2(2, 1) < 0 {
            return None;
        }
        Some(std::fs::File::from_raw_fd(fd))
    }
}

/// The replies' channel: the host's stdout.
#[cfg(not(unix))]
fn protocol_out() -> Option<std::io::Stdout> {
    Some(std::io::stdout())
}

/// A running host process.
struct Proc {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl Proc {
    /// Starts `host` on `lib` and waits for its word that the library loaded.
    fn start(host: &Host, lib: &Path) -> Result<Proc, String> {
        let mut child = Command::new(&host.program)
            .args(&host.args)
            .arg(lib)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| {
                format!(
                    "cannot start the plugin host {}: {e}",
                    host.program.display()
                )
            })?;
        let (Some(stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
            return Err("the plugin host has no pipes".into());
        };
        let mut p = Proc {
            child,
            stdin,
            stdout: BufReader::new(stdout),
        };
        let hello = p.read()?;
        match hello.get("error").and_then(Value::as_str) {
            Some(e) => Err(e.to_string()),
            None if hello.get("host").and_then(Value::as_str) == Some("ready") => Ok(p),
            None => Err(format!("the plugin host said {}", clip(&hello.to_string()))),
        }
    }

    /// One reply line; when there is none, how the host ended.
    fn read(&mut self) -> Result<Value, String> {
        let mut line = Vec::new();
        let n = (&mut self.stdout)
            .take(MAX_REPLY_BYTES as u64 + 1)
            .read_until(b'\n', &mut line)
            .map_err(|e| format!("lost the plugin host: {e}"))?;
        if n == 0 {
            return Err(self.ended());
        }
        if line.len() > MAX_REPLY_BYTES {
            return Err(format!(
                "the reply is over {MAX_REPLY_BYTES} bytes, the cap on replies"
            ));
        }
        serde_json::from_slice(&line).map_err(|e| {
            format!(
                "reply is not JSON ({e}): {}",
                clip(&String::from_utf8_lossy(&line))
            )
        })
    }

    /// How the host ended (it closed its stdout: it crashed or exited).
    fn ended(&mut self) -> String {
        match self.child.wait() {
            Ok(st) => match signal(&st) {
                Some(sig) => format!(
                    "the plugin crashed (its host process was killed by signal {sig}); this call failed, the next starts a new host"
                ),
                None => format!("the plugin host exited ({st}) without a reply"),
            },
            Err(e) => format!("lost the plugin host: {e}"),
        }
    }

    fn call(&mut self, request: &Value) -> Result<Value, String> {
        if writeln!(self.stdin, "{request}")
            .and_then(|()| self.stdin.flush())
            .is_err()
        {
            return Err(self.ended());
        }
        self.read()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        // A host that answers is idle and ends when its stdin closes; one that broke the
        // protocol may not, so it is killed.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[cfg(unix)]
fn signal(st: &std::process::ExitStatus) -> Option<i32> {
    std::os::unix::process::ExitStatusExt::signal(st)
}

#[cfg(not(unix))]
fn signal(_: &std::process::ExitStatus) -> Option<i32> {
    None
}

/// Hosts of one library: idle ones wait for the next call, a broken one is dropped.
struct Pool {
    host: Host,
    lib: PathBuf,
    idle: Mutex<Vec<Proc>>,
}

impl Pool {
    fn call(&self, request: &Value) -> Result<Value, String> {
        let idle = self.idle.lock().unwrap_or_else(|e| e.into_inner()).pop();
        let mut p = match idle {
            Some(p) => p,
            None => Proc::start(&self.host, &self.lib)?,
        };
        let r = p.call(request)?;
        self.idle.lock().unwrap_or_else(|e| e.into_inner()).push(p);
        Ok(r)
    }
}

/// Where the library runs.
enum Loaded {
    InProcess(Library),
    Hosted(Pool),
}

impl Loaded {
    fn call(&self, request: &Value) -> Result<Value, String> {
        match self {
            Loaded::InProcess(l) => l.call(request),
            Loaded::Hosted(p) => p.call(request),
        }
    }
}

/// A backend in a shared library.
pub struct Plugin {
    path: PathBuf,
    loaded: Arc<Loaded>,
    model: String,
    counters: Counters,
}

impl Plugin {
    /// Loads `path` (in hosts started by `host`, else in this process), checks its ABI
    /// version and asks its model id.
    pub fn open(path: &Path, host: Option<&Host>) -> Result<Self, Error> {
        let name = path.display().to_string();
        let bad = |reason: String| Error::Config(format!("plugin {name}: {reason}"));
        let loaded = match host {
            None => Loaded::InProcess(Library::open(path).map_err(&bad)?),
            Some(h) => {
                let pool = Pool {
                    host: h.clone(),
                    lib: path.to_path_buf(),
                    idle: Mutex::default(),
                };
                // The first host checks the library now, and serves the first call later.
                let first = Proc::start(h, path).map_err(&bad)?;
                pool.idle
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .push(first);
                Loaded::Hosted(pool)
            }
        };
        let reply = loaded
            .call(&json!({"abi": PLUGIN_ABI, "op": "model"}))
            .map_err(&bad)?;
        let model = reply
            .get("model")
            .and_then(Value::as_str)
            .ok_or_else(|| {
                bad(format!(
                    "`model` reply without a model: {}",
                    clip(&reply.to_string())
                ))
            })?
            .to_string();
        Ok(Plugin {
            path: path.to_path_buf(),
            loaded: Arc::new(loaded),
            model,
            counters: Counters::default(),
        })
    }

    fn error(&self, reason: String) -> Error {
        Error::Plugin {
            lib: self.path.display().to_string(),
            reason: crate::redact::redact(&reason, None),
        }
    }

    /// Runs one call on a blocking thread (plugins are synchronous).
    async fn call(&self, request: Value) -> Result<Value, Error> {
        let loaded = Arc::clone(&self.loaded);
        let r = tokio::task::spawn_blocking(move || loaded.call(&request))
            .await
            .map_err(|e| self.error(format!("call aborted: {e}")))?;
        let v = r.map_err(|reason| self.error(reason))?;
        match v.get("error").and_then(Value::as_str) {
            Some("unsupported") => Err(Error::Unsupported("this call".into())),
            Some(e) => Err(self.error(e.to_string())),
            None => Ok(v),
        }
    }

    /// The completion a reply describes; a cost that is negative or not finite is refused.
    fn response(&self, v: &Value, t0: Instant) -> Result<Response, Error> {
        let text = v
            .get("text")
            .and_then(Value::as_str)
            .ok_or_else(|| self.error(format!("reply without `text`: {}", clip(&v.to_string()))))?;
        let n = |k: &str| v.get(k).and_then(Value::as_u64).unwrap_or(0);
        let cost = match v.get("cost_usd") {
            None | Some(Value::Null) => 0.0,
            Some(c) => c
                .as_f64()
                .ok_or_else(|| format!("cost_usd {c} is not a number"))
                .and_then(check_cost)
                .map_err(|e| self.error(e))?,
        };
        Ok(Response {
            text: text.to_string(),
            model: v
                .get("model")
                .and_then(Value::as_str)
                .map_or_else(|| self.model.clone(), str::to_string),
            usage: Usage {
                input_tokens: n("input_tokens"),
                output_tokens: n("output_tokens"),
            },
            cost_usd: cost,
            latency_s: t0.elapsed().as_secs_f64(),
            retries: 0,
        })
    }
}

impl Backend for Plugin {
    fn model(&self) -> String {
        self.model.clone()
    }

    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            self.counters.count(Event::Call);
            let t0 = Instant::now();
            let req = json!({"abi": PLUGIN_ABI, "op": "complete", "request": request});
            let r = self.call(req).await.and_then(|v| self.response(&v, t0));
            self.counters.completion(&r);
            r
        })
    }

    fn embed<'a>(&'a self, texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async move {
            let v = self
                .call(json!({"abi": PLUGIN_ABI, "op": "embed", "texts": texts}))
                .await?;
            let e: Vec<Vec<f32>> = v
                .get("embeddings")
                .cloned()
                .and_then(|e| serde_json::from_value(e).ok())
                .ok_or_else(|| {
                    self.error(format!(
                        "reply without `embeddings`: {}",
                        clip(&v.to_string())
                    ))
                })?;
            if e.len() != texts.len() {
                return Err(self.error(format!(
                    "{} embeddings for {} texts",
                    e.len(),
                    texts.len()
                )));
            }
            Ok(e)
        })
    }

    fn stats(&self) -> Stats {
        self.counters.snapshot()
    }
}
