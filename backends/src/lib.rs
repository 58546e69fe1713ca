//! Proposal backends (DESIGN.md section 10): one async trait over hosted APIs (Anthropic,
//! OpenAI), local servers speaking OpenAI's format, replay and record files, plugins, and
//! the builtin planner that needs no LLM.
#![warn(missing_docs)]

pub mod backend;
pub mod builtin;
pub mod http;
pub mod meter;
pub mod plugin;
pub mod redact;
pub mod replay;
pub mod spec;
pub mod types;

pub use backend::{Backend, BoxFuture, Error, Stats};
pub use spec::{Options, Spec, open};
pub use types::{Message, Purpose, Request, Response, Role, Usage};

/// The first 300 characters of `s` (bodies and replies in error messages).
pub(crate) fn clip(s: &str) -> String {
    let mut out: String = s.chars().take(300).collect();
    if s.chars().count() > 300 {
        out.push('…');
    }
    out
}
