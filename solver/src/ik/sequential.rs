//! The sequential pass over the joint problem: its knots solved in time order, each knot a
//! small SQP over that knot's variables and the phases that start there, the knots before it
//! fixed (the paper's sequential kinematic optimisation, section 3.1). When a knot cannot be
//! met with the earlier choices fixed (a foot put down where the next step up cannot start
//! from it), the knots before it are solved again with it jointly, in windows that double
//! back toward the plan's start, up to [`WIDEST`] knots.
//!
//! Every row of the joint problem belongs to one knot (an object's sweep to the later of its
//! two) or to the phases, so a pass whose knots all end within tolerance is a feasible point
//! of the whole problem. A pass that fails leaves the verdict to the whole-plan solve.

use std::cell::RefCell;

use scenes::ContactPlan;
use scenes::scene::ChannelKind;

use super::problem::{Problem, Row, Square, State, Workspace};
use super::solve::joint_limit_rows;
use crate::qp::Qp;
use crate::sqp::{self, Nlp, Settings, Status};

/// QPs allowed to one window's solve.
const WINDOW_ITER: usize = 25;

/// The largest trust region of a window's step (rad, m; [`Settings::trust`]): the QP holds
/// every row of the window, but a long step crosses collision rows it does not yet see. At
/// 0.2 or 0.4 instead (before the foothold pull), the passes of PPP1's and the climb's
/// reference plans failed.
const TRUST: f64 = 0.3;

/// Iterations in which a window's violation must fall by a tenth ([`Settings::progress_window`]):
/// a window that cannot meet its knot settles within a few steps, and a wider one is tried.
const PROGRESS_WINDOW: usize = 4;

/// Weight of the pull of a step's new foothold toward the guess's, in a walk knot's own
/// window (per m², rad²): at 1 or 30 instead the clutter's pass fails (at knot 21), and
/// without it the long carry's pass takes 3.8 times the work (QPs times knots), the climb's
/// 3.4 times.
const FOOTHOLD_PULL: f64 = 10.0;

/// Knots in the first window wider than one, which then doubles: the knots of a stance (a
/// step, a grasp) span two modes, four knots.
const FIRST_WIDE: usize = 4;

/// Knots in the widest window: a knot that no window of this many knots ending there meets
/// stops the pass, and the whole-plan solve decides. The clutter's reference pass needs
/// windows of 16 knots; windows back to knot 1 met no reference plan's knot that these did
/// not, and on the plans that skip their scene's intent they cost 0.8 to 1.2 s each.
const WIDEST: usize = 16;

/// Knots `a..=b` of the joint problem, with the phases that start there; everything else
/// fixed at the state's values.
struct Window<'p, 'a> {
    p: &'p Problem<'a>,
    a: usize,
    b: usize,
    /// Phases that start in the window.
    phases: Vec<usize>,
    /// Local index of each of the whole problem's variables (`usize::MAX`: fixed).
    local: Vec<usize>,
    n: usize,
    ws: RefCell<Workspace>,
    /// Footholds the window's new sole phases are pulled toward, with weight
    /// [`FOOTHOLD_PULL`] (phase, values).
    pulls: Vec<(usize, Vec<f64>)>,
}

impl<'p, 'a> Window<'p, 'a> {
    /// The window over knots `a..=b`.
    fn new(p: &'p Problem<'a>, a: usize, b: usize) -> Self {
        let v = &p.vars;
        let mut local = vec![usize::MAX; v.n];
        let mut n = 0;
        for k in a..=b {
            for j in 0..v.stride {
                local[v.robot(k, j)] = n;
                n += 1;
            }
        }
        let phases: Vec<usize> = (0..p.layout.phases.len())
            .filter(|&ph| (a..=b).contains(&p.layout.phases[ph].knots[0]))
            .collect();
        for &ph in &phases {
            for d in 0..v.phase_size[ph] {
                local[v.phase(ph, d)] = n;
                n += 1;
            }
        }
        Window {
            p,
            a,
            b,
            phases,
            local,
            n,
            ws: RefCell::new(p.workspace()),
            pulls: Vec::new(),
        }
    }

    /// Keeps the entries on free variables, in local indices.
    fn localise(&self, jac: &mut Vec<(usize, f64)>) {
        jac.retain_mut(|(i, _)| {
            let l = self.local[*i];
            *i = l;
            l != usize::MAX
        });
    }
}

impl Nlp for Window<'_, '_> {
    type State = State;

    fn n(&self) -> usize {
        self.n
    }

