//! A primal-dual interior-point method (Mehrotra predictor-corrector) for the SQP's QPs,
//! whose Newton systems are factored by the chain-structured LDLᵀ of [`super::frontal`].
//!
//! minimise ½ xᵀPx + cᵀx subject to E x = e and G x + s = g, s ≥ 0. Each iteration condenses
//! the inequalities into the Hessian, `H = P + Gᵀ (Z/S) G`, and solves the quasi-definite
//! system `[H Eᵀ; E −δI]` once for the predictor and once for the corrector.

use super::frontal::{self, Symbolic};
use super::{Linear, QpStatus};

/// Static regularisation: added to the variables' pivots, subtracted from the rows'.
const STATIC_REG: f64 = 1e-9;
/// Dynamic regularisation: a pivot below `EPS` in its expected direction becomes `±DELTA`.
const DELTA: f64 = 1e-7;
const EPS: f64 = 1e-13;
/// Fraction of the way to the boundary a step may go.
const STEP_TO_BOUNDARY: f64 = 0.99;

/// Tolerances, as clarabel's settings name them.
#[derive(Clone, Copy, Debug)]
pub struct Tolerances {
    /// Relative primal and dual residual.
    pub feas: f64,
    /// Absolute duality gap.
    pub gap_abs: f64,
    /// Duality gap relative to the objective.
    pub gap_rel: f64,
}

/// A QP as the SQP builds it: `p` upper-triangle triplets, `c`, equality and inequality
/// rows, and a group (time stage) per variable, `None` for variables that span many stages.
pub struct Problem<'a> {
    /// Number of variables.
    pub n: usize,
    /// P's upper triangle, duplicates summed.
    pub p: &'a [(usize, usize, f64)],
    /// Linear cost.
    pub c: &'a [f64],
    /// Rows `a·x = b`.
    pub eq: &'a [Linear],
    /// Rows `a·x ≤ b`.
    pub le: &'a [Linear],
    /// Stage of each variable.
    pub stage: &'a [Option<usize>],
}

/// The result: status, primal solution, iterations.
pub struct Solution {
    /// Status.
    pub status: QpStatus,
    /// Primal solution (zeros on failure).
    pub x: Vec<f64>,
    /// Interior-point iterations.
    pub iterations: u32,
}

/// The groups of the Newton system's unknowns (variables, then equality rows): staged
/// variables in their stage, an equality row with the first stage it touches, a long
/// variable right after the last stage it couples to.
fn groups(pr: &Problem) -> Vec<usize> {
    let n = pr.n;
    let last = pr
        .stage
        .iter()
        .flatten()
        .copied()
        .max()
        .map_or(0, |s| s + 1);
    let mut group: Vec<Option<usize>> =
        (0..n).map(|i| pr.stage.get(i).copied().flatten()).collect();
    let staged_max = |vars: &mut dyn Iterator<Item = usize>, group: &[Option<usize>]| {
        vars.filter_map(|i| group[i]).max()
    };
    // A row linking knots k and k + 1 goes with knot k: the front then carries knot
    // k + 1's variables it touches (about a state's worth), not the rows themselves.
    let mut row_group: Vec<Option<usize>> = pr
        .eq
        .iter()
        .map(|(a, _)| a.iter().filter_map(|&(i, _)| group[i]).min())
        .collect();
    // Long variables: after the last stage any of their couplings reaches.
    let mut reach: Vec<Option<usize>> = vec![None; n];
    let note = |reach: &mut Vec<Option<usize>>, i: usize, g: Option<usize>| {
        if group[i].is_none() {
            if let Some(g) = g {
                reach[i] = Some(reach[i].map_or(g, |r: usize| r.max(g)));
            }
        }
    };
    for &(i, j, _) in pr.p {
        note(&mut reach, i, group[j]);
        note(&mut reach, j, group[i]);
    }
    for (a, _) in pr.le {
        let g = staged_max(&mut a.iter().map(|&(i, _)| i), &group);
        for &(i, _) in a {
            note(&mut reach, i, g);
        }
    }
    for (r, (a, _)) in pr.eq.iter().enumerate() {
        for &(i, _) in a {
            note(&mut reach, i, row_group[r]);
        }
    }
    for i in 0..n {
        if group[i].is_none() {
            group[i] = Some(reach[i].unwrap_or(last));
        }
    }
    for (r, (a, _)) in pr.eq.iter().enumerate() {
        if row_group[r].is_none() {
            row_group[r] = staged_max(&mut a.iter().map(|&(i, _)| i), &group).or(Some(last));
        }
    }
    group
        .into_iter()
        .chain(row_group)
        .map(|g| g.unwrap_or(last))
        .collect()
}

