//! The kinodynamic trajectory optimisation (DESIGN.md section 6; paper eq. 2-3): direct
//! multiple shooting over the whole plan, warm-started from the kinematic check, returning
//! the cost of paper eq. 3 and the motion resampled at 50 Hz.

pub mod guess;
pub mod problem;
pub mod trajectory;

use std::time::Instant;

use robots::Model;
use scenes::scene::ChannelKind;
use scenes::scene::Target;
use scenes::{ContactPlan, Scene};

pub use problem::Problem;
pub use trajectory::{FPS, Frame, Trajectory};

use crate::ik;
use crate::ik::problem::{Row, Weights};
use crate::nlp;
use crate::sqp::{self, Status};

/// TO settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Knots per mode (N of DESIGN.md section 6).
    pub knots_per_mode: usize,
    /// Shortest mode, s.
    pub t_min: f64,
    /// Longest mode, s.
    pub t_max: f64,
    /// Friction coefficient of every contact.
    pub mu: f64,
    /// Weight of the squared joint jerk (w_j of paper eq. 3), per rad²/s⁵ · s.
    pub w_jerk: f64,
    /// Weight of the squared forces (robot weights), which picks one force distribution.
    pub w_force: f64,
    /// Pull of each duration toward its guess, per s².
    pub w_duration: f64,
    /// Weight of the continuous goal at the last knot, per m².
    pub w_goal: f64,
    /// Levenberg–Marquardt damping of each stage duration, relative to the other variables'.
    pub duration_damping: f64,
    /// Which NLP solver runs ([`Method`]).
    pub method: Method,
    /// The interior point ([`Method::InteriorPoint`]).
    pub nlp: nlp::Settings,
    /// The penalty SQP ([`Method::Sqp`]).
    pub sqp: sqp::Settings,
    /// Frame rate of the resampled trajectory, Hz.
    pub fps: f64,
    /// Largest slip of a held contact between knots accepted as converged, m.
    pub max_drift: f64,
    /// Sticking rows: a contact pinned at both knots of an interval is pinned at its midpoint.
    pub sticking: bool,
    /// Which knots the SQP starts from ([`Start`]).
    pub start: Start,
}

/// Which knots the TO's SQP starts from. Neither warm start converges every reference plan:
/// the check's leaves box_stacking's right palm 8.7 cm from box_b at its grasp, the balanced
/// one the under-table plan's right sole 4.7 mm off at mode 16; each converges where the
/// other fails.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// The check's knots: the whole-plan solve's ([`ik::check_whole_plan`]), or the report
    /// given when that solve finds the plan infeasible.
    Check,
    /// The check rerun with the quasi-static balance rows, the CoM this far (m) inside the
    /// support of every knot ([`ik::balanced`]); [`Start::Check`]'s knots when that is
    /// infeasible.
    Balanced(f64),
    /// [`Start::Balanced`], and when that does not converge, [`Start::Check`]'s knots: a
    /// plan that fails costs two solves.
    BalancedThenCheck(f64),
}

/// The NLP solver of the TO.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// The primal-dual interior point over the whole program ([`crate::nlp`]).
    InteriorPoint,
    /// The exact-penalty SQP ([`crate::sqp`]), kept for side-by-side benches.
    Sqp,
}

/// The start a [`Report`] comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StartUsed {
    /// The check's report.
    Check,
    /// The balanced check's.
    Balanced,
}

