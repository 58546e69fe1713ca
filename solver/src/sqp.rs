//! The exact-penalty SQP (trust by Levenberg–Marquardt damping) shared by the kinematic check
//! and the TO, with clarabel solving each QP. Constraint rows enter the QP with L1 slacks, so
//! every QP is feasible and the merit `cost + ρ·Σ violation` decides steps; ρ grows while
//! constraints stay violated. Feasible means every row within `tol` at the end.

use std::time::Instant;

use crate::ik::problem::{Row, Square};
use crate::qp::{Qp, QpStatus};

/// A nonlinear program as the SQP sees it: a state, its linearisation and its update.
pub trait Nlp {
    /// The iterate.
    type State: Clone;
    /// Number of decision variables (the step's length).
    fn n(&self) -> usize;
    /// Constraint rows and cost terms with their gradients at `state`.
    fn linearize(&self, state: &Self::State) -> (Vec<Row>, Vec<Square>);
    /// Rows and costs at `state` for the merit alone, gradients left empty, when that is
    /// cheaper than [`Nlp::linearize`]; `None` makes the line search linearise.
    fn values(&self, _state: &Self::State) -> Option<(Vec<Row>, Vec<Square>)> {
        None
    }
    /// `state` moved by `scale · delta`.
    fn step(&self, state: &Self::State, delta: &[f64], scale: f64) -> Self::State;
    /// Relative weight of a row's violation in the merit.
    fn row_weight(&self, _row: &Row) -> f64 {
        1.0
    }
    /// Whether a row enters the QP as a hard constraint instead of with an L1 slack. Only rows
    /// whose linearisation can always be met together (a chain of integration rows, each
    /// with a free control; force cones, which zero force meets) may be hard: they leave the
    /// QP smaller and are met exactly after each full step.
    fn hard(&self, _row: &Row) -> bool {
        false
    }
    /// Whether the interior point ([`crate::nlp`]) takes a row into its objective as a
    /// smoothed L1 penalty instead of as a constraint: for rows whose linearisation a Newton
    /// step cannot be trusted to meet (piecewise-smooth distances between convex shapes).
    fn elastic(&self, _row: &Row) -> bool {
        false
    }
    /// Inequality rows with more slack than this are left out of the QP: a damped step of
    /// the whole plan cannot reach them, and leaving them out keeps its QPs small.
    fn inactive(&self) -> f64 {
        INACTIVE
    }
    /// Hard bounds on the step at `state` (joint limits, duration bounds), as QP rows.
    fn bounds(&self, state: &Self::State, qp: &mut Qp);
    /// The time stage (knot) variable `i` belongs to, `None` for one that spans many (a
    /// contact phase, a duration). A problem that stages its variables has its QPs solved by
    /// the structure-exploiting interior point; one that does not, by clarabel.
    fn stage(&self, _i: usize) -> Option<usize> {
        None
    }
    /// The Levenberg–Marquardt damping of variable `i`, relative to the others': a variable
    /// whose step the rows feel far more strongly than the rest's (a stage duration) needs
    /// more damping for the model to hold along it.
    fn damping_scale(&self, _i: usize) -> f64 {
        1.0
    }
    /// What variable `i` is, for trace lines.
    fn describe_var(&self, _i: usize) -> String {
        String::new()
    }
    /// Name in trace lines.
    fn name(&self) -> &'static str;
}

