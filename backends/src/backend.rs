//! The backend trait, its errors and the counters every backend keeps.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::types::{Request, Response};

/// A boxed future, so that backends can be chosen at run time (`Arc<dyn Backend>`).
pub type BoxFuture<'a, T> = Pin<Box<dyn Future<Output = T> + Send + 'a>>;

/// Why a call failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum Error {
    /// The server answered with an error status after the retries (or a status not worth
    /// retrying, such as 400 or 401).
    #[error("HTTP {status} from {url}: {body}")]
    Status {
        /// Status code.
        status: u16,
        /// Endpoint.
        url: String,
        /// The start of the body.
        body: String,
    },
    /// The server refused the key (401) or its permissions (403): no retry and no other call
    /// can succeed, so the run stops.
    #[error("HTTP {status} from {url}: the key in {key_var} was refused ({body})")]
    Refused {
        /// Status code.
        status: u16,
        /// Endpoint.
        url: String,
        /// The environment variable the key came from.
        key_var: String,
        /// The start of the body.
        body: String,
    },
    /// No answer within the per-request timeout, on every attempt.
    #[error("no reply from {url} within {timeout_s} s ({attempts} attempts)")]
    Timeout {
        /// Endpoint.
        url: String,
        /// The per-request timeout.
        timeout_s: f64,
        /// Attempts made.
        attempts: u32,
    },
    /// The connection failed.
    #[error("cannot reach {url}: {reason}")]
    Connect {
        /// Endpoint.
        url: String,
        /// What failed.
        reason: String,
    },
    /// The body was not the API's format (truncated, not JSON, missing fields).
    #[error("malformed reply from {url}: {reason}")]
    Malformed {
        /// Endpoint (or file).
        url: String,
        /// What was wrong.
        reason: String,
    },
    /// A cost ceiling is reached.
    #[error("the {scope} cost ceiling of ${ceiling:.2} is reached (${spent:.4} spent)")]
    CostCeiling {
        /// `search` or `sweep`.
        scope: String,
        /// The ceiling, USD.
        ceiling: f64,
        /// Spent so far, USD.
        spent: f64,
    },
    /// The wall-time budget ends before the call could be made or tried again.
    #[error("the wall-time budget is spent before {url} could answer ({why})")]
    Deadline {
        /// Endpoint.
        url: String,
        /// What was waited for (the server's retry-after, a backoff, an attempt).
        why: String,
    },
    /// A replay file has no record for the request.
    #[error("{file}: no recorded reply for request {key} ({what})")]
    ReplayMissing {
        /// The replay file.
        file: String,
        /// The request's key.
        key: String,
        /// Which request (task, tag, start of the last message).
        what: String,
    },
    /// The backend cannot be set up (missing key, bad file, bad plugin): bad input.
    #[error("{0}")]
    Config(String),
    /// The backend does not offer this call (e.g. embeddings).
    #[error("{0} is not offered by this backend")]
    Unsupported(String),
    /// A plugin reported an error or broke its ABI.
    #[error("plugin {lib}: {reason}")]
    Plugin {
        /// The library.
        lib: String,
        /// What went wrong.
        reason: String,
    },
}

impl Error {
    /// Whether the error is the user's to fix (a CLI exits 2 on these).
    pub fn is_bad_input(&self) -> bool {
        matches!(
            self,
            Error::Config(_) | Error::ReplayMissing { .. } | Error::Refused { .. }
        )
    }

    /// The error with `f` applied to every text it carries (to redact keys before the text is
    /// shown or stored).
    pub fn map_text(self, f: impl Fn(&str) -> String) -> Error {
        match self {
            Error::Status { status, url, body } => Error::Status {
                status,
                url: f(&url),
                body: f(&body),
            },
            Error::Refused {
                status,
                url,
                key_var,
                body,
            } => Error::Refused {
                status,
                url: f(&url),
                key_var,
                body: f(&body),
            },
            Error::Timeout {
                url,
                timeout_s,
                attempts,
            } => Error::Timeout {
                url: f(&url),
                timeout_s,
                attempts,
            },
            Error::Connect { url, reason } => Error::Connect {
                url: f(&url),
                reason: f(&reason),
            },
            Error::Malformed { url, reason } => Error::Malformed {
                url: f(&url),
                reason: f(&reason),
            },
            Error::Deadline { url, why } => Error::Deadline {
                url: f(&url),
                why: f(&why),
            },
            Error::ReplayMissing { file, key, what } => Error::ReplayMissing {
                file,
                key,
                what: f(&what),
            },
            Error::Config(m) => Error::Config(f(&m)),
            Error::Plugin { lib, reason } => Error::Plugin {
                lib,
                reason: f(&reason),
            },
            e @ (Error::CostCeiling { .. } | Error::Unsupported(_)) => e,
        }
    }
}