impl StartUsed {
    /// The name in `check --json`.
    pub fn name(self) -> &'static str {
        match self {
            StartUsed::Check => "check",
            StartUsed::Balanced => "balanced",
        }
    }
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            knots_per_mode: 4,
            t_min: 0.2,
            // A step-up while carrying (parkour_pick_place_1: the box held, one sole on the
            // 0.6 m table, the other on the floor) keeps its contacts between knots only when
            // its double-support mode takes longer than 3 s; at 3 s the SQP stalled with the
            // palms 3 mm off at that mode (116 iterations), at 6 s it converges.
            t_max: 6.0,
            mu: 0.6,
            w_jerk: 1e-4,
            w_force: 1e-3,
            w_duration: 1e-2,
            w_goal: 10.0,
            // A mode's duration scales every interval of it, the integration rows to second
            // order. At 100 the under-table plan converges from the balanced start (69
            // iterations; at 1 its right sole stays 4.7 mm off after 100, every accepted step
            // gaining 2 %), but the long carry takes 53 iterations to cost 1.37 against 34 to
            // 0.73, and PPP2's earlier plan and the climb still fail: not the default yet.
            duration_damping: 1.0,
            // The interior point converges the step plans several times faster, but on the
            // long reference plans it ends at a costlier (jerkier) feasible point than the SQP
            // (PPP2: 33.3 against 0.38): not the default yet.
            method: Method::Sqp,
            // Dynamics rows are bilinear (durations times accelerations, forces times lever
            // arms): the first steps are damped as for unit-scaled variables, and the damping
            // adapts from there.
            nlp: nlp::Settings {
                damping: 1.0,
                // An elastic row (a collision distance) is met only when its price per metre
                // exceeds its multiplier: a whole plan's cost is of order 10 (jerk) and a
                // centimetre of clearance can move it by that much, so multipliers reach 1e3;
                // the price sits ten times above. At 1e3 PPP2's whole plan stalled 80
                // iterations with a box 1.6 cm into a shin.
                rho: 1e4,
                ..nlp::Settings::default()
            },
            sqp: sqp::Settings {
                max_iter: 150,
                // Dynamics rows are bilinear (durations times accelerations, forces times
                // lever arms): a weaker first penalty and a stiffer first damping keep the
                // first steps inside where the linearisation holds (with the check's 500 and
                // 0.01, lifting the box stalled at its first step).
                rho: 50.0,
                damping: 1.0,
                // The TO's QPs have dense per-knot blocks; on long plans the structured
                // interior point solves them several times faster than clarabel.
                structured: true,
                ..sqp::Settings::default()
            },
            fps: FPS,
            max_drift: 0.01,
            sticking: true,
            // The CoM 2 cm inside the support: the margin box_stacking converges from.
            start: Start::BalancedThenCheck(0.02),
        }
    }
}

/// The verdict of the TO.
#[derive(Clone, Debug)]
pub struct Report {
    /// Every row within tolerance within the iteration limit.
    pub converged: bool,
    /// How the SQP ended.
    pub status: Status,
    /// Paper eq. 3: `residual + jerk`.
    pub cost: f64,
    /// L1 norm of every constraint's violation over the knots.
    pub residual: f64,
    /// `w_j Σ ‖jerk‖² dt`.
    pub jerk: f64,
    /// SQP iterations (QP solves) of the solve reported.
    pub iterations: usize,
    /// Largest violation at the end.
    pub max_violation: f64,
    /// Largest slip of a held contact within its phase over the frames, m.
    pub contact_drift: f64,
    /// The worst violated row, when not converged.
    pub worst: Option<String>,
    /// The mode the feedback blames when not converged: the worst row's, the sliding
    /// contact's, or for a start row the mode a repair changes ([`blamed_mode`]).
    pub failed_mode: Option<usize>,
    /// Stage durations, s.
    pub durations: Vec<f64>,
    /// Knots of the transcription.
    pub knots: usize,
    /// Decision variables.
    pub variables: usize,
    /// Wall time, s, of every attempt and the balanced check.
    pub solve_time: f64,
    /// The start this report's solve came from.
    pub start: StartUsed,
    /// SQP solves run ([`Start::BalancedThenCheck`] runs a second when the first fails).
    pub attempts: usize,
    /// Feedback sentence for the search.
    pub feedback: String,
    /// The motion at [`FPS`].
    pub trajectory: Trajectory,
    /// The solution at the knots.
    pub solution: Vec<KnotSolution>,
}

/// One contact force of the solution, in world terms (for the dataset and for checks that
/// re-evaluate the physics without the solver's residuals).
#[derive(Clone, Debug, PartialEq)]
pub struct AppliedForce {
    /// The channel making the contact.
    pub channel: usize,
    /// Where it acts, world.
    pub point: [f64; 3],
    /// The force, world, N.
    pub force: [f64; 3],
    /// Outward normal of the face pushing (the force's cone axis), world.
    pub normal: [f64; 3],
    /// The movable object it acts on (scene object index), `None` for the robot.
    pub on_object: Option<usize>,
    /// The movable object pushed back (the face's holder), if any.
    pub reaction_on: Option<usize>,
}

