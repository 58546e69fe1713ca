//! A sparse convex QP assembled from triplets: minimise ½ xᵀPx + cᵀx subject to equality rows
//! `a·x = b` and inequality rows `a·x ≤ b`. A QP whose variables carry time stages is solved by
//! the structure-exploiting interior point of [`ipm`]; any other by clarabel. A QP that asks
//! for it ([`Qp::set_active_set`]) is first solved from its predicted active set ([`active`]),
//! the interior point answering only when that set does not verify.

pub mod active;
pub mod frontal;
pub mod ipm;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// Outcome of one QP solve.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpStatus {
    /// Solved to clarabel's tolerances (or its reduced ones).
    Solved,
    /// Clarabel stopped for another reason (infeasible, iteration limit, numerical trouble).
    Failed,
}

/// How a QP was answered, for the solver's figures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct QpFigures {
    /// The predicted active set gave the answer.
    pub by_active_set: bool,
    /// KKT factorisations: the interior point's (one for its start, one per iteration), plus
    /// the active set's tries.
    pub factorisations: usize,
}

/// A linear row: coefficients by variable, and the right-hand side.
pub type Linear = (Vec<(usize, f64)>, f64);

/// A QP under construction. Rows are kept in the order added.
#[derive(Default)]
pub struct Qp {
    n: usize,
    p: Vec<(usize, usize, f64)>,
    c: Vec<f64>,
    eq: Vec<Linear>,
    le: Vec<Linear>,
    stage: Vec<Option<usize>>,
    /// Stopping tolerances; `None`: [`TOLERANCES`].
    tolerances: Option<ipm::Tolerances>,
    /// Per inequality row: predicted to bind at the solution.
    le_active: Vec<bool>,
    /// Try the predicted active set before the interior point.
    active_set: bool,
}

/// Adds `½ w (r + a·x)²`'s Gauss–Newton terms to the upper-triangle triplets `p` and the
/// linear cost `c` (its constant dropped).
pub(crate) fn add_square(
    p: &mut Vec<(usize, usize, f64)>,
    c: &mut [f64],
    a: &[(usize, f64)],
    r: f64,
    w: f64,
) {
    for (k, &(i, ai)) in a.iter().enumerate() {
        c[i] += w * ai * r;
        // P is stored as its upper triangle: each unordered pair once.
        for &(j, aj) in &a[k..] {
            let (lo, hi) = if i <= j { (i, j) } else { (j, i) };
            p.push((lo, hi, w * ai * aj));
        }
    }
}

impl Qp {
    /// An empty QP over `n` variables.
    pub fn new(n: usize) -> Self {
        Qp {
            n,
            c: vec![0.0; n],
            ..Default::default()
        }
    }

    /// Number of variables.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Adds a fresh variable; returns its index.
    pub fn add_var(&mut self) -> usize {
        self.c.push(0.0);
        self.n += 1;
        self.n - 1
    }

    /// Puts variable `i` in time stage `stage` (`None`: it spans many stages). A QP with
    /// [`STRUCTURED_MIN_STAGES`] stages or more is solved by the structured interior point.
    pub fn set_stage(&mut self, i: usize, stage: Option<usize>) {
        if self.stage.len() <= i {
            self.stage.resize(i + 1, None);
        }
        self.stage[i] = stage;
    }

    /// The stage of variable `i`.
    pub fn stage(&self, i: usize) -> Option<usize> {
        self.stage.get(i).copied().flatten()
    }

    /// Solves to `tolerances` instead of [`TOLERANCES`].
    pub fn set_tolerances(&mut self, tolerances: ipm::Tolerances) {
        self.tolerances = Some(tolerances);
    }

    fn tolerances(&self) -> ipm::Tolerances {
        self.tolerances.unwrap_or(TOLERANCES)
    }

    /// Adds `value` to `P[i][j]` (and its mirror; give each off-diagonal pair once).
    pub fn add_p(&mut self, i: usize, j: usize, value: f64) {
        let (r, c) = if i <= j { (i, j) } else { (j, i) };
        self.p.push((r, c, value));
    }

    /// Adds `value` to the linear cost of variable `i`.
    pub fn add_c(&mut self, i: usize, value: f64) {
        self.c[i] += value;
    }