/// Solver settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Outer iterations (QP solves) allowed.
    pub max_iter: usize,
    /// Largest constraint violation accepted as feasible (m, or unitless for directions).
    pub tol: f64,
    /// First penalty weight.
    pub rho: f64,
    /// Largest penalty weight.
    pub rho_max: f64,
    /// First Levenberg–Marquardt damping.
    pub damping: f64,
    /// Interior-point iterations per QP.
    pub qp_iter: u32,
    /// Solve staged problems' QPs with the structured interior point, else with clarabel.
    /// The TO turns it on; the kinematic check keeps clarabel, whose small QPs it solves
    /// faster today and whose verdicts the reference plans were tuned on.
    pub structured: bool,
    /// `None`: stop at the first feasible iterate (the check and the TO). `Some(r)`: keep
    /// minimising the cost while feasible, until an accepted step changes it by less than the
    /// fraction `r` (for comparisons with optimisers that converge to a KKT point).
    pub optimality: Option<f64>,
    /// Solve each QP from the active set its linearisation predicts (rows at their bounds,
    /// constraints met) before the interior point ([`crate::qp::active`]). Off for the check
    /// and the TO: their QPs' sets rarely verify (36 of 1,353 over the check's bench plans,
    /// none of the first TO step's 25), and each miss costs four factorisations.
    pub active_set: bool,
    /// `Some(r)`: an adaptive ℓ∞ trust region on the step, at most `r`: half the step's
    /// length after a rejection, the part taken after a shortened step, doubled after a
    /// full one (reset with ρ). The exact
    /// penalty's step is not bounded by its damping (ρ·|∇c| outweighs it), so a problem whose
    /// QP holds every row ([`Nlp::inactive`]) needs one to keep its steps where the
    /// linearisation holds. Off for the whole-plan check and the TO.
    pub trust: Option<f64>,
    /// Iterations over which the violation, summed and largest, must fall by a tenth or the
    /// solve counts as stalled (ρ then grows, or the solve ends at `rho_max`).
    pub progress_window: usize,
    /// End a restoration whose violation creeps (over `progress_window`) as infeasible
    /// instead of raising ρ. While restoring, the merit is ρ·violation alone: a higher ρ
    /// scales the QP and the merit together, so the raise only resets the damping. For a
    /// solve that another follows when it fails (the TO's balanced start).
    pub end_creeping_restoration: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            max_iter: 120,
            tol: 2e-3,
            rho: 500.0,
            rho_max: 5e4,
            damping: 1e-2,
            qp_iter: 60,
            structured: false,
            optimality: None,
            active_set: false,
            trust: None,
            progress_window: WINDOW,
            end_creeping_restoration: false,
        }
    }
}

/// How a solve ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Every constraint within tolerance.
    Feasible,
    /// The violation stopped decreasing above tolerance at the largest penalty.
    Infeasible,
    /// The iteration limit came first.
    IterationLimit,
    /// A QP failed to solve.
    NumericalError,
}

/// Figures of a solve.
#[derive(Clone, Debug, Default)]
pub struct Info {
    /// QP solves.
    pub iterations: usize,
    /// Largest violation at the end.
    pub max_violation: f64,
    /// Wall time, s.
    pub solve_time: f64,
    /// QPs solved (steps and second-order corrections).
    pub qps: usize,
    /// Of those, the ones answered by their predicted active set ([`Settings::active_set`]).
    pub active_set_qps: usize,
    /// KKT factorisations over all QPs (each interior point's start and iterations, and the
    /// active set's tries): the solve's work, which unlike its time does not depend on the
    /// machine.
    pub factorisations: usize,
}

/// A solve's end: status, figures, the final state and its rows (for feedback).
pub struct Outcome<S> {
    /// Status.
    pub status: Status,
    /// Figures.
    pub info: Info,
    /// Final iterate.
    pub state: S,
    /// Constraint rows at the final iterate.
    pub rows: Vec<Row>,
}

/// Rejected steps in a row that count as a stall.
const STALL: usize = 5;

/// Iterations over which the violation, summed and largest, must fall by `PROGRESS`
/// (relative) or count as stalled.
const WINDOW: usize = 10;

/// Relative fall of the violation expected over `WINDOW` iterations.
const PROGRESS: f64 = 0.1;

/// The trust region's smallest radius ([`Settings::trust`]).
const MIN_RADIUS: f64 = 1e-4;

/// Inequality rows with more slack than this (m) are left out of the QP.
const INACTIVE: f64 = 0.05;

/// Below this largest violation the costs leave the QP and the merit: the steps become
/// least-change (damped) steps onto the linearised constraints. Near the end the cost terms
/// only pull along the constraint manifold, and that pull, not the constraints, is what made
/// the L1 merit reject full steps (the Maratos effect).
const RESTORE: f64 = 0.03;

/// Whether a feasibility solve at `rows` restores: the costs out of the QP and the merit
/// ([`RESTORE`]).
fn is_restoring(settings: &Settings, rows: &[Row]) -> bool {
    settings.optimality.is_none() && max_violation(rows) < RESTORE
}

/// The costs' value, `Σ ½ w r²`.
pub(crate) fn cost(costs: &[Square]) -> f64 {
    costs
        .iter()
        .map(|c| 0.5 * c.weight * c.value * c.value)
        .sum()
}