/// The solution at one knot.
#[derive(Clone, Debug, PartialEq)]
pub struct KnotSolution {
    /// Time, s.
    pub t: f64,
    /// Length of the interval starting here (0 at the last knot), s.
    pub dt: f64,
    /// Mode index.
    pub mode: usize,
    /// Robot configuration.
    pub q: Vec<f64>,
    /// Robot velocity.
    pub v: Vec<f64>,
    /// Robot acceleration over the interval starting here.
    pub a: Vec<f64>,
    /// Contact forces acting over the interval starting here.
    pub forces: Vec<AppliedForce>,
    /// Pose (x, y, z, yaw) of each movable object.
    pub objects: Vec<[f64; 4]>,
    /// Twist (vx, vy, vz, ωz) of each movable object.
    pub twists: Vec<[f64; 4]>,
}

/// Why the TO cannot start.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ToError {
    /// The kinematic check did not find the plan feasible.
    NotFeasible,
    /// The plan has no modes.
    Empty,
    /// The check's solution does not fit the TO's layout (a bug).
    Layout,
}

/// The TO's problem and warm start for `plan` (the check's `ik` must be feasible).
pub fn setup<'a>(
    scene: &'a Scene,
    model: &'a Model,
    plan: &ContactPlan,
    targets: &[Target],
    ik: &ik::Report,
    settings: &Settings,
) -> Result<(Problem<'a>, problem::State), ToError> {
    if !ik.feasible {
        return Err(ToError::NotFeasible);
    }
    let modes = plan.modes.len();
    if modes == 0 {
        return Err(ToError::Empty);
    }
    let n = settings.knots_per_mode.max(1);
    let mut interior: Vec<usize> = (0..modes).map(|k| if k == 0 { n } else { n - 1 }).collect();
    // The last mode ends in one knot more: the end of its last interval.
    interior[modes - 1] += 1;
    let layout = ik::plan::layout_with(&plan.modes, &interior);
    // The check's smoothing cost stands in for dynamics it does not have; here the dynamics
    // and the jerk cost do its work.
    let weights = Weights {
        smooth: 0.0,
        ..Weights::default()
    };
    let kin = ik::problem::Problem::new(scene, model, layout, weights);
    let mut p = Problem::new(kin, modes, targets.to_vec(), settings.clone());
    let st = guess::warm_start(&p, ik).ok_or(ToError::Layout)?;
    p.t_guess = st.t.clone();
    Ok((p, st))
}

/// Where the base begins against where the scene puts it, in the scene's start heading:
/// (ahead, to the left), m.
fn start_offset(p: &Problem, st: &problem::State) -> (f64, f64) {
    let start = &p.kin.scene.robot;
    let q = &st.kin.q[0];
    let (dx, dy) = (q[0] - start.base_xyz[0], q[1] - start.base_xyz[1]);
    let (c, s) = (start.base_yaw.cos(), start.base_yaw.sin());
    (dx * c + dy * s, dy * c - dx * s)
}

/// The first mode that lifts or sets down a sole: the walk that a start moved ahead or
/// behind shows the plan's steps fall short or carry too far.
fn first_step(plan: &ContactPlan, scene: &Scene) -> Option<usize> {
    let soles: Vec<usize> = (0..scene.channels.len())
        .filter(|&c| scene.channels[c].kind == ChannelKind::Sole)
        .collect();
    (1..plan.modes.len()).find(|&m| {
        soles
            .iter()
            .any(|&c| plan.modes[m].values.get(c) != plan.modes[m - 1].values.get(c))
    })
}

/// The mode whose program line a repair of violated row `r` should change: the row's own;
/// for the start of the base or a sole, the first step's; for a resting object's start, the
/// first mode a palm touches it in (the grasp the walk before falls short of).
pub fn blamed_mode(p: &Problem, plan: &ContactPlan, r: &Row) -> usize {
    if r.label.what != ik::What::Start {
        return p.kin.layout.knots[r.label.knot].mode;
    }
    let scene = p.kin.scene;
    let grasp = r.label.channel.and_then(|c| match scene.channels[c].kind {
        ChannelKind::Object(o) => first_touch(plan, scene, o),
        _ => None,
    });
    grasp.or_else(|| first_step(plan, scene)).unwrap_or(0)
}

