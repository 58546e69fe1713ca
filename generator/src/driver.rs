//! Running one search from the command line's options: the backend, the evaluator, the state
//! file and the nodes table under `--out`, the progress line. `search` and `ablate` share it.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use backends::meter::{CostMeter, Metered};
use backends::{Backend, Options, Spec};
use scenes::Task;

use crate::evaluate::{Evaluator, Runner, Stage};
use crate::search::report::{Summary, rows, search_id, summary};
use crate::search::{Budget, Search, SearchError, Settings, State, checkpoint};

/// Why a search could not run, split by whose fault it is.
#[derive(Debug, thiserror::Error)]
pub enum DriverError {
    /// The user's to fix (a flag, a file, a key, a missing replay record): exit 2.
    #[error("{0}")]
    BadInput(String),
    /// Ours: exit 1.
    #[error("{0}")]
    Internal(String),
}

/// Everything a search run reads besides the task.
#[derive(Clone, Debug)]
pub struct SearchOptions {
    /// `--backend`.
    pub backend: String,
    /// Backend options (`--base-url`, `--model`, `--record-backend`, keys, scenes).
    pub backend_options: Options,
    /// Tree-shaping settings (seed included).
    pub settings: Settings,
    /// Budget.
    pub budget: Budget,
    /// Deepest stage.
    pub stage: Stage,
    /// Evaluations at once.
    pub workers: usize,
    /// `--out`.
    pub out: Option<PathBuf>,
    /// `--resume`.
    pub resume: bool,
    /// Draw a progress line on stderr (when it is a terminal).
    pub progress: bool,
    /// How plan programs run.
    pub runner: Runner,
    /// Keep the outcomes of valid programs here (the sweep writes their trajectories).
    pub keep: Option<crate::evaluate::Kept>,
    /// Frame rate of the trajectories, Hz.
    pub fps: f64,
    /// Draw the progress line inside this group (the sweep's) rather than alone.
    pub multi: Option<indicatif::MultiProgress>,
    /// Evaluations shared with the other searches of this task (`ablate`'s variants).
    pub shared: Option<crate::search::SharedEvaluations>,
}

/// Where a search keeps its files under `out`.
pub struct Paths {
    /// The state file (`searches/<id>.json`).
    pub state: PathBuf,
    /// The nodes table (`meta/nodes/<id>.parquet`).
    pub nodes: PathBuf,
}

impl Paths {
    /// The files of search `id` under `out`.
    pub fn new(out: &Path, id: &str) -> Self {
        Paths {
            state: out.join("searches").join(format!("{id}.json")),
            nodes: out.join("meta").join("nodes").join(format!("{id}.parquet")),
        }
    }
}

/// Opens the backend with the search's cost ceiling and wall-time deadline (less what a
/// resumed tree already spent of each).
fn backend(o: &SearchOptions, spent: f64, elapsed_s: f64) -> Result<Arc<dyn Backend>, DriverError> {
    let spec = Spec::parse(&o.backend).map_err(|e| DriverError::BadInput(e.to_string()))?;
    let mut options = o.backend_options.clone();
    // A wall time too long for an `Instant` is no deadline at all.
    options.retry.deadline = o
        .budget
        .wall_s
        .and_then(|w| std::time::Duration::try_from_secs_f64((w - elapsed_s).max(0.0)).ok())
        .and_then(|left| std::time::Instant::now().checked_add(left));
    let inner = backends::open(&spec, &options).map_err(|e| {
        if e.is_bad_input() {
            DriverError::BadInput(e.to_string())
        } else {
            DriverError::Internal(e.to_string())
        }
    })?;
    Ok(match o.budget.cost_usd {
        Some(c) => Arc::new(Metered::new(
            inner,
            vec![CostMeter::new("search", Some((c - spent).max(0.0)))],
        )),
        None => inner,
    })
}

