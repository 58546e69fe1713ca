//! The sequential kinematic feasibility check (DESIGN.md section 5; paper sections 3.1, 3.2.4):
//! one multiple-shooting problem over the whole expanded plan, and on failure the longest
//! feasible prefix by bisection with the first failing mode and its cause.

pub mod guess;
pub mod plan;
pub mod problem;
pub mod sequential;
pub mod solve;

use std::time::Instant;

use robots::Model;
use scenes::scene::ChannelKind;
use scenes::{ContactPlan, Mode, Scene};

pub use problem::{Weights, What};
pub use solve::{Settings, Status};

use plan::KnotKind;
use problem::{Problem, Row, State};

/// Why the plan fails, for the search's feedback and `check --json`.
#[derive(Clone, Debug, PartialEq)]
pub struct Cause {
    /// The channel concerned (`right_ee`, `white_box`), if any.
    pub channel: Option<String>,
    /// The feature concerned (`table_tall top (env_id 8)`), if any.
    pub feature: Option<String>,
    /// `reach`, `orientation`, `inside`, `heading`, `rest`, `collision`, `start`.
    pub constraint: String,
    /// For collisions: the two bodies.
    pub bodies: Option<(String, String)>,
    /// Size of the violation (m, or the sine of the angle for orientations).
    pub amount: f64,
    /// Joints at a limit at the failing knot.
    pub at_limits: Vec<String>,
    /// One sentence.
    pub text: String,
}

/// The output at one knot, for the TO's warm start.
#[derive(Clone, Debug)]
pub struct KnotOut {
    /// Mode index.
    pub mode: usize,
    /// Whether the knot is the switch into `mode`.
    pub switch: bool,
    /// Robot configuration (the model's `q`).
    pub q: Vec<f64>,
    /// Pose (x, y, z, yaw) of each movable object, by name.
    pub objects: Vec<(String, [f64; 4])>,
}

/// The verdict of the check.
#[derive(Clone, Debug)]
pub struct Report {
    /// The whole plan is kinematically feasible.
    pub feasible: bool,
    /// Number of modes of the plan.
    pub modes: usize,
    /// Longest feasible prefix K̂ (modes 0..K̂-1 feasible); `modes` when feasible.
    pub prefix: usize,
    /// The first failing mode (= `prefix`), when infeasible.
    pub failed_mode: Option<usize>,
    /// Whether the failure is the transition into `failed_mode` rather than the mode itself.
    pub failed_transition: bool,
    /// The cause, when infeasible.
    pub cause: Option<Cause>,
    /// Feedback in the paper's phrasing.
    pub feedback: String,
    /// Knots of the last feasible solve (the whole plan when feasible, else the prefix).
    pub knots: Vec<KnotOut>,
    /// Phase variables of that solve, in the layout's phase order (the TO's warm start).
    pub phases: Vec<Vec<f64>>,
    /// QP solves over all solves.
    pub iterations: usize,
    /// KKT factorisations over all solves' QPs ([`crate::sqp::Info::factorisations`]).
    pub factorisations: usize,
    /// Number of prefix solves (1 when the whole plan is feasible).
    pub solves: usize,
    /// Wall time, s.
    pub solve_time: f64,
}

#[derive(Clone)]
struct Attempt {
    status: Status,
    state: State,
    rows: Vec<Row>,
    layout: plan::Layout,
    iterations: usize,
    factorisations: usize,
}

fn attempt(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    n: usize,
    (settings, weights): (&Settings, &Weights),
    warm: Option<&State>,
) -> Attempt {
    let layout = plan::layout(&plan.modes[..n]);
    let mut problem = Problem::new(scene, model, layout.clone(), weights.clone());
    problem.soft_mode = n.checked_sub(1);
    let state = match warm {
        // A solution of a shorter prefix, continued by the guess (see `guess::extend`).
        Some(w) => guess::extend(&problem, w, plan),
        None => guess::warm_start(&problem, plan),
    };
    let out = solve::solve(&problem, state, settings);
    if tracing() {
        trace_knots(&problem, &out.state, out.status, &out.rows);
    }
    Attempt {
        status: out.status,
        state: out.state,
        rows: out.rows,
        layout,
        iterations: out.info.iterations,
        factorisations: out.info.factorisations,
    }
}