/// The first mode in which a palm is on a face of object `o`.
fn first_touch(plan: &ContactPlan, scene: &Scene, o: usize) -> Option<usize> {
    plan.modes.iter().position(|m| {
        scene.channels.iter().enumerate().any(|(c, ch)| {
            ch.kind == ChannelKind::Ee
                && m.values
                    .get(c)
                    .and_then(|v| scene.feature(v.env_id()?))
                    .is_some_and(|f| f.object == o)
        })
    })
}

/// The feedback phrase for a start row the TO could not hold: which way the base, a sole or
/// a resting object wanted to begin, and what that says of the plan.
fn describe_start(p: &Problem, st: &problem::State, r: &Row, mode: usize) -> String {
    let scene = p.kin.scene;
    let head = format!("the start in mode {mode}, violated by {:.4}", r.violation());
    let Some(c) = r.label.channel else {
        let (ahead, left) = start_offset(p, st);
        if ahead.abs().max(left.abs()) < 0.01 {
            // The heading row: the sine of the turn.
            return format!(
                "{head}: the base begins turned {:.0} degrees from the scene's start heading",
                r.violation().clamp(0.0, 1.0).asin().to_degrees()
            );
        }
        if left.abs() > ahead.abs() {
            return format!(
                "{head}: the base begins {:.2} m to the {} of where the scene puts it",
                left.abs(),
                if left > 0.0 { "left" } else { "right" }
            );
        }
        // The dynamics pulled the start toward (or away from) the contacts: the steps between
        // do not cover the distance the plan needs.
        let (side, fall) = if ahead >= 0.0 {
            ("ahead of", "short of")
        } else {
            ("behind", "past")
        };
        return format!(
            "{head}: the base begins {:.2} m {side} where the scene puts it, so the plan's steps fall {fall} its contacts",
            ahead.abs()
        );
    };
    let name = &scene.channels[c].name;
    let ChannelKind::Object(o) = scene.channels[c].kind else {
        return format!(
            "{head}: {name} begins off the stance the scene starts it in, so the first step cannot start from there"
        );
    };
    // Where the object wanted to rest at the start, against where the scene has it, seen from
    // the robot's start: pulled toward the robot, the palms fall short of it.
    let Some(slot) = p.kin.movables.iter().position(|&m| m == o) else {
        return format!("{head}: {name} begins off where the scene puts it");
    };
    let (now, at, base) = (
        st.kin.obj[0][slot],
        scene.objects[o].xyz,
        scene.robot.base_xyz,
    );
    let (dx, dy) = (now[0] - at[0], now[1] - at[1]);
    let (ox, oy) = (at[0] - base[0], at[1] - base[1]);
    let toward = -(dx * ox + dy * oy) / ox.hypot(oy).max(1e-9);
    if toward >= 0.0 {
        format!(
            "{head}: {name} begins {:.2} m nearer the robot than the scene puts it, so the palms fall short of it",
            dx.hypot(dy)
        )
    } else {
        format!(
            "{head}: {name} begins {:.2} m farther from the robot than the scene puts it, so the plan comes too close to it",
            dx.hypot(dy)
        )
    }
}

/// The feedback phrase for a violated row at `st`: what, whose, in which mode, by how much.
pub fn describe_row(p: &Problem, st: &problem::State, r: &Row) -> String {
    let mode = p.kin.layout.knots[r.label.knot].mode;
    if r.label.what == ik::What::Start {
        return describe_start(p, st, r, mode);
    }
    let what = match &r.label.what {
        ik::What::Dynamics("sticking") => "a held contact moving between knots".to_string(),
        ik::What::Dynamics(part) => format!("the {part} dynamics"),
        ik::What::Friction => "a friction cone".to_string(),
        ik::What::VelocityLimit => "a joint velocity limit".to_string(),
        ik::What::PositionLimit => "a joint position limit between knots".to_string(),
        ik::What::Collision(a, b) => format!("clearance between {a} and {b}"),
        other => format!("{other:?}").to_lowercase(),
    };
    let channel = r
        .label
        .channel
        .map(|c| format!(" of {}", p.kin.scene.channels[c].name))
        .unwrap_or_default();
    format!(
        "{what}{channel} in mode {mode}, violated by {:.4}{}",
        r.violation(),
        held_span(p, r)
    )
}

