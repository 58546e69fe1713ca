//! A QP solved from a predicted active set: the inequality rows predicted to bind are made
//! equalities, the resulting equality-constrained QP is solved by one sparse LDLᵀ (QDLDL),
//! and the answer is kept only if it meets the whole QP's KKT conditions: every other row
//! satisfied and every binding row's multiplier of the right sign. A miss moves rows in or
//! out of the set (primal-dual active set) a few times before the caller falls back to an
//! interior point.
//!
//! An SQP near its solution changes its active set little, so one factorisation often
//! replaces an interior point's fifteen; a verified answer is the QP's exact optimum (the QP
//! is convex), so nothing is traded for the speed.

use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};

use super::{Linear, csc, separable};

/// Static regularisation of the equality-constrained KKT system; iterative refinement
/// against the unregularised system removes its effect on the answer.
const REG: f64 = 1e-10;
/// Ruiz equilibration passes.
const RUIZ: usize = 10;
/// Refinement rounds after the first solve.
const REFINE: usize = 3;
/// Primal tolerance, relative to `1 + |b|`, for rows the answer must meet.
const FEAS: f64 = 1e-9;
/// Residual, relative to `1 + |b|`, above which the binding rows count as inconsistent (a
/// singular system that the regularisation alone solved).
const CONSISTENT: f64 = 1e-8;
/// Dual tolerance on the binding rows' multipliers, relative to the largest one.
const DUAL: f64 = 1e-9;

/// Figures of one attempt, for traces and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Attempt {
    /// Factorisations done.
    pub factorisations: usize,
    /// Inequality rows binding at the answer (or at the last try).
    pub active: usize,
}

/// The QP `min ½ xᵀPx + cᵀx, eq rows = b, le rows ≤ b` with `active[i]` the prediction for
/// le row `i`. Returns the primal solution when a set within `rounds` factorisations
/// verifies, else `None`.
pub fn solve(
    n: usize,
    p: &[(usize, usize, f64)],
    c: &[f64],
    eq: &[Linear],
    le: &[Linear],
    active: &[bool],
    rounds: usize,
) -> (Option<Vec<f64>>, Attempt) {
    let mut attempt = Attempt::default();
    // A non-finite coefficient would pass every comparison below; the interior point reports it.
    let finite = |r: &Linear| r.1.is_finite() && r.0.iter().all(|(_, v)| v.is_finite());
    if !(eq.iter().all(finite)
        && le.iter().all(finite)
        && c.iter().all(|v| v.is_finite())
        && p.iter().all(|t| t.2.is_finite()))
    {
        return (None, attempt);
    }
    let mut set: Vec<bool> = active.to_vec();
    set.resize(le.len(), false);
    let slack = slacks(n, p, eq, le);
    for _ in 0..rounds {
        attempt.factorisations += 1;
        attempt.active = set.iter().filter(|&&a| a).count();
        let Some(reduced) = reduce(n, c, eq, le, &set, &slack) else {
            return (None, attempt);
        };
        let Some((mut x, mu)) = equality_qp(n, p, &reduced.c, &reduced.rows, &slack.is) else {
            return (None, attempt);
        };
        // The eliminated slacks from their defining rows, and every binding row's
        // multiplier (a defining row's from the slack's stationarity).
        let lhs = |x: &[f64], a: &[(usize, f64)]| a.iter().map(|&(i, v)| v * x[i]).sum::<f64>();
        let mut y = vec![0.0; le.len()];
        for (&row, &m) in reduced.le_of.iter().zip(&mu[eq.len()..]) {
            y[row] = m;
        }
        for &(var, row, alpha) in &reduced.defining {
            let (a, b) = &le[row];
            x[var] = 0.0;
            x[var] = (b - lhs(&x, a)) / alpha;
            let pulled: f64 = slack.rows[var]
                .iter()
                .filter(|&&(r, _)| r != row && set[r])
                .map(|&(r, al)| al * y[r])
                .sum();
            y[row] = -(c[var] + pulled) / alpha;
        }
        let scale = y.iter().chain(&mu).fold(1.0f64, |m, v| m.max(v.abs()));
        let mut changed = false;
        for (i, (a, b)) in le.iter().enumerate() {
            if set[i] {
                // A binding row pulling the wrong way leaves the set (an L1 slack's side
                // whose constraint the others contradict, among them).
                if y[i] < -DUAL * scale {
                    set[i] = false;
                    changed = true;
                }
            } else if lhs(&x, a) - b > FEAS * (1.0 + b.abs()) {
                set[i] = true;
                changed = true;
            }
        }
        if changed {
            continue;
        }
        // The equality and binding rows must hold: a system that only the regularisation
        // solved (rows contradicting each other) does not.
        let holds = eq
            .iter()
            .chain(le.iter().zip(&set).filter(|(_, a)| **a).map(|(r, _)| r))
            .all(|(a, b)| (lhs(&x, a) - b).abs() <= CONSISTENT * (1.0 + b.abs()));
        return (holds.then_some(x), attempt);
    }
    (None, attempt)
}