/// A separable variable (an L1 slack): no cross term in P, in no equality row, alone among
/// such variables in each of its inequality rows. It is eliminated before the factorisation,
/// which leaves a rank-one term on its rows' support, so the fronts do not carry it.
struct Separable {
    var: usize,
    /// P's diagonal on it.
    p_diag: f64,
    /// Its inequality rows, with its coefficient in each.
    rows: Vec<(usize, f64)>,
    /// The other variables of those rows (as Newton-system unknowns).
    support: Vec<usize>,
    /// Per row, the other variables' places in `support` and their coefficients.
    coef: Vec<Vec<(usize, f64)>>,
    /// Entries of the pairs of `support`, upper triangle by rows.
    entries: Vec<usize>,
}

/// The Newton system's pattern and the fixed and inequality-weighted parts of its values.
pub(crate) struct Kkt {
    sym: Symbolic,
    /// Newton-system unknown of each variable (`None` for separable ones), then the rows'.
    unknown: Vec<Option<usize>>,
    /// Unknowns: kept variables, then equality rows.
    size: usize,
    /// Values without the inequalities: P, E.
    base: Vec<f64>,
    /// Per inequality row `i`, `(entry, g_ia g_ib)` for each pair of its kept support.
    pairs: Vec<Vec<(usize, f64)>>,
    /// Entries of the static regularisation on the diagonal, with its sign.
    diag: Vec<(usize, f64)>,
    positive: Vec<bool>,
    separable: Vec<Separable>,
}

/// One factorisation of the Newton system for inequality weights `w`.
pub(crate) struct Newton<'a> {
    kkt: &'a Kkt,
    pub(crate) factor: frontal::Factor,
    exact: Vec<f64>,
    /// Per separable variable: its pivot.
    pivots: Vec<f64>,
    /// Their couplings to their `support`, one after another in the same order.
    cross: Vec<f64>,
}

