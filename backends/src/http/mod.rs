//! Hosted and local HTTP APIs: Anthropic's Messages API and OpenAI's chat completions (which
//! llama.cpp server, vLLM and Ollama also speak), with retries, timeouts and pricing.

mod retry;
mod wire;

use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime};

use crate::backend::{Backend, BoxFuture, Counters, Error, Event, Stats};
use crate::types::{Request, Response};

pub use retry::{RetrySettings, backoff_delay, parse_retry_after, time_left};
pub use wire::{Api, Pricing};

/// Largest response body read, bytes. Replies are a few tens of KB (a program of at most
/// 64 KiB, or a batch of embeddings); a larger body is refused unread rather than buffered
/// (a 500 MB body took 2.1 GB of memory before this cap).
pub const MAX_BODY_BYTES: usize = 8 << 20;
/// Redirects followed within the configured host, at most.
const MAX_REDIRECTS: usize = 5;

/// An API key: never printed, logged or written anywhere.
#[derive(Clone)]
pub struct Secret(String);

impl Secret {
    /// Wraps a key.
    pub fn new(key: impl Into<String>) -> Self {
        Secret(key.into())
    }

    /// The key from the environment variable `var`, if set and not empty.
    pub fn from_env(var: &str) -> Option<Self> {
        std::env::var(var)
            .ok()
            .filter(|k| !k.trim().is_empty())
            .map(Secret)
    }

    fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(***)")
    }
}

/// Settings of an HTTP backend.
#[derive(Clone, Debug)]
pub struct HttpSettings {
    /// Which wire format.
    pub api: Api,
    /// The API's base URL, in the API's own convention: OpenAI's includes `/v1`, Anthropic's
    /// does not. `None`: the hosted API.
    pub base_url: Option<String>,
    /// The chat model.
    pub model: String,
    /// The embedding model (OpenAI format only).
    pub embed_model: Option<String>,
    /// The key; required by the hosted APIs, optional for local servers.
    pub key: Option<Secret>,
    /// Retries, backoff and the per-request timeout.
    pub retry: RetrySettings,
    /// Price per million tokens; `None`: the built-in table for hosted models, free for
    /// local servers.
    pub pricing: Option<Pricing>,
}

/// A backend over an HTTP API.
pub struct HttpBackend {
    settings: HttpSettings,
    base: String,
    pricing: Pricing,
    client: reqwest::Client,
    counters: Counters,
}

impl std::fmt::Debug for HttpBackend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HttpBackend")
            .field("api", &self.settings.api)
            .field("base", &self.base)
            .field("model", &self.settings.model)
            .finish_non_exhaustive()
    }
}

/// The process-wide rustls crypto provider (ring), installed once before any client.
fn install_crypto() {
    static ONCE: OnceLock<()> = OnceLock::new();
    ONCE.get_or_init(|| {
        // Fails only when another provider is installed already, which serves as well. ring
        // lacks the post-quantum key exchange (hence the deprecation) but builds in seconds
        // where aws-lc-sys takes minutes of C (../shared/STACK.md).
        #[allow(deprecated)]
        let _ = rustls::crypto::ring::default_provider().install_default();
    });
}

