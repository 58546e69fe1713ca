//! A primal-dual interior point for a whole nonlinear program (the TO), after IPOPT
//! (Wächter and Biegler 2006) and the stagewise solvers fatrop and Hippo: one factorisation of
//! the chain-structured Newton system ([`crate::qp::frontal`]) per iteration, a monotone
//! barrier update, a filter line search with a second-order correction, and a feasibility
//! restoration phase.
//!
//! The program is an [`Nlp`]: rows `c(x) = 0` or `c(x) ≥ 0` and least-squares costs, both
//! with their Jacobians, on a state that [`Nlp::step`] moves. Equalities keep their
//! multipliers in the Newton system; inequalities (and the bounds of [`Nlp::bounds`]) a slack
//! and a multiplier, condensed into the Hessian. A row [`Nlp::elastic`] names enters with an
//! L1 price on its violation as a pair of elastic slacks, `c − p + n = 0` with `p, n ≥ 0` and
//! `ρ (p + n)` (or `ρ n` for an inequality) in the objective, primal-dual like every other
//! slack and condensed the same way (IPOPT's penalty formulation of its restoration phase).
//! The Hessian is the costs' Gauss–Newton term with a Levenberg–Marquardt damping that adapts
//! like a trust region, so the system is quasi-definite and needs no inertia correction.
//! Restoration minimises the rows' L1 violation through the same pairs.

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
    /// Price of a unit of an elastic row's violation (and of every row's in restoration),
    /// times [`Nlp::row_weight`]; an elastic row is met exactly once its multiplier is below it.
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
    /// Once the rows hold at the smallest barrier, keep minimising while the Newton step
    /// predicts a gain of more than this fraction of the cost; the solve returns the cheapest
    /// feasible iterate it met.
    pub polish: f64,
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
            // A tenth of a percent: below the 1 % that two turned copies of a plan may differ by.
            polish: 1e-3,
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
    /// A soft equality (elastic, or in restoration): `c − p + n = 0` priced `ρ (p + n)`.
    SoftEq,
    /// A soft inequality: `c − p + n = 0` priced `ρ n`.
    SoftIneq,
}

/// The identity of a hard inequality across iterations, whose slack and multiplier persist:
/// a labelled row by its label and its place among rows of that label, a bound by its
/// variable and side.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
enum Key {
    /// Knot, channel, feature, constraint, place among its like, and whether it is a pair.
    Row(usize, Option<usize>, Option<u32>, What, usize, bool),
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

/// The barrier variables of a row that is not a hard equality: `c − p + n = 0` with
/// `p, n ≥ 0` and their multipliers. A hard inequality has `p` alone (its slack); a soft row
/// both, `n` its violation's part that `c ≥ 0` (or `c = 0`) forbids.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Slack {
    p: f64,
    zp: f64,
    n: f64,
    zn: f64,
}

/// A row's prices `(ρ_p, ρ_n)` of its slack parts: none for a hard inequality, `ρ n` for a
/// soft one, `ρ (p + n)` for a soft equality.
fn prices(kind: Kind, rho: f64) -> (f64, f64) {
    match kind {
        Kind::SoftEq => (rho, rho),
        Kind::SoftIneq => (0.0, rho),
        Kind::Eq | Kind::Ineq => (0.0, 0.0),
    }
}

/// The slacks of a row new at value `c`: a hard inequality's pushed `floor` inside, its
/// multiplier on the central path; a soft row's pair at the minimum of its barrier problem,
/// `p − n = c` and `μ/p + μ/n = ρ_p + ρ_n` (both multipliers then sum to the prices, as the
/// pair's stationarity asks).
fn central(kind: Kind, c: f64, mu: f64, rho: (f64, f64), floor: f64) -> Slack {
    if kind == Kind::Ineq {
        let p = c.max(floor);
        return Slack {
            p,
            zp: mu / p,
            ..Slack::default()
        };
    }
    // R p² − (R c + 2μ) p + μ c = 0 for p, its mirror for n; the root taken without
    // cancellation whichever sign c has.
    let r = rho.0 + rho.1;
    let d = (r * c).hypot(2.0 * mu);
    let root = |b: f64, sc: f64| {
        if b >= 0.0 {
            (b + d) / (2.0 * r)
        } else {
            2.0 * mu * sc / (d - b)
        }
    };
    let p = root(r * c + 2.0 * mu, -c);
    let n = root(-r * c + 2.0 * mu, c);
    Slack {
        p,
        zp: mu / p,
        n,
        zn: mu / n,
    }
}

