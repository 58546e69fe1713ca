//! An example proposal-backend plugin (ABI version 1 of `backends::plugin`).
//!
//! It answers a proposal with its parent program unchanged inside a ```python fence (the root
//! gets a program that walks one step), and embeds a text as its letter histogram. Build with
//! `cargo build -p motiondisco-plugin-example` and pass `--backend
//! plugin:target/debug/libmotiondisco_plugin_example.so`. Setting `MOTIONDISCO_EXAMPLE_PLUGIN_CRASH_TAG`
//! makes it segfault on matching requests (a test hook).

use std::ffi::{CStr, CString, c_char};

use serde_json::{Value, json};

/// The ABI version this plugin speaks.
#[unsafe(no_mangle)]
pub extern "C" fn motiondisco_plugin_abi() -> u32 {
    1
}

const ROOT_PROGRAM: &str = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}
# EVOLVE-BLOCK-START
walk(plan, 1)
# EVOLVE-BLOCK-END
return plan
";

/// A test hook: a completion whose request tag starts with this variable's value crashes the
/// plugin with a segfault, so that tests can show a crash costs one call and not the run.
const CRASH_VAR: &str = "MOTIONDISCO_EXAMPLE_PLUGIN_CRASH_TAG";

fn crash_if_asked(request: &Value) {
    let Ok(prefix) = std::env::var(CRASH_VAR) else {
        return;
    };
    let tag = request.get("tag").and_then(Value::as_str).unwrap_or("");
    if !prefix.is_empty() && tag.starts_with(&prefix) {
        // SAFETY: not safe at all, on purpose: a write to an unmapped page (non-null, so that
        // debug builds' pointer checks do not turn it into a tidy abort) is a real SIGSEGV.
        unsafe { std::ptr::without_provenance_mut::<u8>(8).write_volatile(1) };
    }
}

fn complete(request: &Value) -> Value {
    crash_if_asked(request);
    let parent = request
        .pointer("/purpose/propose/parent")
        .and_then(Value::as_str)
        .filter(|p| !p.trim().is_empty())
        .unwrap_or(ROOT_PROGRAM);
    let prompt_words: usize = request
        .get("messages")
        .and_then(Value::as_array)
        .map_or(0, |m| {
            m.iter()
                .filter_map(|x| x.get("content").and_then(Value::as_str))
                .map(|c| c.split_whitespace().count())
                .sum()
        });
    let text = format!("```python\n{parent}```\n");
    json!({
        "text": text,
        "model": "example-plugin/1",
        "input_tokens": prompt_words,
        "output_tokens": text.split_whitespace().count(),
        "cost_usd": 0.0,
    })
}

fn embed(texts: &[Value]) -> Value {
    let vectors: Vec<Vec<f32>> = texts
        .iter()
        .map(|t| {
            let mut h = [0f32; 26];
            for c in t.as_str().unwrap_or("").chars() {
                if c.is_ascii_alphabetic() {
                    h[(c.to_ascii_lowercase() as u8 - b'a') as usize] += 1.0;
                }
            }
            let n = h.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-6);
            h.iter().map(|x| x / n).collect()
        })
        .collect();
    json!({ "embeddings": vectors })
}

fn handle(request: &str) -> Value {
    let Ok(v) = serde_json::from_str::<Value>(request) else {
        return json!({"error": "request is not JSON"});
    };
    if v.get("abi").and_then(Value::as_u64) != Some(1) {
        return json!({"error": "this plugin speaks ABI version 1"});
    }
    match v.get("op").and_then(Value::as_str) {
        Some("model") => json!({"model": "example-plugin/1"}),
        Some("complete") => complete(v.get("request").unwrap_or(&Value::Null)),
        Some("embed") => embed(
            v.get("texts")
                .and_then(Value::as_array)
                .map_or(&[][..], Vec::as_slice),
        ),
        _ => json!({"error": "unsupported"}),
    }
}

/// One call: a JSON request in, a JSON reply out (freed with `motiondisco_plugin_free`).
///
/// # Safety
/// `request` is NULL or a valid NUL-terminated string.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn motiondisco_plugin_call(request: *const c_char) -> *mut c_char {
    let reply = if request.is_null() {
        json!({"error": "NULL request"})
    } else {
        // SAFETY: the caller passes a NUL-terminated string (the ABI contract).
        let r = unsafe { CStr::from_ptr(request) }.to_string_lossy();
        // A panic must not cross the C boundary.
        std::panic::catch_unwind(|| handle(&r))
            .unwrap_or_else(|_| json!({"error": "the plugin panicked"}))
    };
    CString::new(reply.to_string())
        .map(CString::into_raw)
        .unwrap_or(std::ptr::null_mut())
}

/// Frees a reply of `motiondisco_plugin_call`.
///
/// # Safety
/// `reply` is NULL or a pointer `motiondisco_plugin_call` returned, freed once.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn motiondisco_plugin_free(reply: *mut c_char) {
    if !reply.is_null() {
        // SAFETY: `reply` came from `CString::into_raw` above.
        drop(unsafe { CString::from_raw(reply) });
    }
}