impl Kkt {
    /// The pattern of `pr`'s Newton system, its inequalities condensed into the Hessian.
    pub(crate) fn new(pr: &Problem) -> Kkt {
        let n = pr.n;
        let me = pr.eq.len();
        // Separable variables; one in no inequality row is not worth the bookkeeping.
        let rows_of = super::separable(n, pr.p, pr.eq, pr.le, true);
        let candidate: Vec<bool> = rows_of.iter().map(|r| !r.is_empty()).collect();
        let mut unknown: Vec<Option<usize>> = vec![None; n + me];
        let mut next = 0;
        for i in 0..n {
            if !candidate[i] {
                unknown[i] = Some(next);
                next += 1;
            }
        }
        for r in 0..me {
            unknown[n + r] = Some(next);
            next += 1;
        }
        let size = next;
        let kid = |i: usize| unknown[i];
        // Groups of the kept unknowns.
        let all_groups = groups(pr);
        let mut group = vec![0; size];
        for (u, g) in all_groups.iter().enumerate() {
            if let Some(k) = kid(u) {
                group[k] = *g;
            }
        }
        // P's diagonal, summed in P's order (one pass; a scan of P per separable variable
        // was quadratic). Each sum starts where `Iterator::sum` starts (−0.0), so the values
        // are the old per-variable sums bit for bit.
        let mut p_diag: Vec<f64> = vec![std::iter::empty::<f64>().sum(); n];
        for &(a, b, v) in pr.p {
            if a == b && candidate[a] {
                p_diag[a] += v;
            }
        }
        let mut separable: Vec<Separable> = Vec::new();
        for i in 0..n {
            if !candidate[i] {
                continue;
            }
            let mut support: Vec<usize> = rows_of[i]
                .iter()
                .flat_map(|&(r, _)| pr.le[r].0.iter().filter_map(|&(j, _)| kid(j)))
                .collect();
            support.sort_unstable();
            support.dedup();
            let coef = rows_of[i]
                .iter()
                .map(|&(r, _)| {
                    pr.le[r]
                        .0
                        .iter()
                        .filter_map(|&(j, v)| {
                            kid(j).map(|k| (support.binary_search(&k).unwrap_or(0), v))
                        })
                        .collect()
                })
                .collect();
            let p_diag = p_diag[i];
            separable.push(Separable {
                var: i,
                p_diag,
                rows: rows_of[i].clone(),
                support,
                coef,
                entries: Vec::new(),
            });
        }
        let p_pairs =
            pr.p.iter()
                .filter_map(|&(i, j, _)| Some((kid(i)?, kid(j)?)));
        let e_pairs = pr.eq.iter().enumerate().flat_map(|(r, (a, _))| {
            let row = kid(n + r);
            a.iter().filter_map(move |&(i, _)| Some((row?, kid(i)?)))
        });
        // Each inequality row, and each separable variable's rows, couple their kept support
        // pairwise. Many share one support (a contact's three position rows, an equality's
        // two L1 rows, a slack and its rows), so each distinct support enters the pattern
        // once: the pairs would otherwise number millions on a long plan.
        let mut cliques: Vec<Vec<usize>> = pr
            .le
            .iter()
            .map(|(a, _)| {
                let mut support: Vec<usize> = a.iter().filter_map(|&(i, _)| kid(i)).collect();
                support.sort_unstable();
                support.dedup();
                support
            })
            .chain(separable.iter().map(|sp| sp.support.clone()))
            .collect();
        cliques.sort_unstable();
        cliques.dedup();
        let g_pairs = cliques.iter().flat_map(|support| {
            support
                .iter()
                .enumerate()
                .flat_map(move |(k, &a)| support[k..].iter().map(move |&b| (a, b)))
        });
        let sym = Symbolic::new(&group, p_pairs.chain(e_pairs).chain(g_pairs));
        let at = |a: usize, b: usize| sym.entry(a, b).unwrap_or(usize::MAX);
        for sp in &mut separable {
            for (k, &a) in sp.support.iter().enumerate() {
                for &b in &sp.support[k..] {
                    sp.entries.push(at(a, b));
                }
            }
        }
        let mut base = vec![0.0; sym.nnz()];
        for &(i, j, v) in pr.p {
            if let (Some(a), Some(b)) = (kid(i), kid(j)) {
                base[at(a, b)] += v;
            }
        }
        for (r, (a, _)) in pr.eq.iter().enumerate() {
            for &(i, v) in a {
                if let (Some(row), Some(k)) = (kid(n + r), kid(i)) {
                    base[at(row, k)] += v;
                }
            }
        }
        let diag: Vec<(usize, f64)> = (0..size)
            .map(|u| {
                (
                    at(u, u),
                    if u < size - me {
                        STATIC_REG
                    } else {
                        -STATIC_REG
                    },
                )
            })
            .collect();
        // A separable variable's rows enter through its elimination alone (see `factor`).
        let mut own_row = vec![false; pr.le.len()];
        for sp in &separable {
            for &(r, _) in &sp.rows {
                own_row[r] = true;
            }
        }
        let pairs = pr
            .le
            .iter()
            .zip(&own_row)
            .map(|((a, _), &own)| {
                if own {
                    return Vec::new();
                }
                let mut out = Vec::with_capacity(a.len() * (a.len() + 1) / 2);
                for (k, &(i, x)) in a.iter().enumerate() {
                    for (l, &(j, y)) in a.iter().enumerate().skip(k) {
                        if let (Some(ki), Some(kj)) = (kid(i), kid(j)) {
                            // A row naming a variable twice puts both halves of the pair
                            // on one diagonal entry.
                            let f = if l > k && i == j { 2.0 } else { 1.0 };
                            out.push((at(ki, kj), f * x * y));
                        }
                    }
                }
                out
            })
            .collect();
        Kkt {
            sym,
            unknown,
            size,
            base,
            pairs,
            diag,
            positive: (0..size).map(|u| u < size - me).collect(),
            separable,
        }
    }

