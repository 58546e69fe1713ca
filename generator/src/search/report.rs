//! What a search reports: the summary of DESIGN.md section 12 and the tree as table rows.

use serde::Serialize;

use datasets::nodes::NodeRow;

use super::State;

/// The `search --json` summary.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// The task.
    pub task: String,
    /// Evaluated children (roots and repeats excluded).
    pub nodes: usize,
    /// Children whose program an earlier node already had (not evaluated again).
    pub repeats: usize,
    /// Valid children (kinematically feasible and the TO converged).
    pub valid: usize,
    /// valid / nodes, percent.
    pub valid_pct: f64,
    /// Kinematically feasible children.
    pub feasible: usize,
    /// feasible / nodes, percent.
    pub feasible_pct: f64,
    /// Best score of any node.
    pub best_score: f64,
    /// The node with the best score.
    pub best_node: Option<usize>,
    /// Lowest TO cost of a valid node.
    pub best_cost: Option<f64>,
    /// Wall seconds to the first valid node.
    pub first_valid_s: Option<f64>,
    /// The first valid node.
    pub first_valid_node: Option<usize>,
    /// Wall seconds to the first kinematically feasible node.
    pub first_feasible_s: Option<f64>,
    /// Children whose proposal gave no usable program.
    pub failed_proposals: usize,
    /// LLM calls (proposals, retries, resamples, judges).
    pub llm_calls: u64,
    /// Prompt plus reply tokens.
    pub tokens: u64,
    /// Prompt tokens.
    pub input_tokens: u64,
    /// Reply tokens.
    pub output_tokens: u64,
    /// LLM cost, USD.
    pub cost_usd: f64,
    /// Wall time over every run of the search, s.
    pub elapsed_s: f64,
    /// Why it stopped.
    pub stop: Option<super::Stop>,
    /// Where embeddings came from.
    pub embeddings: super::Embeddings,
    /// The backend's model.
    pub model: String,
    /// The backend's traffic in this run (retries, faults, tokens), when it ran.
    pub backend: Option<backends::Stats>,
}

/// The summary of a search state.
pub fn summary(state: &State) -> Summary {
    let nodes = &state.tree.nodes;
    let children: Vec<_> = state.tree.evaluated_nodes().collect();
    let repeats = nodes.iter().filter(|n| n.repeat_of.is_some()).count();
    let count = children.len();
    let pct = |k: usize| {
        if count == 0 {
            0.0
        } else {
            100.0 * k as f64 / count as f64
        }
    };
    let valid = children.iter().filter(|n| n.valid).count();
    let feasible = children.iter().filter(|n| n.feasible).count();
    let best = state.tree.best();
    let first_valid = children.iter().find(|n| n.valid);
    // Token counts come from servers and plugins: totals saturate rather than overflow.
    let sum =
        |f: &dyn Fn(&super::tree::Node) -> u64| nodes.iter().map(f).fold(0u64, u64::saturating_add);
    let input_tokens = sum(&|n| n.input_tokens);
    let output_tokens = sum(&|n| n.output_tokens);
    Summary {
        task: state.task.clone(),
        nodes: count,
        repeats,
        valid,
        valid_pct: pct(valid),
        feasible,
        feasible_pct: pct(feasible),
        best_score: best.map_or(0.0, |n| n.score),
        best_node: best.map(|n| n.id),
        best_cost: children
            .iter()
            .filter(|n| n.valid)
            .filter_map(|n| n.cost)
            .min_by(f64::total_cmp),
        first_valid_s: first_valid.map(|n| n.clock.created_s),
        first_valid_node: first_valid.map(|n| n.id),
        first_feasible_s: children
            .iter()
            .find(|n| n.feasible)
            .map(|n| n.clock.created_s),
        failed_proposals: children.iter().filter(|n| n.program.is_empty()).count(),
        llm_calls: sum(&|n| n.calls as u64),
        tokens: input_tokens.saturating_add(output_tokens),
        input_tokens,
        output_tokens,
        cost_usd: nodes.iter().map(|n| n.cost_usd).sum(),
        elapsed_s: state.elapsed_s,
        stop: state.stop,
        embeddings: state.embeddings,
        model: state.model.clone(),
        backend: None,
    }
}

/// A file-name-safe id for the search of `task` under `seed`.
pub fn search_id(task: &str, seed: u64) -> String {
    let t: String = task
        .chars()
        .map(|c| match c {
            '/' => '.',
            c if c.is_ascii_alphanumeric() || c == '_' || c == '-' => c,
            _ => '_',
        })
        .collect();
    format!("{t}.s{seed}")
}

/// The tree as rows of the nodes table.
pub fn rows(state: &State, search_id: &str) -> Vec<NodeRow> {
    state
        .tree
        .nodes
        .iter()
        .map(|n| NodeRow {
            search_id: search_id.into(),
            task: state.task.clone(),
            node_id: n.id as u64,
            parent: n.parent.map(|p| p as u64),
            other_parent: n.other.map(|p| p as u64),
            repeat_of: n.repeat_of.map(|p| p as u64),
            inspirations: n.inspirations.iter().map(|&i| i as u64).collect(),
            island: n.island as u32,
            born_on: n.born_on as u32,
            generation: n.generation,
            mutation: n.mutation.name().into(),
            program: n.program.clone(),
            score: n.score,
            band: n.band.name().into(),
            feedback: n.feedback.clone(),
            valid: n.valid,
            feasible: n.feasible,
            modes: n.modes.map(|m| m as u64),
            cost: n.cost,
            offspring: n.offspring,
            model: n.model.clone(),
            calls: n.calls,
            input_tokens: n.input_tokens,
            output_tokens: n.output_tokens,
            cost_usd: n.cost_usd,
            similarity: n.similarity,
            notes: n.notes.clone(),
            created_s: n.clock.created_s,
            llm_s: n.clock.llm_s,
            eval_s: n.clock.eval_s,
        })
        .collect()
}
