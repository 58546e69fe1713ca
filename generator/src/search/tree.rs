//! The search tree: evaluated nodes, their islands, and migration between islands.

use serde::{Deserialize, Serialize};

use scenes::variation::SplitMix64;

use crate::scoring::Band;

/// How a node's program came about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mutation {
    /// The root: a program that returns the initial mode.
    Root,
    /// SEARCH/REPLACE edits inside the parent's evolve block.
    Diff,
    /// A whole new program.
    Full,
    /// Ideas of the parent and one more node combined.
    Crossover,
}

impl Mutation {
    /// The name used in prompts, requests and files.
    pub fn name(self) -> &'static str {
        match self {
            Mutation::Root => "root",
            Mutation::Diff => "diff",
            Mutation::Full => "full",
            Mutation::Crossover => "crossover",
        }
    }
}

/// Wall-clock figures of a node: reported, never compared (they differ run to run).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// Seconds from the search's start to the node's insertion (summed over resumed runs).
    pub created_s: f64,
    /// LLM wall time of every call the node took, s.
    pub llm_s: f64,
    /// Evaluation wall time, s.
    pub eval_s: f64,
}

/// One evaluated candidate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// Index in the tree.
    pub id: usize,
    /// The node it was mutated from (none for roots).
    pub parent: Option<usize>,
    /// The second parent of a crossover.
    pub other: Option<usize>,
    /// The inspirations its prompt showed, best last.
    pub inspirations: Vec<usize>,
    /// Island it lives on now (migration moves it).
    pub island: usize,
    /// Island it was born on.
    pub born_on: usize,
    /// Parent's generation + 1 (0 for roots).
    pub generation: u32,
    /// How the program came about.
    pub mutation: Mutation,
    /// The program text (empty when no usable reply came back).
    pub program: String,
    /// Score in the bands of DESIGN.md section 7.
    pub score: f64,
    /// Where the evaluation stopped.
    pub band: Band,
    /// Text feedback.
    pub feedback: String,
    /// Kinematically feasible and the TO converged.
    pub valid: bool,
    /// Kinematically feasible (whole plan).
    pub feasible: bool,
    /// Modes of the expanded plan, when the program produced one.
    pub modes: Option<usize>,
    /// The TO cost J, when the TO ran.
    pub cost: Option<f64>,
    /// Children inserted so far.
    pub offspring: u32,
    /// The backend's model.
    pub model: String,
    /// LLM calls the node took: proposals, patch retries, resamples, novelty judges.
    pub calls: u32,
    /// Prompt tokens over those calls.
    pub input_tokens: u64,
    /// Reply tokens over those calls.
    pub output_tokens: u64,
    /// Cost of those calls, USD.
    pub cost_usd: f64,
    /// Largest cosine similarity of its evolve block to a node of its island at proposal time.
    pub similarity: Option<f64>,
    /// What happened on the way (patch retries, novelty rejections, a failed reply).
    pub notes: Vec<String>,
    /// Embedding of the evolve block (for later novelty checks).
    pub embedding: Vec<f32>,
    /// Wall-clock figures.
    pub clock: Clock,
    /// The earlier node with the same program, whose evaluation this one reuses. A repeat
    /// is kept as a record of what the backend proposed, but it is not counted against the
    /// node budget, in the summary's figures, or as a parent.
    #[serde(default)]
    pub repeat_of: Option<usize>,
}

impl Node {
    /// A node with no program and no evaluation yet (band program, score 0).
    pub fn new(
        island: usize,
        parent: Option<usize>,
        mutation: Mutation,
        generation: u32,
        model: String,
    ) -> Self {
        Node {
            id: 0,
            parent,
            other: None,
            inspirations: vec![],
            island,
            born_on: island,
            generation,
            mutation,
            program: String::new(),
            score: 0.0,
            band: Band::Program,
            feedback: String::new(),
            valid: false,
            feasible: false,
            modes: None,
            cost: None,
            offspring: 0,
            model,
            calls: 0,
            input_tokens: 0,
            output_tokens: 0,
            cost_usd: 0.0,
            similarity: None,
            notes: vec![],
            embedding: vec![],
            clock: Clock::default(),
            repeat_of: None,
        }
    }

