//! `generate`: the overnight sweep (DESIGN.md sections 9 and 11). Every unit — one search of a
//! (task, variation, seed) — runs to its budget; its distinct valid trajectories (distinct
//! contact-mode sequences, the cheapest of each) become episodes; the LeRobot files are rebuilt
//! from all finished units at the end (see `datasets::lerobot`).
//!
//! Several searches run at once (`jobs`), each on its own async runtime for the LLM calls and
//! with `workers` evaluations at once, so that the solver work is bounded by
//! `jobs × workers` threads. A unit's outcome depends only on its task, seed and backend,
//! never on the jobs, the shard or interruptions: the search checkpoints after every batch
//! and a resumed unit grows the same tree, and a valid node whose trajectory was not kept in
//! memory (it was found before the interruption) is optimised again to the same result.

pub mod config;
pub mod units;

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;

use datasets::episodes::EpisodeMeta;
use datasets::lerobot::{self, RobotInfo, SweepInfo, Totals, UnitRecord};
use scenes::{SceneLibrary, Task};

use crate::driver::{self, DriverError, Paths, SearchOptions};
use crate::evaluate::{Outcome, Runner};
use crate::search::report::search_id;
use config::Config;
use units::{Shard, Unit};

/// Everything a sweep run reads.
#[derive(Clone, Debug)]
pub struct SweepOptions {
    /// The parsed configuration.
    pub config: Config,
    /// Its text, as given (the manifest records it).
    pub config_text: String,
    /// The scene library (builtin scenes, `--scenes` and `sweep.scenes`).
    pub library: SceneLibrary,
    /// Backend options (keys from the environment, scenes for the builtin backend).
    pub backend_options: backends::Options,
    /// The dataset directory.
    pub out: PathBuf,
    /// Continue a sweep begun in `out`.
    pub resume: bool,
    /// This run's shard.
    pub shard: Shard,
    /// Draw progress bars on stderr (when it is a terminal).
    pub progress: bool,
    /// How plan programs run.
    pub runner: Runner,
}

/// What one unit gave.
#[derive(Clone, Debug, Serialize)]
pub struct UnitReport {
    /// Index in the sweep.
    pub unit: u64,
    /// Task id.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// Nodes evaluated (roots excluded).
    pub nodes: u64,
    /// Valid nodes.
    pub valid: u64,
    /// Episodes written (distinct valid plans).
    pub episodes: u64,
    /// Wall seconds to the first valid node.
    pub first_valid_s: Option<f64>,
    /// Best TO cost.
    pub best_cost: Option<f64>,
    /// Search wall time, s.
    pub search_s: f64,
    /// Finished by an earlier run (nothing done now).
    pub earlier: bool,
}

/// What a sweep run did.
#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    /// Units of the whole sweep.
    pub units_total: usize,
    /// This shard's units.
    pub units_shard: usize,
    /// This shard's units, finished.
    pub units: Vec<UnitReport>,
    /// The dataset after the run (all shards' finished units).
    pub dataset_units: usize,
    /// Episodes in the dataset.
    pub episodes: usize,
    /// Frames in the dataset.
    pub frames: usize,
    /// Wall time of this run, s.
    pub wall_s: f64,
}

fn bad(m: impl Into<String>) -> DriverError {
    DriverError::BadInput(m.into())
}

fn internal(m: impl Into<String>) -> DriverError {
    DriverError::Internal(m.into())
}

/// The robot sidecar of the built-in G1 at `fps`.
pub fn robot_info(model: &robots::Model, fps: f64) -> RobotInfo {
    let sdk: Vec<String> = robots::g1::SDK_JOINT_ORDER
        .iter()
        .map(|s| s.to_string())
        .collect();
    let ids: Vec<Option<usize>> = sdk.iter().map(|n| model.joint_id(n)).collect();
    let per_joint = |f: &dyn Fn(usize) -> f64| ids.iter().map(|j| j.map_or(f64::NAN, f)).collect();
    let child = ids
        .iter()
        .map(|j| j.map_or_else(String::new, |j| model.body_name[j + 1].clone()))
        .collect();
    RobotInfo {
        model_id: "unitree_g1_29dof_rev_1_0 (motiondisco robots/g1)".into(),
        model_sha256: crate::search::checkpoint::robot_fingerprint(),
        joint_names: sdk,
        body_names: model.body_name.clone(),
        joint_child_body: child,
        joint_lower: per_joint(&|j| model.lower[j]),
        joint_upper: per_joint(&|j| model.upper[j]),
        joint_velocity_limit: per_joint(&|j| model.velocity_limit[j]),
        quaternion_order: "wxyz".into(),
        gravity: [0.0, 0.0, -9.81],
        fps,
    }
}