    /// Adds the least-squares term ½ w (a·x + r)² to the cost. `a` holds distinct indices.
    pub fn add_square(&mut self, a: &[(usize, f64)], r: f64, w: f64) {
        add_square(&mut self.p, &mut self.c, a, r, w);
    }

    /// Adds the equality row `a·x = b`.
    pub fn add_eq(&mut self, a: Vec<(usize, f64)>, b: f64) {
        self.eq.push((a, b));
    }

    /// The inequality rows `a·x ≤ b` added so far, in order.
    pub fn le_rows(&self) -> &[Linear] {
        &self.le
    }

    /// Adds the inequality row `a·x ≤ b`, predicted to bind if `b` is (nearly) zero or less.
    pub fn add_le(&mut self, a: Vec<(usize, f64)>, b: f64) {
        self.le_active.push(b <= ACTIVE_MARGIN);
        self.le.push((a, b));
    }

    /// Adds the inequality row `a·x ≤ b`, predicted to bind at the solution whatever `b` (an
    /// L1 slack's rows, which a met constraint makes bind).
    pub fn add_le_binding(&mut self, a: Vec<(usize, f64)>, b: f64) {
        self.le_active.push(true);
        self.le.push((a, b));
    }

    /// Solves by the predicted active set first ([`active`]), the interior point only when
    /// that set does not verify within [`ACTIVE_ROUNDS`] factorisations.
    pub fn set_active_set(&mut self, on: bool) {
        self.active_set = on;
    }

    /// Solves; returns the status and the primal solution.
    pub fn solve(&self, max_iter: u32) -> (QpStatus, Vec<f64>) {
        let (status, x, _) = self.solve_reporting(max_iter);
        (status, x)
    }

    /// [`Qp::solve`], also saying how it was answered.
    pub fn solve_reporting(&self, max_iter: u32) -> (QpStatus, Vec<f64>, QpFigures) {
        let mut figures = QpFigures::default();
        if self.active_set {
            let (x, attempt) = active::solve(
                self.n,
                &self.p,
                &self.c,
                &self.eq,
                &self.le,
                &self.le_active,
                ACTIVE_ROUNDS,
            );
            if std::env::var_os("MOTIONDISCO_QP_TRACE").is_some() {
                eprintln!(
                    "qp active set: n {} eq {} le {} binding {} factorisations {} {}",
                    self.n,
                    self.eq.len(),
                    self.le.len(),
                    attempt.active,
                    attempt.factorisations,
                    if x.is_some() { "verified" } else { "missed" }
                );
            }
            figures.factorisations = attempt.factorisations;
            if let Some(x) = x {
                figures.by_active_set = true;
                return (QpStatus::Solved, x, figures);
            }
        }
        let (status, x, factorisations) = self.solve_interior(max_iter);
        figures.factorisations += factorisations;
        (status, x, figures)
    }

    /// The interior point: structured for a staged QP, clarabel for any other; with its
    /// factorisations.
    fn solve_interior(&self, max_iter: u32) -> (QpStatus, Vec<f64>, usize) {
        let stages = self.stage.iter().flatten().max().map_or(0, |s| s + 1);
        if stages >= STRUCTURED_MIN_STAGES {
            let out = self.structured(max_iter);
            if std::env::var_os("MOTIONDISCO_QP_COMPARE").is_some() {
                let other = self.solve_clarabel(max_iter);
                eprintln!(
                    "qp compare: structured {:?} {:.6e}, clarabel {:?} {:.6e}",
                    out.0,
                    self.objective(&out.1),
                    other.0,
                    self.objective(&other.1)
                );
            }
            out
        } else {
            self.clarabel(max_iter)
        }
    }

    /// The objective at `x`.
    pub fn objective(&self, x: &[f64]) -> f64 {
        ipm::objective(&self.p, &self.c, x)
    }

    /// Solves with the structured interior point, whatever the stages.
    pub fn solve_structured(&self, max_iter: u32) -> (QpStatus, Vec<f64>) {
        let (status, x, _) = self.structured(max_iter);
        (status, x)
    }

