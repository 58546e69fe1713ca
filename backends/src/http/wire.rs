//! The two wire formats: request bodies, reply parsing, and prices.

use serde_json::{Value, json};

use crate::types::{Request, Role, Usage};

/// The `anthropic-version` header the Messages API is spoken in.
pub const ANTHROPIC_VERSION: &str = "2023-06-01";

/// Which API an HTTP backend speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Api {
    /// Anthropic's Messages API.
    Anthropic,
    /// OpenAI's chat completions and embeddings (also llama.cpp server, vLLM, Ollama).
    OpenAi,
}

impl Api {
    /// The backend kind's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Api::Anthropic => "anthropic",
            Api::OpenAi => "openai",
        }
    }

    /// The hosted API's base URL, in its own convention.
    pub fn default_base(self) -> &'static str {
        match self {
            Api::Anthropic => "https://api.anthropic.com",
            Api::OpenAi => "https://api.openai.com/v1",
        }
    }

    /// The environment variable holding the key.
    pub fn key_var(self) -> &'static str {
        match self {
            Api::Anthropic => "ANTHROPIC_API_KEY",
            Api::OpenAi => "OPENAI_API_KEY",
        }
    }
}

/// Price of a model, USD per million tokens.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pricing {
    /// Prompt tokens.
    pub input_per_mtok: f64,
    /// Reply tokens.
    pub output_per_mtok: f64,
}

impl Pricing {
    /// Nothing charged (local servers, replays).
    pub const FREE: Pricing = Pricing {
        input_per_mtok: 0.0,
        output_per_mtok: 0.0,
    };

    /// List prices of the hosted model families (USD per Mtok) as this table knows them; a
    /// model not in it is priced as its API's dearest family, so that a cost ceiling errs on
    /// the safe side. Prices move: `HttpSettings::pricing` overrides.
    pub fn hosted(api: Api, model: &str) -> Pricing {
        let m = model.to_ascii_lowercase();
        let (i, o) = match api {
            Api::Anthropic if m.contains("haiku") => (1.0, 5.0),
            Api::Anthropic if m.contains("sonnet") => (3.0, 15.0),
            Api::Anthropic if m.contains("opus-4-5") || m.contains("opus-4.5") => (5.0, 25.0),
            Api::Anthropic => (15.0, 75.0),
            Api::OpenAi if m.contains("mini") || m.contains("nano") => (0.4, 1.6),
            Api::OpenAi if m.starts_with("gpt-4o") => (2.5, 10.0),
            Api::OpenAi if m.starts_with("gpt-4.1") => (2.0, 8.0),
            Api::OpenAi if m.starts_with("gpt-5") => (1.25, 10.0),
            Api::OpenAi => (15.0, 60.0),
        };
        Pricing {
            input_per_mtok: i,
            output_per_mtok: o,
        }
    }

    /// The cost of `usage`.
    pub fn cost(&self, usage: Usage) -> f64 {
        (usage.input_tokens as f64 * self.input_per_mtok
            + usage.output_tokens as f64 * self.output_per_mtok)
            / 1e6
    }
}

/// FNV-1a, 64 bits (jitter seeds; not for keys).
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn role(r: Role) -> &'static str {
    match r {
        Role::User => "user",
        Role::Assistant => "assistant",
    }
}

/// The endpoint path and JSON body of a completion request.
pub fn completion_body(api: Api, model: &str, r: &Request) -> (&'static str, Vec<u8>) {
    let messages: Vec<Value> = r
        .messages
        .iter()
        .map(|m| json!({"role": role(m.role), "content": m.content}))
        .collect();
    let body = match api {
        Api::Anthropic => json!({
            "model": model,
            "max_tokens": r.max_tokens,
            "temperature": r.temperature,
            "system": r.system,
            "messages": messages,
        }),
        Api::OpenAi => {
            let mut all = vec![json!({"role": "system", "content": r.system})];
            all.extend(messages);
            json!({
                "model": model,
                "max_tokens": r.max_tokens,
                "temperature": r.temperature,
                // Best-effort determinism where the server supports it (vLLM, llama.cpp, OpenAI).
                "seed": r.seed,
                "messages": all,
            })
        }
    };
    let path = match api {
        Api::Anthropic => "/messages",
        Api::OpenAi => "/chat/completions",
    };
    (path, body.to_string().into_bytes())
}

fn tokens(v: &Value, key: &str) -> u64 {
    v.get(key).and_then(Value::as_u64).unwrap_or(0)
}

/// Text, model and usage of a completion reply; `Err` says what is missing.
pub fn parse_completion(api: Api, v: &Value) -> Result<(String, Option<String>, Usage), String> {
    let model = v.get("model").and_then(Value::as_str).map(str::to_string);
    match api {
        Api::Anthropic => {
            let content = v
                .get("content")
                .and_then(Value::as_array)
                .ok_or("no `content` array")?;
            // Text blocks joined; thinking and tool blocks carry no program.
            let text: String = content
                .iter()
                .filter(|b| b.get("type").and_then(Value::as_str) == Some("text"))
                .filter_map(|b| b.get("text").and_then(Value::as_str))
                .collect();
            if text.is_empty() && !content.is_empty() {
                return Err("no text block in `content`".into());
            }
            let u = v.get("usage").cloned().unwrap_or(Value::Null);
            let usage = Usage {
                input_tokens: tokens(&u, "input_tokens"),
                output_tokens: tokens(&u, "output_tokens"),
            };
            Ok((text, model, usage))
        }
        Api::OpenAi => {
            let choice = v
                .get("choices")
                .and_then(Value::as_array)
                .and_then(|c| c.first())
                .ok_or("no `choices[0]`")?;
            let text = choice
                .pointer("/message/content")
                .and_then(Value::as_str)
                .ok_or("no `choices[0].message.content` string")?
                .to_string();
            let u = v.get("usage").cloned().unwrap_or(Value::Null);
            let usage = Usage {
                input_tokens: tokens(&u, "prompt_tokens"),
                output_tokens: tokens(&u, "completion_tokens"),
            };
            Ok((text, model, usage))
        }
    }
}