/// `costs` with their weights multiplied by `k`.
fn scaled(mut costs: Vec<Square>, k: f64) -> Vec<Square> {
    if k != 1.0 {
        for c in &mut costs {
            c.weight *= k;
        }
    }
    costs
}

/// Whether `a` and `b` are the same rows (kind, knot, constraint) in the same order, as a
/// second-order correction needs.
fn same_rows(a: &[Row], b: &[Row]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(r, t)| {
            r.eq == t.eq && r.label.knot == t.label.knot && r.label.what == t.label.what
        })
}

fn violation<P: Nlp>(p: &P, rows: &[Row]) -> f64 {
    rows.iter().map(|r| p.row_weight(r) * r.violation()).sum()
}

/// The largest violation among `rows`.
pub(crate) fn max_violation(rows: &[Row]) -> f64 {
    rows.iter().map(Row::violation).fold(0.0, f64::max)
}

/// The value of the QP's model of the merit at step `d`.
fn model_merit<P: Nlp>(p: &P, rows: &[Row], costs: &[Square], rho: f64, d: &[f64]) -> f64 {
    let lin = |v: f64, jac: &[(usize, f64)]| v + jac.iter().map(|&(i, x)| x * d[i]).sum::<f64>();
    let c: f64 = costs
        .iter()
        .map(|s| 0.5 * s.weight * lin(s.value, &s.jac).powi(2))
        .sum();
    let v: f64 = rows
        .iter()
        .map(|r| {
            let l = lin(r.value, &r.jac);
            p.row_weight(r) * if r.eq { l.abs() } else { (-l).max(0.0) }
        })
        .sum();
    c + rho * v
}

#[allow(clippy::too_many_arguments)]
fn build_qp<P: Nlp>(
    p: &P,
    state: &P::State,
    rows: &[Row],
    costs: &[Square],
    rho: f64,
    damping: f64,
    radius: Option<f64>,
    settings: &Settings,
) -> Qp {
    let n = p.n();
    let mut qp = Qp::new(n);
    let structured = settings.structured;
    if structured {
        for i in 0..n {
            qp.set_stage(i, p.stage(i));
        }
    }
    for s in costs {
        qp.add_square(&s.jac, s.value, s.weight);
    }
    for i in 0..n {
        qp.add_p(i, i, damping * p.damping_scale(i));
    }
    for r in rows {
        // An inequality satisfied by a wide margin cannot bind within a damped step.
        if p.hard(r) {
            if r.eq {
                qp.add_eq(r.jac.clone(), -r.value);
            } else {
                // v + a·d ≥ 0.
                qp.add_le(r.jac.iter().map(|&(i, x)| (i, -x)).collect(), r.value);
            }
            continue;
        }
        if !r.eq && r.value > p.inactive() {
            continue;
        }
        let t = qp.add_var();
        qp.add_c(t, rho * p.row_weight(r));
        if structured {
            qp.set_stage(t, r.jac.iter().filter_map(|&(i, _)| p.stage(i)).max());
        }
        let mut a = r.jac.clone();
        if r.eq {
            // |v + a·d| ≤ t; a row the step can meet binds on both sides (t = 0).
            a.push((t, -1.0));
            qp.add_le_binding(a, -r.value);
            let mut b: Vec<(usize, f64)> = r.jac.iter().map(|&(i, x)| (i, -x)).collect();
            b.push((t, -1.0));
            qp.add_le_binding(b, r.value);
        } else {
            // v + a·d + t ≥ 0, t ≥ 0.
            let mut b: Vec<(usize, f64)> = a.iter().map(|&(i, x)| (i, -x)).collect();
            b.push((t, -1.0));
            qp.add_le(b, r.value);
            qp.add_le_binding(vec![(t, -1.0)], 0.0);
        }
    }
    p.bounds(state, &mut qp);
    if let Some(r) = radius {
        for i in 0..n {
            qp.add_le(vec![(i, 1.0)], r);
            qp.add_le(vec![(i, -1.0)], r);
        }
    }
    qp.set_active_set(settings.active_set);
    qp
}