    /// Whether the node can be a parent or an inspiration: it has a program of its own.
    pub fn usable(&self) -> bool {
        !self.program.is_empty() && self.repeat_of.is_none()
    }
}

/// The tree of one search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Tree {
    /// Nodes in insertion order (ids are indices).
    pub nodes: Vec<Node>,
    /// Number of islands.
    pub islands: usize,
    /// Batches completed (the index of the next batch's random stream).
    pub batches: u64,
    /// Migrations done.
    pub migrations: u32,
    /// Batches in a row, up to the last, that added no evaluated node (only repeats).
    #[serde(default)]
    pub stale_batches: u32,
}

impl Tree {
    /// An empty tree over `islands` islands.
    pub fn new(islands: usize) -> Self {
        Tree {
            nodes: Vec::new(),
            islands: islands.max(1),
            batches: 0,
            migrations: 0,
            stale_batches: 0,
        }
    }

    /// Nodes on island `k`.
    pub fn on_island(&self, k: usize) -> impl Iterator<Item = &Node> {
        self.nodes.iter().filter(move |n| n.island == k)
    }

    /// The best node of island `k` (highest score, the earliest among ties) that has a program.
    pub fn best_on(&self, k: usize) -> Option<&Node> {
        best(self.on_island(k).filter(|n| n.usable()))
    }

    /// The best node of the tree.
    pub fn best(&self) -> Option<&Node> {
        best(self.nodes.iter().filter(|n| n.usable()))
    }

    /// Children so far, roots excluded.
    pub fn children(&self) -> usize {
        self.nodes.iter().filter(|n| n.parent.is_some()).count()
    }

    /// Children that were evaluated, in node order: roots (the scene's start) and repeats of
    /// an earlier program excluded. The node budget, the summary, the progress line and the
    /// sweep's episodes all count these.
    pub fn evaluated_nodes(&self) -> impl Iterator<Item = &Node> {
        self.nodes
            .iter()
            .filter(|n| n.parent.is_some() && n.repeat_of.is_none())
    }

    /// How many children were evaluated ([`Tree::evaluated_nodes`]).
    pub fn evaluated(&self) -> usize {
        self.evaluated_nodes().count()
    }

    /// Appends `node` (its id is set here, and `repeat_of` when an earlier node has its
    /// program), counts it as its parent's offspring, and migrates every `interval`
    /// children. Returns the id.
    pub fn insert(&mut self, mut node: Node, migration: &Migration, seed: u64) -> usize {
        let id = self.nodes.len();
        node.id = id;
        // A copy of a node in the batch's snapshot is marked when it is proposed (its
        // evaluation is skipped there); one of a batch-mate, which that snapshot did not hold,
        // only here, in proposal order.
        if node.parent.is_some() && node.repeat_of.is_none() && !node.program.is_empty() {
            node.repeat_of = self
                .nodes
                .iter()
                .find(|m| m.program == node.program)
                .map(|m| m.id);
            if let Some(m) = node.repeat_of {
                node.notes.push(format!(
                    "the same program as node {m}, proposed in the same batch"
                ));
            }
        }
        if let Some(p) = node.parent
            && let Some(parent) = self.nodes.get_mut(p)
        {
            parent.offspring += 1;
        }
        self.nodes.push(node);
        let children = self.children();
        if migration.interval > 0 && children > 0 && children.is_multiple_of(migration.interval) {
            self.migrate(migration.fraction, seed);
        }
        id
    }