    /// Solves with clarabel, ignoring the stages.
    pub fn solve_clarabel(&self, max_iter: u32) -> (QpStatus, Vec<f64>) {
        let (status, x, _) = self.clarabel(max_iter);
        (status, x)
    }

    /// [`Qp::solve_structured`] with its factorisations: the start's and one per iteration.
    fn structured(&self, max_iter: u32) -> (QpStatus, Vec<f64>, usize) {
        let mut stage = self.stage.clone();
        stage.resize(self.n, None);
        let problem = ipm::Problem {
            n: self.n,
            p: &self.p,
            c: &self.c,
            eq: &self.eq,
            le: &self.le,
            stage: &stage,
        };
        let s = ipm::solve(&problem, max_iter, self.tolerances());
        (s.status, s.x, s.iterations as usize + 1)
    }

    /// [`Qp::solve_clarabel`] with its factorisations: the start's (clarabel's default start
    /// solves a KKT system) and one per iteration.
    fn clarabel(&self, max_iter: u32) -> (QpStatus, Vec<f64>, usize) {
        let n = self.n;
        let p = csc(n, n, self.p.iter().copied());
        let rows = self.eq.iter().chain(&self.le);
        let mut trip = Vec::new();
        let mut b = Vec::with_capacity(self.eq.len() + self.le.len());
        for (r, (a, bi)) in rows.enumerate() {
            for &(j, v) in a {
                trip.push((r, j, v));
            }
            b.push(*bi);
        }
        let m = b.len();
        let a = csc(m, n, trip.into_iter());
        let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
        if !self.eq.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(self.eq.len()));
        }
        if !self.le.is_empty() {
            cones.push(SupportedConeT::NonnegativeConeT(self.le.len()));
        }
        let tol = self.tolerances();
        let settings = match DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .presolve_enable(false)
            .tol_gap_abs(tol.gap_abs)
            .tol_gap_rel(tol.gap_rel)
            .tol_feas(tol.feas)
            // Refinement cost a quarter of the solve time and changed no SQP step measurably.
            .iterative_refinement_enable(false)
            .build()
        {
            Ok(s) => s,
            Err(_) => return (QpStatus::Failed, vec![0.0; n], 0),
        };
        let mut solver = match DefaultSolver::new(&p, &self.c, &a, &b, &cones, settings) {
            Ok(s) => s,
            Err(_) => return (QpStatus::Failed, vec![0.0; n], 0),
        };
        solver.solve();
        let status = match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => QpStatus::Solved,
            _ => QpStatus::Failed,
        };
        (
            status,
            solver.solution.x.clone(),
            solver.solution.iterations as usize + 1,
        )
    }
}

/// Inequality rows with at most this margin at the linearisation point are predicted to bind.
pub const ACTIVE_MARGIN: f64 = 1e-7;

/// Factorisations the predicted active set gets before the interior point takes over: each
/// costs about one interior-point iteration.
pub const ACTIVE_ROUNDS: usize = 4;

/// Below this many stages clarabel's sparse LDLᵀ, which sees the sparsity inside each
/// knot's block, is the faster (TO, 13 knots: 0.2 s per QP against 0.4 s); above it the
/// structured interior point, whose cost stays linear in the knots (25 knots: 1.2 s against
/// 1.8 s; 61 knots: 4.4 s against 19.9 s).
pub const STRUCTURED_MIN_STAGES: usize = 20;

/// SQP steps need a few digits, not eight: 1e-6 took a third more interior-point iterations
/// and a third more time over the bench, for the same verdicts.
pub const TOLERANCES: ipm::Tolerances = ipm::Tolerances {
    feas: 1e-5,
    gap_abs: 1e-4,
    gap_rel: 1e-4,
};

/// The QP tolerances of a minimisation to a KKT point ([`crate::sqp::Settings::optimality`]):
/// an objective of order 1e-4 needs its QPs solved far below [`TOLERANCES`]' gap.
pub const TIGHT: ipm::Tolerances = ipm::Tolerances {
    feas: 1e-9,
    gap_abs: 1e-10,
    gap_rel: 1e-9,
};