/// The separable slacks of a QP: variables with no term in P, in no equality row, alone
/// among such variables in each of their inequality rows (the SQP's L1 slacks). A binding
/// row defines such a slack, which leaves the factored system: its zero pivot there would
/// cost the unpivoted LDLᵀ all its digits.
struct Slacks {
    /// Per variable: whether it is one.
    is: Vec<bool>,
    /// Per variable: its inequality rows, with its coefficient in each (empty if not one).
    rows: Vec<Vec<(usize, f64)>>,
}

fn slacks(n: usize, p: &[(usize, usize, f64)], eq: &[Linear], le: &[Linear]) -> Slacks {
    let mut rows = separable(n, p, eq, le, false);
    // A zero coefficient cannot define its slack; a variable left in no row is an ordinary
    // one (its cost alone decides it).
    for r in &mut rows {
        r.retain(|&(_, v)| v != 0.0);
    }
    let is = rows.iter().map(|r| !r.is_empty()).collect();
    Slacks { is, rows }
}

/// The equality-constrained QP of one active set, the slacks eliminated.
struct Reduced {
    /// Equality rows, then the binding rows that do not define a slack (rewritten free of
    /// their slack).
    rows: Vec<Linear>,
    /// The inequality row behind each of `rows` after the equality ones.
    le_of: Vec<usize>,
    /// Per slack: (variable, the binding row defining it, its coefficient there).
    defining: Vec<(usize, usize, f64)>,
    /// The linear cost with the slacks' costs carried onto their defining rows.
    c: Vec<f64>,
}

/// `None` when a slack has no binding row: its cost alone would send it to infinity.
fn reduce(
    n: usize,
    c: &[f64],
    eq: &[Linear],
    le: &[Linear],
    set: &[bool],
    slack: &Slacks,
) -> Option<Reduced> {
    let mut c = c.to_vec();
    let mut rows: Vec<Linear> = eq.to_vec();
    let mut le_of = Vec::new();
    let mut defining = Vec::new();
    // The defining row of each slack: its first binding row. t = (b₁ − g₁·x)/α₁.
    let mut define: Vec<Option<(usize, f64)>> = vec![None; n];
    for var in (0..n).filter(|&v| slack.is[v]) {
        let Some(&(row, alpha)) = slack.rows[var].iter().find(|&&(r, _)| set[r]) else {
            if c[var] == 0.0 {
                continue;
            }
            return None;
        };
        define[var] = Some((row, alpha));
        defining.push((var, row, alpha));
        let (a, _) = &le[row];
        for &(i, v) in a.iter().filter(|&&(i, _)| i != var) {
            c[i] -= c[var] * v / alpha;
        }
        c[var] = 0.0;
    }
    for (r, (a, b)) in le.iter().enumerate() {
        if !set[r] {
            continue;
        }
        let own = a.iter().find(|&&(i, _)| slack.is[i]).copied();
        match own.and_then(|(i, v)| define[i].map(|d| (i, v, d))) {
            Some((_, _, (row, _))) if row == r => continue,
            Some((var, alpha_r, (row, alpha_1))) => {
                // g_r·x + α_r t = b_r with t from the defining row.
                let k = alpha_r / alpha_1;
                let (a1, b1) = &le[row];
                let mut coef: Vec<(usize, f64)> =
                    a.iter().filter(|&&(i, _)| i != var).copied().collect();
                coef.extend(
                    a1.iter()
                        .filter(|&&(i, _)| i != var)
                        .map(|&(i, v)| (i, -k * v)),
                );
                rows.push((coef, b - k * b1));
            }
            None => rows.push((a.clone(), *b)),
        }
        le_of.push(r);
    }
    Some(Reduced {
        rows,
        le_of,
        defining,
        c,
    })
}