/// For a row on a contact held over several modes, the span it is held over: the stance a
/// later mode pulls on shows where the program must move it (a sole standing from mode 0
/// through a step-up is one the walks never stepped).
fn held_span(p: &Problem, r: &Row) -> String {
    let contact = matches!(
        r.label.what,
        ik::What::Reach
            | ik::What::Inside
            | ik::What::Orientation
            | ik::What::Heading
            | ik::What::Dynamics("sticking")
    );
    let layout = &p.kin.layout;
    let Some((c, ph)) = r
        .label
        .channel
        .and_then(|c| Some((c, layout.knot_phase.get(r.label.knot)?.get(c).copied()??)))
        .filter(|_| contact)
    else {
        return String::new();
    };
    // A switch knot that lifts the contact belongs to the mode after; that mode does not
    // hold it.
    let phase = &layout.phases[ph];
    let modes = phase
        .knots
        .iter()
        .map(|&k| (k, layout.knots[k].mode))
        .filter(|&(k, m)| problem::mode_value(&p.kin, m, k, c) == phase.value)
        .map(|(_, m)| m);
    let (Some(first), Some(last)) = (modes.clone().min(), modes.max()) else {
        return String::new();
    };
    if first == last {
        return String::new();
    }
    format!(
        " ({} holds that contact from mode {first} to mode {last})",
        p.kin.scene.channels[c].name
    )
}

/// Optimises `plan` (kinematically feasible per `ik`) toward `targets`, from the start
/// [`Settings::start`] names.
pub fn optimize(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    targets: &[Target],
    ik: &ik::Report,
    settings: &Settings,
) -> Result<Report, ToError> {
    let t0 = Instant::now();
    // The check's knots as the whole-plan solve finds them, on which the TO was tuned (from
    // the sequential pass's, PPP2's first step does not converge), or the report given when
    // that solve finds the plan infeasible.
    let whole = || {
        let w = ik::check_whole_plan(scene, model, plan, &ik::Settings::default());
        if w.feasible { w } else { ik.clone() }
    };
    let (mut report, attempts) = run_attempts(
        settings.start,
        |m| ik::balanced(scene, model, plan, &ik::Settings::default(), m),
        whole,
        |knots, used, last| solve_from(scene, model, plan, targets, knots, settings, used, last),
        |r| r.converged,
    )?;
    report.attempts = attempts;
    report.solve_time = t0.elapsed().as_secs_f64();
    Ok(report)
}

/// The solves `start` asks for, in order, and how many ran. The first is from the balanced
/// knots when the start has a margin and `balanced(margin)` finds them, else from `whole()`'s;
/// [`Start::BalancedThenCheck`] runs a second from `whole()`'s when the first, from the
/// balanced knots, did not converge. `solve` is told whether its answer is the last (no
/// second solve follows its failure). Generic so that its tests count the solves without
/// running any.
fn run_attempts<K, R, E>(
    start: Start,
    balanced: impl FnOnce(f64) -> Option<K>,
    whole: impl Fn() -> K,
    mut solve: impl FnMut(&K, StartUsed, bool) -> Result<R, E>,
    converged: impl Fn(&R) -> bool,
) -> Result<(R, usize), E> {
    let (margin, fallback) = match start {
        Start::Check => (None, false),
        Start::Balanced(m) => (Some(m), false),
        Start::BalancedThenCheck(m) => (Some(m), true),
    };
    let Some(knots) = margin.and_then(balanced) else {
        return Ok((solve(&whole(), StartUsed::Check, true)?, 1));
    };
    let first = solve(&knots, StartUsed::Balanced, !fallback)?;
    if !fallback || converged(&first) {
        return Ok((first, 1));
    }
    // The check's own knots: where the balanced start fails, they may not. When neither
    // converges the report is theirs, whose feedback follows the check's knots.
    Ok((solve(&whole(), StartUsed::Check, true)?, 2))
}

