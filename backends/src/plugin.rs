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

use std::ffi::{CStr, CString, c_char};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use serde_json::{Value, json};

use crate::backend::{Backend, BoxFuture, Counters, Error, Event, Stats};
use crate::clip;
use crate::types::{Request, Response, Usage};

/// The ABI version this build speaks.
pub const PLUGIN_ABI: u32 = 1;

type AbiFn = unsafe extern "C" fn() -> u32;
type CallFn = unsafe extern "C" fn(*const c_char) -> *mut c_char;
type FreeFn = unsafe extern "C" fn(*mut c_char);

/// The loaded library and its entry points (valid while `_lib` lives).
struct Loaded {
    call: CallFn,
    free: FreeFn,
    _lib: libloading::Library,
}

/// A backend in a shared library.
pub struct Plugin {
    path: PathBuf,
    loaded: Arc<Loaded>,
    model: String,
    counters: Counters,
}

impl Plugin {
    /// Loads `path`, checks its ABI version and asks its model id.
    pub fn open(path: &Path) -> Result<Self, Error> {
        let name = path.display().to_string();
        let bad = |reason: String| Error::Config(format!("plugin {name}: {reason}"));
        // SAFETY: loading runs the library's initialisers; a plugin is code the user chose to
        // run, like the binary itself.
        let lib = unsafe { libloading::Library::new(path) }.map_err(|e| bad(e.to_string()))?;
        // SAFETY: the symbols are looked up with the ABI's signatures; a library exporting
        // them with other signatures breaks the ABI contract documented above.
        let (abi, call, free) = unsafe {
            let abi: AbiFn = *lib
                .get::<AbiFn>(b"motiondisco_plugin_abi\0")
                .map_err(|e| bad(format!("no motiondisco_plugin_abi ({e})")))?;
            let call: CallFn = *lib
                .get::<CallFn>(b"motiondisco_plugin_call\0")
                .map_err(|e| bad(format!("no motiondisco_plugin_call ({e})")))?;
            let free: FreeFn = *lib
                .get::<FreeFn>(b"motiondisco_plugin_free\0")
                .map_err(|e| bad(format!("no motiondisco_plugin_free ({e})")))?;
            (abi, call, free)
        };
        // SAFETY: a function of no arguments returning an integer, per the ABI.
        let version = unsafe { abi() };
        if version != PLUGIN_ABI {
            return Err(bad(format!(
                "ABI version {version}, this build speaks {PLUGIN_ABI}"
            )));
        }
        let loaded = Arc::new(Loaded {
            call,
            free,
            _lib: lib,
        });
        let reply = invoke(&loaded, &json!({"abi": PLUGIN_ABI, "op": "model"})).map_err(&bad)?;
        let model = reply
            .get("model")
            .and_then(Value::as_str)
            .ok_or_else(|| bad(format!("`model` reply without a model: {reply}")))?
            .to_string();
        Ok(Plugin {
            path: path.to_path_buf(),
            loaded,
            model,
            counters: Counters::default(),
        })
    }

    fn error(&self, reason: String) -> Error {
        Error::Plugin {
            lib: self.path.display().to_string(),
            reason,
        }
    }

    /// Runs one call on a blocking thread (plugins are synchronous).
    async fn call(&self, request: Value) -> Result<Value, Error> {
        let loaded = Arc::clone(&self.loaded);
        let r = tokio::task::spawn_blocking(move || invoke(&loaded, &request))
            .await
            .map_err(|e| self.error(format!("call aborted: {e}")))?;
        let v = r.map_err(|reason| self.error(reason))?;
        match v.get("error").and_then(Value::as_str) {
            Some("unsupported") => Err(Error::Unsupported("this call".into())),
            Some(e) => Err(self.error(e.to_string())),
            None => Ok(v),
        }
    }
}

/// One round trip through the C ABI.
fn invoke(l: &Loaded, request: &Value) -> Result<Value, String> {
    let c = CString::new(request.to_string()).map_err(|e| format!("request has a NUL: {e}"))?;
    // SAFETY: `c` is a valid NUL-terminated string for the duration of the call.
    let p = unsafe { (l.call)(c.as_ptr()) };
    if p.is_null() {
        return Err("motiondisco_plugin_call returned NULL".into());
    }
    // SAFETY: the ABI says `p` is a NUL-terminated string owned by the plugin until freed.
    let text = unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned();
    // SAFETY: `p` came from this plugin's `_call` and is freed exactly once.
    unsafe { (l.free)(p) };
    serde_json::from_str(&text).map_err(|e| format!("reply is not JSON ({e}): {}", clip(&text)))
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
            let r = self.call(req).await.and_then(|v| {
                let text = v.get("text").and_then(Value::as_str).ok_or_else(|| {
                    self.error(format!("reply without `text`: {}", clip(&v.to_string())))
                })?;
                let n = |k: &str| v.get(k).and_then(Value::as_u64).unwrap_or(0);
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
                    cost_usd: v.get("cost_usd").and_then(Value::as_f64).unwrap_or(0.0),
                    latency_s: t0.elapsed().as_secs_f64(),
                    retries: 0,
                })
            });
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
