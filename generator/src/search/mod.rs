//! The LLM-guided evolutionary search (DESIGN.md section 8, paper section 3.2 and appendix
//! A.2), in ShinkaEvolve's split: the tree and its islands (`tree`), what to expand
//! (`sampling`), replies to programs (`edit`), novelty rejection (`novelty`), the prompt
//! (`prompts`), and here the loop that ties them to a backend and an evaluator.
//!
//! Reproducible under concurrency: each batch of proposals is drawn from the tree as it stood
//! when the batch began, with a random stream fixed by the seed and the batch's index; the
//! proposals run concurrently (LLM calls on the async runtime, evaluations on a bounded
//! blocking pool) and their nodes are inserted in proposal order. The same seed and backend
//! give the same tree with 1 worker or 8, and a resumed search the same tree as one that was
//! never interrupted.

pub mod checkpoint;
pub mod edit;
pub mod novelty;
pub mod prompts;
pub mod report;
pub mod sampling;
pub mod tree;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use tokio::sync::{OnceCell, Semaphore};

use backends::{Backend, Error as BackendError, Message, Purpose, Request};
use scenes::variation::SplitMix64;

use crate::evaluate::Evaluator;
use crate::scoring::Band;
use sampling::{MutationMix, Weighting};
use tree::{Migration, Mutation, Node, Tree};

/// The root's program: the initial mode and an empty evolve block.
pub const ROOT_PROGRAM: &str = "plan = {ch: list(seq) for ch, seq in get_initial_mode().items()}
# EVOLVE-BLOCK-START
# EVOLVE-BLOCK-END
return plan
";

/// A 64-bit value fixed by `seed` and two indices: the seeds of batches, requests, migrations.
pub fn mix(seed: u64, a: u64, b: u64) -> u64 {
    SplitMix64::new(
        seed ^ a.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ b.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7),
    )
    .next_u64()
}

/// When the search stops: the first budget exhausted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Budget {
    /// Evaluated children (roots excluded).
    pub nodes: usize,
    /// Wall time, s.
    pub wall_s: Option<f64>,
    /// LLM cost, USD (enforced through the backend's cost meter; see `backends::CostMeter`).
    pub cost_usd: Option<f64>,
}

/// Everything that shapes the tree (the budget and the pool size aside).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    /// Drives every random choice.
    pub seed: u64,
    /// Islands.
    pub islands: usize,
    /// Proposals drawn per batch from one snapshot of the tree.
    pub batch: usize,
    /// Parent weights.
    pub weighting: Weighting,
    /// Mutation types.
    pub mix: MutationMix,
    /// Migration.
    pub migration: Migration,
    /// Inspirations from the island's best.
    pub inspirations_top: usize,
    /// Random inspirations.
    pub inspirations_random: usize,
    /// Cosine similarity above which the novelty judge is asked (η).
    pub novelty_threshold: f64,
    /// Resamples after a candidate is judged not novel.
    pub novelty_resamples: u32,
    /// Retries of a reply that gave no program, with the error text (then resampled).
    pub reply_retries: u32,
    /// Fresh proposals after a reply and its retries gave no program.
    pub reply_resamples: u32,
    /// Show feedback text in prompts (off: the paper's "MD w/o TF").
    pub text_feedback: bool,
    /// Every proposal a full rewrite of the root (the paper's "SC").
    pub single_call: bool,
    /// Reply length cap, tokens.
    pub max_tokens: u32,
    /// Sampling temperature.
    pub temperature: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            seed: 0,
            islands: 2,
            batch: 4,
            weighting: Weighting::default(),
            mix: MutationMix::default(),
            migration: Migration {
                interval: 10,
                fraction: 0.1,
            },
            inspirations_top: 2,
            inspirations_random: 1,
            novelty_threshold: 0.95,
            novelty_resamples: 3,
            reply_retries: 1,
            reply_resamples: 2,
            text_feedback: true,
            single_call: false,
            max_tokens: 8192,
            temperature: 1.0,
        }
    }
}

/// Where novelty embeddings come from, fixed for a search so that vectors stay comparable.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Embeddings {
    /// The backend's embeddings.
    Backend,
    /// The built-in text embedding (the backend has none).
    Builtin,
}

