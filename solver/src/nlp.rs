//! A primal-dual interior point for a whole nonlinear program (the TO), after IPOPT
//! (Wächter and Biegler 2006) and the stagewise solvers fatrop and Hippo: one factorisation of
//! the chain-structured Newton system ([`crate::qp::frontal`]) per iteration, a monotone
//! barrier update, a filter line search with a second-order correction, and a feasibility
//! restoration phase.
//!
//! The program is an [`Nlp`]: rows `c(x) = 0` or `c(x) ≥ 0` and least-squares costs, both
//! with their Jacobians, on a state that [`Nlp::step`] moves. Every row but those
//! [`Nlp::elastic`] names (smoothed L1 penalties) is a constraint: equalities keep their multipliers in the Newton system, inequalities (and the bounds of
//! [`Nlp::bounds`]) a slack and a multiplier, condensed into the Hessian. The Hessian is the
//! costs' Gauss–Newton term with a Levenberg–Marquardt damping that adapts like a trust
//! region, so the system is quasi-definite and needs no inertia correction. Restoration
//! minimises the rows' L1 violation, smoothed (pseudo-Huber) over the barrier's scale.

use std::collections::HashMap;
use std::time::Instant;

use crate::ik::problem::{Label, Row, Square, What};
use crate::qp::Linear;
use crate::qp::Qp;
use crate::qp::ipm::{Kkt, Problem as KktProblem};
use crate::sqp::{self, Info, Nlp, Outcome, Status};

/// Interior-point settings.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Newton iterations allowed (restoration's included).
    pub max_iter: usize,
    /// Largest violation of any row accepted as converged (m, or unitless for directions).
    pub tol: f64,
    /// Weight of a row's L1 violation in restoration's objective, per unit of violation: it
    /// sets the smoothing's width `μ / ρ` (a tenth of a millimetre at the first barrier).
    pub rho: f64,
    /// First barrier parameter.
    pub mu_init: f64,
    /// The barrier parameter at which a feasible point on the central path ends the solve.
    pub mu_final: f64,
    /// First Levenberg–Marquardt damping (per unit of [`Nlp::damping_scale`]): the
    /// Gauss–Newton Hessian is singular along variables no cost or active row curves, and an
    /// L1 penalty is linear away from its kink, so the step needs a trust region; the damping
    /// is that region, shrunk after a full step and grown after a shortened one.
    pub damping: f64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            max_iter: 150,
            // The kinematic check's tolerance: what "a row holds" means throughout.
            tol: 2e-3,
            rho: 1e3,
            mu_init: 0.1,
            mu_final: 1e-4,
            damping: 1e-2,
        }
    }
}

/// How a row enters the program.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// A hard equality, with a multiplier in the Newton system.
    Eq,
    /// A hard inequality `c − s = 0`, `s ≥ 0`.
    Ineq,
    /// A soft equality (elastic, or in restoration): the L1 penalty `ρ |c|`, smoothed.
    SoftEq,
    /// A soft inequality: the L1 penalty `ρ max(0, −c)`, smoothed.
    SoftIneq,
}

/// The identity of a hard inequality across iterations, whose slack and multiplier persist:
/// a labelled row by its label and its place among rows of that label, a bound by its
/// variable and side.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Key {
    Row(usize, Option<usize>, Option<u32>, What, usize),
    Bound(usize, bool),
}

/// IPOPT's fraction-to-the-boundary floor, filter margins, switching rule and Armijo factor
/// (Wächter and Biegler 2006, section 3 and table 1: τ_min, γ_θ, γ_φ, δ, s_θ, s_φ, η_φ).
const TAU_MIN: f64 = 0.99;
const GAMMA_THETA: f64 = 1e-5;
const GAMMA_PHI: f64 = 1e-5;
const SWITCH_DELTA: f64 = 1.0;
const S_THETA: f64 = 1.1;
const S_PHI: f64 = 2.3;
const ETA_PHI: f64 = 1e-4;
/// The barrier update: μ ← min(κ_μ μ, μ^θ_μ) once the barrier problem is solved to κ_ε μ.
const KAPPA_MU: f64 = 0.2;
const THETA_MU: f64 = 1.5;
const KAPPA_EPS: f64 = 10.0;
/// The next barrier parameter, no smaller than `mu_final`.
fn next_mu(mu: f64, mu_final: f64) -> f64 {
    (KAPPA_MU * mu).min(mu.powf(THETA_MU)).max(mu_final)
}

/// Multipliers are kept within this factor of μ / s (IPOPT's κ_Σ).
const KAPPA_SIGMA: f64 = 1e10;
/// Scale of multipliers beyond which the dual error is measured relative to them (s_max).
const S_MAX: f64 = 100.0;
/// How far inside its bound a new slack starts (IPOPT's κ₁).
const BOUND_PUSH: f64 = 1e-2;