/// Solves `p` from `state`.
pub fn solve<P: Nlp>(p: &P, mut state: P::State, settings: &Settings) -> Outcome<P::State> {
    let t0 = Instant::now();
    let mut rho = settings.rho;
    let mut damping = settings.damping;
    let (mut rows, mut costs) = p.linearize(&state);
    let mut cost_scale = 1.0;
    let mut rescaled = false;
    let mut iterations = 0;
    let (mut qps, mut active_set_qps, mut factorisations) = (0, 0, 0);
    let mut rejected = 0;
    let mut radius = settings.trust;
    // The violation `WINDOW` iterations ago (reset with ρ): accepted steps that only creep
    // (damping climbing to keep them acceptable) are a stall too.
    let mut window = (0, violation(p, &rows), max_violation(&rows));
    // MOTIONDISCO_IK_TRACE=1 prints one line per iteration on stderr (for tuning).
    let trace = crate::ik::tracing();
    let mut status = Status::IterationLimit;
    // A feasibility check from a feasible start is done before its first QP.
    if settings.optimality.is_none() && max_violation(&rows) <= settings.tol {
        status = Status::Feasible;
    }
    while status == Status::IterationLimit && iterations < settings.max_iter {
        iterations += 1;
        // A minimisation near feasibility rescales the cost to order one: ρ then compares
        // with multipliers of that order, where a cost of order 1e-4 against ρ = 50 had the
        // merit reject the steps along the constraints (the Maratos effect) 1e-4 short of the
        // optimum.
        if settings.optimality.is_some() && !rescaled && max_violation(&rows) < RESTORE {
            let c = cost(&costs);
            if c > 0.0 {
                cost_scale = 1.0 / c;
                costs = scaled(costs, cost_scale);
            }
            rescaled = true;
        }
        // Minimising the cost to the end keeps the costs in the model throughout.
        let restoring = is_restoring(settings, &rows);
        let cost_before = cost(&costs);
        let merit_of = |rows: &[Row], costs: &[Square]| {
            let c = if restoring { 0.0 } else { cost(costs) };
            c + rho * violation(p, rows)
        };
        let merit = merit_of(&rows, &costs);
        let model_costs: &[Square] = if restoring { &[] } else { &costs };
        let tq = Instant::now();
        let mut qp = build_qp(
            p,
            &state,
            &rows,
            model_costs,
            rho,
            damping,
            radius,
            settings,
        );
        if settings.optimality.is_some() {
            qp.set_tolerances(crate::qp::TIGHT);
        }
        let (qs, sol, figures) = qp.solve_reporting(settings.qp_iter);
        qps += 1;
        active_set_qps += usize::from(figures.by_active_set);
        factorisations += figures.factorisations;
        if trace {
            eprintln!(
                "{} iter {iterations}: rows {} vars {} qp {:.1} ms rho {rho} damping {damping:.1e} violation sum {:.4} max {:.4}{}",
                p.name(),
                rows.len(),
                qp.n(),
                tq.elapsed().as_secs_f64() * 1e3,
                violation(p, &rows),
                max_violation(&rows),
                if restoring { " restoring" } else { "" }
            );
        }
        if qs != QpStatus::Solved {
            if damping < 1e6 {
                damping *= 10.0;
                continue;
            }
            status = Status::NumericalError;
            break;
        }
        let d = &sol[..p.n()];
        let predicted = merit - model_merit(p, &rows, model_costs, rho, d);
        if trace {
            eprintln!("  merit {merit:.5}, predicted decrease {predicted:.5}");
        }
        let step_norm = d.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        if trace {
            let (arg, _) = d.iter().enumerate().fold((0, 0.0f64), |(ai, am), (i, x)| {
                if x.abs() > am { (i, x.abs()) } else { (ai, am) }
            });
            eprintln!(
                "  largest step component: variable {arg} ({})",
                p.describe_var(arg)
            );
        }
        // Backtrack along the QP step before damping harder: a linearisation costs a few
        // milliseconds, a QP tens.
        let mut accepted = false;
        // The fraction of the step taken, when accepted.
        let mut taken = 1.0;
        if predicted > 0.0 {
            for alpha in [1.0, 0.5, 0.25] {
                let trial = p.step(&state, d, alpha);
                let cheap = p.values(&trial);
                let values_only = cheap.is_some();
                let (trial_rows, trial_costs) = cheap.unwrap_or_else(|| p.linearize(&trial));
                let trial_costs = scaled(trial_costs, cost_scale);
                let trial_merit = merit_of(&trial_rows, &trial_costs);
                if trace {
                    eprintln!(
                        "  alpha {alpha}: merit {merit:.5} -> {trial_merit:.5}, predicted {predicted:.5}, step {step_norm:.2e}"
                    );
                }
                // The model is convex along the step, so α·predicted bounds its decrease.
                if merit - trial_merit >= 0.1 * alpha * predicted {
                    (rows, costs) = if values_only {
                        let (r, c) = p.linearize(&trial);
                        (r, scaled(c, cost_scale))
                    } else {
                        (trial_rows, trial_costs)
                    };
                    state = trial;
                    accepted = true;
                    taken = alpha;
                    break;
                }
                // A minimisation's full step along curved constraints leaves them violated to
                // second order; a correction back onto them (the rows at the trial, their
                // gradients here) keeps the step's decrease (Nocedal & Wright, 18.3).
                if alpha == 1.0 && settings.optimality.is_some() && same_rows(&rows, &trial_rows) {
                    let soc: Vec<Row> = rows
                        .iter()
                        .zip(&trial_rows)
                        .map(|(r, t)| Row {
                            value: t.value,
                            ..r.clone()
                        })
                        .collect();
                    let mut qp = build_qp(p, &trial, &soc, &[], rho, damping, radius, settings);
                    qp.set_tolerances(crate::qp::TIGHT);
                    let (cs, c, figures) = qp.solve_reporting(settings.qp_iter);
                    qps += 1;
                    active_set_qps += usize::from(figures.by_active_set);
                    factorisations += figures.factorisations;
                    if cs == QpStatus::Solved {
                        let corrected = p.step(&trial, &c[..p.n()], 1.0);
                        let (cr, cc) = p.linearize(&corrected);
                        let cc = scaled(cc, cost_scale);
                        let corrected_merit = merit_of(&cr, &cc);
                        if trace {
                            eprintln!("  corrected: merit {merit:.5} -> {corrected_merit:.5}");
                        }
                        if merit - corrected_merit >= 0.1 * predicted {
                            (rows, costs) = (cr, cc);
                            state = corrected;
                            accepted = true;
                            break;
                        }
                    }
                }
            }
        }
        if let (Some(max), Some(r)) = (settings.trust, radius.as_mut()) {
            *r = match (accepted, taken == 1.0) {
                (true, true) => (2.0 * *r).min(max),
                (true, false) => (taken * step_norm).max(MIN_RADIUS),
                (false, _) => (0.5 * step_norm).max(MIN_RADIUS),
            };
        }
        if accepted {
            rejected = 0;
            damping = (damping / 3.0).max(1e-6);
            // A feasibility check stops at the first feasible iterate; a minimisation once
            // a feasible step no longer changes the cost.
            if max_violation(&rows) <= settings.tol {
                let now = cost(&costs);
                let done = settings
                    .optimality
                    .is_none_or(|r| (cost_before - now).abs() <= r * now.abs());
                if done {
                    status = Status::Feasible;
                    break;
                }
            }
        } else {
            rejected += 1;
            damping *= 4.0;
        }
        // Stalled: a negligible step, or five rejections in a row (the model no longer
        // predicts the merit, so more damping only shrinks the step).
        let minimising = settings.optimality.is_some() && max_violation(&rows) <= settings.tol;
        // A minimisation judges the predicted decrease against the cost's own scale.
        let small = match settings.optimality {
            Some(r) if minimising => predicted.abs() <= r * merit.abs(),
            _ => step_norm < 1e-5 || predicted.abs() < 1e-7 * (1.0 + merit),
        };
        let mut creeping = false;
        if iterations - window.0 >= settings.progress_window && !minimising {
            let (sum, max) = (violation(p, &rows), max_violation(&rows));
            creeping = sum > (1.0 - PROGRESS) * window.1 || max > (1.0 - PROGRESS) * window.2;
            window = (iterations, sum, max);
        }
        // A minimisation lets the damping grow on rejections until a step is accepted: the
        // merit rejects long steps along curved constraints, short ones it accepts.
        let stalled = rejected >= STALL && !minimising;
        if small || creeping || stalled || damping > 1e5 {
            window = (iterations, violation(p, &rows), max_violation(&rows));
            rejected = 0;
            if max_violation(&rows) <= settings.tol {
                status = Status::Feasible;
                break;
            }
            if rho >= settings.rho_max
                || (creeping && is_restoring(settings, &rows) && settings.end_creeping_restoration)
            {
                status = Status::Infeasible;
                break;
            }
            rho = (rho * 10.0).min(settings.rho_max);
            damping = settings.damping;
            radius = settings.trust;
        }
    }
    if status == Status::IterationLimit && max_violation(&rows) <= settings.tol {
        status = Status::Feasible;
    }
    let info = Info {
        iterations,
        max_violation: max_violation(&rows),
        solve_time: t0.elapsed().as_secs_f64(),
        qps,
        active_set_qps,
        factorisations,
    };
    Outcome {
        status,
        info,
        state,
        rows,
    }
}