    /// Factors for inequality weights `w`, into `spare`'s buffers when given (the factor of
    /// an earlier iteration, which has the same pattern).
    pub(crate) fn factor(&self, w: &[f64], spare: Option<frontal::Factor>) -> Newton<'_> {
        let mut v = self.base.clone();
        for (pairs, wi) in self.pairs.iter().zip(w) {
            for &(k, coef) in pairs {
                v[k] += wi * coef;
            }
        }
        let mut pivots = Vec::with_capacity(self.separable.len());
        let mut cross = Vec::with_capacity(self.separable.iter().map(|sp| sp.support.len()).sum());
        // Scratch shared by the separable variables (a TO's QP has thousands).
        let (mut wg, mut m, mut c, mut mc) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for sp in &self.separable {
            // Eliminating t from rows r (weights w_r, t's coefficient g_r, the rest c_r)
            // leaves Σ_rs M_rs c_r c_sᵀ with M_rs = w_r δ_rs − w_r w_s g_r g_s / D and
            // D = p + Σ w_r g_r². M's diagonal is formed as w_r (D − w_r g_r²)/D without the
            // subtraction: with one row's weight near 1e12 and its partner's near 1e-6 the
            // two terms cancel to nothing in floating point.
            let k = sp.rows.len();
            wg.clear();
            wg.extend(sp.rows.iter().map(|&(r, g)| (w[r], g)));
            let d = (sp.p_diag + wg.iter().map(|(w, g)| w * g * g).sum::<f64>()).max(1e-300);
            m.clear();
            m.resize(k * k, 0.0);
            for r in 0..k {
                for q in 0..k {
                    m[r * k + q] = if r == q {
                        let rest: f64 = sp.p_diag
                            + (0..k)
                                .filter(|&o| o != r)
                                .map(|o| wg[o].0 * wg[o].1 * wg[o].1)
                                .sum::<f64>();
                        wg[r].0 * rest / d
                    } else {
                        -wg[r].0 * wg[q].0 * wg[r].1 * wg[q].1 / d
                    };
                }
            }
            let ns = sp.support.len();
            c.clear();
            c.resize(k * ns, 0.0);
            let at = cross.len();
            cross.resize(at + ns, 0.0);
            let own = &mut cross[at..];
            for (r, coef) in sp.coef.iter().enumerate() {
                for &(l, x) in coef {
                    c[r * ns + l] += x;
                    own[l] += wg[r].0 * wg[r].1 * x;
                }
            }
            // mc = M C, then the upper triangle of Cᵀ M C.
            mc.clear();
            mc.resize(k * ns, 0.0);
            for r in 0..k {
                for q in 0..k {
                    let f = m[r * k + q];
                    for l in 0..ns {
                        mc[r * ns + l] += f * c[q * ns + l];
                    }
                }
            }
            let mut e = 0;
            for a in 0..ns {
                for b in a..ns {
                    let mut sum = 0.0;
                    for r in 0..k {
                        sum += c[r * ns + a] * mc[r * ns + b];
                    }
                    v[sp.entries[e]] += sum;
                    e += 1;
                }
            }
            pivots.push(d);
        }
        let exact = v.clone();
        for &(k, d) in &self.diag {
            v[k] += d;
        }
        let factor = match spare {
            Some(mut f) => {
                frontal::refactor(&mut f, &self.sym, &v, &self.positive, DELTA, EPS);
                f
            }
            None => frontal::factor(&self.sym, &v, &self.positive, DELTA, EPS),
        };
        Newton {
            kkt: self,
            factor,
            exact,
            pivots,
            cross,
        }
    }
}