/// Why the search ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// The node budget is spent.
    Nodes,
    /// The wall-time budget is spent.
    WallTime,
    /// The cost ceiling is reached.
    Cost,
    /// `STALE_BATCHES` batches in a row gave only programs already in the tree.
    Exhausted,
}

/// Longest feedback a node stores and a prompt shows of it, bytes: feedback quotes what a
/// program and a backend said, and both are untrusted.
pub const MAX_FEEDBACK_BYTES: usize = 4096;

/// Longest note a node stores, bytes.
pub const MAX_NOTE_BYTES: usize = 1024;

/// `text` within `max` bytes, with a mark where it was cut.
fn capped(text: &str, max: usize) -> String {
    scenes::program::truncated(text, max).into_owned()
}

/// Notes within [`MAX_NOTE_BYTES`] each.
fn capped_notes(notes: Vec<String>) -> Vec<String> {
    notes
        .into_iter()
        .map(|x| capped(&x, MAX_NOTE_BYTES))
        .collect()
}

/// Batches in a row of nothing but repeats after which the search stops: the backend has
/// nothing new to propose from this tree (a deterministic one can run dry).
pub const STALE_BATCHES: u32 = 5;

/// A search's saved state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// The task id.
    pub task: String,
    /// The backend's model.
    pub model: String,
    /// The settings the tree was grown with.
    pub settings: Settings,
    /// Embedding source.
    pub embeddings: Embeddings,
    /// The tree.
    pub tree: Tree,
    /// Wall time of earlier runs, s.
    pub elapsed_s: f64,
    /// Why the last run stopped (none while running).
    pub stop: Option<Stop>,
    /// What the tree was grown against, which a resumed run must match (none in states
    /// written before it was recorded).
    #[serde(default)]
    pub origin: Option<checkpoint::Origin>,
}

/// What ends a search early with an error.
#[derive(Debug, thiserror::Error)]
pub enum SearchError {
    /// The backend cannot serve this search (bad key, missing replay record, bad plugin).
    #[error("the backend: {0}")]
    Backend(BackendError),
    /// A checkpoint cannot be written.
    #[error("{0}")]
    Checkpoint(String),
    /// A bug of ours.
    #[error("{0}")]
    Internal(String),
}

/// One search: a task, a backend, an evaluator and the settings.
#[derive(Clone)]
pub struct Search {
    /// The task id (`scene/variation/goal`).
    pub task: String,
    /// The planner prompt (system text of every proposal).
    pub system: String,
    /// Settings.
    pub settings: Settings,
    /// Budget.
    pub budget: Budget,
    /// Evaluations at once.
    pub workers: usize,
    /// Proposals from here.
    pub backend: Arc<dyn Backend>,
    /// Evaluations by this.
    pub evaluator: Arc<Evaluator>,
    /// Evaluations shared with other searches of the same task and evaluator, if any.
    pub shared: Option<SharedEvaluations>,
}

/// The note of a node whose evaluation came from `SharedEvaluations`.
const SHARED_NOTE: &str = "evaluated by an earlier search of this task";

/// Evaluations shared by searches of one task with one evaluator (the ablation's three
/// variants propose many of the same programs): program text to its evaluated node. An
/// evaluation is a function of the program alone, so sharing changes no score; a reused one
/// is charged its measured time on the search's clock, so that first-valid times read as
/// if it had run again (exactly so with one worker).
#[derive(Clone, Debug, Default)]
pub struct SharedEvaluations(Arc<Mutex<HashMap<String, Node>>>);

impl SharedEvaluations {
    fn get(&self, program: &str) -> Option<Node> {
        let m = self.0.lock().unwrap_or_else(|e| e.into_inner());
        m.get(program).cloned()
    }

    fn put(&self, program: &str, n: &Node) {
        let mut m = self.0.lock().unwrap_or_else(|e| e.into_inner());
        m.entry(program.to_string()).or_insert_with(|| n.clone());
    }