/// One SQP solve of `plan` from the knots of `ik`; `last` when no other solve follows its
/// failure.
#[allow(clippy::too_many_arguments)]
fn solve_from(
    scene: &Scene,
    model: &Model,
    plan: &ContactPlan,
    targets: &[Target],
    ik: &ik::Report,
    settings: &Settings,
    start: StartUsed,
    last: bool,
) -> Result<Report, ToError> {
    let t0 = Instant::now();
    let (p, st) = setup(scene, model, plan, targets, ik, settings)?;
    // A solve with a fallback gives up once its restoration creeps: on the step scene the
    // balanced start's sat at 4.7 mm from its 5th iteration to its 45th, ρ raised thrice.
    let sqp_settings = sqp::Settings {
        end_creeping_restoration: settings.sqp.end_creeping_restoration || !last,
        ..settings.sqp.clone()
    };
    let (out, tol) = match settings.method {
        Method::InteriorPoint => (nlp::solve(&p, st, &settings.nlp), settings.nlp.tol),
        Method::Sqp => (sqp::solve(&p, st, &sqp_settings), settings.sqp.tol),
    };
    let (rows, _) = sqp::Nlp::values(&p, &out.state).unwrap_or_default();
    let residual = p.residual(&rows);
    let jerk = p.jerk(&out.state);
    let trajectory = trajectory::resample(&p, &out.state, settings.fps);
    // The rows hold at the knots; between them a held contact must not slide either, or the
    // frames the dataset writes are not the motion the rows describe.
    let drift = trajectory::contact_drift(&p, &trajectory);
    let slipping = drift
        .as_ref()
        .filter(|d| out.status == Status::Feasible && d.distance > settings.max_drift);
    let converged = out.status == Status::Feasible && slipping.is_none();
    let worst_row = rows
        .iter()
        .filter(|r| r.violation() > tol)
        .max_by(|a, b| a.violation().total_cmp(&b.violation()));
    let worst = worst_row.map(|r| describe_row(&p, &out.state, r));
    let failed_mode = match (slipping, converged) {
        (Some(d), _) => Some(d.mode),
        (None, false) => worst_row.map(|r| blamed_mode(&p, plan, r)),
        (None, true) => None,
    };
    let total: f64 = out.state.t.iter().sum();
    let feedback = if let Some(d) = slipping {
        format!(
            "The trajectory optimisation met its rows at the knots, but between knots {} slides {:.3} m within its contact in mode {} (at {:.2} s; at most {} m is accepted).",
            d.channel, d.distance, d.mode, d.t, settings.max_drift
        )
    } else if converged {
        format!(
            "The trajectory optimisation converged: {total:.1} s of motion, cost {:.3} (residual {residual:.4}, jerk {jerk:.3}).",
            residual + jerk
        )
    } else {
        format!(
            "The trajectory optimisation did not converge ({:?} after {} iterations): {}.",
            out.status,
            out.info.iterations,
            worst.clone().unwrap_or_else(|| "no row identified".into())
        )
    };
    let solution = knot_solutions(&p, &out.state);
    Ok(Report {
        converged,
        status: out.status,
        cost: residual + jerk,
        residual,
        jerk,
        iterations: out.info.iterations,
        max_violation: out.info.max_violation,
        contact_drift: drift.map_or(0.0, |d| d.distance),
        worst,
        failed_mode,
        durations: out.state.t.clone(),
        knots: p.knots(),
        variables: sqp::Nlp::n(&p),
        solve_time: t0.elapsed().as_secs_f64(),
        start,
        attempts: 1,
        feedback,
        trajectory,
        solution,
    })
}

