//! What a backend is asked and what it answers.

use serde::{Deserialize, Serialize};

/// Who speaks a message.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The search (prompt, feedback, retry notes).
    User,
    /// The model (an earlier reply, e.g. a patch that did not apply).
    Assistant,
}

/// One turn of the conversation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Message {
    /// Speaker.
    pub role: Role,
    /// Text.
    pub content: String,
}

impl Message {
    /// A user turn.
    pub fn user(content: impl Into<String>) -> Self {
        Message {
            role: Role::User,
            content: content.into(),
        }
    }

    /// An assistant turn.
    pub fn assistant(content: impl Into<String>) -> Self {
        Message {
            role: Role::Assistant,
            content: content.into(),
        }
    }
}

/// What the request is for; the transports send only the text, the builtin planner reads it.
/// (Externally tagged, as `replay::Record` says why.)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Purpose {
    /// A new plan program: a child of `parent` by `mutation`.
    Propose {
        /// `diff`, `full` or `crossover`.
        mutation: String,
        /// The parent's program (empty for the root).
        parent: String,
        /// The parent's score.
        parent_score: f64,
        /// The parent's feedback.
        parent_feedback: String,
        /// The extra parent of a crossover.
        other: Option<String>,
    },
    /// The novelty judge: answer NOVEL or NOT_NOVEL.
    Judge,
    /// Anything else.
    Other,
}

impl Purpose {
    /// The root's proposal: a whole program with no parent.
    pub fn root() -> Self {
        Purpose::Propose {
            mutation: "full".into(),
            parent: String::new(),
            parent_score: 0.0,
            parent_feedback: String::new(),
            other: None,
        }
    }
}

/// A completion request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Request {
    /// System prompt.
    pub system: String,
    /// The conversation, oldest first; the last is the user's.
    pub messages: Vec<Message>,
    /// Reply length cap.
    pub max_tokens: u32,
    /// Sampling temperature.
    pub temperature: f64,
    /// Tells apart deliberate repeats of one prompt (the proposal's index in the search), so
    /// that replay files map each exchange to one reply.
    pub tag: String,
    /// The task id (`scene/variation/goal`) the request is about.
    pub task: String,
    /// What the reply is for.
    pub purpose: Purpose,
    /// The search's seed for this request (the builtin planner's only randomness).
    pub seed: u64,
}

/// Token counts of one exchange.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Usage {
    /// Prompt tokens.
    pub input_tokens: u64,
    /// Reply tokens.
    pub output_tokens: u64,
}

/// A completion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Response {
    /// The reply text.
    pub text: String,
    /// The model that answered, as the server names it.
    pub model: String,
    /// Tokens.
    pub usage: Usage,
    /// Cost in US dollars (0 where nothing is charged).
    pub cost_usd: f64,
    /// Wall time of the exchange including retries, s (0 when replayed).
    pub latency_s: f64,
    /// Retries it took.
    pub retries: u32,
}

/// `usd` if it can be a cost (finite, not negative); else why not. A negative or NaN cost
/// reported by a plugin or a replay file would otherwise lower the spent total below a
/// `--max-cost` ceiling.
pub fn check_cost(usd: f64) -> Result<f64, String> {
    if usd.is_finite() && usd >= 0.0 {
        Ok(usd)
    } else {
        Err(format!(
            "cost_usd {usd} is not a cost (a finite number of dollars, 0 or more)"
        ))
    }
}