    /// Programs held.
    pub fn len(&self) -> usize {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A drawn proposal: what to mutate and how.
#[derive(Clone, Debug)]
struct Draw {
    slot: usize,
    island: usize,
    parent: usize,
    other: Option<usize>,
    inspirations: Vec<usize>,
    mutation: Mutation,
    seed: u64,
}

/// How one proposal ended.
enum Slot {
    Node(Box<Node>),
    /// A budget the backend enforces (cost, wall time) is spent.
    Stop(Stop),
    /// The backend cannot go on.
    Fatal(BackendError),
}

/// LLM accounting of one proposal.
#[derive(Default)]
struct Spent {
    calls: u32,
    input_tokens: u64,
    output_tokens: u64,
    cost_usd: f64,
    llm_s: f64,
}

impl Spent {
    fn add(&mut self, r: &backends::Response) {
        // Counts come from servers and plugins: saturate rather than overflow.
        self.calls = self.calls.saturating_add(1);
        self.input_tokens = self.input_tokens.saturating_add(r.usage.input_tokens);
        self.output_tokens = self.output_tokens.saturating_add(r.usage.output_tokens);
        self.cost_usd += r.cost_usd;
        self.llm_s += r.latency_s;
    }
}

/// Shared by the proposals of a run.
struct Run {
    search: Search,
    embeddings: Embeddings,
    pool: Arc<Semaphore>,
    /// Evaluations of this run by program text.
    cache: Arc<Mutex<HashMap<String, Arc<OnceCell<Node>>>>>,
    /// Seconds of reused shared evaluations, charged to the clock.
    charged_s: Mutex<f64>,
}

impl Run {
    fn charged_s(&self) -> f64 {
        *self.charged_s.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn charge(&self, s: f64) {
        *self.charged_s.lock().unwrap_or_else(|e| e.into_inner()) += s;
    }
}

/// A backend failure that ends the proposal (and the search).
enum Halt {
    /// A budget the backend enforces (cost, wall time) is spent.
    Stop(Stop),
    /// The backend cannot serve this search.
    Fatal(BackendError),
}

impl From<Halt> for Slot {
    fn from(h: Halt) -> Slot {
        match h {
            Halt::Stop(s) => Slot::Stop(s),
            Halt::Fatal(e) => Slot::Fatal(e),
        }
    }
}

/// A backend failure inside a proposal.
enum CallError {
    Halt(Halt),
    /// Worth a resample.
    Soft(String),
}

impl Halt {
    /// Whether `e` ends the search (a spent budget, or a backend that cannot serve it);
    /// `Err(e)` when the proposal may go on.
    fn of(e: BackendError) -> Result<Halt, BackendError> {
        match e {
            BackendError::CostCeiling { .. } => Ok(Halt::Stop(Stop::Cost)),
            BackendError::Deadline { .. } => Ok(Halt::Stop(Stop::WallTime)),
            e if e.is_bad_input() => Ok(Halt::Fatal(e)),
            e => Err(e),
        }
    }
}

impl From<BackendError> for CallError {
    fn from(e: BackendError) -> Self {
        match Halt::of(e) {
            Ok(h) => CallError::Halt(h),
            Err(e) => CallError::Soft(e.to_string()),
        }
    }
}

impl Search {
    /// A fresh state: the roots evaluated, one per island.
    pub async fn start(&self) -> State {
        let ev = self.evaluator.clone();
        let t0 = Instant::now();
        let out = tokio::task::spawn_blocking(move || ev.evaluate(ROOT_PROGRAM)).await;
        let eval_s = t0.elapsed().as_secs_f64();
        let embeddings = match self
            .backend
            .embed(&[edit::evolve_block(ROOT_PROGRAM)])
            .await
        {
            Ok(v) if v.len() == 1 && !v[0].is_empty() => Embeddings::Backend,
            _ => Embeddings::Builtin,
        };
        let mut tree = Tree::new(self.settings.islands);
        let never = Migration {
            interval: 0,
            fraction: 0.0,
        };
        for k in 0..tree.islands {
            let mut n = Node::new(k, None, Mutation::Root, 0, self.backend.model());
            n.program = ROOT_PROGRAM.into();
            match &out {
                Ok(o) => fill_evaluation(&mut n, o),
                Err(e) => internal_failure(&mut n, &e.to_string()),
            }
            n.clock.eval_s = eval_s;
            tree.insert(n, &never, self.settings.seed);
        }
        State {
            task: self.task.clone(),
            model: self.backend.model(),
            settings: self.settings.clone(),
            embeddings,
            tree,
            elapsed_s: 0.0,
            stop: None,
            origin: None,
        }
    }

    /// Grows `state` until a budget is spent, calling `save` after every batch and `progress`
    /// after every node. On a backend failure that ends the search, `state` keeps every
    /// finished batch (and `save` has seen it) and the error is returned.
    pub async fn run(
        &self,
        state: &mut State,
        save: &mut dyn FnMut(&State) -> Result<(), String>,
        progress: &(dyn Fn(&Tree) + Sync),
    ) -> Result<Stop, SearchError> {
        let run = Arc::new(Run {
            search: self.clone(),
            embeddings: state.embeddings,
            pool: Arc::new(Semaphore::new(self.workers.max(1))),
            cache: Arc::default(),
            charged_s: Mutex::new(0.0),
        });
        let started = Instant::now();
        let before = state.elapsed_s;
        let elapsed = |s: &Instant| before + s.elapsed().as_secs_f64() + run.charged_s();
        state.stop = None;
        let stop = loop {
            let done = state.tree.evaluated();
            if done >= self.budget.nodes {
                break Stop::Nodes;
            }
            if state.tree.stale_batches >= STALE_BATCHES {
                break Stop::Exhausted;
            }
            if self.budget.wall_s.is_some_and(|w| elapsed(&started) >= w) {
                break Stop::WallTime;
            }
            let n = self.settings.batch.max(1).min(self.budget.nodes - done);
            let draws = draw_batch(&state.tree, &self.settings, n);
            let snapshot = Arc::new(state.tree.clone());
            let handles: Vec<_> = draws
                .into_iter()
                .map(|d| {
                    let (r, snap) = (run.clone(), snapshot.clone());
                    tokio::spawn(async move { r.propose(&snap, d).await })
                })
                .collect();
            let mut slots = Vec::with_capacity(handles.len());
            let mut fatal = None;
            for h in handles {
                match h.await {
                    Ok(Slot::Fatal(e)) => fatal = fatal.or(Some(SearchError::Backend(e))),
                    Ok(s) => slots.push(s),
                    Err(e) => {
                        fatal = fatal.or(Some(SearchError::Internal(format!(
                            "a proposal failed inside the search: {e}"
                        ))))
                    }
                }
            }
            // A fatal failure drops the whole batch: the state stays at the last batch
            // boundary, so a resumed search redraws this batch from the same tree.
            if let Some(e) = fatal {
                state.elapsed_s = elapsed(&started);
                save(state).map_err(SearchError::Checkpoint)?;
                return Err(e);
            }
            let mut stopped = None;
            let before = state.tree.evaluated();
            for s in slots {
                match s {
                    Slot::Node(mut node) if stopped.is_none() => {
                        node.clock.created_s = elapsed(&started);
                        state
                            .tree
                            .insert(*node, &self.settings.migration, self.settings.seed);
                        progress(&state.tree);
                    }
                    Slot::Stop(why) => stopped = stopped.or(Some(why)),
                    Slot::Node(_) | Slot::Fatal(_) => {}
                }
            }
            state.tree.batches += 1;
            state.tree.stale_batches = if state.tree.evaluated() > before {
                0
            } else {
                state.tree.stale_batches + 1
            };
            state.elapsed_s = elapsed(&started);
            if let Some(why) = stopped {
                state.stop = Some(why);
                save(state).map_err(SearchError::Checkpoint)?;
                return Ok(why);
            }
            save(state).map_err(SearchError::Checkpoint)?;
        };
        state.elapsed_s = elapsed(&started);
        state.stop = Some(stop);
        save(state).map_err(SearchError::Checkpoint)?;
        Ok(stop)
    }
}

/// The proposals of the next batch, from the tree as it stands.
fn draw_batch(tree: &Tree, s: &Settings, n: usize) -> Vec<Draw> {
    let mut rng = SplitMix64::new(mix(s.seed, 0x6261_7463, tree.batches));
    (0..n)
        .map(|k| {
            let slot = tree.nodes.len() + k;
            let island = (rng.next_u64() % tree.islands as u64) as usize;
            let root = tree
                .nodes
                .iter()
                .find(|n| n.mutation == Mutation::Root && n.island == island)
                .or_else(|| tree.nodes.first())
                .map_or(0, |n| n.id);
            if s.single_call {
                return Draw {
                    slot,
                    island,
                    parent: root,
                    other: None,
                    inspirations: vec![],
                    mutation: Mutation::Full,
                    seed: rng.next_u64(),
                };
            }
            let parent =
                sampling::parent(tree, island, None, s.weighting, &mut rng).unwrap_or(root);
            let mut mutation = sampling::mutation(s.mix, &mut rng);
            let other = if mutation == Mutation::Crossover {
                let o = sampling::parent(tree, island, Some(parent), s.weighting, &mut rng);
                if o.is_none() {
                    // Nothing else on the island to cross with.
                    mutation = Mutation::Full;
                }
                o
            } else {
                None
            };
            let inspirations = sampling::inspirations(
                tree,
                island,
                parent,
                s.inspirations_top,
                s.inspirations_random,
                &mut rng,
            );
            Draw {
                slot,
                island,
                parent,
                other,
                inspirations,
                mutation,
                seed: rng.next_u64(),
            }
        })
        .collect()
}

fn fill_evaluation(n: &mut Node, o: &crate::evaluate::Outcome) {
    n.score = o.eval.score;
    n.band = o.eval.band;
    n.feedback = capped(&o.eval.feedback, MAX_FEEDBACK_BYTES);
    n.modes = o.eval.plan.as_ref().map(|p| p.len());
    n.feasible = o.ik.as_ref().is_some_and(|r| r.feasible);
    n.valid = o.eval.band == Band::Valid;
    n.cost = o.to.as_ref().filter(|r| r.converged).map(|r| r.cost);
}

fn copy_evaluation(n: &mut Node, from: &Node) {
    n.score = from.score;
    n.band = from.band;
    n.feedback = from.feedback.clone();
    n.modes = from.modes;
    n.feasible = from.feasible;
    n.valid = from.valid;
    n.cost = from.cost;
    n.notes.extend(
        from.notes
            .iter()
            .filter(|x| x.starts_with("internal:"))
            .cloned(),
    );
}

fn internal_failure(n: &mut Node, what: &str) {
    n.score = 0.0;
    n.band = Band::Program;
    n.feedback = capped(
        &format!(
            "band program (score 0): the evaluation failed inside the evaluator ({what}); this is not the program's fault"
        ),
        MAX_FEEDBACK_BYTES,
    );
    n.notes
        .push(capped(&format!("internal: {what}"), MAX_NOTE_BYTES));
}

impl Run {
    async fn call(&self, req: &Request, spent: &mut Spent) -> Result<String, CallError> {
        let r = self.search.backend.complete(req).await?;
        spent.add(&r);
        Ok(r.text)
    }

    fn request(
        &self,
        d: &Draw,
        messages: Vec<Message>,
        purpose: Purpose,
        tag: String,
        seed: u64,
    ) -> Request {
        let s = &self.search.settings;
        let judge = purpose == Purpose::Judge;
        Request {
            system: if judge {
                novelty::JUDGE_SYSTEM.into()
            } else {
                self.search.system.clone()
            },
            messages,
            max_tokens: if judge { 256 } else { s.max_tokens },
            temperature: if judge { 0.0 } else { s.temperature },
            tag: format!("{}.{tag}", d.slot),
            task: self.search.task.clone(),
            purpose,
            seed: mix(d.seed, seed, 0),
        }
    }

    /// One child program for `d`: a proposal, up to `reply_retries` retries that quote the
    /// error, then up to `reply_resamples` fresh proposals. `Ok(Err(text))`: no reply gave a
    /// program.
    async fn obtain(
        &self,
        tree: &Tree,
        d: &Draw,
        attempt: u32,
        spent: &mut Spent,
        notes: &mut Vec<String>,
    ) -> Result<Result<edit::Child, String>, Halt> {
        let s = &self.search.settings;
        let parent = &tree.nodes[d.parent];
        let ctx = prompts::Context {
            parent,
            other: d.other.map(|o| &tree.nodes[o]),
            inspirations: d.inspirations.iter().map(|&i| &tree.nodes[i]).collect(),
            text_feedback: s.text_feedback,
        };
        let first = Message::user(prompts::user_turn(d.mutation, &ctx));
        let purpose = Purpose::Propose {
            mutation: d.mutation.name().into(),
            parent: parent.program.clone(),
            parent_score: parent.score,
            parent_feedback: if s.text_feedback {
                capped(&parent.feedback, MAX_FEEDBACK_BYTES)
            } else {
                String::new()
            },
            other: ctx.other.map(|o| o.program.clone()),
        };
        let mut last = String::new();
        for resample in 0..=s.reply_resamples {
            let mut messages = vec![first.clone()];
            for retry in 0..=s.reply_retries {
                let tag = format!("a{attempt}.r{resample}.t{retry}");
                let seed = ((attempt as u64) << 16) | ((resample as u64) << 8) | retry as u64;
                let req = self.request(d, messages.clone(), purpose.clone(), tag, seed);
                let text = match self.call(&req, spent).await {
                    Ok(t) => t,
                    Err(CallError::Soft(e)) => {
                        notes.push(format!("backend error: {e}"));
                        last = format!("the backend failed: {e}");
                        break;
                    }
                    Err(CallError::Halt(h)) => return Err(h),
                };
                match edit::child(&parent.program, &text) {
                    Ok(c) => return Ok(Ok(c)),
                    Err(e) => {
                        notes.push(format!("reply not usable: {e}"));
                        messages.push(Message::assistant(text));
                        messages.push(Message::user(prompts::retry_turn(&e)));
                        last = e;
                    }
                }
            }
        }
        Ok(Err(last))
    }

    /// The candidate's embedding and its nearest node on the island.
    async fn similarity(
        &self,
        tree: &Tree,
        island: usize,
        block: &str,
        notes: &mut Vec<String>,
    ) -> Result<(Vec<f32>, Option<(usize, f64)>), Halt> {
        let v = match self.embeddings {
            Embeddings::Builtin => novelty::text_embedding(block),
            Embeddings::Backend => match self.search.backend.embed(&[block.to_string()]).await {
                Ok(mut v) if v.len() == 1 => v.swap_remove(0),
                other => {
                    let why = match other.err().map(Halt::of) {
                        Some(Ok(h)) => return Err(h),
                        Some(Err(e)) => e.to_string(),
                        None => "wrong count".to_string(),
                    };
                    notes.push(format!("no embedding ({why}): novelty not checked"));
                    return Ok((vec![], None));
                }
            },
        };
        let nearest = tree
            .on_island(island)
            .filter(|n| !n.embedding.is_empty())
            .map(|n| (n.id, novelty::cosine(&v, &n.embedding)))
            .fold(None, |b: Option<(usize, f64)>, x| match b {
                Some(b) if b.1 >= x.1 => Some(b),
                _ => Some(x),
            });
        Ok((v, nearest))
    }

    async fn propose(&self, tree: &Tree, d: Draw) -> Slot {
        let s = &self.search.settings;
        let parent = &tree.nodes[d.parent];
        let mut n = Node::new(
            d.island,
            Some(d.parent),
            d.mutation,
            parent.generation + 1,
            self.search.backend.model(),
        );
        n.other = d.other;
        n.inspirations = d.inspirations.clone();
        let mut spent = Spent::default();
        let mut notes = Vec::new();
        let mut chosen: Option<(edit::Child, Vec<f32>, Option<f64>)> = None;
        // The last candidate rejected as not novel: kept if a resample gives no program.
        let mut rejected_last = None;
        for attempt in 0..=s.novelty_resamples {
            let child = match self.obtain(tree, &d, attempt, &mut spent, &mut notes).await {
                Ok(Ok(c)) => c,
                Ok(Err(e)) => {
                    chosen = rejected_last.take();
                    if chosen.is_some() {
                        notes.push(
                            "the resample gave no program: the rejected candidate kept".into(),
                        );
                    } else {
                        n.feedback = capped(
                            &format!("band program (score 0): no program came back: {e}"),
                            MAX_FEEDBACK_BYTES,
                        );
                    }
                    break;
                }
                Err(h) => return h.into(),
            };
            let block = edit::evolve_block(&child.program);
            let (v, nearest) = match self.similarity(tree, d.island, &block, &mut notes).await {
                Ok(x) => x,
                Err(h) => return h.into(),
            };
            let sim = nearest.map(|x| x.1);
            let last = attempt == s.novelty_resamples;
            let same = tree.on_island(d.island).find(|m| {
                novelty::normalize(&edit::evolve_block(&m.program)) == novelty::normalize(&block)
            });
            let rejected = if let Some(m) = same {
                notes.push(format!("not novel: the same evolve block as node {}", m.id));
                true
            } else if let Some((id, sim)) = nearest.filter(|x| x.1 > s.novelty_threshold) {
                let q = novelty::judge_prompt(
                    &block,
                    &edit::evolve_block(&tree.nodes[id].program),
                    sim,
                );
                let req = self.request(
                    &d,
                    vec![Message::user(q)],
                    Purpose::Judge,
                    format!("a{attempt}.judge"),
                    0xFFFF + attempt as u64,
                );
                match self.call(&req, &mut spent).await {
                    Ok(text) => match novelty::verdict(&text) {
                        Some(false) => {
                            notes.push(format!(
                                "judged NOT_NOVEL against node {id} (similarity {sim:.3})"
                            ));
                            true
                        }
                        Some(true) => {
                            notes.push(format!(
                                "judged NOVEL against node {id} (similarity {sim:.3})"
                            ));
                            false
                        }
                        None => {
                            notes.push("the novelty judge gave no verdict: kept".into());
                            false
                        }
                    },
                    Err(CallError::Halt(h)) => return h.into(),
                    Err(CallError::Soft(e)) => {
                        notes.push(format!("novelty judge failed ({e}): kept"));
                        false
                    }
                }
            } else {
                false
            };
            if rejected && !last {
                rejected_last = Some((child, v, sim));
                continue;
            }
            if rejected {
                notes.push(format!("kept after {} novelty rejections", attempt + 1));
            }
            chosen = Some((child, v, sim));
            break;
        }
        n.calls = spent.calls;
        n.input_tokens = spent.input_tokens;
        n.output_tokens = spent.output_tokens;
        n.cost_usd = spent.cost_usd;
        n.clock.llm_s = spent.llm_s;
        let Some((child, v, sim)) = chosen else {
            n.notes = capped_notes(notes);
            return Slot::Node(Box::new(n));
        };
        notes.push(child.how.clone());
        n.program = child.program;
        n.embedding = v;
        n.similarity = sim;
        // The same program evaluates the same way: an earlier node's evaluation is reused,
        // and programs proposed twice in one batch are evaluated once (the cache).
        if let Some(m) = tree.nodes.iter().find(|m| m.program == n.program) {
            notes.push(format!(
                "the same program as node {}: its evaluation reused",
                m.id
            ));
            n.repeat_of = Some(m.id);
            copy_evaluation(&mut n, m);
        } else {
            let cell = {
                let mut c = self.cache.lock().unwrap_or_else(|e| e.into_inner());
                c.entry(n.program.clone()).or_default().clone()
            };
            let done = cell
                .get_or_init(|| async {
                    let mut e = Node::new(0, None, Mutation::Diff, 0, String::new());
                    // Inside the cell, so that batch-mates with one program charge it once.
                    let shared = self.search.shared.as_ref();
                    if let Some(m) = shared.and_then(|s| s.get(&n.program)) {
                        copy_evaluation(&mut e, &m);
                        e.clock.eval_s = m.clock.eval_s;
                        e.notes.push(SHARED_NOTE.into());
                        self.charge(m.clock.eval_s);
                        return e;
                    }
                    let Ok(permit) = self.pool.clone().acquire_owned().await else {
                        internal_failure(&mut e, "the evaluation pool is closed");
                        return e;
                    };
                    let ev = self.search.evaluator.clone();
                    let program = n.program.clone();
                    let out = tokio::task::spawn_blocking(move || {
                        let _permit = permit;
                        // Timed on the worker: the evaluation alone, without the wait for
                        // the worker or for the runtime to resume this task.
                        let t1 = Instant::now();
                        let o = ev.evaluate(&program);
                        (o, t1.elapsed().as_secs_f64())
                    })
                    .await;
                    match out {
                        Ok((o, eval_s)) => {
                            fill_evaluation(&mut e, &o);
                            e.clock.eval_s = eval_s;
                            if let Some(s) = &self.search.shared {
                                s.put(&n.program, &e);
                            }
                        }
                        Err(err) => internal_failure(&mut e, &err.to_string()),
                    }
                    e
                })
                .await;
            copy_evaluation(&mut n, done);
            // The evaluation's own time: a batch-mate that waited for a worker, or for the
            // same program's evaluation, is not charged the wait.
            n.clock.eval_s = done.clock.eval_s;
            if done.notes.iter().any(|x| x == SHARED_NOTE) {
                notes.push(format!(
                    "{SHARED_NOTE}: its evaluation reused, its {:.1} s charged",
                    done.clock.eval_s
                ));
            }
        }
        n.notes = capped_notes(notes);
        Slot::Node(Box::new(n))
    }
}

#[cfg(test)]
mod tests;
