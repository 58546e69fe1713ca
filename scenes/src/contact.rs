//! Contact values, modes and plans (DESIGN.md section 3).

use serde::{Deserialize, Serialize};

/// The value of one channel in one mode. `contact_type` is always 1 (unilateral sticking).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactValue {
    /// `()`: not in contact.
    Free,
    /// `(env_id, 1)`: a sole or EE on a feature.
    Env {
        /// The contacted feature.
        env_id: u32,
    },
    /// `(self_id, env_id, 1)`: an object's face `self_id` resting on feature `env_id`.
    Object {
        /// The object's own face.
        self_id: u32,
        /// The supporting feature.
        env_id: u32,
    },
}

impl ContactValue {
    /// True for `()`.
    pub fn is_free(&self) -> bool {
        matches!(self, ContactValue::Free)
    }

    /// The contacted env_id, if any.
    pub fn env_id(&self) -> Option<u32> {
        match *self {
            ContactValue::Free => None,
            ContactValue::Env { env_id } | ContactValue::Object { env_id, .. } => Some(env_id),
        }
    }

    /// The value as the integers of its Python tuple (contact_type included).
    pub fn as_tuple(&self) -> Vec<u32> {
        match *self {
            ContactValue::Free => vec![],
            ContactValue::Env { env_id } => vec![env_id, 1],
            ContactValue::Object { self_id, env_id } => vec![self_id, env_id, 1],
        }
    }
}

impl std::fmt::Display for ContactValue {
    /// Python tuple syntax: `()`, `(8, 1)`, `(6, 8, 1)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let t = self.as_tuple();
        let parts: Vec<String> = t.iter().map(|x| x.to_string()).collect();
        write!(f, "({})", parts.join(", "))
    }
}

/// A full contact mode: one value per channel, in the scene's channel order.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Mode {
    /// Values indexed by channel.
    pub values: Vec<ContactValue>,
}

/// Where a mode of an expanded plan came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ModeSource {
    /// Mode 0, from `get_initial_mode()`.
    Initial,
    /// Appended by `append_mode` at this source line.
    Append {
        /// 1-based line of the call in the program.
        line: Option<u32>,
    },
    /// Half-step `half` (0-based) of a `walk(plan, steps)` call at this line.
    Walk {
        /// 1-based line of the call in the program.
        line: Option<u32>,
        /// 0-based index of the mode within the walk (2 per step).
        half: u32,
        /// The call's step count.
        steps: u32,
    },
    /// Added by the program without the helpers (e.g. `list.append`).
    Other,
}

impl ModeSource {
    /// A short description for feedback: `walk(plan, 3) at line 7, step 2 of 3`.
    pub fn describe(&self) -> String {
        let at = |line: &Option<u32>| line.map(|l| format!(" at line {l}")).unwrap_or_default();
        match self {
            ModeSource::Initial => "the initial mode".into(),
            ModeSource::Append { line } => format!("append_mode{}", at(line)),
            ModeSource::Walk { line, half, steps } => format!(
                "walk(plan, {steps}){}, step {} of {steps}",
                at(line),
                half / 2 + 1
            ),
            ModeSource::Other => "a mode added without the helpers".into(),
        }
    }
}

/// An expanded contact plan: the sequence of full modes, mode 0 first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactPlan {
    /// Channel names, in scene channel order.
    pub channels: Vec<String>,
    /// The modes.
    pub modes: Vec<Mode>,
    /// Where each mode came from (same length as `modes`).
    pub sources: Vec<ModeSource>,
}

impl ContactPlan {
    /// Number of modes.
    pub fn len(&self) -> usize {
        self.modes.len()
    }

    /// True when the plan has no modes.
    pub fn is_empty(&self) -> bool {
        self.modes.is_empty()
    }

    /// The plan as the paper's `contact_mode_seq`: channel -> list of tuples.
    pub fn to_json(&self) -> serde_json::Value {
        let mut map = serde_json::Map::new();
        for (c, name) in self.channels.iter().enumerate() {
            let seq: Vec<serde_json::Value> = self
                .modes
                .iter()
                .map(|m| serde_json::json!(m.values[c].as_tuple()))
                .collect();
            map.insert(name.clone(), serde_json::Value::Array(seq));
        }
        serde_json::Value::Object(map)
    }

    /// A stable key of the mode sequence (plans with equal keys are the same plan).
    pub fn key(&self) -> String {
        self.to_json().to_string()
    }
}
