//! `record:FILE` and `replay:FILE`: exchanges kept as JSONL, one record per line, keyed by a
//! stable hash of the model, the messages and the sampling parameters. A recorded search
//! replays to the identical tree, offline.

use std::collections::{HashMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::backend::{Backend, BoxFuture, Counters, Error, Event, Stats};
use crate::types::{Message, Request, Response};

/// One line of a replay file: `{"complete": {..}}` or `{"embed": {..}}`. (Externally
/// tagged: an internally tagged enum buffers its content, and serde_json's
/// arbitrary-precision numbers, which the workspace enables, do not survive the buffer.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Record {
    /// A completion.
    Complete {
        /// `request_key` of the request.
        key: String,
        /// The request (kept whole, for reading the file).
        request: Box<Request>,
        /// The reply, returned verbatim on replay.
        response: Box<Response>,
    },
    /// An embedding call.
    Embed {
        /// `embed_key` of the texts.
        key: String,
        /// The embedded texts.
        texts: Vec<String>,
        /// One vector per text.
        embeddings: Vec<Vec<f32>>,
    },
}

impl Record {
    fn key(&self) -> &str {
        match self {
            Record::Complete { key, .. } | Record::Embed { key, .. } => key,
        }
    }
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The key of a completion: SHA-256 of the model, the system prompt, the messages, the
/// sampling parameters, the seed and the tag, as canonical JSON.
pub fn request_key(model: &str, r: &Request) -> String {
    #[derive(Serialize)]
    struct Keyed<'a> {
        model: &'a str,
        system: &'a str,
        messages: &'a [Message],
        max_tokens: u32,
        temperature: f64,
        seed: u64,
        tag: &'a str,
    }
    let k = Keyed {
        model,
        system: &r.system,
        messages: &r.messages,
        max_tokens: r.max_tokens,
        temperature: r.temperature,
        seed: r.seed,
        tag: &r.tag,
    };
    // Serialising plain strings and numbers cannot fail.
    sha256_hex(&serde_json::to_vec(&k).unwrap_or_default())
}

/// The key of an embedding call.
pub fn embed_key(model: &str, texts: &[String]) -> String {
    sha256_hex(&serde_json::to_vec(&(model, texts)).unwrap_or_default())
}

/// Replays a file: each request gets the next unused record with its key.
pub struct Replay {
    file: PathBuf,
    model: String,
    records: Mutex<HashMap<String, VecDeque<Record>>>,
    /// The recorded backend had no embeddings.
    no_embeddings: bool,
    counters: Counters,
}

impl Replay {
    /// Loads `file`. `model` is the model the recording was made with; `None`: the model of
    /// its first completion.
    pub fn open(file: &Path, model: Option<&str>) -> Result<Self, Error> {
        let name = file.display().to_string();
        let text = std::fs::read_to_string(file)
            .map_err(|e| Error::Config(format!("replay file {name}: {e}")))?;
        let mut records: HashMap<String, VecDeque<Record>> = HashMap::new();
        let mut first_model = None;
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let r: Record = serde_json::from_str(line).map_err(|e| {
                Error::Config(format!("{name}:{}: not a replay record: {e}", i + 1))
            })?;
            if let Record::Complete { response, .. } = &r {
                crate::types::check_cost(response.cost_usd)
                    .map_err(|e| Error::Config(format!("{name}:{}: {e}", i + 1)))?;
            }
            if let (None, Record::Complete { response, .. }) = (&first_model, &r) {
                first_model = Some(response.model.clone());
            }
            records.entry(r.key().to_string()).or_default().push_back(r);
        }
        let model = model
            .map(str::to_string)
            .or(first_model)
            .unwrap_or_else(|| "replay".into());
        let no_embeddings = records.remove(UNSUPPORTED_EMBED).is_some();
        Ok(Replay {
            file: file.to_path_buf(),
            model,
            records: Mutex::new(records),
            no_embeddings,
            counters: Counters::default(),
        })
    }

    fn take(&self, key: &str) -> Option<Record> {
        let mut m = self.records.lock().unwrap_or_else(|e| e.into_inner());
        m.get_mut(key).and_then(VecDeque::pop_front)
    }

    fn missing(&self, key: &str, what: String) -> Error {
        self.counters.count(Event::Failed);
        Error::ReplayMissing {
            file: self.file.display().to_string(),
            key: key.to_string(),
            what,
        }
    }
}