/// The JSON body of an embeddings request (OpenAI format).
pub fn embedding_body(model: &str, texts: &[String]) -> Vec<u8> {
    json!({"model": model, "input": texts})
        .to_string()
        .into_bytes()
}

/// The vectors of an embeddings reply, in input order; `Err` says what is wrong.
pub fn parse_embeddings(v: &Value, n: usize) -> Result<Vec<Vec<f32>>, String> {
    let data = v
        .get("data")
        .and_then(Value::as_array)
        .ok_or("no `data` array")?;
    if data.len() != n {
        return Err(format!("{} embeddings for {n} inputs", data.len()));
    }
    let mut out = vec![Vec::new(); n];
    for (i, d) in data.iter().enumerate() {
        let idx = d
            .get("index")
            .and_then(Value::as_u64)
            .map_or(i, |x| x as usize);
        let slot = out
            .get_mut(idx)
            .ok_or_else(|| format!("embedding index {idx} out of range"))?;
        let e = d
            .get("embedding")
            .and_then(Value::as_array)
            .ok_or_else(|| format!("data[{i}] has no `embedding` array"))?;
        *slot = e
            .iter()
            .map(|x| x.as_f64().map(|f| f as f32))
            .collect::<Option<Vec<f32>>>()
            .ok_or_else(|| format!("data[{i}].embedding holds a non-number"))?;
    }
    if let Some(i) = out.iter().position(Vec::is_empty) {
        return Err(format!("no embedding for input {i}"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::{Message, Purpose};

    fn request() -> Request {
        Request {
            system: "sys".into(),
            messages: vec![Message::user("hi")],
            max_tokens: 100,
            temperature: 0.7,
            tag: "t".into(),
            task: "a/b/c".into(),
            purpose: Purpose::Other,
            seed: 3,
        }
    }

    #[test]
    fn anthropic_body_has_system_apart_and_openai_as_first_message() {
        let (p, b) = completion_body(Api::Anthropic, "claude-x", &request());
        let v: Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(p, "/messages");
        assert_eq!(v["system"], "sys");
        assert_eq!(v["messages"][0], json!({"role": "user", "content": "hi"}));
        assert_eq!(v["max_tokens"], 100);
        let (p, b) = completion_body(Api::OpenAi, "gpt-x", &request());
        let v: Value = serde_json::from_slice(&b).unwrap();
        assert_eq!(p, "/chat/completions");
        assert_eq!(
            v["messages"][0],
            json!({"role": "system", "content": "sys"})
        );
        assert_eq!(v["messages"][1]["content"], "hi");
    }

    #[test]
    fn replies_parse_and_missing_fields_are_named() {
        let a = json!({"model": "claude-x", "content": [{"type": "thinking", "thinking": "…"},
            {"type": "text", "text": "ab"}, {"type": "text", "text": "c"}],
            "usage": {"input_tokens": 5, "output_tokens": 7}});
        let (t, m, u) = parse_completion(Api::Anthropic, &a).unwrap();
        assert_eq!(
            (t.as_str(), m.as_deref(), u.input_tokens, u.output_tokens),
            ("abc", Some("claude-x"), 5, 7)
        );
        let o = json!({"choices": [{"message": {"content": "x"}}],
            "usage": {"prompt_tokens": 2, "completion_tokens": 3}});
        let (t, _, u) = parse_completion(Api::OpenAi, &o).unwrap();
        assert_eq!((t.as_str(), u.input_tokens, u.output_tokens), ("x", 2, 3));
        let e = parse_completion(Api::OpenAi, &json!({"choices": []})).unwrap_err();
        assert!(e.contains("choices[0]"), "{e}");
        let e = parse_completion(Api::Anthropic, &json!({"type": "message"})).unwrap_err();
        assert!(e.contains("content"), "{e}");
    }

    #[test]
    fn embeddings_come_back_in_input_order() {
        let v = json!({"data": [{"index": 1, "embedding": [0.5]}, {"index": 0, "embedding": [1.0, 2.0]}]});
        assert_eq!(
            parse_embeddings(&v, 2).unwrap(),
            vec![vec![1.0, 2.0], vec![0.5]]
        );
        assert!(parse_embeddings(&v, 3).is_err());
        let bad = json!({"data": [{"index": 0, "embedding": ["x"]}]});
        assert!(
            parse_embeddings(&bad, 1)
                .unwrap_err()
                .contains("non-number")
        );
    }

    #[test]
    fn unknown_hosted_models_are_priced_high() {
        let u = Usage {
            input_tokens: 1_000_000,
            output_tokens: 1_000_000,
        };
        assert_eq!(
            Pricing::hosted(Api::Anthropic, "claude-sonnet-4-5").cost(u),
            18.0
        );
        assert!(
            Pricing::hosted(Api::OpenAi, "some-new-model").cost(u)
                >= Pricing::hosted(Api::OpenAi, "gpt-4o").cost(u)
        );
        assert_eq!(Pricing::FREE.cost(u), 0.0);
    }
}
