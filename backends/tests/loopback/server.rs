//! A loopback HTTP/1.1 server that speaks both wire formats (Anthropic Messages, OpenAI chat
//! completions and embeddings) and injects the faults real APIs produce.
//!
//! Shared by the backends' tests and the end-to-end search test; each uses part of it.
#![allow(dead_code)]

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{Value, json};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// What the server does with the next request.
#[derive(Clone, Debug)]
pub enum Fault {
    /// Answers normally.
    Ok,
    /// Answers with this status (and a retry-after in seconds, if given).
    Status(u16, Option<f64>),
    /// Waits this long, then answers normally.
    Slow(Duration),
    /// Sends a Content-Length larger than the body, then closes.
    Truncated,
    /// Sends 200 with a body that is not JSON.
    NotJson,
    /// Sends 200 with JSON in the wrong shape.
    WrongShape,
    /// Answers with this status and one extra header line (`name: value`).
    Header(u16, &'static str, String),
    /// Sends a 200 body of this many bytes, in 64 KiB writes, with or without a
    /// Content-Length (without: the body ends when the connection closes).
    Huge {
        /// Body bytes.
        bytes: usize,
        /// Whether a Content-Length says so up front.
        declared: bool,
    },
    /// Answers with this status and a body that echoes the request's headers (as some
    /// proxies and error pages do).
    Echo(u16),
}

/// One request as the server saw it.
#[derive(Clone, Debug)]
pub struct Seen {
    /// Request path.
    pub path: String,
    /// Header lines, lower-cased names.
    pub headers: Vec<(String, String)>,
    /// Parsed body.
    pub body: Value,
}

impl Seen {
    /// The value of header `name`.
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }
}

/// The running server.
pub struct Server {
    /// Where it listens.
    pub addr: SocketAddr,
    faults: Arc<Mutex<VecDeque<Fault>>>,
    seen: Arc<Mutex<Vec<Seen>>>,
    answer: Answer,
    sent: Arc<AtomicUsize>,
}

/// The reply text for the last user message (default: an echo of it).
type Answer = Arc<Mutex<Option<Box<dyn Fn(&str) -> String + Send>>>>;

impl Server {
    /// Starts a server on an ephemeral port.
    pub async fn start() -> Server {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let faults: Arc<Mutex<VecDeque<Fault>>> = Arc::default();
        let seen: Arc<Mutex<Vec<Seen>>> = Arc::default();
        let answer: Answer = Arc::default();
        let sent: Arc<AtomicUsize> = Arc::default();
        let (f, s, a, n) = (faults.clone(), seen.clone(), answer.clone(), sent.clone());
        tokio::spawn(async move {
            while let Ok((stream, _)) = listener.accept().await {
                let (f, s, a, n) = (f.clone(), s.clone(), a.clone(), n.clone());
                tokio::spawn(async move { serve(stream, f, s, a, n).await });
            }
        });
        Server {
            addr,
            faults,
            seen,
            answer,
            sent,
        }
    }

    /// `http://127.0.0.1:PORT` (Anthropic's convention) — append `/v1` for OpenAI's.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Queues faults for the next requests (then answers normally).
    pub fn inject(&self, faults: impl IntoIterator<Item = Fault>) {
        self.faults.lock().unwrap().extend(faults);
    }

    /// Answers completions with `f(last user message)` instead of an echo.
    pub fn answer_with(&self, f: impl Fn(&str) -> String + Send + 'static) {
        *self.answer.lock().unwrap() = Some(Box::new(f));
    }

    /// Body bytes of `Fault::Huge` replies written so far (what the client took in, plus
    /// what the socket buffers held when it hung up).
    pub fn huge_bytes_sent(&self) -> usize {
        self.sent.load(Ordering::SeqCst)
    }

    /// Drops the faults not yet served.
    pub fn clear(&self) {
        self.faults.lock().unwrap().clear();
    }

    /// Requests seen so far.
    pub fn seen(&self) -> Vec<Seen> {
        self.seen.lock().unwrap().clone()
    }
}

async fn read_request(stream: &mut TcpStream) -> Option<(String, Vec<(String, String)>, Vec<u8>)> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    let head_end = loop {
        let n = stream.read(&mut chunk).await.ok()?;
        if n == 0 {
            return None;
        }
        buf.extend_from_slice(&chunk[..n]);
        if let Some(p) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            break p;
        }
    };
    let head = String::from_utf8_lossy(&buf[..head_end]).to_string();
    let mut lines = head.split("\r\n");
    let path = lines.next()?.split(' ').nth(1)?.to_string();
    let headers: Vec<(String, String)> = lines
        .filter_map(|l| l.split_once(':'))
        .map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string()))
        .collect();
    let len: usize = headers
        .iter()
        .find(|(k, _)| k == "content-length")
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or(0);
    let mut body = buf[head_end + 4..].to_vec();
    while body.len() < len {
        let n = stream.read(&mut chunk).await.ok()?;
        if n == 0 {
            return None;
        }
        body.extend_from_slice(&chunk[..n]);
    }
    Some((path, headers, body))
}