/// The versions the manifest records.
fn versions() -> BTreeMap<String, String> {
    [
        ("motiondisco", env!("CARGO_PKG_VERSION")),
        ("dataset", lerobot::DATASET_VERSION),
        ("builtin_backend", backends::builtin::MODEL),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect()
}

/// What a sweep's data were computed against besides its configuration: the scenes it uses
/// and the robot (`meta/fingerprint.json`, written by the first run).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
struct Fingerprint {
    /// [`crate::search::checkpoint::robot_fingerprint`].
    robot: String,
    /// Per scene name: the file it was read from and its fingerprint.
    scenes: BTreeMap<String, (String, String)>,
}

impl Fingerprint {
    fn of(lib: &SceneLibrary, names: &[&str]) -> Fingerprint {
        use crate::search::checkpoint::{robot_fingerprint, scene_fingerprint};
        Fingerprint {
            robot: robot_fingerprint(),
            scenes: names
                .iter()
                .filter_map(|n| lib.scene(n))
                .map(|s| (s.name.clone(), (s.source.clone(), scene_fingerprint(s))))
                .collect(),
        }
    }

    /// What changed from `was` to `self`, in words (empty: nothing).
    fn changes(&self, was: &Fingerprint) -> Vec<String> {
        use crate::search::checkpoint::short;
        let mut out = Vec::new();
        for (name, (file, old)) in &was.scenes {
            match self.scenes.get(name) {
                Some((now_file, new)) if new != old => out.push(format!(
                    "scene '{name}' ({now_file}) is not the one the sweep began with (fingerprint {} then, {} now)",
                    short(old),
                    short(new)
                )),
                None => out.push(format!("scene '{name}' (read from {file}) is gone")),
                _ => {}
            }
        }
        if self.robot != was.robot {
            out.push(format!(
                "the robot model is not the one the sweep began with (fingerprint {} then, {} now; another build of motiondisco?)",
                short(&was.robot),
                short(&self.robot)
            ));
        }
        out
    }
}

/// The keys whose values differ between two JSON trees, as dotted paths.
fn changed_keys(was: &serde_json::Value, now: &serde_json::Value, at: &str) -> Vec<String> {
    use serde_json::Value;
    match (was, now) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .flat_map(|k| {
                    let path = if at.is_empty() {
                        k.clone()
                    } else {
                        format!("{at}.{k}")
                    };
                    let null = Value::Null;
                    changed_keys(a.get(k).unwrap_or(&null), b.get(k).unwrap_or(&null), &path)
                })
                .collect()
        }
        _ if was == now => Vec::new(),
        _ => vec![format!("{at} (was {was}, now {now})")],
    }
}

/// Checks `out` against the sweep: the same configuration, scenes and robot as any run before
/// (all shards share `meta/sweep.json` and `meta/fingerprint.json`), and without `--resume`
/// none of this shard's units begun.
fn check_out(o: &SweepOptions, mine: &[Unit], scenes: &[&str]) -> Result<(), DriverError> {
    let saved = o.out.join("meta").join("sweep.json");
    let json = serde_json::to_value(&o.config).map_err(|e| internal(e.to_string()))?;
    if saved.exists() {
        let text = std::fs::read_to_string(&saved)
            .map_err(|e| bad(format!("{}: {e}", saved.display())))?;
        let earlier: Config =
            serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", saved.display())))?;
        if earlier != o.config {
            let was = serde_json::to_value(&earlier).map_err(|e| internal(e.to_string()))?;
            return Err(bad(format!(
                "{} holds a sweep with another configuration ({}; changed: {}); give the same SWEEP.toml or another --out",
                o.out.display(),
                saved.display(),
                changed_keys(&was, &json, "").join(", ")
            )));
        }
    }
    let marks = o.out.join("meta").join("fingerprint.json");
    let now = Fingerprint::of(&o.library, scenes);
    if marks.exists() {
        let text = std::fs::read_to_string(&marks)
            .map_err(|e| bad(format!("{}: {e}", marks.display())))?;
        let was: Fingerprint =
            serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", marks.display())))?;
        let changes = now.changes(&was);
        if !changes.is_empty() {
            return Err(bad(format!(
                "{} holds a sweep computed against other inputs ({}): {}; restore them, or write to another --out",
                o.out.display(),
                marks.display(),
                changes.join("; ")
            )));
        }
    }
    if !o.resume
        && let Some(u) = mine.iter().find(|u| {
            lerobot::unit_done(&o.out, u.index)
                || Paths::new(&o.out, &search_id(&u.task.to_string(), u.seed))
                    .state
                    .exists()
        })
    {
        return Err(bad(format!(
            "{} already holds unit {} ({} seed {}) of this sweep; pass --resume to continue it",
            o.out.display(),
            u.index,
            u.task,
            u.seed
        )));
    }
    let text = serde_json::to_string_pretty(&json).map_err(|e| internal(e.to_string()))?;
    datasets::io::write_atomic(&saved, text.as_bytes()).map_err(bad)?;
    if !marks.exists() {
        let text = serde_json::to_string_pretty(&now).map_err(|e| internal(e.to_string()))?;
        datasets::io::write_atomic(&marks, text.as_bytes()).map_err(bad)?;
    }
    Ok(())
}