impl HttpBackend {
    /// A backend with `settings`; fails when a hosted API has no key or the URL is bad.
    pub fn new(settings: HttpSettings) -> Result<Self, Error> {
        let hosted = settings.base_url.is_none();
        let base = settings
            .base_url
            .clone()
            .unwrap_or_else(|| settings.api.default_base().to_string())
            .trim_end_matches('/')
            .to_string();
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            return Err(Error::Config(format!(
                "--base-url {base}: not an http:// or https:// URL"
            )));
        }
        if hosted && settings.key.is_none() {
            return Err(Error::Config(format!(
                "the {} backend needs a key in {} (or --base-url for a local server)",
                settings.api.name(),
                settings.api.key_var()
            )));
        }
        if settings.model.trim().is_empty() {
            return Err(Error::Config(format!(
                "the {} backend needs --model",
                settings.api.name()
            )));
        }
        let pricing = match settings.pricing {
            Some(p) => p,
            None if hosted => Pricing::hosted(settings.api, &settings.model),
            None => Pricing::FREE,
        };
        let origin = reqwest::Url::parse(&base)
            .map_err(|e| Error::Config(format!("--base-url {base}: {e}")))?;
        install_crypto();
        let client = reqwest::Client::builder()
            .connect_timeout(settings.retry.timeout)
            .redirect(same_origin_redirects(origin))
            .build()
            .map_err(|e| Error::Config(format!("HTTP client: {e}")))?;
        Ok(HttpBackend {
            settings,
            base,
            pricing,
            client,
            counters: Counters::default(),
        })
    }

    /// The endpoint for `path` (`/messages`, `/chat/completions`, `/embeddings`).
    fn url(&self, path: &str) -> String {
        match self.settings.api {
            Api::Anthropic => format!("{}/v1{path}", self.base),
            Api::OpenAi => format!("{}{path}", self.base),
        }
    }

    /// The key's text, for redaction.
    fn key(&self) -> Option<&str> {
        self.settings.key.as_ref().map(Secret::expose)
    }

    /// `e` with the key and anything key-like taken out of its texts.
    fn redacted(&self, e: Error) -> Error {
        e.map_text(|t| crate::redact::redact(t, self.key()))
    }

    fn headers(&self) -> Vec<(&'static str, String)> {
        let mut h = vec![("content-type", "application/json".to_string())];
        let key = self.settings.key.as_ref().map(Secret::expose);
        match self.settings.api {
            Api::Anthropic => {
                h.push(("anthropic-version", wire::ANTHROPIC_VERSION.to_string()));
                if let Some(k) = key {
                    h.push(("x-api-key", k.to_string()));
                }
            }
            Api::OpenAi => {
                if let Some(k) = key {
                    h.push(("authorization", format!("Bearer {k}")));
                }
            }
        }
        h
    }

    /// POSTs `body` to `url` with retries; returns the parsed JSON body and the retries.
    async fn post(
        &self,
        url: &str,
        body: Vec<u8>,
        jitter_seed: u64,
    ) -> Result<(serde_json::Value, u32), Error> {
        let r = &self.settings.retry;
        let mut attempt = 0u32;
        loop {
            let outcome = self.attempt(url, &body).await;
            let (err, retry_after) = match outcome {
                Ok(v) => return Ok((v, attempt)),
                Err(Failure::Final(e)) => return Err(e),
                Err(Failure::Retry(e, after)) => (e, after),
            };
            if attempt >= r.max_retries {
                return Err(match err {
                    Error::Timeout { url, timeout_s, .. } => Error::Timeout {
                        url,
                        timeout_s,
                        attempts: attempt + 1,
                    },
                    e => e,
                });
            }
            let (delay, what) = match retry_after {
                Some(d) => (d, "its retry-after"),
                None => (backoff_delay(r, attempt, jitter_seed), "the backoff"),
            };
            self.wait(url, delay, &format!("{what} after {err}"))
                .await?;
            attempt += 1;
        }
    }

    /// Sleeps `delay` before a retry, unless the deadline comes first: then the call ends now
    /// rather than sleeping into (or past) the end of the search's wall time.
    async fn wait(&self, url: &str, delay: Duration, why: &str) -> Result<(), Error> {
        if time_left(self.settings.retry.deadline).is_some_and(|left| left <= delay) {
            return Err(Error::Deadline {
                url: url.to_string(),
                why: format!("a wait of {:.1} s for {why}", delay.as_secs_f64()),
            });
        }
        self.counters.count(Event::Retry);
        tokio::time::sleep(delay).await;
        Ok(())
    }

    async fn attempt(&self, url: &str, body: &[u8]) -> Result<serde_json::Value, Failure> {
        // No attempt outlives the deadline.
        let timeout = match time_left(self.settings.retry.deadline) {
            Some(left) if left.is_zero() => {
                return Err(Failure::Final(Error::Deadline {
                    url: url.to_string(),
                    why: "no time left for another attempt".into(),
                }));
            }
            Some(left) => left.min(self.settings.retry.timeout),
            None => self.settings.retry.timeout,
        };
        let mut req = self.client.post(url).timeout(timeout).body(body.to_vec());
        for (k, v) in self.headers() {
            req = req.header(k, v);
        }
        let timed_out = || {
            self.counters.count(Event::Timeout);
            Failure::Retry(
                Error::Timeout {
                    url: url.to_string(),
                    timeout_s: timeout.as_secs_f64(),
                    attempts: 1,
                },
                None,
            )
        };
        let resp = match req.send().await {
            Ok(r) => r,
            Err(e) if e.is_timeout() => return Err(timed_out()),
            Err(e) => {
                return Err(Failure::Retry(
                    Error::Connect {
                        url: url.to_string(),
                        reason: error_chain(&e),
                    },
                    None,
                ));
            }
        };
        let status = resp.status().as_u16();
        let retry_after = parse_retry_after(
            resp.headers(),
            SystemTime::now(),
            self.settings.retry.retry_after_max,
        );
        if (300..400).contains(&status) {
            // Only a redirect to another host is left unfollowed (see `same_origin_redirects`).
            let to = resp
                .headers()
                .get("location")
                .and_then(|v| v.to_str().ok())
                .map_or_else(|| "nowhere".to_string(), crate::clip);
            return Err(Failure::Final(Error::Status {
                status,
                url: url.to_string(),
                body: format!(
                    "a redirect to {to}, not followed: the key is sent only to {}",
                    self.base
                ),
            }));
        }
        let bytes = match read_capped(resp).await {
            Ok(b) => b,
            Err(BodyError::Timeout) => return Err(timed_out()),
            Err(BodyError::TooLarge(n)) => {
                self.counters.count(Event::Malformed);
                let size = n.map_or_else(
                    || format!("more than {MAX_BODY_BYTES} bytes"),
                    |n| format!("{n} bytes (its Content-Length)"),
                );
                return Err(Failure::Final(Error::Malformed {
                    url: url.to_string(),
                    reason: format!(
                        "the body is {size}; replies are capped at {MAX_BODY_BYTES} bytes, so it was not read"
                    ),
                }));
            }
            Err(BodyError::Cut(e)) => {
                self.counters.count(Event::Malformed);
                return Err(Failure::Retry(
                    Error::Malformed {
                        url: url.to_string(),
                        reason: format!("body cut short ({e})"),
                    },
                    None,
                ));
            }
        };
        if matches!(status, 401 | 403) {
            return Err(Failure::Final(Error::Refused {
                status,
                url: url.to_string(),
                key_var: self.settings.api.key_var().into(),
                body: excerpt(&bytes),
            }));
        }
        if !(200..300).contains(&status) {
            let err = Error::Status {
                status,
                url: url.to_string(),
                body: excerpt(&bytes),
            };
            return Err(match status {
                429 => {
                    self.counters.count(Event::RateLimited);
                    Failure::Retry(err, retry_after)
                }
                529 => {
                    self.counters.count(Event::Overloaded);
                    Failure::Retry(err, retry_after)
                }
                500..=599 => {
                    self.counters.count(Event::ServerError);
                    Failure::Retry(err, retry_after)
                }
                // 408 (request timeout) and 409 (conflict) are retried by both vendors' SDKs.
                408 | 409 => Failure::Retry(err, retry_after),
                _ => Failure::Final(err),
            });
        }
        serde_json::from_slice(&bytes).map_err(|e| {
            self.counters.count(Event::Malformed);
            Failure::Retry(
                Error::Malformed {
                    url: url.to_string(),
                    reason: format!("not JSON ({e}): {}", excerpt(&bytes)),
                },
                None,
            )
        })
    }

    async fn complete_inner(&self, request: &Request) -> Result<Response, Error> {
        let t0 = Instant::now();
        let (path, body) = wire::completion_body(self.settings.api, &self.settings.model, request);
        let url = self.url(path);
        let jitter = request.seed ^ wire::fnv1a(request.tag.as_bytes());
        // A body in the wrong shape is retried like a truncated one: both are transient far
        // more often than not.
        let mut malformed_retries = 0;
        let mut retries = 0;
        loop {
            let (json, r) = self.post(&url, body.clone(), jitter).await?;
            retries += r;
            match wire::parse_completion(self.settings.api, &json) {
                Ok((text, model, usage)) => {
                    return Ok(Response {
                        text,
                        model: model.unwrap_or_else(|| self.settings.model.clone()),
                        usage,
                        cost_usd: self.pricing.cost(usage),
                        latency_s: t0.elapsed().as_secs_f64(),
                        retries,
                    });
                }
                Err(reason) => {
                    self.counters.count(Event::Malformed);
                    // One retry budget for the call, whatever failed.
                    if retries >= self.settings.retry.max_retries {
                        return Err(Error::Malformed { url, reason });
                    }
                    malformed_retries += 1;
                    retries += 1;
                    let delay = backoff_delay(&self.settings.retry, malformed_retries, jitter);
                    self.wait(&url, delay, &format!("the backoff after {reason}"))
                        .await?;
                }
            }
        }
    }

    /// The embedding model, when this backend offers embeddings.
    fn embed_model(&self) -> Option<&str> {
        match self.settings.api {
            Api::OpenAi => self.settings.embed_model.as_deref(),
            Api::Anthropic => None,
        }
    }

    async fn embed_inner(&self, model: &str, texts: &[String]) -> Result<Vec<Vec<f32>>, Error> {
        let url = self.url("/embeddings");
        let body = wire::embedding_body(model, texts);
        let (json, _) = self.post(&url, body, wire::fnv1a(model.as_bytes())).await?;
        wire::parse_embeddings(&json, texts.len()).map_err(|reason| {
            self.counters.count(Event::Malformed);
            Error::Malformed { url, reason }
        })
    }
}