/// Test support: fixture plans on their tasks.
#[cfg(test)]
pub(crate) mod fixtures {
    use super::*;

    /// Runs `f` on the whole-plan problem of fixture `file` (tests/fixtures/plans) on `task`
    /// (default weights) and the plan.
    pub fn on_problem(task: &str, file: &str, f: impl FnOnce(&Problem, &ContactPlan)) {
        let lib = scenes::SceneLibrary::builtin().expect("scenes");
        let task = lib
            .task(&scenes::TaskId::parse(task).expect("id"))
            .expect("task");
        let path = format!(
            "{}/../tests/fixtures/plans/{file}",
            env!("CARGO_MANIFEST_DIR")
        );
        let src = std::fs::read_to_string(path).expect("fixture");
        let limits = scenes::program::Limits::default();
        let (plan, _) = scenes::program::evaluate(&task.scene, &src, &limits).expect("runs");
        let model = robots::g1::model();
        let p = Problem::new(
            &task.scene,
            &model,
            plan::layout(&plan.modes),
            Weights::default(),
        );
        f(&p, &plan);
    }
}

/// True when MOTIONDISCO_IK_TRACE is set: the solver then reports on stderr (for tuning).
pub(crate) fn tracing() -> bool {
    std::env::var_os("MOTIONDISCO_IK_TRACE").is_some()
}

/// With MOTIONDISCO_IK_TRACE set: where each knot of a finished solve puts the pelvis, the
/// contact frames and the movable objects (stderr, for tuning plans and guesses).
fn trace_knots(p: &Problem, state: &State, status: Status, rows: &[Row]) {
    let mut data = robots::Data::new(p.model);
    eprintln!("ik solve of {} knots: {status:?}", p.vars.knots);
    let mut worst: Vec<&Row> = rows.iter().filter(|r| r.violation() > 1e-4).collect();
    worst.sort_by(|a, b| b.violation().total_cmp(&a.violation()));
    for r in worst.iter().take(8) {
        eprintln!("  violated by {:.4}: {:?}", r.violation(), r.label);
    }
    // What holds the worst row back: the inequalities binding at its knot.
    if let Some(w) = worst.first() {
        for r in rows
            .iter()
            .filter(|r| r.label.knot == w.label.knot && !r.eq && r.value.abs() < 1e-3)
        {
            eprintln!(
                "  binding at knot {} ({:+.4}): {:?}",
                w.label.knot, r.value, r.label
            );
        }
    }
    for (k, q) in state.q.iter().enumerate() {
        robots::forward_kinematics(p.model, &mut data, q);
        let mut line = format!(
            "  knot {k:2} mode {:2} pelvis ({:+.2} {:+.2} {:.2})",
            p.layout.knots[k].mode, q[0], q[1], q[2]
        );
        for c in &p.model.contacts {
            let t = c.world_pose(&data.body_pose[c.body]).trans;
            line.push_str(&format!(" {} ({:+.2} {:+.2} {:.2})", c.name, t.x, t.y, t.z));
        }
        for (s, &o) in p.movables.iter().enumerate() {
            let x = state.obj[k][s];
            line.push_str(&format!(
                " {} ({:+.2} {:+.2} {:.2})",
                p.scene.objects[o].name, x[0], x[1], x[2]
            ));
        }
        eprintln!("{line}");
    }
}

/// The whole `plan` solved with the quasi-static balance rows (the CoM `margin` m inside
/// the support region of every knot's contacts), `None` when that is infeasible. The
/// check's verdict leaves balance to the TO (DESIGN.md section 5); this is a start for it.
pub fn balanced(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    settings: &Settings,
    margin: f64,
) -> Option<Report> {
    let weights = Weights {
        balance: Some(margin),
        ..Weights::default()
    };
    Some(check_with(scene, model, plan, settings, &weights)).filter(|r| r.feasible)
}

/// Checks `plan` (whose mode 0 is the scene's initial mode) for kinematic feasibility.
pub fn check(scene: &Scene, model: &Model, plan: &ContactPlan, settings: &Settings) -> Report {
    check_with(scene, model, plan, settings, &Weights::default())
}