/// Bounds of the Levenberg–Marquardt damping (per unit of [`Nlp::damping_scale`]): below
/// the first the step is the Newton step to machine precision for unit-scaled variables; above
/// the second a step of the program's variables (m, rad, N·s) is far below its tolerance.
const MIN_DAMPING: f64 = 1e-8;
const MAX_DAMPING: f64 = 1e8;

/// `ψ(c)`, `ψ'`, `ψ''` of a soft equality: `ρ |c|` smoothed over `ε` (pseudo-Huber,
/// `ρ (√(c² + ε²) − ε)`), exact as `ε → 0`, convex, its slope within `ρ`.
fn soft_eq(c: f64, eps: f64, rho: f64) -> (f64, f64, f64) {
    let r = c.hypot(eps);
    // √(c² + ε²) − ε without cancellation for |c| ≪ ε.
    let psi = rho * c * c / (r + eps);
    (psi, rho * c / r, rho * eps * eps / (r * r * r))
}

/// `ψ(c)`, `ψ'`, `ψ''` of a soft inequality: `ρ max(0, −c)` smoothed over `ε`,
/// `ρ (√(c² + ε²) − c) / 2`, which vanishes far inside (so a row the problem drops once far
/// from binding takes nothing from the objective with it).
fn soft_ineq(c: f64, eps: f64, rho: f64) -> (f64, f64, f64) {
    let r = c.hypot(eps);
    // (r − c) without cancellation for c ≫ ε.
    let gap = if c > 0.0 { eps * eps / (r + c) } else { r - c };
    (
        0.5 * rho * gap,
        0.5 * rho * (c / r - 1.0),
        0.5 * rho * eps * eps / (r * r * r),
    )
}

/// A soft row's penalty at barrier `μ` and weight `ρ`: smoothed over `ε = μ / ρ`, so that
/// the smoothing moves the objective by at most `μ` per row, as the barrier moves it.
fn soft(kind: Kind, c: f64, mu: f64, rho: f64) -> (f64, f64, f64) {
    match kind {
        Kind::SoftEq => soft_eq(c, mu / rho, rho),
        _ => soft_ineq(c, mu / rho, rho),
    }
}

/// The rows of a point: the program's, then its bounds as hard inequalities.
struct Point<S> {
    state: S,
    rows: Vec<Row>,
    costs: Vec<Square>,
    kinds: Vec<Kind>,
    /// Per row, its key when it is a hard inequality.
    keys: Vec<Option<Key>>,
    /// Rows of the program (the rest are bounds).
    own: usize,
}

/// The bounds of [`Nlp::bounds`] at `state` as rows `b − a·δ ≥ 0`.
fn bound_rows<P: Nlp>(p: &P, state: &P::State) -> Vec<Row> {
    let mut qp = Qp::new(p.n());
    p.bounds(state, &mut qp);
    qp.le_rows()
        .iter()
        .map(|(a, b)| Row {
            value: *b,
            jac: a.iter().map(|&(i, x)| (i, -x)).collect(),
            eq: false,
            label: Label {
                knot: 0,
                channel: None,
                env_id: None,
                what: What::PositionLimit,
            },
        })
        .collect()
}

fn point<P: Nlp>(
    p: &P,
    state: P::State,
    rows: Vec<Row>,
    costs: Vec<Square>,
    restoring: bool,
) -> Point<P::State> {
    let own = rows.len();
    let mut rows = rows;
    rows.extend(bound_rows(p, &state));
    let mut seen: HashMap<(usize, Option<usize>, Option<u32>, What), usize> = HashMap::new();
    let mut kinds = Vec::with_capacity(rows.len());
    let mut keys = Vec::with_capacity(rows.len());
    for (r, row) in rows.iter().enumerate() {
        let bound = r >= own;
        // A row is a constraint, so the Newton step meets its linearisation, unless the
        // problem names it elastic; restoration minimises the rows' violation instead, the
        // bounds kept.
        let soft = !bound && (restoring || p.elastic(row));
        let kind = match (bound, soft, row.eq) {
            (true, _, _) => Kind::Ineq,
            (false, true, true) => Kind::SoftEq,
            (false, true, false) => Kind::SoftIneq,
            (false, false, true) => Kind::Eq,
            (false, false, false) => Kind::Ineq,
        };
        kinds.push(kind);
        keys.push((kind == Kind::Ineq).then(|| {
            if bound {
                let (i, x) = row.jac.first().copied().unwrap_or((usize::MAX, 0.0));
                Key::Bound(i, x < 0.0)
            } else {
                let l = &row.label;
                let id = (l.knot, l.channel, l.env_id, l.what.clone());
                let k = seen.entry(id.clone()).or_insert(0);
                *k += 1;
                Key::Row(id.0, id.1, id.2, id.3, *k)
            }
        }));
    }
    Point {
        state,
        rows,
        costs,
        kinds,
        keys,
        own,
    }
}