/// Runs (or resumes) the search of `task`; returns its final state and summary.
pub fn run(task: &Task, o: &SearchOptions) -> Result<(State, Summary), DriverError> {
    let id = search_id(&task.id.to_string(), o.settings.seed);
    let paths = o.out.as_ref().map(|d| Paths::new(d, &id));
    // Held to the end: a second run of this search on the same --out would interleave states.
    let _lock = match &o.out {
        Some(d) => Some(
            crate::fsutil::lock(
                &crate::fsutil::lock_path(d, &format!("search-{id}")),
                &format!("search {}", task.id),
            )
            .map_err(DriverError::BadInput)?,
        ),
        None => None,
    };
    let resumed = match (&paths, o.resume) {
        (None, true) => {
            return Err(DriverError::BadInput(
                "--resume needs --out DIR: the search state lives there".into(),
            ));
        }
        (Some(p), true) => {
            if !p.state.exists() {
                return Err(DriverError::BadInput(format!(
                    "--resume: {} does not exist: nothing to resume",
                    p.state.display()
                )));
            }
            Some(checkpoint::load(&p.state).map_err(DriverError::BadInput)?)
        }
        (Some(p), false) if p.state.exists() => {
            return Err(DriverError::BadInput(format!(
                "{} already holds this search; pass --resume to continue it, or another --out",
                p.state.display()
            )));
        }
        _ => None,
    };
    let spent = resumed
        .as_ref()
        .map_or(0.0, |s| s.tree.nodes.iter().map(|n| n.cost_usd).sum());
    let elapsed_s = resumed.as_ref().map_or(0.0, |s| s.elapsed_s);
    let backend = backend(o, spent, elapsed_s)?;
    let origin = checkpoint::Origin::new(&o.backend, o.stage, &task.scene);
    if let (Some(s), Some(p)) = (&resumed, &paths) {
        checkpoint::check_resumable(
            &p.state,
            s,
            &task.id.to_string(),
            &backend.model(),
            &o.settings,
            &origin,
        )
        .map_err(DriverError::BadInput)?;
    }
    let search = Search {
        task: task.id.to_string(),
        system: crate::prompt::render(task),
        settings: o.settings.clone(),
        budget: o.budget,
        workers: o.workers.max(1),
        backend,
        evaluator: Arc::new(evaluator(task, o)),
        shared: o.shared.clone(),
    };
    let traffic = search.backend.clone();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| DriverError::Internal(format!("cannot start the async runtime: {e}")))?;
    let bar = progress_bar(o, task);
    let result = rt.block_on(async {
        let mut state = match resumed {
            Some(s) => s,
            None => search.start().await,
        };
        state.origin.get_or_insert(origin);
        let mut save = |s: &State| match &paths {
            Some(p) => checkpoint::save(&p.state, s),
            None => Ok(()),
        };
        // The roots are saved before the first proposal, so that even an interrupted first
        // batch leaves a state to resume.
        save(&state).map_err(SearchError::Checkpoint)?;
        let show = |t: &crate::search::tree::Tree| {
            // The summary's counts: evaluated children, repeats aside.
            let children = t.evaluated();
            let valid = t.evaluated_nodes().filter(|n| n.valid).count();
            let feasible = t.evaluated_nodes().filter(|n| n.feasible).count();
            let best = t.best().map_or(0.0, |n| n.score);
            bar.set_position(children as u64);
            bar.set_message(format!(
                "valid {valid} · feasible {feasible} · best {best:.3}"
            ));
        };
        show(&state.tree);
        let r = search.run(&mut state, &mut save, &show).await;
        r.map(|_| state)
    });
    bar.finish_and_clear();
    let state = result.map_err(|e| match e {
        SearchError::Backend(b) if b.is_bad_input() => DriverError::BadInput(b.to_string()),
        SearchError::Backend(b) => DriverError::Internal(b.to_string()),
        SearchError::Checkpoint(c) => DriverError::BadInput(c),
        SearchError::Internal(m) => DriverError::Internal(m),
    })?;
    if let Some(p) = &paths {
        datasets::nodes::write(&p.nodes, &rows(&state, &id)).map_err(DriverError::BadInput)?;
    }
    let mut s = summary(&state);
    s.backend = Some(traffic.stats());
    Ok((state, s))
}

/// The evaluator a search of `task` with options `o` uses (the sweep re-evaluates with the
/// same one, so that a re-evaluation gives the same result).
pub fn evaluator(task: &Task, o: &SearchOptions) -> Evaluator {
    let e = Evaluator::new(task.clone(), o.stage, o.runner.clone()).with_fps(o.fps);
    match &o.keep {
        Some(k) => e.keeping(k.clone()),
        None => e,
    }
}

fn progress_bar(o: &SearchOptions, task: &Task) -> ProgressBar {
    if !o.progress {
        return ProgressBar::hidden();
    }
    let bar =
        ProgressBar::with_draw_target(Some(o.budget.nodes as u64), ProgressDrawTarget::stderr());
    let bar = match &o.multi {
        Some(m) => m.add(bar),
        None => bar,
    };
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} nodes · {msg}",
    ) {
        bar.set_style(style);
    }
    bar.set_prefix(task.id.to_string());
    bar
}