/// Checks modes `0..=upto` of `plan` only (`check --upto K`): the later modes still guide the
/// guess (where a trailing walk heads) but are not solved. An `upto` past the last mode checks
/// the whole plan. Its verdict on a prefix is the whole check's: when [`check`] fails at mode
/// k, `check_upto(k - 1)` is feasible and `check_upto(k)` is not (see [`verdict`]).
pub fn check_upto(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    upto: usize,
    settings: &Settings,
) -> Report {
    let n = upto.saturating_add(1).min(plan.modes.len());
    let mut r = verdict(scene, model, plan, n, (settings, &Weights::default()));
    if r.feasible && n < plan.modes.len() {
        r.feedback = format!(
            "Modes 0..{} (of {}) are kinematically feasible; the later modes were not checked.",
            n - 1,
            plan.modes.len()
        );
    }
    r
}

/// [`check`] with other weights and margins than the defaults. The balanced check (with
/// [`Weights::balance`]), the TO's start, keeps the whole-plan solve without the sequential
/// pass: the TO's figures were measured from its knots.
pub fn check_with(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    settings: &Settings,
    weights: &Weights,
) -> Report {
    match weights.balance {
        None => verdict(scene, model, plan, plan.modes.len(), (settings, weights)),
        Some(_) => check_by(scene, model, plan, (settings, weights), false),
    }
}

/// The check as it was before the prefix verdict ([`verdict`]): the sequential pass over the
/// whole plan, else bisection over prefixes warm-started from the feasible ones. Kept for the
/// bench's old-against-new figures; its failing mode may be one whose prefix a fresh check
/// finds feasible.
pub fn check_by_bisection(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    settings: &Settings,
) -> Report {
    check_by(scene, model, plan, (settings, &Weights::default()), true)
}

/// [`check`] by the whole-plan solve alone, without the sequential pass first: the knots
/// the TO starts from when the balanced check's do not serve ([`crate::to::Start`]).
pub fn check_whole_plan(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    settings: &Settings,
) -> Report {
    check_by(scene, model, plan, (settings, &Weights::default()), false)
}

/// The check, by the sequential pass first when `pass`, else by the whole-plan solve alone.
fn check_by(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    settings: (&Settings, &Weights),
    pass: bool,
) -> Report {
    let t0 = Instant::now();
    let k = plan.modes.len();
    let mut solves = Solves::default();
    let found = search(scene, model, plan, k, settings, pass, &mut solves);
    let work = solves.work;
    match found {
        Searched::Feasible(a) => feasible_report(scene, &a, k, work, t0),
        Searched::Infeasible {
            lo,
            hi,
            failing,
            best,
            ..
        } => infeasible_report(
            (scene, model, plan),
            (k, lo, hi),
            &failing,
            best.as_ref(),
            work,
            t0,
        ),
    }
}

/// What [`search`] found on a prefix.
enum Searched {
    /// A feasible solve of the prefix.
    Feasible(Attempt),
    /// Modes `0..lo` feasible (solved by `best`), `0..hi` = `0..lo + 1` not (the `failing`
    /// solve); `whole` is the solve of the whole prefix from the guess.
    Infeasible {
        lo: usize,
        hi: usize,
        failing: Attempt,
        best: Option<Attempt>,
        whole: Attempt,
    },
}