    fn linearize(&self, state: &State) -> (Vec<Row>, Vec<Square>) {
        let (mut rows, mut costs) =
            self.p
                .linearize_window(state, self.a, self.b, &mut self.ws.borrow_mut());
        // A row no free variable moves (a fixed knot's) still counts in the merit.
        for r in &mut rows {
            self.localise(&mut r.jac);
        }
        for c in &mut costs {
            self.localise(&mut c.jac);
        }
        costs.retain(|c| !c.jac.is_empty());
        for (ph, target) in &self.pulls {
            for (d, t) in target.iter().enumerate() {
                let i = self.local[self.p.vars.phase(*ph, d)];
                if i != usize::MAX {
                    costs.push(Square {
                        value: state.phase[*ph][d] - t,
                        jac: vec![(i, 1.0)],
                        weight: FOOTHOLD_PULL,
                    });
                }
            }
        }
        (rows, costs)
    }

    fn step(&self, state: &State, delta: &[f64], scale: f64) -> State {
        let mut full = vec![0.0; self.p.vars.n];
        for (g, &l) in self.local.iter().enumerate() {
            if l != usize::MAX {
                full[g] = delta[l];
            }
        }
        self.p
            .step_window(state, (self.a, self.b), &self.phases, &full, scale)
    }

    fn row_weight(&self, row: &Row) -> f64 {
        self.p.row_weight(row)
    }

    fn inactive(&self) -> f64 {
        f64::INFINITY
    }

    fn bounds(&self, state: &State, qp: &mut Qp) {
        let stride = self.p.vars.stride;
        for k in self.a..=self.b {
            joint_limit_rows(self.p, &state.q[k], (k - self.a) * stride, qp);
        }
    }

    fn name(&self) -> &'static str {
        "ik window"
    }
}

/// What a pass did.
pub struct Pass {
    /// The state after the pass.
    pub state: State,
    /// The first knot the pass could not meet, `None` when it met every knot.
    pub failed: Option<usize>,
    /// QPs of all the windows' solves.
    pub iterations: usize,
    /// Their KKT factorisations.
    pub factorisations: usize,
    /// Windows solved.
    pub windows: usize,
}