/// Solves `min ½ xᵀPx + cᵀx` subject to `rows` as equalities; returns the primal solution
/// and the rows' multipliers `y` (stationarity `Px + c + Aᵀy = 0`), or `None` when the
/// factorisation fails.
fn equality_qp(
    n: usize,
    p: &[(usize, usize, f64)],
    c: &[f64],
    rows: &[Linear],
    removed: &[bool],
) -> Option<(Vec<f64>, Vec<f64>)> {
    let m = rows.len();
    let dim = n + m;
    // K₀ = [P Aᵀ; A 0] as upper-triangle triplets: P's, then each row's coefficients in
    // the row's own column.
    let mut k0: Vec<(usize, usize, f64)> = Vec::with_capacity(p.len() + dim);
    k0.extend(p.iter().copied());
    // Eliminated variables stay as decoupled unit pivots (their value is set afterwards).
    k0.extend((0..n).filter(|&i| removed[i]).map(|i| (i, i, 1.0)));
    for (j, (a, _)) in rows.iter().enumerate() {
        k0.extend(a.iter().map(|&(i, v)| (i, n + j, v)));
    }
    let d = ruiz(dim, &k0);
    // The factored matrix is D K₀ D, regularised: a cost scaled to order one beside rows
    // in metres spans more digits than an unpivoted LDLᵀ keeps (clarabel equilibrates too).
    let trip = k0
        .iter()
        .map(|&(i, j, v)| (i, j, d[i] * v * d[j]))
        .chain((0..dim).map(|i| (i, i, if i < n { REG } else { -REG })));
    let k = csc(dim, dim, trip);
    let signs: Vec<i8> = (0..dim).map(|i| if i < n { 1 } else { -1 }).collect();
    let settings = QDLDLSettingsBuilder::default().Dsigns(signs).build().ok()?;
    let mut ldl = QDLDLFactorisation::new(&k, Some(settings)).ok()?;
    // z = D (D K₀ D + R)⁻¹ D r: a solve of K₀ up to the regularisation.
    let mut solve = |r: &mut Vec<f64>| {
        for (ri, di) in r.iter_mut().zip(&d) {
            *ri *= di;
        }
        ldl.solve(r);
        for (ri, di) in r.iter_mut().zip(&d) {
            *ri *= di;
        }
    };
    let rhs: Vec<f64> = c
        .iter()
        .map(|v| -v)
        .chain(rows.iter().map(|(_, b)| *b))
        .collect();
    let mut z = rhs.clone();
    solve(&mut z);
    // Refinement against the unregularised system.
    for _ in 0..REFINE {
        let mut r = rhs.clone();
        for &(i, j, v) in &k0 {
            r[i] -= v * z[j];
            if i != j {
                r[j] -= v * z[i];
            }
        }
        solve(&mut r);
        for (zi, ri) in z.iter_mut().zip(&r) {
            *zi += ri;
        }
    }
    if z.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let y = z.split_off(n);
    Some((z, y))
}

/// Symmetric Ruiz equilibration of the symmetric matrix whose upper triangle is `upper`:
/// `d` such that every row of `D K D` has an infinity norm near one.
fn ruiz(dim: usize, upper: &[(usize, usize, f64)]) -> Vec<f64> {
    let mut d = vec![1.0; dim];
    let mut norm = vec![0.0f64; dim];
    for _ in 0..RUIZ {
        norm.iter_mut().for_each(|x| *x = 0.0);
        for &(i, j, v) in upper {
            let s = (d[i] * v * d[j]).abs();
            norm[i] = norm[i].max(s);
            norm[j] = norm[j].max(s);
        }
        for (di, &ni) in d.iter_mut().zip(&norm) {
            if ni > 0.0 {
                *di /= ni.sqrt();
            }
        }
    }
    d
}