/// A non-equality row's condensation into the Newton system at slacks `sl`: the weight of
/// `a aᵀ` and the `b` of its multiplier's prediction `λ⁺ = w (b − c − a·δ)`, from the
/// linearised row, the slacks' complementarity and stationarity (`ρ_p + λ = z_p`,
/// `ρ_n − λ = z_n`).
fn condense(kind: Kind, sl: &Slack, mu: f64, rho: (f64, f64)) -> (f64, f64) {
    let sp = sl.zp / sl.p;
    let mut d = 1.0 / sp;
    let mut b = sl.p + (mu / sl.p - rho.0) / sp;
    if kind != Kind::Ineq {
        let sn = sl.zn / sl.n;
        d += 1.0 / sn;
        b += -sl.n + (rho.1 - mu / sl.n) / sn;
    }
    (1.0 / d, b)
}

/// The rows of a point: the program's, then its bounds as hard inequalities.
struct Point<S> {
    state: S,
    rows: Vec<Row>,
    costs: Vec<Square>,
    kinds: Vec<Kind>,
    /// Per row, its slack parts' prices ([`prices`]).
    prices: Vec<(f64, f64)>,
    /// Per row, its key when it has slacks.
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
    rho: f64,
) -> Point<P::State> {
    let own = rows.len();
    let mut rows = rows;
    rows.extend(bound_rows(p, &state));
    let mut seen: HashMap<(usize, Option<usize>, Option<u32>, What), usize> = HashMap::new();
    let mut kinds = Vec::with_capacity(rows.len());
    let mut row_prices = Vec::with_capacity(rows.len());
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
        row_prices.push(prices(kind, rho * p.row_weight(row)));
        keys.push((kind != Kind::Eq).then(|| {
            if bound {
                let (i, x) = row.jac.first().copied().unwrap_or((usize::MAX, 0.0));
                Key::Bound(i, x < 0.0)
            } else {
                let l = &row.label;
                let id = (l.knot, l.channel, l.env_id, l.what.clone());
                let k = seen.entry(id.clone()).or_insert(0);
                *k += 1;
                Key::Row(id.0, id.1, id.2, id.3, *k, soft)
            }
        }));
    }
    Point {
        state,
        rows,
        costs,
        kinds,
        prices: row_prices,
        keys,
        own,
    }
}

/// The largest violation of the program's own rows (not the bounds).
fn max_violation<S>(pt: &Point<S>) -> f64 {
    sqp::max_violation(&pt.rows[..pt.own])
}

/// The residual `c − p + n` of a row with slacks (`c` of an equality).
fn residual<S>(pt: &Point<S>, sl: &[Slack], r: usize) -> f64 {
    let c = pt.rows[r].value;
    match pt.kinds[r] {
        Kind::Eq => c,
        Kind::Ineq => c - sl[r].p,
        Kind::SoftEq | Kind::SoftIneq => c - sl[r].p + sl[r].n,
    }
}

/// The filter's measures at a point: the rows' violation θ (slacks included) and the
/// barrier objective φ (the costs, the soft rows' prices, the slacks' barriers).
fn measures<S>(pt: &Point<S>, sl: &[Slack], mu: f64, cost_scale: f64) -> (f64, f64) {
    let mut theta = 0.0;
    let mut phi = cost_scale * sqp::cost(&pt.costs);
    for r in 0..pt.rows.len() {
        theta += residual(pt, sl, r).abs();
        let (rp, rn) = pt.prices[r];
        match pt.kinds[r] {
            Kind::Eq => {}
            Kind::Ineq => phi -= mu * sl[r].p.ln(),
            Kind::SoftEq | Kind::SoftIneq => {
                phi += rp * sl[r].p + rn * sl[r].n - mu * (sl[r].p.ln() + sl[r].n.ln())
            }
        }
    }
    (theta, phi)
}