impl Newton<'_> {
    /// Each separable variable with its pivot and its couplings to its support.
    fn separable(&self) -> impl Iterator<Item = (&Separable, f64, &[f64])> {
        let mut at = 0;
        self.kkt
            .separable
            .iter()
            .zip(&self.pivots)
            .map(move |(sp, &h)| {
                let cross = &self.cross[at..at + sp.support.len()];
                at += sp.support.len();
                (sp, h, cross)
            })
    }

    /// Solves the full Newton system (variables, then equality rows) for `rhs`.
    pub(crate) fn solve(&self, rhs: &[f64]) -> Vec<f64> {
        let kkt = self.kkt;
        let mut red = vec![0.0; kkt.size];
        for (u, k) in kkt.unknown.iter().enumerate() {
            if let Some(k) = k {
                red[*k] = rhs[u];
            }
        }
        for (sp, h, cross) in self.separable() {
            let f = rhs[sp.var] / h;
            for (&a, c) in sp.support.iter().zip(cross) {
                red[a] -= c * f;
            }
        }
        let mut x = red.clone();
        self.factor.solve(&kkt.sym, &mut x);
        // One step of refinement recovers what the static regularisation perturbs.
        let kx = kkt.sym.multiply(&self.exact, &x);
        let mut r: Vec<f64> = red.iter().zip(&kx).map(|(b, a)| b - a).collect();
        self.factor.solve(&kkt.sym, &mut r);
        for (xi, ri) in x.iter_mut().zip(&r) {
            *xi += ri;
        }
        let mut out = vec![0.0; rhs.len()];
        for (u, k) in kkt.unknown.iter().enumerate() {
            if let Some(k) = k {
                out[u] = x[*k];
            }
        }
        for (sp, h, cross) in self.separable() {
            let dot: f64 = sp.support.iter().zip(cross).map(|(&a, c)| c * x[a]).sum();
            out[sp.var] = (rhs[sp.var] - dot) / h;
        }
        out
    }
}

/// `½ xᵀPx + cᵀx` for P given by its upper-triangle triplets.
pub fn objective(p: &[(usize, usize, f64)], c: &[f64], x: &[f64]) -> f64 {
    let mut f: f64 = x.iter().zip(c).map(|(a, b)| a * b).sum();
    for &(i, j, v) in p {
        f += if i == j { 0.5 } else { 1.0 } * v * x[i] * x[j];
    }
    f
}

fn dot(a: &[(usize, f64)], x: &[f64]) -> f64 {
    a.iter().map(|&(i, v)| v * x[i]).sum()
}

fn inf_norm(x: impl Iterator<Item = f64>) -> f64 {
    x.fold(0.0, |m, v| m.max(v.abs()))
}

/// The largest step keeping `v + α dv` nonnegative (infinite if nothing limits it).
fn max_step(v: &[f64], dv: &[f64]) -> f64 {
    v.iter()
        .zip(dv)
        .filter(|(_, d)| **d < 0.0)
        .map(|(x, d)| -x / d)
        .fold(f64::INFINITY, f64::min)
}