/// Solves the knots of `p` in order from `state`. Each knot starts from the solved knot
/// before it, moved as `state` moves between the two. The pass stops at the first knot that
/// no window of up to [`WIDEST`] knots, back to knot 1 at most (knot 0 is the scene's start),
/// meets.
pub fn pass(p: &Problem, plan: &ContactPlan, mut state: State, settings: &Settings) -> Pass {
    let walk = |k: usize| {
        matches!(
            plan.sources.get(p.layout.knots[k].mode),
            Some(scenes::ModeSource::Walk { .. })
        )
    };
    let sole = |ph: usize| p.scene.channels[p.layout.phases[ph].channel].kind == ChannelKind::Sole;
    let settings = Settings {
        max_iter: WINDOW_ITER,
        structured: false,
        trust: Some(TRUST),
        progress_window: PROGRESS_WINDOW,
        // A window that stalls is infeasible from where the knots before it are fixed: a
        // wider window, not a higher penalty, is what it needs.
        rho_max: settings.rho,
        ..settings.clone()
    };
    let guess = state.clone();
    let mut out = Pass {
        state: guess.clone(),
        failed: None,
        iterations: 0,
        factorisations: 0,
        windows: 0,
    };
    let trace = super::tracing();
    // Windows reach back to knot 1 at most: knot 0 is the scene's start.
    let first = 1;
    for k in 0..p.vars.knots {
        if k > 0 {
            let mut q = state.q[k - 1].clone();
            for (d, x) in q.iter_mut().take(3).enumerate() {
                *x += guess.q[k][d] - guess.q[k - 1][d];
            }
            state.q[k] = q;
            for s in 0..state.obj[k].len() {
                for d in 0..4 {
                    state.obj[k][s][d] =
                        state.obj[k - 1][s][d] + guess.obj[k][s][d] - guess.obj[k - 1][s][d];
                }
            }
        }
        let mut a = k;
        loop {
            let mut w = Window::new(p, a, k);
            if a == k && walk(k) {
                // A step's new foothold is free in the window, and the least change from the
                // knot before puts it where the foot already is: the walk would stand still.
                w.pulls = w
                    .phases
                    .iter()
                    .filter(|&&ph| sole(ph))
                    .map(|&ph| (ph, guess.phase[ph].clone()))
                    .collect();
            }
            let solved = sqp::solve(&w, state.clone(), &settings);
            out.iterations += solved.info.iterations;
            out.factorisations += solved.info.factorisations;
            out.windows += 1;
            if trace {
                let worst = solved
                    .rows
                    .iter()
                    .max_by(|x, y| x.violation().total_cmp(&y.violation()));
                // Where the pass has the pelvis against the guess: a walk the pass lags on.
                let (q, g) = (&solved.state.q[k], &guess.q[k]);
                eprintln!(
                    "  window {a}..={k} (mode {} {:?}) pelvis ({:+.2} {:+.2} {:.2}) guess ({:+.2} {:+.2}): {:?} in {} QPs {:.1} ms, worst {:?}",
                    p.layout.knots[k].mode,
                    p.layout.knots[k].kind,
                    q[0],
                    q[1],
                    q[2],
                    g[0],
                    g[1],
                    solved.status,
                    solved.info.iterations,
                    solved.info.solve_time * 1e3,
                    worst.map(|r| (r.violation(), &r.label))
                );
            }
            if solved.status == Status::Feasible {
                state = solved.state;
                break;
            }
            if a <= first || k + 1 - a >= WIDEST {
                out.failed = Some(k);
                out.state = state;
                return out;
            }
            // Twice as many knots, back toward the start.
            a = if a == k {
                (k + 1).saturating_sub(FIRST_WIDE)
            } else {
                (2 * a).saturating_sub(k + 1)
            }
            .max(first);
        }
    }
    out.state = state;
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::guess;

    const PPP2: &str = "parkour_pick_place_2/default/place_box_on_table";

    /// Runs `f` on the whole-plan problem of PPP2's fixture `file` and the plan.
    fn on_ppp2(file: &str, f: impl FnOnce(&Problem, &ContactPlan)) {
        crate::ik::fixtures::on_problem(PPP2, file, f);
    }

    /// A window's rows and costs, in its own columns, have the gradients of the whole
    /// problem's along the window's variables: the column map and the step agree.
    #[test]
    fn window_gradients_match_finite_differences() {
        on_ppp2("parkour_pick_place_2.py", |p, plan| {
            let state = guess::warm_start(p, plan);
            let w = Window::new(p, 5, 8);
            assert!(!w.phases.is_empty(), "no phase starts in knots 5..=8");
            let state = sqp::check::bump(&w, &state, 3, 0.05);
            let vars: Vec<usize> = (0..w.n).collect();
            let keep = |r: &Row| !matches!(r.label.what, crate::ik::What::Collision(..));
            let (worst, row) = sqp::check::worst_gradient_error(&w, &state, &vars, keep);
            assert!(worst < 1e-5, "worst gradient error {worst:e}: {row}");
            // Every row is of the window's knots, or of a phase that starts there.
            let (rows, _) = w.linearize(&state);
            assert!(rows.iter().all(|r| (5..=8).contains(&r.label.knot)));
        });
    }

    /// A pass that meets every knot leaves every row of the whole problem met: no row of the
    /// joint problem falls between its windows.
    #[test]
    fn a_pass_that_meets_every_knot_is_a_feasible_point_of_the_plan() {
        on_ppp2("parkour_pick_place_2.py", |p, plan| {
            let settings = Settings::default();
            let out = pass(p, plan, guess::warm_start_with(p, plan, true), &settings);
            assert_eq!(out.failed, None);
            assert!(out.windows >= p.vars.knots, "{} windows", out.windows);
            let (rows, _) = p.linearize(&out.state);
            let worst = rows.iter().map(Row::violation).fold(0.0, f64::max);
            assert!(worst <= settings.tol, "worst row {worst}");
        });
    }

    /// On the plan that sets the box on table_tall from the floor, out of the G1's reach,
    /// the pass stops at a knot no window meets, no later than the mode the check names (9).
    #[test]
    fn a_pass_stops_where_the_plan_cannot_be_met() {
        on_ppp2("parkour_pick_place_2_from_floor.py", |p, plan| {
            let out = pass(
                p,
                plan,
                guess::warm_start_with(p, plan, true),
                &Settings::default(),
            );
            let failed = out
                .failed
                .expect("the pass met every knot of an infeasible plan");
            assert!(p.layout.knots[failed].mode <= 9, "failed at knot {failed}");
            // It widened its window before it stopped, and not past WIDEST knots: the knots
            // before it each met alone, the failing one tried in windows of 1, 4, 8 and 16.
            assert!(out.windows > failed + 1, "{} windows", out.windows);
            assert!(out.windows <= failed + 4, "{} windows", out.windows);
        });
    }
}