    /// Moves `fraction` of every island's nodes, never its best, to another island, chosen
    /// by the seed and the migration count (so a resumed search migrates alike).
    pub fn migrate(&mut self, fraction: f64, seed: u64) {
        if self.islands < 2 {
            return;
        }
        let mut rng = SplitMix64::new(super::mix(seed, 0x6d69_6772, self.migrations as u64));
        // Decide every move from the tree as it stood, then apply them, so that a node
        // arriving on an island cannot move on in the same round.
        let mut moves = Vec::new();
        for k in 0..self.islands {
            let elite = self.best_on(k).map(|n| n.id);
            let mut movable: Vec<usize> = self
                .on_island(k)
                .filter(|n| Some(n.id) != elite && n.mutation != Mutation::Root)
                .map(|n| n.id)
                .collect();
            let count = (fraction * movable.len() as f64).round() as usize;
            for _ in 0..count.min(movable.len()) {
                let i = (rng.next_u64() % movable.len() as u64) as usize;
                let id = movable.swap_remove(i);
                let step = 1 + (rng.next_u64() % (self.islands as u64 - 1)) as usize;
                moves.push((id, (k + step) % self.islands));
            }
        }
        for (id, to) in moves {
            self.nodes[id].island = to;
        }
        self.migrations += 1;
    }
}

/// When and how much migrates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Migration {
    /// Children between migrations (0: never).
    pub interval: usize,
    /// Share of an island's movable nodes that move.
    pub fraction: f64,
}

fn best<'a>(nodes: impl Iterator<Item = &'a Node>) -> Option<&'a Node> {
    nodes.fold(None, |b: Option<&Node>, n| match b {
        Some(b) if b.score >= n.score => Some(b),
        _ => Some(n),
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A node with only the fields sampling reads set, and a program no other node has.
    pub(crate) fn node(island: usize, score: f64, parent: Option<usize>) -> Node {
        static MADE: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(1);
        let k = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let mutation = if parent.is_some() {
            Mutation::Diff
        } else {
            Mutation::Root
        };
        Node {
            program: format!("walk(plan, {k})\n"),
            score,
            band: Band::Goal,
            ..Node::new(island, parent, mutation, 0, "test".into())
        }
    }

    #[test]
    fn migration_moves_a_tenth_and_never_an_islands_best() {
        let never = Migration {
            interval: 0,
            fraction: 0.1,
        };
        for seed in 0..50u64 {
            let mut t = Tree::new(2);
            for k in 0..2 {
                t.insert(node(k, 0.0, None), &never, seed);
            }
            // 20 children per island; the best of island k scores 1.9 - k.
            for i in 0..40 {
                let k = i % 2;
                let score = if i / 2 == 7 {
                    1.9 - k as f64
                } else {
                    0.1 + (i as f64) * 0.01
                };
                t.insert(node(k, score, Some(k)), &never, seed);
            }
            let elites: Vec<usize> = (0..2).map(|k| t.best_on(k).unwrap().id).collect();
            let before: Vec<usize> = t.nodes.iter().map(|n| n.island).collect();
            t.migrate(0.1, seed);
            let moved: Vec<usize> = (0..t.nodes.len())
                .filter(|&i| t.nodes[i].island != before[i])
                .collect();
            // 10 % of the 19 movable nodes of each island (20 children less the elite), rounded.
            assert_eq!(moved.len(), 4, "seed {seed}: {moved:?}");
            for (k, &elite) in elites.iter().enumerate() {
                assert_eq!(t.nodes[elite].island, k, "seed {seed}: elite moved");
                assert_eq!(t.nodes[k].island, k, "seed {seed}: root moved");
                // Each island still has its best where it was.
                assert_eq!(t.best_on(k).map(|n| n.id), Some(elite));
            }
            assert!(
                moved
                    .iter()
                    .all(|&i| t.nodes[i].island != t.nodes[i].born_on),
                "seed {seed}: a node moved onto its own island"
            );
        }
    }

    #[test]
    fn migration_runs_every_interval_children_and_counts_offspring() {
        let every = Migration {
            interval: 10,
            fraction: 0.1,
        };
        let mut t = Tree::new(2);
        t.insert(node(0, 0.0, None), &every, 1);
        t.insert(node(1, 0.0, None), &every, 1);
        for i in 0..25 {
            t.insert(node(i % 2, 0.5, Some(i % 2)), &every, 1);
        }
        assert_eq!(t.migrations, 2);
        assert_eq!(t.nodes[0].offspring, 13);
        assert_eq!(t.nodes[1].offspring, 12);
    }
}