/// A reply in the wire format of `path`, echoing the request so tests can match them.
fn reply(path: &str, body: &Value, answer: &Answer) -> Value {
    let last = body["messages"]
        .as_array()
        .and_then(|m| m.last())
        .and_then(|m| m["content"].as_str())
        .unwrap_or("")
        .to_string();
    let text = match answer.lock().unwrap().as_ref() {
        Some(f) => f(&last),
        None => format!("echo: {last}"),
    };
    let model = body["model"].as_str().unwrap_or("?");
    match path {
        "/v1/messages" => json!({
            "id": "msg_1", "type": "message", "role": "assistant", "model": model,
            "content": [{"type": "text", "text": text}], "stop_reason": "end_turn",
            "usage": {"input_tokens": 100, "output_tokens": 20}
        }),
        "/v1/chat/completions" => json!({
            "id": "c1", "object": "chat.completion", "model": model,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                         "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 100, "completion_tokens": 20, "total_tokens": 120}
        }),
        "/v1/embeddings" => {
            let inputs = body["input"].as_array().cloned().unwrap_or_default();
            let data: Vec<Value> = inputs
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    let n = t.as_str().unwrap_or("").len() as f64;
                    json!({"object": "embedding", "index": i, "embedding": [n, 1.0, 0.0]})
                })
                .collect();
            json!({"object": "list", "data": data, "model": model})
        }
        _ => json!({"error": "no such path"}),
    }
}

async fn serve(
    mut stream: TcpStream,
    faults: Arc<Mutex<VecDeque<Fault>>>,
    seen: Arc<Mutex<Vec<Seen>>>,
    answer: Answer,
    sent: Arc<AtomicUsize>,
) {
    let Some((path, headers, body)) = read_request(&mut stream).await else {
        return;
    };
    let body: Value = serde_json::from_slice(&body).unwrap_or(Value::Null);
    let echo = headers
        .iter()
        .map(|(k, v)| format!("{k}: {v}"))
        .collect::<Vec<_>>()
        .join("\n");
    seen.lock().unwrap().push(Seen {
        path: path.clone(),
        headers,
        body: body.clone(),
    });
    let fault = faults.lock().unwrap().pop_front().unwrap_or(Fault::Ok);
    let send = |status: u16, extra: String, payload: Vec<u8>, declared: usize| {
        let mut head = format!(
            "HTTP/1.1 {status} X\r\ncontent-type: application/json\r\ncontent-length: {declared}\r\nconnection: close\r\n{extra}\r\n"
        )
        .into_bytes();
        head.extend(payload);
        head
    };
    let ok = || serde_json::to_vec(&reply(&path, &body, &answer)).unwrap();
    let out = match fault {
        Fault::Ok => {
            let b = ok();
            send(200, String::new(), b.clone(), b.len())
        }
        Fault::Slow(d) => {
            tokio::time::sleep(d).await;
            let b = ok();
            send(200, String::new(), b.clone(), b.len())
        }
        Fault::Status(code, after) => {
            let b =
                br#"{"type":"error","error":{"type":"overloaded_error","message":"try later"}}"#
                    .to_vec();
            let extra = after.map_or(String::new(), |s| format!("retry-after: {s}\r\n"));
            send(code, extra, b.clone(), b.len())
        }
        Fault::Truncated => {
            let b = ok();
            let cut = b[..b.len() / 3].to_vec();
            send(200, String::new(), cut, b.len())
        }
        Fault::NotJson => {
            let b = b"<html>502 Bad Gateway</html>".to_vec();
            send(200, String::new(), b.clone(), b.len())
        }
        Fault::WrongShape => {
            let b = br#"{"unexpected": true}"#.to_vec();
            send(200, String::new(), b.clone(), b.len())
        }
        Fault::Header(code, name, value) => {
            let b = br#"{"type":"error","error":{"type":"x","message":"see the header"}}"#.to_vec();
            send(code, format!("{name}: {value}\r\n"), b.clone(), b.len())
        }
        Fault::Echo(code) => {
            let b = serde_json::to_vec(
                &json!({"error": {"message": format!("rejected request:\n{echo}")}}),
            )
            .unwrap();
            send(code, String::new(), b.clone(), b.len())
        }
        Fault::Huge { bytes, declared } => {
            let length = if declared {
                format!("content-length: {bytes}\r\n")
            } else {
                String::new()
            };
            let head = format!(
                "HTTP/1.1 200 OK\r\ncontent-type: application/json\r\n{length}connection: close\r\n\r\n"
            );
            if stream.write_all(head.as_bytes()).await.is_err() {
                return;
            }
            let chunk = vec![b' '; 64 << 10];
            let mut left = bytes;
            while left > 0 {
                let n = left.min(chunk.len());
                if stream.write_all(&chunk[..n]).await.is_err() {
                    break;
                }
                sent.fetch_add(n, Ordering::SeqCst);
                left -= n;
            }
            let _ = stream.shutdown().await;
            return;
        }
    };
    let _ = stream.write_all(&out).await;
    let _ = stream.shutdown().await;
}