/// Test support: gradients against central differences of the state update.
#[cfg(test)]
pub(crate) mod check {
    use super::Nlp;
    use crate::ik::problem::Row;

    /// A bump of every variable by a seeded uniform draw in ±`size`/2, to move a test off a
    /// symmetric warm start where gradients vanish by accident.
    pub fn bump<P: Nlp>(p: &P, state: &P::State, seed: u64, size: f64) -> P::State {
        let mut s = seed;
        let d: Vec<f64> = (0..p.n())
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * size
            })
            .collect();
        p.step(state, &d, 1.0)
    }

    /// The worst error, relative to `1 + |fd|`, of every kept row's and every cost's gradient
    /// along each of `vars`, with the row it is on.
    pub fn worst_gradient_error<P: Nlp>(
        p: &P,
        state: &P::State,
        vars: &[usize],
        keep: impl Fn(&Row) -> bool,
    ) -> (f64, String) {
        let (rows, costs) = p.linearize(state);
        let values = |s: &P::State| p.values(s).unwrap_or_else(|| p.linearize(s));
        let base: Vec<&Row> = rows.iter().filter(|r| keep(r)).collect();
        let along = |jac: &[(usize, f64)], i: usize| {
            jac.iter()
                .filter(|(j, _)| *j == i)
                .map(|(_, x)| x)
                .sum::<f64>()
        };
        let h = 1e-6;
        let mut worst = (0.0f64, String::new());
        for &i in vars {
            let mut e = vec![0.0; p.n()];
            e[i] = h;
            let (rp, cp) = values(&p.step(state, &e, 1.0));
            let (rm, cm) = values(&p.step(state, &e, -1.0));
            let rp: Vec<&Row> = rp.iter().filter(|r| keep(r)).collect();
            let rm: Vec<&Row> = rm.iter().filter(|r| keep(r)).collect();
            assert_eq!((rp.len(), rm.len()), (base.len(), base.len()));
            for (k, r) in base.iter().enumerate() {
                let fd = (rp[k].value - rm[k].value) / (2.0 * h);
                let an = along(&r.jac, i);
                let err = (fd - an).abs() / (1.0 + fd.abs());
                if err > worst.0 {
                    worst = (
                        err,
                        format!("row {k} {:?} var {i}: fd {fd} analytic {an}", r.label),
                    );
                }
            }
            for (k, c) in costs.iter().enumerate() {
                let fd = (cp[k].value - cm[k].value) / (2.0 * h);
                let an = along(&c.jac, i);
                let err = (fd - an).abs() / (1.0 + fd.abs());
                if err > worst.0 {
                    worst = (err, format!("cost {k} var {i}: fd {fd} analytic {an}"));
                }
            }
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ik::problem::{Label, What};

    /// min (x − 2)² + (y − 1)² on the unit circle: the optimum is (2, 1)/√5 with cost
    /// (√5 − 1)², the cost scaled by `k`.
    struct Circle {
        k: f64,
    }

    impl Nlp for Circle {
        type State = Vec<f64>;
        fn n(&self) -> usize {
            2
        }
        fn linearize(&self, s: &Vec<f64>) -> (Vec<Row>, Vec<Square>) {
            let (x, y) = (s[0], s[1]);
            let label = Label {
                knot: 0,
                channel: None,
                env_id: None,
                what: What::Reach,
            };
            let row = Row {
                value: x * x + y * y - 1.0,
                jac: vec![(0, 2.0 * x), (1, 2.0 * y)],
                eq: true,
                label,
            };
            let sq = |value, i| Square {
                value,
                jac: vec![(i, 1.0)],
                weight: 2.0 * self.k,
            };
            (vec![row], vec![sq(x - 2.0, 0), sq(y - 1.0, 1)])
        }
        fn step(&self, s: &Vec<f64>, d: &[f64], scale: f64) -> Vec<f64> {
            vec![s[0] + scale * d[0], s[1] + scale * d[1]]
        }
        fn bounds(&self, _: &Vec<f64>, _: &mut Qp) {}
        fn name(&self) -> &'static str {
            "circle"
        }
    }

    /// min (x − 1)² + (y − 1)² with y damped `scale` times harder than x.
    struct Bowl {
        scale: f64,
    }

    impl Nlp for Bowl {
        type State = Vec<f64>;
        fn n(&self) -> usize {
            2
        }
        fn linearize(&self, s: &Vec<f64>) -> (Vec<Row>, Vec<Square>) {
            let sq = |value, i| Square {
                value,
                jac: vec![(i, 1.0)],
                weight: 2.0,
            };
            (vec![], vec![sq(s[0] - 1.0, 0), sq(s[1] - 1.0, 1)])
        }
        fn step(&self, s: &Vec<f64>, d: &[f64], scale: f64) -> Vec<f64> {
            vec![s[0] + scale * d[0], s[1] + scale * d[1]]
        }
        fn bounds(&self, _: &Vec<f64>, _: &mut Qp) {}
        fn damping_scale(&self, i: usize) -> f64 {
            if i == 1 { self.scale } else { 1.0 }
        }
        fn name(&self) -> &'static str {
            "bowl"
        }
    }

    /// One equality row `0.01 (1 + 1/(1 + x))`, met nowhere: its violation falls toward 0.01
    /// ever more slowly, inside the restoration's band from the start.
    struct Floor;

    impl Nlp for Floor {
        type State = Vec<f64>;
        fn n(&self) -> usize {
            1
        }
        fn linearize(&self, s: &Vec<f64>) -> (Vec<Row>, Vec<Square>) {
            let r = 1.0 / (1.0 + s[0]);
            let row = Row {
                value: 0.01 * (1.0 + r),
                jac: vec![(0, -0.01 * r * r)],
                eq: true,
                label: Label {
                    knot: 0,
                    channel: None,
                    env_id: None,
                    what: What::Reach,
                },
            };
            (vec![row], vec![])
        }
        fn step(&self, s: &Vec<f64>, d: &[f64], scale: f64) -> Vec<f64> {
            vec![s[0] + scale * d[0]]
        }
        fn bounds(&self, _: &Vec<f64>, _: &mut Qp) {}
        fn name(&self) -> &'static str {
            "floor"
        }
    }

    /// A restoration that creeps raises ρ to its cap before it ends; with
    /// `end_creeping_restoration` it ends at its first creeping window.
    #[test]
    fn a_creeping_restoration_ends_at_its_first_window_when_asked() {
        let base = Settings::default();
        let full = solve(&Floor, vec![0.0], &base);
        let settings = Settings {
            end_creeping_restoration: true,
            ..base.clone()
        };
        let ended = solve(&Floor, vec![0.0], &settings);
        assert_eq!(full.status, Status::Infeasible);
        assert_eq!(ended.status, Status::Infeasible);
        // The first window compares with the start, where the violation was 0.02.
        assert!(
            ended.info.iterations <= 2 * WINDOW,
            "{} iterations",
            ended.info.iterations
        );
        // Without it ρ rises to its cap (500 to 5e4), where the next creeping window ends it.
        assert!(
            full.info.iterations >= ended.info.iterations + WINDOW,
            "{} against {}",
            full.info.iterations,
            ended.info.iterations
        );
        // Both stop on the floor, not short of it.
        for out in [&full, &ended] {
            assert!(
                out.info.max_violation < 0.0101,
                "{}",
                out.info.max_violation
            );
        }
    }

    /// The QP's step along a variable shrinks with its damping scale as Levenberg–Marquardt
    /// says: `d = g / (1 + μ s / 2)` for the cost `(x + d − 1)²` and damping `½ μ s d²`.
    #[test]
    fn a_variable_damped_harder_takes_the_shorter_step() {
        let mu = 1.0;
        for scale in [1.0, 100.0] {
            let p = Bowl { scale };
            let state = vec![0.0, 0.0];
            let (rows, costs) = p.linearize(&state);
            let qp = build_qp(
                &p,
                &state,
                &rows,
                &costs,
                1.0,
                mu,
                None,
                &Settings::default(),
            );
            let (status, d) = qp.solve(60);
            assert_eq!(status, QpStatus::Solved);
            let expect = |s: f64| 1.0 / (1.0 + 0.5 * mu * s);
            assert!((d[0] - expect(1.0)).abs() < 1e-6, "{d:?}");
            assert!((d[1] - expect(scale)).abs() < 1e-6, "scale {scale}: {d:?}");
        }
    }

    /// With a trust region each component of the QP's step stays within its radius, where
    /// the damped step alone goes most of the way to the minimum.
    #[test]
    fn the_trust_region_bounds_every_component_of_the_step() {
        let p = Bowl { scale: 1.0 };
        let state = vec![0.0, 0.0];
        let (rows, costs) = p.linearize(&state);
        let settings = Settings::default();
        let free = build_qp(&p, &state, &rows, &costs, 1.0, 1e-2, None, &settings);
        let bounded = build_qp(&p, &state, &rows, &costs, 1.0, 1e-2, Some(0.1), &settings);
        let (_, d) = free.solve(60);
        assert!(d.iter().all(|x| *x > 0.9), "{d:?}");
        let (status, d) = bounded.solve(60);
        assert_eq!(status, QpStatus::Solved);
        assert!(d.iter().all(|x| (*x - 0.1).abs() < 1e-4), "{d:?}");
    }

    /// From far off the circle, a solve whose steps the trust region bounds still reaches
    /// it, in more steps than the unbounded solve: 2.04 m at most 0.5 a component a step.
    #[test]
    fn a_trust_region_solve_reaches_the_constraint_in_bounded_steps() {
        let p = Circle { k: 1.0 };
        let start = vec![3.0, 0.5];
        let free = solve(&p, start.clone(), &Settings::default());
        let settings = Settings {
            trust: Some(0.5),
            ..Settings::default()
        };
        let out = solve(&p, start, &settings);
        assert_eq!(
            (free.status, out.status),
            (Status::Feasible, Status::Feasible)
        );
        let r = out.state[0].hypot(out.state[1]);
        assert!((r - 1.0).abs() <= settings.tol, "radius {r}");
        assert!(
            out.info.iterations >= 3 && out.info.iterations > free.info.iterations,
            "{} QPs bounded, {} free",
            out.info.iterations,
            free.info.iterations
        );
    }

    /// A feasibility check that starts feasible stops before its first QP, where it is.
    #[test]
    fn a_feasible_start_takes_no_qp() {
        let p = Circle { k: 1.0 };
        let out = solve(&p, vec![0.6, 0.8], &Settings::default());
        assert_eq!(out.status, Status::Feasible);
        assert_eq!((out.info.iterations, out.info.factorisations), (0, 0));
        assert_eq!(out.state, vec![0.6, 0.8]);
    }

    #[test]
    fn a_minimisation_reaches_the_optimum_where_a_feasibility_check_stops_short() {
        let best = (5f64.sqrt() - 1.0).powi(2);
        let at = [2.0 / 5f64.sqrt(), 1.0 / 5f64.sqrt()];
        // A cost of order 1e-4, as the TO's jerk, is where ρ = 500 met the Maratos effect.
        for k in [1.0, 1e-4] {
            let p = Circle { k };
            let start = vec![0.6, 0.8];
            let first = solve(&p, start.clone(), &Settings::default());
            assert_eq!(first.status, Status::Feasible);
            let (_, c) = p.linearize(&first.state);
            let first_cost = cost(&c) / k;
            let opt = Settings {
                optimality: Some(1e-10),
                tol: 1e-8,
                ..Settings::default()
            };
            let out = solve(&p, start, &opt);
            assert_eq!(out.status, Status::Feasible, "k {k}");
            let (_, c) = p.linearize(&out.state);
            let got = cost(&c) / k;
            assert!(
                (got - best).abs() < 1e-7 * best,
                "k {k}: cost {got}, optimum {best}"
            );
            assert!(
                (out.state[0] - at[0]).abs() < 1e-5 && (out.state[1] - at[1]).abs() < 1e-5,
                "k {k}: {:?}",
                out.state
            );
            // Stopping at the first feasible point leaves the cost well above the optimum.
            assert!(
                first_cost > best * 1.01,
                "k {k}: first feasible cost {first_cost}"
            );
        }
    }
}