/// The separable variables of a QP (the SQP's L1 slacks): no cross term in P (nor a diagonal
/// one unless `diagonal` allows it), in no equality row, alone among such variables in each of
/// their inequality rows, and in at least one. Per variable, its inequality rows with its
/// coefficient in each; empty for every other variable.
pub(crate) fn separable(
    n: usize,
    p: &[(usize, usize, f64)],
    eq: &[Linear],
    le: &[Linear],
    diagonal: bool,
) -> Vec<Vec<(usize, f64)>> {
    let mut candidate = vec![true; n];
    for &(i, j, _) in p {
        if i != j || !diagonal {
            candidate[i] = false;
            candidate[j] = false;
        }
    }
    for (a, _) in eq {
        for &(i, _) in a {
            candidate[i] = false;
        }
    }
    for (a, _) in le {
        if a.iter().filter(|&&(i, _)| candidate[i]).count() > 1 {
            for &(i, _) in a {
                candidate[i] = false;
            }
        }
    }
    let mut rows_of: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (r, (a, _)) in le.iter().enumerate() {
        for &(i, v) in a {
            if candidate[i] {
                rows_of[i].push((r, v));
            }
        }
    }
    rows_of
}

/// A CSC matrix from (row, col, value) triplets, duplicates summed.
fn csc(m: usize, n: usize, trip: impl Iterator<Item = (usize, usize, f64)>) -> CscMatrix<f64> {
    let mut t: Vec<(usize, usize, f64)> = trip.collect();
    t.sort_unstable_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0usize; n + 1];
    let mut rowval = Vec::with_capacity(t.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(t.len());
    let mut last: Option<(usize, usize)> = None;
    for (r, c, v) in t {
        if last == Some((r, c)) {
            if let Some(x) = nzval.last_mut() {
                *x += v;
            }
            continue;
        }
        last = Some((r, c));
        rowval.push(r);
        nzval.push(v);
        colptr[c + 1] += 1;
    }
    for j in 0..n {
        colptr[j + 1] += colptr[j];
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_least_squares() {
        // min ½ (x0 - 1)² + ½ (x1 + 2)² s.t. x0 + x1 = 0.5, x0 ≤ 0.6.
        let mut qp = Qp::new(2);
        qp.add_square(&[(0, 1.0)], -1.0, 1.0);
        qp.add_square(&[(1, 1.0)], 2.0, 1.0);
        qp.add_eq(vec![(0, 1.0), (1, 1.0)], 0.5);
        qp.add_le(vec![(0, 1.0)], 0.6);
        let (status, x) = qp.solve(50);
        assert_eq!(status, QpStatus::Solved);
        assert!(
            (x[0] - 0.6).abs() < 1e-4 && (x[1] + 0.1).abs() < 1e-4,
            "{x:?}"
        );
    }

    /// A seeded uniform draw in [-1, 1).
    fn draw(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    /// A chain QP like a multiple-shooting one: `knots` stages of `nv` variables, equality
    /// rows linking each stage to the one before, inequality rows within a stage (some
    /// active at the optimum), L1-style slack variables, and two long variables coupled to
    /// every stage. Feasible by construction.
    fn chain_qp(seed: u64, knots: usize, nv: usize) -> Qp {
        let mut seed = seed;
        let n_long = 2;
        let n = knots * nv + n_long;
        let mut qp = Qp::new(n);
        let feasible: Vec<f64> = (0..n).map(|_| draw(&mut seed)).collect();
        for k in 0..knots {
            for a in 0..nv {
                let i = k * nv + a;
                qp.set_stage(i, Some(k));
                qp.add_square(
                    &[(i, 1.0), (n - 1, 0.2)],
                    draw(&mut seed),
                    1.0 + draw(&mut seed).abs(),
                );
                qp.add_p(i, i, 1e-3);
                if k > 0 {
                    qp.add_p(i, i - nv, 0.1 * draw(&mut seed));
                }
            }
            if k > 0 {
                for e in 0..nv / 2 {
                    let mut a: Vec<(usize, f64)> = (0..nv)
                        .flat_map(|j| {
                            [
                                (k * nv + j, draw(&mut seed)),
                                ((k - 1) * nv + j, draw(&mut seed)),
                            ]
                        })
                        .collect();
                    a.push((n - 2 + e % 2, 0.5));
                    let b = a.iter().map(|&(i, v)| v * feasible[i]).sum();
                    qp.add_eq(a, b);
                }
            }
            for _ in 0..nv {
                let a: Vec<(usize, f64)> = (0..nv).map(|j| (k * nv + j, draw(&mut seed))).collect();
                let b = a.iter().map(|&(i, v)| v * feasible[i]).sum::<f64>()
                    + 0.1 * draw(&mut seed).abs();
                qp.add_le(a, b);
            }
            // An L1 slack: |r + a·x| ≤ t, t ≥ 0, cost 3 t.
            let a: Vec<(usize, f64)> = (0..nv).map(|j| (k * nv + j, draw(&mut seed))).collect();
            let r = draw(&mut seed);
            let t = qp.add_var();
            qp.set_stage(t, Some(k));
            qp.add_c(t, 3.0);
            let mut up = a.clone();
            up.push((t, -1.0));
            qp.add_le(up, -r);
            let mut down: Vec<(usize, f64)> = a.iter().map(|&(i, v)| (i, -v)).collect();
            down.push((t, -1.0));
            qp.add_le(down, r);
        }
        for l in 0..n_long {
            qp.add_p(n - 1 - l, n - 1 - l, 1.0);
            qp.add_le(vec![(n - 1 - l, 1.0)], 0.5);
        }
        qp
    }

    #[test]
    fn the_structured_interior_point_agrees_with_clarabel_on_chain_qps() {
        for (seed, knots, nv) in [(1, 3, 4), (2, 12, 6), (3, 30, 5)] {
            let qp = chain_qp(seed, knots, nv);
            let (sa, xa) = qp.solve_structured(60);
            let (sb, xb) = qp.solve_clarabel(60);
            assert_eq!(
                (sa, sb),
                (QpStatus::Solved, QpStatus::Solved),
                "seed {seed}"
            );
            let (fa, fb) = (qp.objective(&xa), qp.objective(&xb));
            assert!(
                (fa - fb).abs() <= 1e-4 * (1.0 + fb.abs()),
                "seed {seed}: objective {fa} against clarabel's {fb}"
            );
            let worst_eq = qp
                .eq
                .iter()
                .map(|(a, b)| (a.iter().map(|&(i, v)| v * xa[i]).sum::<f64>() - b).abs())
                .fold(0.0, f64::max);
            let worst_le = qp
                .le
                .iter()
                .map(|(a, b)| a.iter().map(|&(i, v)| v * xa[i]).sum::<f64>() - b)
                .fold(0.0, f64::max);
            assert!(
                worst_eq < 1e-5 && worst_le < 1e-5,
                "seed {seed}: {worst_eq} {worst_le}"
            );
        }
    }

    fn dot(a: &[(usize, f64)], x: &[f64]) -> f64 {
        a.iter().map(|&(i, v)| v * x[i]).sum()
    }

    #[test]
    fn a_predicted_active_set_is_kept_only_when_it_is_the_optimum() {
        let mut verified = 0;
        for (seed, knots, nv) in [(1, 3, 4), (2, 12, 6), (3, 30, 5)] {
            let mut qp = chain_qp(seed, knots, nv);
            // The verified answer is exact; clarabel's is within its tolerances.
            qp.set_tolerances(TIGHT);
            let (status, xb) = qp.solve_clarabel(60);
            assert_eq!(status, QpStatus::Solved);
            let fb = qp.objective(&xb);
            // Clarabel's binding rows, no row, every row.
            let binding: Vec<bool> = qp.le.iter().map(|(a, b)| b - dot(a, &xb) < 1e-6).collect();
            let m = qp.le.len();
            for (name, guess) in [
                ("clarabel's", binding),
                ("none", vec![false; m]),
                ("all", vec![true; m]),
            ] {
                let (x, attempt) = active::solve(qp.n, &qp.p, &qp.c, &qp.eq, &qp.le, &guess, 12);
                let Some(x) = x else {
                    assert_ne!(name, "clarabel's", "seed {seed}: {attempt:?}");
                    continue;
                };
                verified += 1;
                let f = qp.objective(&x);
                assert!(
                    (f - fb).abs() <= 1e-6 * (1.0 + fb.abs()),
                    "seed {seed}, {name}: objective {f} against clarabel's {fb}"
                );
                for (a, b) in &qp.eq {
                    assert!((dot(a, &x) - b).abs() < 1e-8, "seed {seed}, {name}");
                }
                for (a, b) in &qp.le {
                    assert!(dot(a, &x) - b < 1e-8, "seed {seed}, {name}");
                }
            }
        }
        assert!(verified >= 3, "only {verified} sets verified");
    }

    #[test]
    fn contradicting_l1_rows_leave_the_cheaper_one_violated() {
        // min ½ x² + 10 t₁ + t₂ with |x − 1| ≤ t₁ and |x + 1| ≤ t₂. The optimum meets the
        // dearer row: x = 1, t₂ = 2, objective 2.5. Predicted: both rows met, which
        // contradict each other.
        let mut qp = Qp::new(3);
        qp.add_p(0, 0, 1.0);
        qp.add_c(1, 10.0);
        qp.add_c(2, 1.0);
        qp.add_le_binding(vec![(0, 1.0), (1, -1.0)], 1.0);
        qp.add_le_binding(vec![(0, -1.0), (1, -1.0)], -1.0);
        qp.add_le_binding(vec![(0, 1.0), (2, -1.0)], -1.0);
        qp.add_le_binding(vec![(0, -1.0), (2, -1.0)], 1.0);
        let (x, attempt) = active::solve(qp.n, &qp.p, &qp.c, &qp.eq, &qp.le, &qp.le_active, 6);
        let x = x.unwrap_or_else(|| panic!("no set verified: {attempt:?}"));
        assert!(attempt.factorisations > 1, "{attempt:?}");
        assert!(
            (x[0] - 1.0).abs() < 1e-9 && x[1].abs() < 1e-9 && (x[2] - 2.0).abs() < 1e-9,
            "{x:?}"
        );
        qp.set_active_set(true);
        let (status, y, figures) = qp.solve_reporting(50);
        assert!(status == QpStatus::Solved && figures.by_active_set, "{y:?}");
        assert_eq!(figures.factorisations, attempt.factorisations);
        // Without the active set, clarabel's start and iterations are the count.
        qp.set_active_set(false);
        let (status, _, figures) = qp.solve_reporting(50);
        assert!(status == QpStatus::Solved && !figures.by_active_set);
        assert!(figures.factorisations > 1, "{figures:?}");
        let (_, z) = qp.solve_clarabel(50);
        assert!((qp.objective(&z) - 2.5).abs() < 1e-4, "{z:?}");
        // Hard rows that contradict each other have no answer to verify.
        let mut hard = Qp::new(1);
        hard.add_p(0, 0, 1.0);
        hard.add_eq(vec![(0, 1.0)], 1.0);
        hard.add_eq(vec![(0, 1.0)], 2.0);
        let (x, _) = active::solve(1, &hard.p, &hard.c, &hard.eq, &hard.le, &[], 4);
        assert_eq!(x, None);
    }

    #[test]
    fn an_infeasible_qp_is_reported_failed() {
        let mut qp = Qp::new(2);
        qp.set_stage(0, Some(0));
        qp.set_stage(1, Some(1));
        qp.add_p(0, 0, 1.0);
        qp.add_p(1, 1, 1.0);
        qp.add_le(vec![(0, 1.0)], -1.0);
        qp.add_le(vec![(0, -1.0)], -1.0);
        let (status, _) = qp.solve(40);
        assert_eq!(status, QpStatus::Failed);
    }

    #[test]
    fn a_square_of_two_variables_couples_them() {
        // min ½ (x0 + x1 - 2)² + ½ 1e-3 (x0² + x1²): symmetric optimum x0 = x1 ≈ 1.
        let mut qp = Qp::new(2);
        qp.add_square(&[(0, 1.0), (1, 1.0)], -2.0, 1.0);
        qp.add_square(&[(0, 1.0)], 0.0, 1e-3);
        qp.add_square(&[(1, 1.0)], 0.0, 1e-3);
        let (_, x) = qp.solve(50);
        assert!(
            (x[0] - x[1]).abs() < 1e-8 && (x[0] - 2.0 / 2.001).abs() < 1e-6,
            "{x:?}"
        );
    }
}