/// Per row with slacks, its slacks and multipliers.
type Duals = HashMap<Key, Slack>;

/// The slacks of `pt`'s rows: kept for the rows seen before, [`central`] for a new row.
fn slacks<S>(pt: &Point<S>, duals: &Duals, mu: f64, floor: f64) -> Vec<Slack> {
    pt.keys
        .iter()
        .enumerate()
        .map(|(r, key)| match key {
            None => Slack::default(),
            Some(key) => duals
                .get(key)
                .copied()
                .unwrap_or_else(|| central(pt.kinds[r], pt.rows[r].value, mu, pt.prices[r], floor)),
        })
        .collect()
}

/// The Newton step at a point, and what the line search and the next iteration need of it.
struct Step {
    dx: Vec<f64>,
    /// Per row, its slacks' and multipliers' steps.
    ds: Vec<Slack>,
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
    /// Per equality row, the row.
    eq_row: Vec<usize>,
    /// Per row with slacks, its condensation's weight and `b` ([`condense`]).
    cond: Vec<(f64, f64)>,
    stage: Vec<Option<usize>>,
    /// The condensed rows' contributions to the right-hand side, `Σ a w (b − c)`.
    ineq_rhs: Vec<f64>,
    /// Per variable, its Levenberg–Marquardt damping.
    damping: Vec<f64>,
}