/// The first `k` modes of `plan`, by the sequential pass first when `pass`, else by the
/// whole-prefix solve alone; when that fails, bisection over shorter prefixes, each probe
/// warm-started from the longest feasible one and from the guess. Its work is added to `work`.
fn search(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    k: usize,
    settings: (&Settings, &Weights),
    pass: bool,
    solves: &mut Solves,
) -> Searched {
    let found = pass
        .then(|| sequential_attempt(scene, model, plan, k, settings, &mut solves.work))
        .flatten();
    let mut attempt =
        |n: usize, warm: Option<&State>| solves.attempt((scene, model, plan), n, settings, warm);
    let full = match found {
        Some(a) => a,
        None => attempt(k, None),
    };
    if full.status == Status::Feasible {
        return Searched::Feasible(full);
    }
    // Bisection over prefix lengths: lo feasible (0 = none known), hi infeasible. The failed
    // solve's iterate is a poor start for a probe (it traded contacts away to reduce
    // violation), so probes start from the guess or from the feasible shorter prefix.
    let (mut lo, mut hi) = (0usize, k);
    let mut best_feasible: Option<Attempt> = None;
    let whole = full.clone();
    let mut failing = full;
    // The feasible prefix the failing probe was warm-started from, if any.
    let mut failing_from: Option<usize> = None;
    loop {
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            let warm = best_feasible.as_ref().map(|b| &b.state);
            let mut a = attempt(mid, warm);
            // A shorter prefix's solution knows nothing of the modes after it (a walk that
            // stayed put because nothing ahead called for going anywhere), so a probe that
            // fails from it gets the guess, which looks at the whole plan, too.
            if a.status != Status::Feasible && warm.is_some() {
                let cold = attempt(mid, None);
                if cold.status == Status::Feasible {
                    a = cold;
                }
            }
            if a.status == Status::Feasible {
                lo = mid;
                best_feasible = Some(a);
            } else {
                failing_from = warm.is_some().then_some(lo);
                hi = mid;
                failing = a;
            }
        }
        // The first infeasible prefix, once more from the feasible one just before it: a local
        // solver can miss a solution from a cold start that continuation finds.
        let Some(b) = best_feasible.as_ref().filter(|_| lo > 0) else {
            break;
        };
        // Already tried from exactly this prefix during the bisection.
        if failing_from == Some(lo) {
            break;
        }
        let a = attempt(hi, Some(&b.state));
        if a.status != Status::Feasible {
            failing = a;
            break;
        }
        failing_from = None;
        if hi == k {
            return Searched::Feasible(a);
        }
        lo = hi;
        best_feasible = Some(a);
        hi = k;
    }
    Searched::Infeasible {
        lo,
        hi,
        failing,
        best: best_feasible,
        whole,
    }
}

/// The report of a feasible solve `a` of the first `k` modes.
fn feasible_report(scene: &Scene, a: &Attempt, k: usize, work: Work, t0: Instant) -> Report {
    Report {
        feasible: true,
        modes: k,
        prefix: k,
        failed_mode: None,
        failed_transition: false,
        cause: None,
        feedback: format!("The full contact sequence is kinematically feasible ({k} modes)."),
        knots: knots_out(scene, a),
        phases: a.state.phase.clone(),
        iterations: work.iterations,
        factorisations: work.factorisations,
        solves: work.solves,
        solve_time: t0.elapsed().as_secs_f64(),
    }
}

/// The report of a check of `k` modes whose first `lo` modes are feasible (solved by `best`)
/// and whose first `hi` = `lo + 1` are not (the `failing` solve): mode `lo` fails.
fn infeasible_report(
    (scene, model, plan): (&Scene, &Model, &ContactPlan),
    (k, lo, hi): (usize, usize, usize),
    failing: &Attempt,
    best: Option<&Attempt>,
    work: Work,
    t0: Instant,
) -> Report {
    let failed = hi - 1;
    let (cause, transition) = cause_of(scene, model, &plan.modes, failing, failed);
    let mut feedback =
        format!("IK infeasible at mode {failed} (of {k}); mode 0 is the scene's initial state.");
    let at = if transition {
        format!(
            " The transition from mode {} to mode {failed} fails: ",
            failed.saturating_sub(1)
        )
    } else {
        format!(" Mode {failed} fails: ")
    };
    feedback.push_str(&at);
    feedback.push_str(&cause.text);
    Report {
        feasible: false,
        modes: k,
        prefix: lo,
        failed_mode: Some(failed),
        failed_transition: transition,
        cause: Some(cause),
        feedback,
        knots: best.map(|a| knots_out(scene, a)).unwrap_or_default(),
        phases: best.map(|a| a.state.phase.clone()).unwrap_or_default(),
        iterations: work.iterations,
        factorisations: work.factorisations,
        solves: work.solves,
        solve_time: t0.elapsed().as_secs_f64(),
    }
}