fn knot_solutions(p: &Problem, st: &problem::State) -> Vec<KnotSolution> {
    let model = p.kin.model;
    let mut data = robots::Data::new(model);
    let times = p.times(st);
    (0..p.knots())
        .map(|k| {
            robots::forward_kinematics(model, &mut data, &st.kin.q[k]);
            let forces = p.forces[k]
                .iter()
                .enumerate()
                .map(|(i, fp)| {
                    let point = match fp.anchor {
                        problem::Anchor::Corner { contact, corner } => {
                            let c = &model.contacts[contact];
                            c.corners(&data.body_pose[c.body])[corner]
                        }
                        problem::Anchor::Origin { contact } => {
                            let c = &model.contacts[contact];
                            c.world_pose(&data.body_pose[c.body]).trans
                        }
                        problem::Anchor::OnObject { slot, local } => {
                            let pose = ik::problem::object_pose(&st.kin.obj[k][slot]);
                            pose.trans + pose.rot * local
                        }
                    };
                    let axes = p.face_axes(&st.kin, k, &fp.face);
                    let [a, b, c] = st.f[k][i];
                    let f = axes * robots::spatial::Vec3::new(a, b, c) * p.weight();
                    let n = axes.column(2);
                    AppliedForce {
                        channel: fp.channel,
                        point: [point.x, point.y, point.z],
                        force: [f.x, f.y, f.z],
                        normal: [n[0], n[1], n[2]],
                        on_object: fp.on.map(|s| p.kin.movables[s]),
                        reaction_on: fp.face.slot.map(|s| p.kin.movables[s]),
                    }
                })
                .collect();
            KnotSolution {
                t: times[k],
                dt: if k + 1 < p.knots() { p.dt(st, k) } else { 0.0 },
                mode: p.kin.layout.knots[k].mode,
                q: st.kin.q[k].clone(),
                v: st.v[k].clone(),
                a: st.a[k].clone(),
                forces,
                objects: st.kin.obj[k].clone(),
                twists: st.w[k].clone(),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A solve as a test records it: the knots' name, the start, and whether it is the last.
    type Call = (&'static str, StartUsed, bool);

    /// The solves [`run_attempts`] makes for `start`, as (knots, start, last) triples, with the
    /// balanced check finding knots or not and each solve converging or not as given, and
    /// what it returns.
    fn attempts(
        start: Start,
        balanced_found: bool,
        converges: &[bool],
    ) -> (Vec<Call>, (StartUsed, usize)) {
        let mut calls = Vec::new();
        let mut margins = Vec::new();
        let out = run_attempts::<_, _, ()>(
            start,
            |m| {
                margins.push(m);
                balanced_found.then_some("balanced")
            },
            || "whole",
            |k, used, last| {
                calls.push((*k, used, last));
                Ok((used, converges[calls.len() - 1]))
            },
            |r| r.1,
        )
        .expect("no solve fails");
        let expected_margins: Vec<f64> = match start {
            Start::Check => vec![],
            Start::Balanced(m) | Start::BalancedThenCheck(m) => vec![m],
        };
        assert_eq!(
            margins, expected_margins,
            "the margin reaches the balanced check"
        );
        (calls, (out.0.0, out.1))
    }

    #[test]
    fn the_check_start_solves_once_from_the_check_knots() {
        let (calls, out) = attempts(Start::Check, true, &[false]);
        assert_eq!(calls, [("whole", StartUsed::Check, true)]);
        assert_eq!(out, (StartUsed::Check, 1));
    }

    #[test]
    fn the_balanced_start_keeps_its_answer_even_when_it_fails() {
        let (calls, out) = attempts(Start::Balanced(0.02), true, &[false]);
        assert_eq!(calls, [("balanced", StartUsed::Balanced, true)]);
        assert_eq!(out, (StartUsed::Balanced, 1));
    }

    #[test]
    fn a_start_without_balanced_knots_solves_from_the_check_knots() {
        for start in [Start::Balanced(0.03), Start::BalancedThenCheck(0.01)] {
            let (calls, out) = attempts(start, false, &[false]);
            assert_eq!(calls, [("whole", StartUsed::Check, true)], "{start:?}");
            assert_eq!(out, (StartUsed::Check, 1), "{start:?}");
        }
    }

    #[test]
    fn the_default_start_falls_back_to_the_check_knots_only_when_the_balanced_solve_fails() {
        let start = Settings::default().start;
        assert!(matches!(start, Start::BalancedThenCheck(_)), "{start:?}");
        // The balanced solve is not the last: a failure falls back.
        let (calls, out) = attempts(start, true, &[true]);
        assert_eq!(calls, [("balanced", StartUsed::Balanced, false)]);
        assert_eq!(out, (StartUsed::Balanced, 1));
        for second in [true, false] {
            let (calls, out) = attempts(start, true, &[false, second]);
            assert_eq!(
                calls,
                [
                    ("balanced", StartUsed::Balanced, false),
                    ("whole", StartUsed::Check, true)
                ]
            );
            assert_eq!(out, (StartUsed::Check, 2));
        }
    }

    #[test]
    fn a_failing_solve_ends_the_attempts_with_its_error() {
        let mut solves = 0;
        let out = run_attempts(
            Start::BalancedThenCheck(0.02),
            |_| Some(()),
            || (),
            |_, _, _| {
                solves += 1;
                Err::<bool, _>("setup")
            },
            |&c| c,
        );
        assert_eq!(out, Err("setup"));
        assert_eq!(solves, 1);
    }
}