fn assemble<P: Nlp, S>(
    p: &P,
    pt: &Point<S>,
    sl: &[Slack],
    mu: f64,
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
        eq_row: Vec::new(),
        cond: vec![(0.0, 0.0); pt.rows.len()],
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
        if pt.kinds[r] == Kind::Eq {
            sys.eq.push((row.jac.clone(), -c));
            sys.eq_row.push(r);
            continue;
        }
        let (w, b) = condense(pt.kinds[r], &sl[r], mu, pt.prices[r]);
        sys.cond[r] = (w, b);
        for &(i, a) in &row.jac {
            sys.ineq_rhs[i] += a * w * (b - c);
        }
        sys.le.push((row.jac.clone(), 0.0));
        sys.weight.push(w);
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

/// The step's parts from the Newton solution: each row's multiplier prediction, from it the
/// slacks' steps (their stationarity), from those the multipliers' (their complementarity).
fn unpack<S>(sys: &System, pt: &Point<S>, sl: &[Slack], mu: f64, sol: &[f64]) -> Step {
    let n = sys.n;
    let dx = sol[..n].to_vec();
    let lambda = sol[n..].iter().map(|v| -v).collect();
    let mut ds = vec![Slack::default(); pt.rows.len()];
    let mut dphi: f64 = sys.grad.iter().zip(&dx).map(|(g, d)| g * d).sum();
    for (r, row) in pt.rows.iter().enumerate() {
        let kind = pt.kinds[r];
        if kind == Kind::Eq {
            continue;
        }
        let (rp, rn) = pt.prices[r];
        let s = &sl[r];
        let jd: f64 = row.jac.iter().map(|&(i, a)| a * dx[i]).sum();
        let (w, b) = sys.cond[r];
        let l = w * (b - row.value - jd);
        let d = &mut ds[r];
        d.p = (mu / s.p - rp - l) * s.p / s.zp;
        d.zp = (mu - s.p * s.zp - s.zp * d.p) / s.p;
        dphi += (rp - mu / s.p) * d.p;
        if kind != Kind::Ineq {
            d.n = (l - rn + mu / s.n) * s.n / s.zn;
            d.zn = (mu - s.n * s.zn - s.zn * d.n) / s.n;
            dphi += (rn - mu / s.n) * d.n;
        }
    }
    Step {
        dx,
        ds,
        lambda,
        dphi,
    }
}

/// The largest step in (0, 1] keeping each slack part (`dual`: each multiplier) above
/// `(1 − τ)` of its value.
fn to_boundary<S>(pt: &Point<S>, sl: &[Slack], ds: &[Slack], tau: f64, dual: bool) -> f64 {
    let mut alpha: f64 = 1.0;
    let mut keep = |v: f64, dv: f64| {
        if dv < 0.0 {
            alpha = alpha.min(-tau * v / dv);
        }
    };
    for r in 0..pt.rows.len() {
        let (s, d) = (&sl[r], &ds[r]);
        match (pt.kinds[r], dual) {
            (Kind::Eq, _) => {}
            (Kind::Ineq, false) => keep(s.p, d.p),
            (Kind::Ineq, true) => keep(s.zp, d.zp),
            (_, false) => {
                keep(s.p, d.p);
                keep(s.n, d.n);
            }
            (_, true) => {
                keep(s.zp, d.zp);
                keep(s.zn, d.zn);
            }
        }
    }
    alpha
}

/// The trial point's rows, from [`Nlp::values`] where the problem has it.
fn evaluate<P: Nlp>(p: &P, state: P::State, restoring: bool, rho: f64) -> Point<P::State> {
    let (rows, costs) = p.values(&state).unwrap_or_else(|| p.linearize(&state));
    point(p, state, rows, costs, restoring, rho)
}

/// The trial slacks: the current rows' moved by `α ds` (their multipliers kept), a new row's
/// [`central`].
fn trial_slacks<S, T>(
    at: &Point<S>,
    sl: &[Slack],
    ds: &[Slack],
    alpha: f64,
    trial: &Point<T>,
    mu: f64,
    floor: f64,
) -> Vec<Slack> {
    let moved: Duals = at
        .keys
        .iter()
        .enumerate()
        .filter_map(|(r, k)| {
            let (s, d) = (&sl[r], &ds[r]);
            Some((
                k.clone()?,
                Slack {
                    p: (s.p + alpha * d.p).max(f64::MIN_POSITIVE),
                    n: (s.n + alpha * d.n).max(f64::MIN_POSITIVE),
                    ..*s
                },
            ))
        })
        .collect();
    slacks(trial, &moved, mu, floor)
}

/// Prints the rows' violation per row family (L1 sum, largest, count), for tracing.
fn trace_families<S>(pt: &Point<S>) {
    let mut fam: std::collections::BTreeMap<String, (f64, f64, usize)> = Default::default();
    for (r, row) in pt.rows.iter().enumerate() {
        let v = row.violation();
        let name = match &row.label.what {
            What::Collision(..) => "Collision".to_string(),
            w => format!("{w:?}"),
        };
        let e = fam
            .entry(format!(
                "{name}{}",
                if r >= pt.own { " (bound)" } else { "" }
            ))
            .or_default();
        e.0 += v;
        e.1 = e.1.max(v);
        e.2 += 1;
    }
    for (name, (sum, max, n)) in fam {
        eprintln!("  family {name}: sum {sum:.3e} max {max:.3e} rows {n}");
    }
    let mut worst: Vec<(f64, usize)> = (0..pt.own)
        .filter(|&r| pt.kinds[r] == Kind::Eq)
        .map(|r| (pt.rows[r].value.abs(), r))
        .collect();
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    for &(v, r) in worst.iter().take(6) {
        eprintln!("  worst row {r}: {v:.3e} {:?}", pt.rows[r].label);
    }
}

/// A trial the line search accepted: the point, its slacks and violation, its step length, whether it
/// augments the filter, and the slack steps it took (a correction's or the step's).
struct Accepted<S> {
    trial: Point<S>,
    slacks: Vec<Slack>,
    /// Its rows' violation θ.
    theta: f64,
    alpha: f64,
    augment: bool,
    ds: Vec<Slack>,
}

/// A feasible iterate at the smallest barrier, its own rows and its cost.
struct Best<S> {
    state: S,
    rows: Vec<Row>,
    cost: f64,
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
    let mut pt = point(p, state, rows, costs, restoring, rho);
    let mut duals: Duals = HashMap::new();
    let mut lambda: Vec<f64> = Vec::new();
    let mut filter: Vec<(f64, f64)> = Vec::new();
    let (mut iterations, mut factorisations) = (0, 0);
    let mut damping = settings.damping;
    let mut status = Status::IterationLimit;
    // The hard rows' violation when restoration began; it ends once that falls by a tenth
    // and the filter takes the point.
    let mut theta_restore = 0.0;
    // The cheapest iterate whose rows held at the smallest barrier.
    let mut best: Option<Best<P::State>> = None;
    // Whether a Newton step was taken at the present barrier.
    let mut stepped = false;
    let (theta0, _) = measures(&pt, &slacks(&pt, &duals, mu, floor), mu, 1.0);
    let theta_max = 1e4 * theta0.max(1.0);
    let theta_min = 1e-4 * theta0.max(1.0);
    while iterations < settings.max_iter {
        // The cost of the present iterate when it is feasible at the smallest barrier.
        let mut polishing: Option<f64> = None;
        let sl = slacks(&pt, &duals, mu, floor);
        // Restoration minimises the violation alone.
        let cost_scale = if restoring { 0.0 } else { 1.0 };
        let (theta, phi) = measures(&pt, &sl, mu, cost_scale);
        let sys = assemble(p, &pt, &sl, mu, cost_scale, damping);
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
        // A row's multiplier: its slack's, less the price that slack pays (a soft row's two
        // estimates averaged).
        let multiplier = |r: usize| {
            let (sr, (rp, rn)) = (&sl[r], pt.prices[r]);
            match pt.kinds[r] {
                Kind::Eq => 0.0,
                Kind::Ineq => sr.zp,
                _ => 0.5 * ((sr.zp - rp) + (rn - sr.zn)),
            }
        };
        let mut z_sum = 0.0;
        let mut z_count = 0;
        let mut compl = 0.0f64;
        for (r, row) in pt.rows.iter().enumerate() {
            if pt.kinds[r] == Kind::Eq {
                continue;
            }
            let l = multiplier(r);
            for &(i, v) in &row.jac {
                rx[i] -= l * v;
            }
            z_sum += l.abs();
            z_count += 1;
            compl = compl.max((sl[r].p * sl[r].zp - mu).abs());
            if pt.kinds[r] != Kind::Ineq {
                compl = compl.max((sl[r].n * sl[r].zn - mu).abs());
            }
        }
        let m = (lambda.len() + z_count).max(1);
        let dual_scale =
            ((lambda.iter().map(|v| v.abs()).sum::<f64>() + z_sum) / m as f64).max(S_MAX) / S_MAX;
        let dual_err = rx.iter().fold(0.0f64, |a, v| a.max(v.abs())) / dual_scale;
        let compl = compl / dual_scale;
        let theta_inf = (0..pt.rows.len()).fold(0.0f64, |a, r| a.max(residual(&pt, &sl, r).abs()));
        let err_mu = dual_err.max(compl).max(theta_inf);
        let viol = max_violation(&pt);
        if trace && iterations % 10 == 0 {
            trace_families(&pt);
        }
        if trace {
            eprintln!(
                "{} ipm {iterations}: mu {mu:.1e} theta {theta:.3e} phi {phi:.5e} max violation {viol:.2e} dual {dual_err:.2e} compl {compl:.2e}{}",
                p.name(),
                if restoring { " restoring" } else { "" }
            );
        }
        if restoring {
            let (hard_theta, phi_orig) = {
                let normal = point(
                    p,
                    pt.state.clone(),
                    pt.rows[..pt.own].to_vec(),
                    pt.costs.clone(),
                    false,
                    rho,
                );
                measures(&normal, &slacks(&normal, &duals, mu, floor), mu, 1.0)
            };
            let acceptable = filter
                .iter()
                .all(|&(tf, pf)| hard_theta < tf || phi_orig < pf);
            if hard_theta <= 0.9 * theta_restore && acceptable || hard_theta <= settings.tol {
                restoring = false;
                pt = point(
                    p,
                    pt.state,
                    pt.rows[..pt.own].to_vec(),
                    pt.costs,
                    false,
                    rho,
                );
                continue;
            }
        } else {
            // The TO asks for a trajectory whose rows hold: once they do, the barrier shrinks,
            // as it does at a central point of the barrier problem; the solve ends when the
            // rows hold at a central point of the smallest barrier.
            let holds = viol <= settings.tol && theta_inf <= settings.tol;
            let central = err_mu <= KAPPA_EPS * mu;
            if holds && mu <= settings.mu_final * 1.0001 {
                let cost = sqp::cost(&pt.costs);
                if best.as_ref().is_none_or(|b| cost < b.cost) {
                    best = Some(Best {
                        state: pt.state.clone(),
                        rows: pt.rows[..pt.own].to_vec(),
                        cost,
                    });
                }
                polishing = Some(cost);
                if central {
                    status = Status::Feasible;
                    break;
                }
            }
            // Rows held lower the barrier one notch per Newton step, so the iterates follow
            // the central path down instead of jumping to the smallest barrier where its
            // slacks leave no room to move; a central point lowers it at once.
            if (holds && stepped || central) && mu > settings.mu_final {
                mu = next_mu(mu, settings.mu_final);
                filter.clear();
                stepped = false;
                continue;
            }
        }
        iterations += 1;
        stepped = true;
        let eq_rhs: Vec<f64> = sys.eq.iter().map(|(_, b)| *b).collect();
        factorisations += 1;
        let Some(sol) = newton(&sys, &eq_rhs) else {
            status = Status::NumericalError;
            break;
        };
        let step = unpack(&sys, &pt, &sl, mu, &sol);
        // Polishing ends where the model predicts less than the fraction `polish` of the cost
        // still to gain (the Newton decrement's stopping rule of barrier methods).
        if polishing.is_some_and(|c| -step.dphi <= settings.polish * c.abs()) {
            break;
        }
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
        let alpha_max = to_boundary(&pt, &sl, &step.ds, tau, false);
        if trace && alpha_max < 1.0 {
            let r = (0..pt.rows.len())
                .filter(|&r| pt.kinds[r] != Kind::Eq)
                .map(|r| {
                    let a = |v: f64, d: f64| if d < 0.0 { -v / d } else { f64::INFINITY };
                    (r, a(sl[r].p, step.ds[r].p).min(a(sl[r].n, step.ds[r].n)))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((r, _)) = r {
                eprintln!(
                    "  boundary {alpha_max:.3e} at {:?} {:?} value {:.3e} slacks {:?} steps {:?}",
                    pt.rows[r].label, pt.kinds[r], pt.rows[r].value, sl[r], step.ds[r]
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
        let mut accepted: Option<Accepted<P::State>> = None;
        let mut first = true;
        // The point `a` along a step, its slacks and its filter measures.
        let at = |dx: &[f64], ds: &[Slack], a: f64| {
            let trial = evaluate(p, p.step(&pt.state, dx, a), restoring, rho);
            let st = trial_slacks(&pt, &sl, ds, a, &trial, mu, floor);
            let m = measures(&trial, &st, mu, cost_scale);
            (trial, st, m)
        };
        while alpha >= alpha_min {
            let (trial, st, (theta_t, phi_t)) = at(&step.dx, &step.ds, alpha);
            if trace {
                eprintln!("  alpha {alpha:.3e}: theta {theta_t:.3e} phi {phi_t:.5e}");
            }
            if let Some(augment) = accept(theta_t, phi_t, alpha, &filter) {
                accepted = Some(Accepted {
                    trial,
                    slacks: st,
                    theta: theta_t,
                    alpha,
                    augment,
                    ds: step.ds.clone(),
                });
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
                    let soc = unpack(&sys, &pt, &sl, mu, &sol);
                    let a_soc = to_boundary(&pt, &sl, &soc.ds, tau, false);
                    let (trial, st, (theta_t, phi_t)) = at(&soc.dx, &soc.ds, a_soc);
                    if trace {
                        eprintln!("  second-order correction: theta {theta_t:.3e} phi {phi_t:.5e}");
                    }
                    if let Some(augment) = accept(theta_t, phi_t, alpha, &filter) {
                        accepted = Some(Accepted {
                            trial,
                            slacks: st,
                            theta: theta_t,
                            alpha: a_soc,
                            augment,
                            ds: soc.ds,
                        });
                        break;
                    }
                }
            }
            first = false;
            alpha *= 0.5;
        }
        let Some(Accepted {
            trial,
            slacks: st,
            theta: theta_t,
            alpha,
            augment,
            ds,
        }) = accepted
        else {
            // No acceptable point along the step: the model did not hold over it. Damp
            // harder and take the step again from here, as a trust region shrinks; only a
            // step the damping cannot make acceptable sends the solve to restoration.
            if damping < MAX_DAMPING {
                damping *= 10.0;
                continue;
            }
            // Polishing a feasible point went as far as it can.
            if best.is_some() {
                break;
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
            pt = point(p, pt.state, pt.rows[..pt.own].to_vec(), pt.costs, true, rho);
            continue;
        };
        // The full step held: widen the region. One the line search shortened reached past
        // where its model holds: narrow it. One a slack's boundary shortened says nothing of
        // the model (a shorter step meets the same fraction of the boundary).
        // One the filter took although the rows' violation grew (its linearisation predicts
        // a fall to (1 − α) θ) reached past where the model holds too.
        let model_held = theta_t <= theta.max(settings.tol);
        if alpha < alpha_max || !model_held {
            damping = (damping * 4.0).min(MAX_DAMPING);
        } else if alpha >= 1.0 {
            damping = (damping / 3.0).max(MIN_DAMPING);
        }
        if augment && !restoring {
            filter.push(((1.0 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta));
        }
        // The multipliers move by α_z, kept within κ_Σ of the central path; a row new at
        // the trial starts on it.
        let alpha_z = to_boundary(&pt, &sl, &ds, tau, true);
        let moved: HashMap<&Key, (f64, f64)> = pt
            .keys
            .iter()
            .enumerate()
            .filter_map(|(r, k)| {
                let (s, d) = (&sl[r], &ds[r]);
                Some((k.as_ref()?, (s.zp + alpha_z * d.zp, s.zn + alpha_z * d.zn)))
            })
            .collect();
        let clamp = |z: f64, s: f64| z.clamp(mu / (KAPPA_SIGMA * s), KAPPA_SIGMA * mu / s);
        let mut next = Duals::with_capacity(duals.len());
        for (r, key) in trial.keys.iter().enumerate() {
            let Some(key) = key else { continue };
            let mut sr = st[r];
            if let Some(&(zp, zn)) = moved.get(key) {
                sr.zp = clamp(zp, sr.p);
                if trial.kinds[r] != Kind::Ineq {
                    sr.zn = clamp(zn, sr.n);
                }
            }
            next.insert(key.clone(), sr);
        }
        duals = next;
        lambda = step.lambda;
        // The accepted point's rows with their Jacobians.
        let (rows, costs) = p.linearize(&trial.state);
        pt = point(p, trial.state, rows, costs, restoring, rho);
    }
    // The cheapest feasible iterate, whatever came after it.
    let (state, rows) = match best {
        Some(b) => {
            status = Status::Feasible;
            (b.state, b.rows)
        }
        None => (pt.state, pt.rows[..pt.own].to_vec()),
    };
    let max_violation = sqp::max_violation(&rows);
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
    Outcome {
        status,
        info,
        state,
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

    /// A new soft row's pair sits at its barrier problem's minimum: `p − n = c`, both
    /// positive, `μ/p + μ/n` the prices' sum, for violations from far inside to far outside
    /// and barriers from coarse to fine (the roots taken without cancellation).
    #[test]
    fn a_new_pair_starts_at_its_barrier_minimum() {
        for kind in [Kind::SoftEq, Kind::SoftIneq] {
            for rho in [1.0, 1e3] {
                let pr = prices(kind, rho);
                for mu in [1e-1, 1e-4, 1e-8] {
                    for c in [-1e3, -1.0, -1e-3, -1e-9, 0.0, 1e-9, 1e-3, 1.0, 1e3] {
                        let sl = central(kind, c, mu, pr, 1e-2);
                        assert!(sl.p > 0.0 && sl.n > 0.0, "{kind:?} c {c} mu {mu}: {sl:?}");
                        let scale = c.abs().max(mu / (pr.0 + pr.1));
                        assert!(
                            (sl.p - sl.n - c).abs() <= 1e-12 * scale.max(1e-300),
                            "{kind:?} c {c} mu {mu}: p − n = {} ≠ c",
                            sl.p - sl.n
                        );
                        let sum = sl.zp + sl.zn;
                        assert!(
                            (sum - (pr.0 + pr.1)).abs() <= 1e-9 * (pr.0 + pr.1),
                            "{kind:?} c {c} mu {mu}: z_p + z_n = {sum}"
                        );
                    }
                }
            }
        }
    }

    /// min (x − 2)² with the elastic row `1 − x ≥ 0` priced ρ (the row's weight): an exact
    /// penalty once ρ exceeds the row's multiplier at the constrained minimum x = 1 (there 2).
    struct Elastic(f64);

    impl Nlp for Elastic {
        type State = Vec<f64>;
        fn n(&self) -> usize {
            1
        }
        fn linearize(&self, s: &Vec<f64>) -> (Vec<Row>, Vec<Square>) {
            let row = Row {
                value: 1.0 - s[0],
                jac: vec![(0, -1.0)],
                eq: false,
                label: Label {
                    knot: 0,
                    channel: None,
                    env_id: None,
                    what: What::Collision("a".into(), "b".into()),
                },
            };
            let sq = Square {
                value: s[0] - 2.0,
                jac: vec![(0, 1.0)],
                weight: 2.0,
            };
            (vec![row], vec![sq])
        }
        fn step(&self, s: &Vec<f64>, d: &[f64], scale: f64) -> Vec<f64> {
            vec![s[0] + scale * d[0]]
        }
        fn bounds(&self, _s: &Vec<f64>, _qp: &mut Qp) {}
        fn elastic(&self, _row: &Row) -> bool {
            true
        }
        fn row_weight(&self, _row: &Row) -> f64 {
            self.0
        }
        fn name(&self) -> &'static str {
            "elastic"
        }
    }

    /// Priced above its multiplier, the elastic row is met at the constrained minimum from
    /// starts inside (where the first iterate is already feasible and only the polish moves
    /// it) and outside.
    #[test]
    fn an_elastic_row_priced_above_its_multiplier_is_met_at_the_minimum() {
        let settings = Settings {
            rho: 1.0,
            tol: 1e-6,
            mu_final: 1e-9,
            ..Settings::default()
        };
        for start in [-3.0, 0.0, 1.5, 4.0] {
            let out = solve(&Elastic(10.0), vec![start], &settings);
            assert_eq!(out.status, Status::Feasible, "from {start}");
            // Met, and the cost within a percent of the minimum's (1): the polish stops once a
            // step gains less than a tenth of a percent.
            let x = out.state[0];
            assert!(
                x <= 1.0 + settings.tol,
                "from {start}: x = {x} breaks the row"
            );
            assert!(
                (x - 2.0).powi(2) <= 1.01,
                "from {start}: x = {x} is no minimum"
            );
        }
    }
}