/// The verdict on the first `n` modes of `plan`. A prefix is feasible when [`search`] finds
/// it so, searched on its own from scratch: that verdict depends on the prefix's length only,
/// never on what was solved before, so the failing mode k reported has modes `0..k` infeasible
/// and `0..k-1` feasible by the very search [`check_upto`] runs on them (the check of a prefix
/// agrees with the whole check). The whole search's own failing mode is not that: its probes
/// start from the feasible prefixes it happened to find, and a probe that misses from there
/// puts the failure early. The prefixes probed here start where the last failing search
/// stopped (its failing mode, then the mode before), then bisect.
fn verdict(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    n: usize,
    settings: (&Settings, &Weights),
) -> Report {
    let t0 = Instant::now();
    // One set of solves for all the prefix searches: they repeat some of each other's.
    let mut solves = Solves::default();
    let (mut hint, mut failing) = match search(scene, model, plan, n, settings, true, &mut solves) {
        Searched::Feasible(a) => return feasible_report(scene, &a, n, solves.work, t0),
        Searched::Infeasible {
            hi, failing, whole, ..
        } => (hi - 1, (hi, failing, whole)),
    };
    // lo modes feasible (0: none), hi modes infeasible.
    let (mut lo, mut hi) = (0usize, n);
    let mut best: Option<Attempt> = None;
    while hi - lo > 1 {
        let within = |m: usize| lo < m && m < hi;
        let mid = if within(hint + 1) {
            hint + 1
        } else if within(hint) {
            hint
        } else {
            (lo + hi) / 2
        };
        match search(scene, model, plan, mid, settings, true, &mut solves) {
            Searched::Feasible(a) => {
                lo = mid;
                best = Some(a);
            }
            Searched::Infeasible {
                hi: h,
                failing: f,
                whole,
                ..
            } => {
                hi = mid;
                hint = h - 1;
                failing = (h, f, whole);
            }
        }
    }
    // The cause is read from the search of the first hi modes: from its failing solve when
    // that was of all hi modes (failing at mode hi - 1) and from its solve of them all, the
    // first that leaves a contact the failing mode makes violated (the change the plan asked
    // for), else the first.
    let (h, f, whole) = failing;
    let mut from: Vec<Attempt> = if h == hi { vec![f, whole] } else { vec![whole] };
    let pick = from
        .iter()
        .position(|a| a.rows.iter().any(|r| violated_made(a, r, hi - 1)))
        .unwrap_or(0);
    let cause_from = from.swap_remove(pick);
    infeasible_report(
        (scene, model, plan),
        (n, lo, hi),
        &cause_from,
        best.as_ref(),
        solves.work,
        t0,
    )
}

/// The first `k` modes of `plan` by the sequential pass ([`sequential::pass`]) from the
/// guess, when the pass meets every knot; its work is added to `work` either way.
fn sequential_attempt(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    k: usize,
    (settings, weights): (&Settings, &Weights),
    work: &mut Work,
) -> Option<Attempt> {
    let layout = plan::layout(&plan.modes[..k]);
    let problem = Problem::new(scene, model, layout.clone(), weights.clone());
    let start = guess::warm_start_with(&problem, plan, true);
    let pass = sequential::pass(&problem, plan, start, settings);
    work.iterations += pass.iterations;
    work.factorisations += pass.factorisations;
    work.solves += 1;
    if tracing() {
        eprintln!(
            "sequential pass: {} windows, {} QPs, failed at knot {:?}",
            pass.windows, pass.iterations, pass.failed
        );
    }
    if pass.failed.is_some() {
        return None;
    }
    // The pass met each knot's rows as it went; the whole problem's rows at its end decide.
    let (rows, _) = problem.linearize(&pass.state);
    let met = rows.iter().all(|r| r.violation() <= settings.tol);
    if tracing() {
        for r in rows.iter().filter(|r| r.violation() > settings.tol) {
            eprintln!(
                "  after the pass, violated by {:.4}: {:?}",
                r.violation(),
                r.label
            );
        }
    }
    met.then_some(Attempt {
        status: Status::Feasible,
        state: pass.state,
        rows,
        layout,
        iterations: 0,
        factorisations: 0,
    })
}

/// What the check's solves cost, summed.
#[derive(Clone, Copy, Default)]
struct Work {
    iterations: usize,
    factorisations: usize,
    solves: usize,
}