/// The largest violation of the program's own rows (not the bounds).
fn max_violation<S>(pt: &Point<S>) -> f64 {
    sqp::max_violation(&pt.rows[..pt.own])
}

/// The filter's measures at a point: hard rows' violation θ and the barrier objective φ.
fn measures<P: Nlp, S>(
    p: &P,
    pt: &Point<S>,
    slack: &[f64],
    mu: f64,
    rho: f64,
    cost_scale: f64,
) -> (f64, f64) {
    let mut theta = 0.0;
    let mut phi = cost_scale * sqp::cost(&pt.costs);
    for (r, row) in pt.rows.iter().enumerate() {
        let c = row.value;
        match pt.kinds[r] {
            Kind::Eq => theta += c.abs(),
            Kind::Ineq => {
                theta += (c - slack[r]).abs();
                phi -= mu * slack[r].ln();
            }
            Kind::SoftEq | Kind::SoftIneq => {
                phi += soft(pt.kinds[r], c, mu, rho * p.row_weight(row)).0
            }
        }
    }
    (theta, phi)
}

/// Per hard inequality, its slack and multiplier.
type Duals = HashMap<Key, (f64, f64)>;

/// The slacks and multipliers of `pt`'s rows: kept for the rows seen before, and for a new
/// row its value pushed `floor` inside, with the multiplier on the central path.
fn slacks<S>(pt: &Point<S>, duals: &Duals, mu: f64, floor: f64) -> (Vec<f64>, Vec<f64>) {
    let mut s = vec![0.0; pt.rows.len()];
    let mut z = vec![0.0; pt.rows.len()];
    for (r, key) in pt.keys.iter().enumerate() {
        let Some(key) = key else { continue };
        let (sr, zr) = duals.get(key).copied().unwrap_or_else(|| {
            let sr = pt.rows[r].value.max(floor);
            (sr, mu / sr)
        });
        s[r] = sr;
        z[r] = zr;
    }
    (s, z)
}

/// The Newton step at a point, and what the line search and the next iteration need of it.
struct Step {
    dx: Vec<f64>,
    /// Per row, the hard inequality's slack and multiplier steps.
    ds: Vec<f64>,
    dz: Vec<f64>,
    /// The hard equalities' multipliers after the step.
    lambda: Vec<f64>,
    /// The directional derivative of φ along the step.
    dphi: f64,
}

/// Everything the Newton system of one point needs, assembled once: a second-order
/// correction solves it again with another right-hand side.
struct System {
    n: usize,
    p: Vec<(usize, usize, f64)>,
    grad: Vec<f64>,
    eq: Vec<Linear>,
    le: Vec<Linear>,
    weight: Vec<f64>,
    /// Per condensed row, the row; per equality row, the row.
    le_row: Vec<usize>,
    eq_row: Vec<usize>,
    stage: Vec<Option<usize>>,
    /// The condensed rows' contributions to the right-hand side, `J_Iᵀ (z + w β)`.
    ineq_rhs: Vec<f64>,
    /// Per variable, its Levenberg–Marquardt damping.
    damping: Vec<f64>,
}

fn assemble<P: Nlp, S>(
    p: &P,
    pt: &Point<S>,
    s: &[f64],
    z: &[f64],
    mu: f64,
    rho: f64,
    cost_scale: f64,
    damping: f64,
) -> System {
    let n = p.n();
    let mut sys = System {
        n,
        p: Vec::new(),
        grad: vec![0.0; n],
        eq: Vec::new(),
        le: Vec::new(),
        weight: Vec::new(),
        le_row: Vec::new(),
        eq_row: Vec::new(),
        stage: (0..n).map(|i| p.stage(i)).collect(),
        ineq_rhs: vec![0.0; n],
        damping: (0..n).map(|i| damping * p.damping_scale(i)).collect(),
    };
    for sq in &pt.costs {
        crate::qp::add_square(
            &mut sys.p,
            &mut sys.grad,
            &sq.jac,
            sq.value,
            cost_scale * sq.weight,
        );
    }
    for (r, row) in pt.rows.iter().enumerate() {
        let c = row.value;
        let (slope, curvature) = match pt.kinds[r] {
            Kind::Eq => {
                sys.eq.push((row.jac.clone(), -c));
                sys.eq_row.push(r);
                continue;
            }
            Kind::Ineq => {
                // z + w β with w = z/s and β = μ/z − c: the multiplier the linearised
                // complementarity predicts at δ = 0.
                let w = z[r] / s[r];
                let target = z[r] + w * (mu / z[r] - c);
                for &(i, a) in &row.jac {
                    sys.ineq_rhs[i] += a * target;
                }
                (0.0, w)
            }
            Kind::SoftEq | Kind::SoftIneq => {
                let (_, d1, d2) = soft(pt.kinds[r], c, mu, rho * p.row_weight(row));
                (d1, d2)
            }
        };
        for &(i, a) in &row.jac {
            sys.grad[i] += slope * a;
        }
        sys.le.push((row.jac.clone(), 0.0));
        sys.weight.push(curvature);
        sys.le_row.push(r);
    }
    sys
}