/// How an attempt failed: worth another try (with the server's retry-after), or not.
enum Failure {
    Retry(Error, Option<Duration>),
    Final(Error),
}

/// Follows a redirect only within the base URL's scheme, host and port: the key headers go
/// with every request the client sends, and reqwest drops only `authorization` (not
/// Anthropic's `x-api-key`) when a redirect leaves the host.
fn same_origin_redirects(origin: reqwest::Url) -> reqwest::redirect::Policy {
    reqwest::redirect::Policy::custom(move |a| {
        let u = a.url();
        let same = u.scheme() == origin.scheme()
            && u.host_str() == origin.host_str()
            && u.port_or_known_default() == origin.port_or_known_default();
        if !same {
            a.stop()
        } else if a.previous().len() > MAX_REDIRECTS {
            a.error(format!("more than {MAX_REDIRECTS} redirects"))
        } else {
            a.follow()
        }
    })
}

/// Why a body was not read whole.
enum BodyError {
    Timeout,
    /// Over [`MAX_BODY_BYTES`]; the declared length when there was one.
    TooLarge(Option<u64>),
    Cut(String),
}

/// The body of `resp`, at most [`MAX_BODY_BYTES`]: a declared length over the cap is refused
/// before reading, an undeclared one as soon as the cap is passed.
async fn read_capped(mut resp: reqwest::Response) -> Result<Vec<u8>, BodyError> {
    if let Some(n) = resp.content_length().filter(|&n| n > MAX_BODY_BYTES as u64) {
        return Err(BodyError::TooLarge(Some(n)));
    }
    let mut body = Vec::new();
    loop {
        match resp.chunk().await {
            Ok(Some(c)) if body.len() + c.len() > MAX_BODY_BYTES => {
                return Err(BodyError::TooLarge(None));
            }
            Ok(Some(c)) => body.extend_from_slice(&c),
            Ok(None) => return Ok(body),
            Err(e) if e.is_timeout() => return Err(BodyError::Timeout),
            Err(e) => return Err(BodyError::Cut(error_chain(&e))),
        }
    }
}

/// The start of a body, for error messages.
fn excerpt(bytes: &[u8]) -> String {
    crate::clip(&String::from_utf8_lossy(bytes))
}

/// An error and its sources on one line (reqwest's top-level message alone says little).
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut src = e.source();
    while let Some(x) = src {
        s.push_str(": ");
        s.push_str(&x.to_string());
        src = x.source();
    }
    s
}

impl Backend for HttpBackend {
    fn model(&self) -> String {
        self.settings.model.clone()
    }

    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            self.counters.count(Event::Call);
            let r = self.complete_inner(request).await;
            self.counters.completion(&r);
            r.map_err(|e| self.redacted(e))
        })
    }

    fn embed<'a>(&'a self, texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async move {
            let Some(model) = self.embed_model() else {
                return Err(Error::Unsupported("embeddings".into()));
            };
            self.counters.count(Event::Call);
            let r = self.embed_inner(model, texts).await;
            match &r {
                Ok(_) => self.counters.reply(0, 0),
                Err(_) => self.counters.count(Event::Failed),
            }
            r.map_err(|e| self.redacted(e))
        })
    }

    fn stats(&self) -> Stats {
        self.counters.snapshot()
    }
}