/// Solves the QP.
pub fn solve(pr: &Problem, max_iter: u32, tol: Tolerances) -> Solution {
    let (n, me, mi) = (pr.n, pr.eq.len(), pr.le.len());
    let t0 = std::time::Instant::now();
    let kkt = Kkt::new(pr);
    let trace: u32 = std::env::var("MOTIONDISCO_QP_TRACE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    if trace > 0 {
        eprintln!(
            "qp: n {n} eq {me} le {mi}, groups {}, largest front {}, {:.2e} flops per factor, symbolic {:.1} ms",
            kkt.sym.groups(),
            kkt.sym.largest_front(),
            kkt.sym.flops(),
            t0.elapsed().as_secs_f64() * 1e3
        );
        if trace > 1 {
            eprintln!(
                "qp: {} separable variables; (group, update) sizes {:?}",
                kkt.separable.len(),
                kkt.sym.sizes()
            );
        }
    }
    let mut log: Vec<String> = Vec::new();
    let mut almost = false;
    // The end when the iteration cannot go on: the iterate if it is almost solved.
    let fail = |iterations, log: &[String], almost: bool, x: Vec<f64>| {
        if almost {
            return Solution {
                status: QpStatus::Solved,
                x,
                iterations,
            };
        }
        if trace > 0 {
            eprintln!(
                "qp: failed after {iterations} iterations\n{}",
                log.join("\n")
            );
        }
        Solution {
            status: QpStatus::Failed,
            x: vec![0.0; n],
            iterations,
        }
    };
    let e: Vec<f64> = pr.eq.iter().map(|r| r.1).collect();
    let g: Vec<f64> = pr.le.iter().map(|r| r.1).collect();
    let gx = |x: &[f64]| -> Vec<f64> { pr.le.iter().map(|(a, _)| dot(a, x)).collect() };
    let gt = |z: &[f64], out: &mut [f64]| {
        for ((a, _), zi) in pr.le.iter().zip(z) {
            for &(i, v) in a {
                out[i] += v * zi;
            }
        }
    };
    // Start: the least-squares point of the inequalities as equalities, s and z pushed
    // into the interior.
    let mut rhs = vec![0.0; n + me];
    for i in 0..n {
        rhs[i] = -pr.c[i];
    }
    for ((a, gi), _) in pr.le.iter().zip(0..) {
        for &(i, v) in a {
            rhs[i] += v * gi;
        }
    }
    rhs[n..].copy_from_slice(&e);
    let start = kkt.factor(&vec![1.0; mi], None);
    let sol = start.solve(&rhs);
    let mut spare = Some(start.factor);
    let mut x = sol[..n].to_vec();
    let mut y = sol[n..].to_vec();
    // Mehrotra's shift of s = g − Gx and z = −s into the interior, then a common
    // correction that makes the two complementary on average.
    let mut s: Vec<f64> = gx(&x).iter().zip(&g).map(|(a, b)| b - a).collect();
    let mut z: Vec<f64> = s.iter().map(|v| -v).collect();
    if mi > 0 {
        let lo = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let ds = (-1.5 * lo(&s)).max(0.0);
        let dz = (-1.5 * lo(&z)).max(0.0);
        s.iter_mut().for_each(|v| *v += ds);
        z.iter_mut().for_each(|v| *v += dz);
        let sz: f64 = s.iter().zip(&z).map(|(a, b)| a * b).sum();
        let (ss, zs): (f64, f64) = (s.iter().sum(), z.iter().sum());
        let (cs, cz) = (0.5 * sz / zs.max(1e-300), 0.5 * sz / ss.max(1e-300));
        // Floors keep an all-zero start (g = Gx everywhere) strictly inside.
        s.iter_mut().for_each(|v| *v = (*v + cs).max(1e-4));
        z.iter_mut().for_each(|v| *v = (*v + cz).max(1e-4));
    }
    let c_norm = 1.0 + inf_norm(pr.c.iter().copied());
    for it in 0..max_iter {
        // Residuals.
        let mut rx = pr.c.to_vec();
        for &(i, j, v) in pr.p {
            rx[i] += v * x[j];
            if i != j {
                rx[j] += v * x[i];
            }
        }
        for ((a, _), yr) in pr.eq.iter().zip(&y) {
            for &(i, v) in a {
                rx[i] += v * yr;
            }
        }
        gt(&z, &mut rx);
        let ry: Vec<f64> = pr.eq.iter().map(|(a, b)| dot(a, &x) - b).collect();
        let gxv = gx(&x);
        let rz: Vec<f64> = (0..mi).map(|i| gxv[i] + s[i] - g[i]).collect();
        let gap: f64 = s.iter().zip(&z).map(|(a, b)| a * b).sum();
        let pobj = objective(pr.p, pr.c, &x);
        if !gap.is_finite() || !pobj.is_finite() {
            return fail(it, &log, false, x);
        }
        // Rows are feasible each to its own scale: a joint bound (g ≈ 0.1) must not borrow
        // the slack of a duration bound (g ≈ 3). Only the gap and the dual residual get the
        // hundredfold allowance when the iteration cannot go on (clarabel's AlmostSolved):
        // a bound is a bound.
        let primal = ry
            .iter()
            .zip(&e)
            .all(|(r, b)| r.abs() <= tol.feas * (1.0 + b.abs()))
            && rz
                .iter()
                .zip(&g)
                .all(|(r, b)| r.abs() <= tol.feas * (1.0 + b.abs()));
        let within = |f: f64| {
            primal
                && inf_norm(rx.iter().copied()) <= f * tol.feas * c_norm
                && (gap <= f * tol.gap_abs || gap <= f * tol.gap_rel * pobj.abs())
        };
        almost = within(100.0);
        if within(1.0) {
            if trace > 0 {
                eprintln!(
                    "qp: solved in {it} iterations, {:.1} ms",
                    t0.elapsed().as_secs_f64() * 1e3
                );
            }
            return Solution {
                status: QpStatus::Solved,
                x,
                iterations: it,
            };
        }
        if trace > 0 {
            log.push(format!(
                "  it {it}: rx {:.2e}/{:.1e} ry {:.2e} rz {:.2e} gap {gap:.2e} pobj {pobj:.4e}",
                inf_norm(rx.iter().copied()),
                tol.feas * c_norm,
                inf_norm(ry.iter().copied()),
                inf_norm(rz.iter().copied()),
            ));
        }
        let w: Vec<f64> = (0..mi).map(|i| z[i] / s[i]).collect();
        let newton = kkt.factor(&w, spare.take());
        // The step for complementarity target `rs` (s∘z minus the centring and correction).
        let direction = |rs: &[f64]| {
            let t: Vec<f64> = (0..mi).map(|i| (z[i] * rz[i] - rs[i]) / s[i]).collect();
            let mut rhs = vec![0.0; n + me];
            for i in 0..n {
                rhs[i] = -rx[i];
            }
            let mut gtt = vec![0.0; n];
            gt(&t, &mut gtt);
            for i in 0..n {
                rhs[i] -= gtt[i];
            }
            for r in 0..me {
                rhs[n + r] = -ry[r];
            }
            let d = newton.solve(&rhs);
            let gdx = gx(&d[..n]);
            let dz: Vec<f64> = (0..mi).map(|i| w[i] * gdx[i] + t[i]).collect();
            let ds: Vec<f64> = (0..mi).map(|i| -rz[i] - gdx[i]).collect();
            (d, ds, dz)
        };
        let mu = gap / mi.max(1) as f64;
        let rs_aff: Vec<f64> = (0..mi).map(|i| s[i] * z[i]).collect();
        let (_, ds_a, dz_a) = direction(&rs_aff);
        let a_aff = max_step(&s, &ds_a).min(max_step(&z, &dz_a)).min(1.0);
        let mu_aff: f64 = (0..mi)
            .map(|i| (s[i] + a_aff * ds_a[i]) * (z[i] + a_aff * dz_a[i]))
            .sum::<f64>()
            / mi.max(1) as f64;
        let sigma = if mu > 0.0 {
            (mu_aff / mu).clamp(0.0, 1.0).powi(3)
        } else {
            0.0
        };
        let rs: Vec<f64> = (0..mi)
            .map(|i| s[i] * z[i] + ds_a[i] * dz_a[i] - sigma * mu)
            .collect();
        let (d, ds, dz) = direction(&rs);
        let alpha = (STEP_TO_BOUNDARY * max_step(&s, &ds).min(max_step(&z, &dz))).min(1.0);
        if !(alpha > 0.0) || d.iter().any(|v| !v.is_finite()) {
            if trace > 0 {
                log.push(format!(
                    "  stop: alpha {alpha:e} (affine {a_aff:e}), step finite {}, min s {:e}, min z {:e}, regularised pivots {}",
                    d.iter().all(|v| v.is_finite()),
                    s.iter().copied().fold(f64::INFINITY, f64::min),
                    z.iter().copied().fold(f64::INFINITY, f64::min),
                    newton.factor.regularized
                ));
            }
            return fail(it, &log, almost, x);
        }
        spare = Some(newton.factor);
        for i in 0..n {
            x[i] += alpha * d[i];
        }
        for r in 0..me {
            y[r] += alpha * d[n + r];
        }
        for i in 0..mi {
            s[i] += alpha * ds[i];
            z[i] += alpha * dz[i];
        }
        if mi == 0 {
            // An equality-constrained QP is one Newton step.
            return Solution {
                status: QpStatus::Solved,
                x,
                iterations: it + 1,
            };
        }
    }
    fail(max_iter, &log, almost, x)
}