/// Solves the Newton system, its Hessian damped, for the equality rows' right-hand side
/// `eq_rhs` (`−c_E`, or a correction's); `None` when the solution is not finite.
fn newton(sys: &System, eq_rhs: &[f64]) -> Option<Vec<f64>> {
    let mut pm = sys.p.clone();
    for i in 0..sys.n {
        pm.push((i, i, sys.damping[i]));
    }
    let pr = KktProblem {
        n: sys.n,
        p: &pm,
        c: &sys.grad,
        eq: &sys.eq,
        le: &sys.le,
        stage: &sys.stage,
    };
    let kkt = Kkt::new(&pr);
    // The Hessian is positive definite (Gauss–Newton, condensed rows and the damping), so
    // the system is quasi-definite: a pivot the factor regularises belongs to dependent rows
    // (their −δ_c), not to a wrong inertia.
    let f = kkt.factor(&sys.weight, None);
    let mut rhs = vec![0.0; sys.n + sys.eq.len()];
    for i in 0..sys.n {
        rhs[i] = -sys.grad[i] + sys.ineq_rhs[i];
    }
    rhs[sys.n..].copy_from_slice(eq_rhs);
    let sol = f.solve(&rhs);
    sol.iter().all(|v| v.is_finite()).then_some(sol)
}

/// The step's parts from the Newton solution.
fn unpack<S>(sys: &System, pt: &Point<S>, s: &[f64], z: &[f64], mu: f64, sol: &[f64]) -> Step {
    let n = sys.n;
    let dx = sol[..n].to_vec();
    let lambda = sol[n..].iter().map(|v| -v).collect();
    let (mut ds, mut dz) = (vec![0.0; pt.rows.len()], vec![0.0; pt.rows.len()]);
    let mut dphi: f64 = sys.grad.iter().zip(&dx).map(|(g, d)| g * d).sum();
    for (r, row) in pt.rows.iter().enumerate() {
        if pt.kinds[r] != Kind::Ineq {
            continue;
        }
        let jd: f64 = row.jac.iter().map(|&(i, a)| a * dx[i]).sum();
        ds[r] = row.value + jd - s[r];
        dz[r] = (mu - z[r] * s[r] - z[r] * ds[r]) / s[r];
        dphi -= mu * ds[r] / s[r];
    }
    Step {
        dx,
        ds,
        dz,
        lambda,
        dphi,
    }
}

/// The largest step in (0, 1] keeping `v + α dv ≥ (1 − τ) v` over the rows of `kind`.
fn to_boundary<S>(pt: &Point<S>, v: &[f64], dv: &[f64], tau: f64) -> f64 {
    let mut alpha: f64 = 1.0;
    for r in 0..pt.rows.len() {
        if pt.kinds[r] == Kind::Ineq && dv[r] < 0.0 {
            alpha = alpha.min(-tau * v[r] / dv[r]);
        }
    }
    alpha
}

/// The trial point's rows, from [`Nlp::values`] where the problem has it.
fn evaluate<P: Nlp>(p: &P, state: P::State, restoring: bool) -> Point<P::State> {
    let (rows, costs) = p.values(&state).unwrap_or_else(|| p.linearize(&state));
    point(p, state, rows, costs, restoring)
}

/// The trial slacks: the current rows' moved by `α ds`, a new row's pushed inside.
fn trial_slacks<S, T>(
    at: &Point<S>,
    s: &[f64],
    ds: &[f64],
    alpha: f64,
    trial: &Point<T>,
    mu: f64,
    floor: f64,
) -> Vec<f64> {
    let moved: Duals = at
        .keys
        .iter()
        .enumerate()
        .filter_map(|(r, k)| {
            Some((
                k.clone()?,
                ((s[r] + alpha * ds[r]).max(f64::MIN_POSITIVE), 0.0),
            ))
        })
        .collect();
    slacks(trial, &moved, mu, floor).0
}