impl Work {
    fn add(&mut self, a: &Attempt) {
        self.iterations += a.iterations;
        self.factorisations += a.factorisations;
        self.solves += 1;
    }
}

/// The solves of one check: what they cost, and each whole-prefix solve by its prefix length
/// and warm start. The prefix searches of [`verdict`] repeat some of each other's solves (the
/// probes from the plain guess above all); a solve is a deterministic function of those, so
/// the repeat is read back instead of solved again, with the same verdict.
#[derive(Default)]
struct Solves {
    work: Work,
    /// (prefix length, the warm start's bits, the solve).
    done: Vec<(usize, Option<Vec<u64>>, Attempt)>,
}

impl Solves {
    /// [`attempt`] on the first `n` modes from `warm`, solved once.
    fn attempt(
        &mut self,
        (scene, model, plan): (&Scene, &Model, &ContactPlan),
        n: usize,
        settings: (&Settings, &Weights),
        warm: Option<&State>,
    ) -> Attempt {
        // The shapes first, so that two starts cannot share their numbers split otherwise.
        let bits = warm.map(|w| {
            let shapes = [w.q.len(), w.phase.len(), w.obj.len()].map(|l| l as u64);
            let values = w.q.iter().chain(&w.phase).flatten();
            let values = values.chain(w.obj.iter().flatten().flatten());
            shapes
                .into_iter()
                .chain(values.map(|x| x.to_bits()))
                .collect::<Vec<u64>>()
        });
        if let Some((_, _, a)) = self.done.iter().find(|(m, b, _)| *m == n && *b == bits) {
            return a.clone();
        }
        let a = attempt(scene, model, plan, n, settings, warm);
        self.work.add(&a);
        self.done.push((n, bits, a.clone()));
        a
    }
}

fn knots_out(scene: &Scene, a: &Attempt) -> Vec<KnotOut> {
    let movables: Vec<usize> = (0..scene.objects.len())
        .filter(|&o| scene.objects[o].is_movable())
        .collect();
    a.layout
        .knots
        .iter()
        .enumerate()
        .map(|(i, kn)| KnotOut {
            mode: kn.mode,
            switch: kn.kind == KnotKind::Switch,
            q: a.state.q[i].clone(),
            objects: movables
                .iter()
                .enumerate()
                .map(|(s, &o)| (scene.objects[o].name.clone(), a.state.obj[i][s]))
                .collect(),
        })
        .collect()
}