/// A proposal backend: completions, embeddings, and the model's name.
pub trait Backend: Send + Sync {
    /// The model id (recorded with every node).
    fn model(&self) -> String;

    /// One completion.
    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>>;

    /// Embeddings of `texts`, one vector each; `Error::Unsupported` when the backend has none
    /// (the search then uses its built-in text embedding).
    fn embed<'a>(&'a self, texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>>;

    /// Counters so far.
    fn stats(&self) -> Stats;
}

/// Counters of a backend's traffic.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Stats {
    /// Calls made (completions and embeddings).
    pub calls: u64,
    /// Calls that returned a reply.
    pub ok: u64,
    /// Calls that returned an error.
    pub failed: u64,
    /// Attempts retried.
    pub retries: u64,
    /// 429 answers.
    pub rate_limited: u64,
    /// 5xx answers other than 529.
    pub server_errors: u64,
    /// 529 answers (overloaded).
    pub overloaded: u64,
    /// Attempts that timed out.
    pub timeouts: u64,
    /// Bodies that were not the API's format.
    pub malformed: u64,
    /// Prompt tokens.
    pub input_tokens: u64,
    /// Reply tokens.
    pub output_tokens: u64,
}

/// Adds `n` to `a`, stopping at `u64::MAX`: token counts come from servers and plugins, and a
/// wrapped total would read as almost nothing spent.
fn saturating_add(a: &AtomicU64, n: u64) {
    // The closure always returns `Some`, so the update cannot fail.
    let _ = a.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |x| {
        Some(x.saturating_add(n))
    });
}

/// Shared atomic counters behind `Stats`.
#[derive(Debug, Default)]
pub struct Counters {
    calls: AtomicU64,
    ok: AtomicU64,
    failed: AtomicU64,
    retries: AtomicU64,
    rate_limited: AtomicU64,
    server_errors: AtomicU64,
    overloaded: AtomicU64,
    timeouts: AtomicU64,
    malformed: AtomicU64,
    input_tokens: AtomicU64,
    output_tokens: AtomicU64,
}

/// One event a counter records.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// A call begins.
    Call,
    /// An attempt is retried.
    Retry,
    /// A 429.
    RateLimited,
    /// A 5xx other than 529.
    ServerError,
    /// A 529.
    Overloaded,
    /// An attempt timed out.
    Timeout,
    /// A malformed body.
    Malformed,
    /// The call failed.
    Failed,
}

impl Counters {
    /// Counts `e`.
    pub fn count(&self, e: Event) {
        let c = match e {
            Event::Call => &self.calls,
            Event::Retry => &self.retries,
            Event::RateLimited => &self.rate_limited,
            Event::ServerError => &self.server_errors,
            Event::Overloaded => &self.overloaded,
            Event::Timeout => &self.timeouts,
            Event::Malformed => &self.malformed,
            Event::Failed => &self.failed,
        };
        c.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a reply and its tokens.
    pub fn reply(&self, input_tokens: u64, output_tokens: u64) {
        self.ok.fetch_add(1, Ordering::Relaxed);
        saturating_add(&self.input_tokens, input_tokens);
        saturating_add(&self.output_tokens, output_tokens);
    }

    /// Counts how a completion ended: its reply and tokens, or a failure.
    pub fn completion(&self, r: &Result<Response, Error>) {
        match r {
            Ok(x) => self.reply(x.usage.input_tokens, x.usage.output_tokens),
            Err(_) => self.count(Event::Failed),
        }
    }

    /// The counts now.
    pub fn snapshot(&self) -> Stats {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Stats {
            calls: g(&self.calls),
            ok: g(&self.ok),
            failed: g(&self.failed),
            retries: g(&self.retries),
            rate_limited: g(&self.rate_limited),
            server_errors: g(&self.server_errors),
            overloaded: g(&self.overloaded),
            timeouts: g(&self.timeouts),
            malformed: g(&self.malformed),
            input_tokens: g(&self.input_tokens),
            output_tokens: g(&self.output_tokens),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_totals_saturate_instead_of_wrapping() {
        let c = Counters::default();
        c.reply(u64::MAX - 1, 5);
        c.reply(7, u64::MAX);
        let s = c.snapshot();
        assert_eq!(
            (s.input_tokens, s.output_tokens, s.ok),
            (u64::MAX, u64::MAX, 2)
        );
    }
}