/// Solves `p` from `state`.
pub fn solve<P: Nlp>(p: &P, state: P::State, settings: &Settings) -> Outcome<P::State> {
    let t0 = Instant::now();
    let trace = crate::ik::tracing();
    // A new slack starts at least this far inside its bound (IPOPT's bound push κ₁, in the
    // rows' units, m or rad): a row met with no margin would stop the first step at its
    // boundary.
    let floor = BOUND_PUSH;
    let rho = settings.rho;
    let mut mu = settings.mu_init;
    let (rows, costs) = p.linearize(&state);
    let mut restoring = false;
    let mut pt = point(p, state, rows, costs, restoring);
    let mut duals: Duals = HashMap::new();
    let mut lambda: Vec<f64> = Vec::new();
    let mut filter: Vec<(f64, f64)> = Vec::new();
    let (mut iterations, mut factorisations) = (0, 0);
    let mut damping = settings.damping;
    let mut status = Status::IterationLimit;
    // The hard rows' violation when restoration began; it ends once that falls by a tenth
    // and the filter takes the point.
    let mut theta_restore = 0.0;
    let (theta0, _) = {
        let (s, _) = slacks(&pt, &duals, mu, floor);
        measures(p, &pt, &s, mu, rho, 1.0)
    };
    let theta_max = 1e4 * theta0.max(1.0);
    let theta_min = 1e-4 * theta0.max(1.0);
    while iterations < settings.max_iter {
        let (s, z) = slacks(&pt, &duals, mu, floor);
        // Restoration minimises the violation alone.
        let cost_scale = if restoring { 0.0 } else { 1.0 };
        let (theta, phi) = measures(p, &pt, &s, mu, rho, cost_scale);
        let sys = assemble(p, &pt, &s, &z, mu, rho, cost_scale, damping);
        // The optimality error of the barrier problem: stationarity (with the last
        // multipliers), hard rows' violation, complementarity.
        let mut rx = sys.grad.clone();
        if lambda.len() == sys.eq.len() {
            for ((a, _), l) in sys.eq.iter().zip(&lambda) {
                for &(i, v) in a {
                    rx[i] -= l * v;
                }
            }
        }
        for (r, row) in pt.rows.iter().enumerate() {
            if pt.kinds[r] == Kind::Ineq {
                for &(i, v) in &row.jac {
                    rx[i] -= z[r] * v;
                }
            }
        }
        let m = (lambda.len() + z.iter().filter(|&&v| v > 0.0).count()).max(1);
        let dual_scale = ((lambda.iter().map(|v| v.abs()).sum::<f64>()
            + z.iter().map(|v| v.abs()).sum::<f64>())
            / m as f64)
            .max(S_MAX)
            / S_MAX;
        let dual_err = rx.iter().fold(0.0f64, |a, v| a.max(v.abs())) / dual_scale;
        let compl = (0..pt.rows.len())
            .filter(|&r| pt.kinds[r] == Kind::Ineq)
            .map(|r| (s[r] * z[r] - mu).abs())
            .fold(0.0, f64::max)
            / dual_scale;
        let theta_inf = pt
            .rows
            .iter()
            .enumerate()
            .fold(0.0f64, |a, (r, row)| match pt.kinds[r] {
                Kind::Eq => a.max(row.value.abs()),
                Kind::Ineq => a.max((row.value - s[r]).abs()),
                _ => a,
            });
        let err_mu = dual_err.max(compl).max(theta_inf);
        let viol = max_violation(&pt);
        if trace {
            eprintln!(
                "{} ipm {iterations}: mu {mu:.1e} theta {theta:.3e} phi {phi:.5e} max violation {viol:.2e} dual {dual_err:.2e} compl {compl:.2e}{}",
                p.name(),
                if restoring { " restoring" } else { "" }
            );
        }
        if restoring {
            let (_, phi_orig) = measures(p, &pt, &s, mu, rho, 1.0);
            let hard_theta = {
                let normal = point(
                    p,
                    pt.state.clone(),
                    pt.rows[..pt.own].to_vec(),
                    pt.costs.clone(),
                    false,
                );
                let (sn, _) = slacks(&normal, &duals, mu, floor);
                measures(p, &normal, &sn, mu, rho, 1.0).0
            };
            let acceptable = filter
                .iter()
                .all(|&(tf, pf)| hard_theta < tf || phi_orig < pf);
            if hard_theta <= 0.9 * theta_restore && acceptable || hard_theta <= settings.tol {
                restoring = false;
                pt = point(p, pt.state, pt.rows[..pt.own].to_vec(), pt.costs, false);
                continue;
            }
        } else {
            // The TO asks for a trajectory whose rows hold: once they do, the barrier (the
            // slacks' and the L1 terms' smoothing) shrinks, as it does at a central point of
            // the barrier problem; the solve ends when the rows hold at the smallest barrier.
            let holds = viol <= settings.tol && theta_inf <= settings.tol;
            if holds && mu <= settings.mu_final * 1.0001 {
                status = Status::Feasible;
                break;
            }
            let central = err_mu <= KAPPA_EPS * mu;
            if (holds || central) && mu > settings.mu_final {
                mu = next_mu(mu, settings.mu_final);
                filter.clear();
                continue;
            }
        }
        iterations += 1;
        let eq_rhs: Vec<f64> = sys.eq.iter().map(|(_, b)| *b).collect();
        factorisations += 1;
        let Some(sol) = newton(&sys, &eq_rhs) else {
            status = Status::NumericalError;
            break;
        };
        let mut step = unpack(&sys, &pt, &s, &z, mu, &sol);
        if trace {
            let (i, d) = step.dx.iter().enumerate().fold((0, 0.0f64), |a, (i, d)| {
                if d.abs() > a.1 { (i, d.abs()) } else { a }
            });
            eprintln!(
                "  damping {damping:.1e} largest step {d:.3e} at {i} {}",
                p.describe_var(i)
            );
        }
        let tau = TAU_MIN.max(1.0 - mu);
        let alpha_max = to_boundary(&pt, &s, &step.ds, tau);
        let alpha_z = to_boundary(&pt, &z, &step.dz, tau);
        if trace && alpha_max < 1.0 {
            let r = (0..pt.rows.len())
                .filter(|&r| pt.kinds[r] == Kind::Ineq && step.ds[r] < 0.0)
                .min_by(|&a, &b| (-s[a] / step.ds[a]).total_cmp(&(-s[b] / step.ds[b])));
            if let Some(r) = r {
                eprintln!(
                    "  boundary {alpha_max:.3e} at {:?} value {:.3e} slack {:.3e} step {:.3e}",
                    pt.rows[r].label, pt.rows[r].value, s[r], step.ds[r]
                );
            }
        }
        // Filter line search (Wächter and Biegler 2006, algorithm A, steps ).
        let switching = |alpha: f64| {
            step.dphi < 0.0 && alpha * (-step.dphi).powf(S_PHI) > SWITCH_DELTA * theta.powf(S_THETA)
        };
        let alpha_min = {
            let g = if step.dphi < 0.0 && theta <= theta_min {
                GAMMA_THETA
                    .min(GAMMA_PHI * theta / -step.dphi)
                    .min(SWITCH_DELTA * theta.powf(S_THETA) / (-step.dphi).powf(S_PHI))
            } else if step.dphi < 0.0 {
                GAMMA_THETA.min(GAMMA_PHI * theta / -step.dphi)
            } else {
                GAMMA_THETA
            };
            0.05 * g
        };
        let accept =
            |theta_t: f64, phi_t: f64, alpha: f64, filter: &[(f64, f64)]| -> Option<bool> {
                if !(theta_t.is_finite() && phi_t.is_finite()) || theta_t > theta_max {
                    return None;
                }
                // Restoration minimises its own merit, without the filter of the problem.
                let filter: &[(f64, f64)] = if restoring { &[] } else { filter };
                if !filter.iter().all(|&(tf, pf)| theta_t < tf || phi_t < pf) {
                    return None;
                }
                if theta <= theta_min && switching(alpha) {
                    // An f-type step: Armijo on φ, the filter unchanged.
                    return (phi_t <= phi + ETA_PHI * alpha * step.dphi).then_some(false);
                }
                (theta_t <= (1.0 - GAMMA_THETA) * theta || phi_t <= phi - GAMMA_PHI * theta)
                    .then_some(true)
            };
        let mut alpha = alpha_max;
        let mut accepted: Option<(Point<P::State>, Vec<f64>, f64, bool)> = None;
        let mut first = true;
        // The point `a` along a step, its slacks and its filter measures.
        let at = |dx: &[f64], ds: &[f64], a: f64| {
            let trial = evaluate(p, p.step(&pt.state, dx, a), restoring);
            let st = trial_slacks(&pt, &s, ds, a, &trial, mu, floor);
            let m = measures(p, &trial, &st, mu, rho, cost_scale);
            (trial, st, m)
        };
        while alpha >= alpha_min {
            let (trial, st, (theta_t, phi_t)) = at(&step.dx, &step.ds, alpha);
            if trace {
                eprintln!("  alpha {alpha:.3e}: theta {theta_t:.3e} phi {phi_t:.5e}");
            }
            if let Some(augment) = accept(theta_t, phi_t, alpha, &filter) {
                accepted = Some((trial, st, alpha, augment));
                break;
            }
            // A second-order correction of the full step, where the hard rows' curvature
            // made it worse: the same factor, the equalities' right-hand side
            // evaluated at the trial.
            // The problem may drop rows far from binding between points; its equalities
            // stay, in order.
            let trial_eq: Vec<f64> = (0..trial.rows.len())
                .filter(|&r| trial.kinds[r] == Kind::Eq)
                .map(|r| trial.rows[r].value)
                .collect();
            if first && theta_t >= theta && trial_eq.len() == sys.eq_row.len() {
                let c_soc: Vec<f64> = sys
                    .eq_row
                    .iter()
                    .zip(&trial_eq)
                    .map(|(&r, ct)| -(alpha * pt.rows[r].value + ct))
                    .collect();
                if let Some(sol) = newton(&sys, &c_soc) {
                    factorisations += 1;
                    let soc = unpack(&sys, &pt, &s, &z, mu, &sol);
                    let a_soc = to_boundary(&pt, &s, &soc.ds, tau);
                    let (trial, st, (theta_t, phi_t)) = at(&soc.dx, &soc.ds, a_soc);
                    if trace {
                        eprintln!("  second-order correction: theta {theta_t:.3e} phi {phi_t:.5e}");
                    }
                    if let Some(augment) = accept(theta_t, phi_t, alpha, &filter) {
                        step.dz = soc.dz;
                        accepted = Some((trial, st, a_soc, augment));
                        break;
                    }
                }
            }
            first = false;
            alpha *= 0.5;
        }
        let Some((trial, st, alpha, augment)) = accepted else {
            // No acceptable point along the step: the model did not hold over it. Damp
            // harder and take the step again from here, as a trust region shrinks; only a
            // step the damping cannot make acceptable sends the solve to restoration.
            if damping < MAX_DAMPING {
                damping *= 10.0;
                continue;
            }
            // With the rows met, no step lowers φ: a stationary point of the barrier problem,
            // whose barrier then shrinks.
            if !restoring && theta_inf <= settings.tol {
                damping = settings.damping;
                if mu > settings.mu_final {
                    mu = next_mu(mu, settings.mu_final);
                } else {
                    status = Status::Infeasible;
                    break;
                }
                filter.clear();
                continue;
            }
            if restoring {
                // Restoration found no better point: a local minimum of the violation.
                status = Status::Infeasible;
                break;
            }
            // Feasibility restoration: minimise the violation of every row, the hard
            // equalities softened, from here.
            restoring = true;
            theta_restore = theta;
            filter.push(((1.0 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta));
            pt = point(p, pt.state, pt.rows[..pt.own].to_vec(), pt.costs, true);
            continue;
        };
        // The full step held: widen the region. One the line search shortened reached past
        // where its model holds: narrow it. One a slack's boundary shortened says nothing of
        // the model (a shorter step meets the same fraction of the boundary).
        if alpha >= 1.0 {
            damping = (damping / 3.0).max(MIN_DAMPING);
        } else if alpha < alpha_max {
            damping = (damping * 4.0).min(MAX_DAMPING);
        }
        if augment && !restoring {
            filter.push(((1.0 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta));
        }
        // The multipliers move by α_z, kept within κ_Σ of the central path; a row new at
        // the trial starts on it.
        let moved: HashMap<&Key, f64> = pt
            .keys
            .iter()
            .enumerate()
            .filter_map(|(r, k)| Some((k.as_ref()?, z[r] + alpha_z * step.dz[r])))
            .collect();
        let mut next = Duals::with_capacity(duals.len());
        for (r, key) in trial.keys.iter().enumerate() {
            let Some(key) = key else { continue };
            let sr = st[r];
            let zr = moved.get(key).copied().unwrap_or(mu / sr);
            next.insert(
                key.clone(),
                (sr, zr.clamp(mu / (KAPPA_SIGMA * sr), KAPPA_SIGMA * mu / sr)),
            );
        }
        duals = next;
        lambda = step.lambda;
        // The accepted point's rows with their Jacobians.
        let (rows, costs) = p.linearize(&trial.state);
        pt = point(p, trial.state, rows, costs, restoring);
    }
    let max_violation = max_violation(&pt);
    if status == Status::IterationLimit && max_violation <= settings.tol {
        status = Status::Feasible;
    }
    let info = Info {
        iterations,
        max_violation,
        solve_time: t0.elapsed().as_secs_f64(),
        qps: 0,
        active_set_qps: 0,
        factorisations,
    };
    let rows = pt.rows[..pt.own].to_vec();
    Outcome {
        status,
        info,
        state: pt.state,
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min (x − 2)² + (y − 1)² on the unit circle with x ≤ ½, the bound a row, and the
    /// bound y ≥ −2 from [`Nlp::bounds`]: the arc's ends (½, ±√¾) are its local minima, the
    /// upper one global.
    struct Circle;

    impl Nlp for Circle {
        type State = Vec<f64>;
        fn n(&self) -> usize {
            2
        }
        fn linearize(&self, s: &Vec<f64>) -> (Vec<Row>, Vec<Square>) {
            let (x, y) = (s[0], s[1]);
            let label = |what| Label {
                knot: 0,
                channel: None,
                env_id: None,
                what,
            };
            let rows = vec![
                Row {
                    value: x * x + y * y - 1.0,
                    jac: vec![(0, 2.0 * x), (1, 2.0 * y)],
                    eq: true,
                    label: label(What::Reach),
                },
                Row {
                    value: 0.5 - x,
                    jac: vec![(0, -1.0)],
                    eq: false,
                    label: label(What::Heading),
                },
            ];
            let sq = |value, i| Square {
                value,
                jac: vec![(i, 1.0)],
                weight: 2.0,
            };
            (rows, vec![sq(x - 2.0, 0), sq(y - 1.0, 1)])
        }
        fn step(&self, s: &Vec<f64>, d: &[f64], scale: f64) -> Vec<f64> {
            vec![s[0] + scale * d[0], s[1] + scale * d[1]]
        }
        fn bounds(&self, s: &Vec<f64>, qp: &mut Qp) {
            qp.add_le(vec![(1, -1.0)], s[1] + 2.0);
        }
        fn name(&self) -> &'static str {
            "circle"
        }
    }

    /// From starts all around (inside, outside, across the bound), the solve ends feasible,
    /// on the circle, within the bounds, at one of the two local minima.
    #[test]
    fn a_small_program_converges_from_every_start() {
        let opt = (0.5f64, 0.75f64.sqrt());
        for k in 0..12 {
            let a = k as f64 * std::f64::consts::TAU / 12.0;
            let r = 0.3 + 0.25 * k as f64;
            let out = solve(
                &Circle,
                vec![r * a.cos(), r * a.sin()],
                &Settings::default(),
            );
            let (x, y) = (out.state[0], out.state[1]);
            assert_eq!(out.status, Status::Feasible, "start {k}: {x} {y}");
            let tol = Settings::default().tol;
            assert!(
                (x * x + y * y - 1.0).abs() <= tol,
                "start {k}: off the circle"
            );
            assert!(x <= 0.5 + tol && y >= -2.0 - tol, "start {k}: bound broken");
            let at_min = (x - opt.0).abs() <= 10.0 * tol && (y.abs() - opt.1).abs() <= 10.0 * tol;
            assert!(at_min, "start {k}: ({x}, {y}) is no local minimum");
        }
    }

    /// ψ and its derivatives against central differences, and the L1 limits: slope ±ρ far on
    /// either side of an equality, 0 and −ρ for an inequality.
    #[test]
    fn soft_penalties_are_smooth_l1() {
        let (mu, rho) = (1e-2, 50.0);
        for f in [soft_eq, soft_ineq] {
            for c in [-1.0, -1e-3, -1e-6, 0.0, 1e-6, 1e-3, 0.3, 2.0] {
                let h = 1e-6 * (1.0 + f64::abs(c));
                let (_, d1, d2) = f(c, mu, rho);
                let fd1 = (f(c + h, mu, rho).0 - f(c - h, mu, rho).0) / (2.0 * h);
                let fd2 = (f(c + h, mu, rho).1 - f(c - h, mu, rho).1) / (2.0 * h);
                assert!(
                    (d1 - fd1).abs() <= 1e-5 * (1.0 + d1.abs()),
                    "c {c}: ψ' {d1} fd {fd1}"
                );
                assert!(
                    (d2 - fd2).abs() <= 1e-4 * (1.0 + d2.abs()),
                    "c {c}: ψ'' {d2} fd {fd2}"
                );
                assert!(d2 > 0.0, "ψ is strictly convex");
            }
        }
        let big = 1e3;
        assert!((soft_eq(1.0, 1e-8, big).1 - big).abs() < 1e-3);
        assert!((soft_eq(-1.0, 1e-8, big).1 + big).abs() < 1e-3);
        assert!(soft_ineq(1.0, 1e-8, big).1.abs() < 1e-3);
        assert!((soft_ineq(-1.0, 1e-8, big).1 + big).abs() < 1e-3);
    }
}