/// A short description of a request for error messages.
fn describe(r: &Request) -> String {
    let last = r.messages.last().map_or("", |m| m.content.as_str());
    let start: String = last.chars().take(60).collect();
    format!("task {}, tag {:?}, last message {start:?}", r.task, r.tag)
}

impl Backend for Replay {
    fn model(&self) -> String {
        self.model.clone()
    }

    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            self.counters.count(Event::Call);
            let key = request_key(&self.model, request);
            match self.take(&key) {
                Some(Record::Complete { response, .. }) => {
                    self.counters
                        .reply(response.usage.input_tokens, response.usage.output_tokens);
                    Ok(*response)
                }
                _ => Err(self.missing(&key, describe(request))),
            }
        })
    }

    fn embed<'a>(&'a self, texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async move {
            self.counters.count(Event::Call);
            let key = embed_key(&self.model, texts);
            match self.take(&key) {
                Some(Record::Embed { embeddings, .. }) => {
                    self.counters.reply(0, 0);
                    Ok(embeddings)
                }
                // Recorded from a backend without embeddings: the same answer again.
                None if self.no_embeddings => Err(Error::Unsupported("embeddings".into())),
                _ => Err(self.missing(&key, format!("embedding of {} texts", texts.len()))),
            }
        })
    }

    fn stats(&self) -> Stats {
        self.counters.snapshot()
    }
}

/// The key under which a recording notes that its backend had no embeddings.
const UNSUPPORTED_EMBED: &str = "embeddings-unsupported";

/// Records every exchange of `inner` to a file (appending), then returns it unchanged.
pub struct Recorder {
    inner: Arc<dyn Backend>,
    file: PathBuf,
    out: Mutex<std::fs::File>,
    /// The no-embeddings marker is written.
    marked: std::sync::atomic::AtomicBool,
}

impl Recorder {
    /// Wraps `inner`, appending to `file` (created if absent).
    pub fn open(inner: Arc<dyn Backend>, file: &Path) -> Result<Self, Error> {
        let out = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(file)
            .map_err(|e| Error::Config(format!("record file {}: {e}", file.display())))?;
        Ok(Recorder {
            inner,
            file: file.to_path_buf(),
            out: Mutex::new(out),
            marked: std::sync::atomic::AtomicBool::new(false),
        })
    }

    fn write(&self, r: &Record) -> Result<(), Error> {
        let mut line = serde_json::to_string(r)
            .map_err(|e| Error::Config(format!("record {}: {e}", self.file.display())))?;
        line.push('\n');
        let mut f = self.out.lock().unwrap_or_else(|e| e.into_inner());
        // One write per line: concurrent records never interleave within a line.
        f.write_all(line.as_bytes())
            .and_then(|()| f.flush())
            .map_err(|e| Error::Config(format!("record file {}: {e}", self.file.display())))
    }
}

impl Backend for Recorder {
    fn model(&self) -> String {
        self.inner.model()
    }

    fn complete<'a>(&'a self, request: &'a Request) -> BoxFuture<'a, Result<Response, Error>> {
        Box::pin(async move {
            let response = self.inner.complete(request).await?;
            self.write(&Record::Complete {
                key: request_key(&self.inner.model(), request),
                request: Box::new(request.clone()),
                response: Box::new(response.clone()),
            })?;
            Ok(response)
        })
    }

    fn embed<'a>(&'a self, texts: &'a [String]) -> BoxFuture<'a, Result<Vec<Vec<f32>>, Error>> {
        Box::pin(async move {
            match self.inner.embed(texts).await {
                Ok(embeddings) => {
                    self.write(&Record::Embed {
                        key: embed_key(&self.inner.model(), texts),
                        texts: texts.to_vec(),
                        embeddings: embeddings.clone(),
                    })?;
                    Ok(embeddings)
                }
                Err(Error::Unsupported(what)) => {
                    if self.marked.swap(true, std::sync::atomic::Ordering::Relaxed) {
                        return Err(Error::Unsupported(what));
                    }
                    self.write(&Record::Embed {
                        key: UNSUPPORTED_EMBED.into(),
                        texts: Vec::new(),
                        embeddings: Vec::new(),
                    })?;
                    Err(Error::Unsupported(what))
                }
                Err(e) => Err(e),
            }
        })
    }

    fn stats(&self) -> Stats {
        self.inner.stats()
    }
}
