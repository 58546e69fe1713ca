//! The exact-penalty SQP (trust by Levenberg–Marquardt damping) over the whole prefix, with
//! clarabel solving each QP. Constraint rows enter the QP with L1 slacks, so every QP is
//! feasible and the merit `cost + ρ·Σ violation` decides steps; ρ grows while constraints
//! stay violated. Feasible means every row within `tol` at the end.

use std::time::Instant;

use super::problem::{Problem, Row, Square, State};
use crate::qp::{Qp, QpStatus};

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
    /// Clarabel iterations per QP.
    pub qp_iter: u32,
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
}

/// A solve's end: status, figures, the final state and its rows (for feedback).
pub struct Outcome {
    /// Status.
    pub status: Status,
    /// Figures.
    pub info: Info,
    /// Final iterate.
    pub state: State,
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

/// Joints closer than this to a limit (rad or m) get a limit row in the QP.
const LIMIT_NEAR: f64 = 0.3;

/// Inequality rows with more slack than this (m) are left out of the QP.
const INACTIVE: f64 = 0.05;

/// Below this largest violation the costs leave the QP and the merit: the steps become
/// least-change (damped) steps onto the linearised constraints. Near the end the cost terms
/// only pull along the constraint manifold, and that pull, not the constraints, is what made
/// the L1 merit reject full steps (the Maratos effect).
const RESTORE: f64 = 0.03;

fn cost(costs: &[Square]) -> f64 {
    costs
        .iter()
        .map(|c| 0.5 * c.weight * c.value * c.value)
        .sum()
}

fn violation(p: &Problem, rows: &[Row]) -> f64 {
    rows.iter().map(|r| p.row_weight(r) * r.violation()).sum()
}

fn max_violation(rows: &[Row]) -> f64 {
    rows.iter().map(Row::violation).fold(0.0, f64::max)
}

/// The value of the QP's model of the merit at step `d`.
fn model_merit(p: &Problem, rows: &[Row], costs: &[Square], rho: f64, d: &[f64]) -> f64 {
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

fn build_qp(
    p: &Problem,
    state: &State,
    rows: &[Row],
    costs: &[Square],
    rho: f64,
    damping: f64,
) -> Qp {
    let n = p.vars.n;
    let mut qp = Qp::new(n);
    for s in costs {
        qp.add_square(&s.jac, s.value, s.weight);
    }
    for i in 0..n {
        qp.add_p(i, i, damping);
    }
    for r in rows {
        // An inequality satisfied by a wide margin cannot bind within a damped step.
        if !r.eq && r.value > INACTIVE {
            continue;
        }
        let t = qp.add_var();
        qp.add_c(t, rho * p.row_weight(r));
        let mut a = r.jac.clone();
        if r.eq {
            // |v + a·d| ≤ t.
            a.push((t, -1.0));
            qp.add_le(a, -r.value);
            let mut b: Vec<(usize, f64)> = r.jac.iter().map(|&(i, x)| (i, -x)).collect();
            b.push((t, -1.0));
            qp.add_le(b, r.value);
        } else {
            // v + a·d + t ≥ 0, t ≥ 0.
            let mut b: Vec<(usize, f64)> = a.iter().map(|&(i, x)| (i, -x)).collect();
            b.push((t, -1.0));
            qp.add_le(b, r.value);
            qp.add_le(vec![(t, -1.0)], 0.0);
        }
    }
    // Joint limits, hard.
    let m = p.model;
    for k in 0..p.vars.knots {
        for j in 0..m.njoints() {
            let i = p.vars.robot(k, m.idx_v(j));
            let x = state.q[k][m.idx_q(j)];
            // Far from its limits a joint cannot reach them in one damped step, and `step`
            // clamps anyway: only joints near a limit get a row.
            if m.upper[j].is_finite() && m.upper[j] - x < LIMIT_NEAR {
                qp.add_le(vec![(i, 1.0)], m.upper[j] - x);
            }
            if m.lower[j].is_finite() && x - m.lower[j] < LIMIT_NEAR {
                qp.add_le(vec![(i, -1.0)], x - m.lower[j]);
            }
        }
    }
    qp
}

/// Solves `p` from `state`.
pub fn solve(p: &Problem, mut state: State, settings: &Settings) -> Outcome {
    let t0 = Instant::now();
    let mut rho = settings.rho;
    let mut damping = settings.damping;
    let (mut rows, mut costs) = p.linearize(&state);
    let mut iterations = 0;
    let mut rejected = 0;
    // The violation `WINDOW` iterations ago (reset with ρ): accepted steps that only creep
    // (damping climbing to keep them acceptable) are a stall too.
    let mut window = (0, violation(p, &rows), max_violation(&rows));
    // MOTIONDISCO_IK_TRACE=1 prints one line per iteration on stderr (for tuning).
    let trace = super::tracing();
    let mut status = Status::IterationLimit;
    while iterations < settings.max_iter {
        iterations += 1;
        let restoring = max_violation(&rows) < RESTORE;
        let merit_of = |rows: &[Row], costs: &[Square]| {
            let c = if restoring { 0.0 } else { cost(costs) };
            c + rho * violation(p, rows)
        };
        let merit = merit_of(&rows, &costs);
        let model_costs: &[Square] = if restoring { &[] } else { &costs };
        let tq = Instant::now();
        let qp = build_qp(p, &state, &rows, model_costs, rho, damping);
        let (qs, sol) = qp.solve(settings.qp_iter);
        if trace {
            eprintln!(
                "ik iter {iterations}: rows {} vars {} qp {:.1} ms rho {rho} damping {damping:.1e} violation sum {:.4} max {:.4}{}",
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
        let d = &sol[..p.vars.n];
        let predicted = merit - model_merit(p, &rows, model_costs, rho, d);
        let step_norm = d.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        // Backtrack along the QP step before damping harder: a linearisation costs a few
        // milliseconds, a QP tens.
        let mut accepted = false;
        if predicted > 0.0 {
            for alpha in [1.0, 0.5, 0.25] {
                let trial = p.step(&state, d, alpha);
                let (trial_rows, trial_costs) = p.linearize(&trial);
                let trial_merit = merit_of(&trial_rows, &trial_costs);
                // The model is convex along the step, so α·predicted bounds its decrease.
                if merit - trial_merit >= 0.1 * alpha * predicted {
                    state = trial;
                    rows = trial_rows;
                    costs = trial_costs;
                    accepted = true;
                    break;
                }
            }
        }
        if accepted {
            rejected = 0;
            damping = (damping / 3.0).max(1e-6);
            // A feasibility check: stop at the first feasible iterate.
            if max_violation(&rows) <= settings.tol {
                status = Status::Feasible;
                break;
            }
        } else {
            rejected += 1;
            damping *= 4.0;
        }
        // Stalled: a negligible step, or five rejections in a row (the model no longer
        // predicts the merit, so more damping only shrinks the step).
        let small = step_norm < 1e-5 || predicted.abs() < 1e-7 * (1.0 + merit);
        let mut creeping = false;
        if iterations - window.0 >= WINDOW {
            let (sum, max) = (violation(p, &rows), max_violation(&rows));
            creeping = sum > (1.0 - PROGRESS) * window.1 || max > (1.0 - PROGRESS) * window.2;
            window = (iterations, sum, max);
        }
        if small || creeping || rejected >= STALL || damping > 1e5 {
            window = (iterations, violation(p, &rows), max_violation(&rows));
            rejected = 0;
            if max_violation(&rows) <= settings.tol {
                status = Status::Feasible;
                break;
            }
            if rho >= settings.rho_max {
                status = Status::Infeasible;
                break;
            }
            rho = (rho * 10.0).min(settings.rho_max);
            damping = settings.damping;
        }
    }
    if status == Status::IterationLimit && max_violation(&rows) <= settings.tol {
        status = Status::Feasible;
    }
    let info = Info {
        iterations,
        max_violation: max_violation(&rows),
        solve_time: t0.elapsed().as_secs_f64(),
    };
    Outcome {
        status,
        info,
        state,
        rows,
    }
}