/// The worst violated row of a contact the failing mode makes, else of the failing mode
/// (its switch or interior knot), else anywhere.
fn cause_of(
    scene: &Scene,
    model: &Model,
    modes: &[Mode],
    a: &Attempt,
    failed: usize,
) -> (Cause, bool) {
    // Which of the mode's rows carries the violation is the local solver's choice (it may
    // let go of the held box rather than leave the box off the table), so the contact the
    // mode makes is named first: that is the change the plan asked for.
    let in_mode = |r: &&Row| violated_in_mode(a, r, failed);
    let made = |r: &&Row| violated_made(a, r, failed);
    let worst = |it: &mut dyn Iterator<Item = &Row>| {
        it.filter(|r| r.violation() > 0.0)
            .max_by(|x, y| x.violation().total_cmp(&y.violation()))
            .cloned()
    };
    let row = worst(&mut a.rows.iter().filter(made))
        .or_else(|| worst(&mut a.rows.iter().filter(in_mode)))
        .or_else(|| worst(&mut a.rows.iter()));
    let Some(row) = row else {
        let text = "the solver could not bring the constraints within tolerance".to_string();
        return (
            Cause {
                channel: None,
                feature: None,
                constraint: "numerical".into(),
                bodies: None,
                amount: 0.0,
                at_limits: vec![],
                text,
            },
            false,
        );
    };
    let knot = &a.layout.knots[row.label.knot];
    let transition = knot.kind == KnotKind::Switch;
    let channel = row.label.channel.map(|c| scene.channels[c].name.clone());
    let feature = row.label.env_id.map(|e| scene.describe_env(e));
    let amount = row.violation();
    let q = &a.state.q[row.label.knot];
    let at_limits: Vec<String> = (0..model.njoints())
        .filter(|&j| {
            let x = q[model.idx_q(j)];
            x <= model.lower[j] + 1e-4 || x >= model.upper[j] - 1e-4
        })
        .map(|j| model.joint_names[j].clone())
        .collect();
    let ch = channel.clone().unwrap_or_default();
    let feat = feature.clone().unwrap_or_default();
    let (constraint, mut text, bodies) = match &row.label.what {
        What::Reach => {
            let mut t = format!("{ch} cannot reach {feat}: {amount:.3} m short (reach)");
            if let (Some(c), Some(e)) = (row.label.channel, row.label.env_id)
                && scene.channels[c].kind == ChannelKind::Sole
                && let Some(step) = step_height(scene, modes, failed, c, e)
                && step > 0.2
            {
                t = format!(
                    "{ch} cannot reach {feat}: {amount:.3} m short (a {step:.2} m step up)"
                );
            }
            ("reach", t, None)
        }
        What::Orientation => (
            "orientation",
            format!(
                "{ch} cannot lie flat against {feat}: off by {:.1} degrees",
                amount.clamp(0.0, 1.0).asin().to_degrees()
            ),
            None,
        ),
        What::Heading => (
            "heading",
            format!("{ch} cannot keep its heading on {feat}"),
            None,
        ),
        What::Inside => (
            "inside",
            format!("{ch} does not fit inside {feat}: {amount:.3} m over its edge"),
            None,
        ),
        What::Rest => (
            "rest",
            format!("{ch} cannot be set down on {feat}: {amount:.3} m away"),
            None,
        ),
        What::RestInside => (
            "rest",
            format!("{ch} does not fit on {feat}: {amount:.3} m over its edge"),
            None,
        ),
        What::Collision(x, y) => (
            "collision",
            format!("{x} collides with {y} ({amount:.3} m too close)"),
            Some((x.clone(), y.clone())),
        ),
        What::Dynamics(_) | What::Friction | What::VelocityLimit | What::PositionLimit => (
            "numerical",
            "a TO row in the kinematic check".to_string(),
            None,
        ),
        What::Balance => (
            "balance",
            // The row keeps the CoM a margin inside the support: the amount is the shortfall.
            format!(
                "the centre of mass is {amount:.3} m short of the balance margin inside the support of the contacts"
            ),
            None,
        ),
        What::Start => (
            "start",
            "the scene's start state cannot be held (the pelvis over the start, the soles where the start stance puts them)".to_string(),
            None,
        ),
    };
    if !at_limits.is_empty() {
        let shown: Vec<&str> = at_limits.iter().take(3).map(String::as_str).collect();
        text.push_str(&format!("; at the joint limit: {}", shown.join(", ")));
    }
    text.push('.');
    (
        Cause {
            channel,
            feature,
            constraint: constraint.into(),
            bodies,
            amount,
            at_limits,
            text,
        },
        transition,
    )
}

/// Whether row `r` of solve `a` is of mode `failed` and violated.
fn violated_in_mode(a: &Attempt, r: &Row, failed: usize) -> bool {
    a.layout.knots[r.label.knot].mode == failed && r.violation() > Settings::default().tol
}

/// Whether row `r` of solve `a` is of a contact that mode `failed` makes, and violated.
fn violated_made(a: &Attempt, r: &Row, failed: usize) -> bool {
    violated_in_mode(a, r, failed)
        && r.label
            .channel
            .is_some_and(|c| a.layout.changes_at(r.label.knot, c))
}

/// Height of feature `env_id`'s top above the other sole's support in mode `k`.
fn step_height(
    scene: &Scene,
    modes: &[Mode],
    k: usize,
    channel: usize,
    env_id: u32,
) -> Option<f64> {
    let other = if channel == scenes::scene::LEFT_SOLE {
        scenes::scene::RIGHT_SOLE
    } else {
        scenes::scene::LEFT_SOLE
    };
    let target = scene.objects[scene.feature(env_id)?.object].top_z();
    let from = modes[..=k]
        .iter()
        .rev()
        .find_map(|m| m.values[other].env_id())?;
    Some(target - scene.objects[scene.feature(from)?.object].top_z())
}