/// Runs this shard's units of the sweep, then rebuilds the dataset's LeRobot files.
pub fn run(o: &SweepOptions) -> Result<SweepReport, DriverError> {
    let t0 = Instant::now();
    let all = units::units(&o.config, &o.library).map_err(bad)?;
    // At most MAX_UNITS, checked as they were enumerated.
    let mine: Vec<Unit> = all.of_shard(o.shard).collect();
    // Shards of one sweep share the directory, each under its own lock (and each search
    // under its own, so that two shardings of one sweep cannot run a unit twice at once).
    let name = format!("generate-{}-of-{}", o.shard.index, o.shard.count);
    let _lock = crate::fsutil::lock(
        &crate::fsutil::lock_path(&o.out, &name),
        &format!("generate --shard {}/{}", o.shard.index, o.shard.count),
    )
    .map_err(bad)?;
    check_out(o, &mine, &all.scenes())?;
    // Fail on a bad backend before any search starts.
    backends::Spec::parse(&o.config.search.backend)
        .map_err(|e| bad(format!("search.backend: {e}")))?;
    let jobs = o
        .config
        .sweep
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .min(mine.len().max(1));
    let multi = MultiProgress::with_draw_target(if o.progress {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    });
    let sweep_bar = multi.add(ProgressBar::new(mine.len() as u64));
    if let Ok(style) =
        ProgressStyle::with_template("sweep [{elapsed_precise}] {bar:30} {pos}/{len} units · {msg}")
    {
        sweep_bar.set_style(style);
    }
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<UnitReport>> = Mutex::new(Vec::new());
    let failure: Mutex<Option<DriverError>> = Mutex::new(None);
    let episodes = AtomicUsize::new(0);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                loop {
                    if failure.lock().unwrap_or_else(|e| e.into_inner()).is_some() {
                        return;
                    }
                    let k = next.fetch_add(1, Ordering::SeqCst);
                    let Some(u) = mine.get(k) else { return };
                    match run_unit(o, u, &multi) {
                        Ok(r) => {
                            episodes.fetch_add(r.episodes as usize, Ordering::SeqCst);
                            sweep_bar.inc(1);
                            sweep_bar.set_message(format!(
                                "{} episodes",
                                episodes.load(Ordering::SeqCst)
                            ));
                            results.lock().unwrap_or_else(|e| e.into_inner()).push(r);
                        }
                        Err(e) => {
                            *failure.lock().unwrap_or_else(|e| e.into_inner()) = Some(e);
                            return;
                        }
                    }
                }
            });
        }
    });
    sweep_bar.finish_and_clear();
    // What finished is kept and indexed even when a unit failed.
    let info = SweepInfo {
        config: o.config_text.clone(),
        units_total: all.len() as usize,
        versions: versions(),
    };
    let totals: Totals = lerobot::finalize(&o.out, &info).map_err(internal)?;
    if let Some(e) = failure.into_inner().unwrap_or_else(|e| e.into_inner()) {
        return Err(e);
    }
    let mut units = results.into_inner().unwrap_or_else(|e| e.into_inner());
    units.sort_by_key(|r| r.unit);
    Ok(SweepReport {
        units_total: all.len() as usize,
        units_shard: mine.len(),
        units,
        dataset_units: totals.units,
        episodes: totals.episodes,
        frames: totals.frames,
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// The unit's earlier record, as a report.
fn earlier(dir: &Path, u: &Unit) -> Result<Option<UnitReport>, DriverError> {
    if !lerobot::unit_done(dir, u.index) {
        return Ok(None);
    }
    let path = lerobot::unit_dir(dir, u.index).join("unit.json");
    let text =
        std::fs::read_to_string(&path).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    let r: UnitRecord =
        serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    if r.task_id != u.task.to_string() || r.seed != u.seed {
        return Err(bad(format!(
            "{}: unit {} is {} seed {} there, {} seed {} in this sweep",
            path.display(),
            u.index,
            r.task_id,
            r.seed,
            u.task,
            u.seed
        )));
    }
    Ok(Some(UnitReport {
        unit: u.index,
        task: r.task_id,
        seed: r.seed,
        nodes: r.nodes,
        valid: r.valid_nodes,
        episodes: r.episodes.len() as u64,
        first_valid_s: None,
        best_cost: r
            .episodes
            .iter()
            .map(|e| e.cost)
            .min_by(|a, b| a.total_cmp(b)),
        search_s: r.search_s,
        earlier: true,
    }))
}

fn search_options(o: &SweepOptions, u: &Unit, multi: &MultiProgress) -> SearchOptions {
    let c = &o.config;
    let state = Paths::new(&o.out, &search_id(&u.task.to_string(), u.seed)).state;
    SearchOptions {
        backend: c.search.backend.clone(),
        backend_options: o.backend_options.clone(),
        settings: c.settings(u.seed),
        budget: c.budget(),
        stage: c.search.stage,
        workers: c.search.workers,
        out: Some(o.out.clone()),
        resume: state.exists(),
        progress: o.progress,
        runner: o.runner.clone(),
        keep: Some(Arc::new(Mutex::new(HashMap::new()))),
        fps: c.output.fps,
        multi: Some(multi.clone()),
        shared: None,
    }
}

/// Runs (or resumes, or skips when finished) one unit and writes its episodes.
fn run_unit(o: &SweepOptions, u: &Unit, multi: &MultiProgress) -> Result<UnitReport, DriverError> {
    if let Some(r) = earlier(&o.out, u)? {
        return Ok(r);
    }
    let task = o.library.task(&u.task).map_err(|e| bad(e.to_string()))?;
    let so = search_options(o, u, multi);
    let t0 = Instant::now();
    let (state, summary) = driver::run(&task, &so)?;
    let search_s = t0.elapsed().as_secs_f64();
    let kept = so.keep.clone().unwrap_or_default();
    let reevaluate = driver::evaluator(
        &task,
        &SearchOptions {
            keep: None,
            ..so.clone()
        },
    );
    // Distinct valid plans: the cheapest node of each contact-mode sequence (the lowest id
    // among equals), in node order.
    let mut best: BTreeMap<String, (usize, Outcome)> = BTreeMap::new();
    // Every valid node of each contact-mode sequence: the episode's provenance.
    let mut sources: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    // What the search found: children, each program once (a root is the scene's start, and
    // a repeat its earlier node's program).
    for n in state.tree.evaluated_nodes().filter(|n| n.valid) {
        let held = kept
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(&n.program)
            .cloned();
        let out = match held {
            Some(x) => x,
            None => reevaluate.evaluate(&n.program),
        };
        let (Some(plan), Some(to)) = (&out.eval.plan, &out.to) else {
            return Err(internal(format!(
                "{} node {}: valid in the tree, but its re-evaluation stopped at band {:?}",
                u.task, n.id, out.eval.band
            )));
        };
        if !to.converged {
            return Err(internal(format!(
                "{} node {}: valid in the tree, but its trajectory optimisation did not converge again",
                u.task, n.id
            )));
        }
        let key = serde_json::to_string(&plan.modes).map_err(|e| internal(e.to_string()))?;
        sources.entry(key.clone()).or_default().push(n.id);
        let better = best
            .get(&key)
            .is_none_or(|(_, b)| b.to.as_ref().is_some_and(|b| to.cost < b.cost));
        if better {
            best.insert(key, (n.id, out));
        }
    }
    let mut chosen: Vec<(usize, Outcome, Vec<usize>)> = best
        .into_iter()
        .map(|(k, (id, out))| (id, out, sources.remove(&k).unwrap_or_default()))
        .collect();
    chosen.sort_by_key(|(id, _, _)| *id);
    // The evaluator's model, which the kinematic stages load; a rules-only sweep has none.
    let loaded;
    let model = match reevaluate.model() {
        Some(m) => m,
        None => {
            loaded = robots::g1::model();
            &loaded
        }
    };
    let robot = robot_info(model, o.config.output.fps);
    let id = search_id(&u.task.to_string(), u.seed);
    let mut metas = Vec::new();
    let mut trajectories = Vec::new();
    for (node_id, out, from) in &chosen {
        let n = &state.tree.nodes[*node_id];
        let (Some(plan), Some(to)) = (&out.eval.plan, &out.to) else {
            continue;
        };
        let mut meta = episode_meta(&task, u, &id, n, plan, to, out, &o.config.search.backend)?;
        meta.sources = from.iter().map(|f| format!("{id}:{f}")).collect();
        metas.push(meta);
        trajectories.push(&to.trajectory);
    }
    let valid = summary.valid;
    let record = UnitRecord {
        unit: u.index,
        task_id: u.task.to_string(),
        seed: u.seed,
        search_id: id,
        robot,
        episodes: metas,
        lengths: Vec::new(),
        search_s,
        nodes: summary.nodes as u64,
        valid_nodes: valid as u64,
    };
    let episodes = record.episodes.len() as u64;
    lerobot::write_unit(&o.out, record, &trajectories).map_err(internal)?;
    Ok(UnitReport {
        unit: u.index,
        task: u.task.to_string(),
        seed: u.seed,
        nodes: summary.nodes as u64,
        valid: valid as u64,
        episodes,
        first_valid_s: summary.first_valid_s,
        best_cost: summary.best_cost,
        search_s,
        earlier: false,
    })
}

#[allow(clippy::too_many_arguments)]
fn episode_meta(
    task: &Task,
    u: &Unit,
    search: &str,
    n: &crate::search::tree::Node,
    plan: &scenes::ContactPlan,
    to: &solver::to::Report,
    out: &Outcome,
    backend: &str,
) -> Result<EpisodeMeta, DriverError> {
    Ok(EpisodeMeta {
        task_id: u.task.to_string(),
        scene: u.task.scene.clone(),
        variation: u.task.variation.clone(),
        goal: u.task.goal.clone(),
        task: task.goal().text.clone(),
        seed: u.seed,
        program: n.program.clone(),
        contact_plan: plan.to_json().to_string(),
        modes: plan.len() as u64,
        score: n.score,
        cost: to.cost,
        residual: to.residual,
        jerk: to.jerk,
        to_iterations: to.iterations as u64,
        max_violation: to.max_violation,
        durations: to.durations.clone(),
        objects: to.trajectory.object_names.clone(),
        search_id: search.to_string(),
        node_id: n.id as u64,
        generation: u64::from(n.generation),
        backend: backend.to_string(),
        model: n.model.clone(),
        solver_version: solver::VERSION.to_string(),
        dataset_version: lerobot::DATASET_VERSION.to_string(),
        found_s: n.clock.created_s,
        to_s: out.timing.to.map_or(0.0, |d| d.as_secs_f64()),
        unit: u.index,
        trajectory_hash: String::new(), // set when the dataset is assembled
        sources: Vec::new(),
    })
}

/// The final table per task: units, nodes, valid %, episodes, first-valid time, best cost.
pub fn table(r: &SweepReport) -> String {
    let mut by: BTreeMap<&str, Vec<&UnitReport>> = BTreeMap::new();
    for u in &r.units {
        by.entry(u.task.as_str()).or_default().push(u);
    }
    let mut s = format!(
        "{:<52} {:>5} {:>6} {:>7} {:>8} {:>14} {:>10}\n",
        "task", "units", "nodes", "valid%", "episodes", "first valid s", "best cost"
    );
    for (task, us) in by {
        let nodes: u64 = us.iter().map(|u| u.nodes).sum();
        let valid: u64 = us.iter().map(|u| u.valid).sum();
        let eps: u64 = us.iter().map(|u| u.episodes).sum();
        let first = us
            .iter()
            .filter_map(|u| u.first_valid_s)
            .min_by(|a, b| a.total_cmp(b));
        let cost = us
            .iter()
            .filter_map(|u| u.best_cost)
            .min_by(|a, b| a.total_cmp(b));
        let pct = if nodes > 0 {
            100.0 * valid as f64 / nodes as f64
        } else {
            0.0
        };
        s.push_str(&format!(
            "{task:<52} {:>5} {nodes:>6} {pct:>7.1} {eps:>8} {:>14} {:>10}\n",
            us.len(),
            first.map_or("-".into(), |f| format!("{f:.1}")),
            cost.map_or("-".into(), |c| format!("{c:.3e}")),
        ));
    }
    s.push_str(&format!(
        "dataset: {} of {} units finished, {} episodes, {} frames; this run {:.1} s\n",
        r.dataset_units, r.units_total, r.episodes, r.frames, r.wall_s
    ));
    s
}
