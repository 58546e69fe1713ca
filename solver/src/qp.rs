//! A sparse convex QP assembled from triplets and solved with clarabel:
//! minimise ½ xᵀPx + cᵀx subject to equality rows `a·x = b` and inequality rows `a·x ≤ b`.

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

/// A QP under construction. Rows are kept in the order added.
#[derive(Default)]
pub struct Qp {
    n: usize,
    p: Vec<(usize, usize, f64)>,
    c: Vec<f64>,
    eq: Vec<(Vec<(usize, f64)>, f64)>,
    le: Vec<(Vec<(usize, f64)>, f64)>,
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
        for (k, &(i, ai)) in a.iter().enumerate() {
            self.c[i] += w * ai * r;
            // P is stored as its upper triangle: each unordered pair once.
            for &(j, aj) in &a[k..] {
                self.add_p(i, j, w * ai * aj);
            }
        }
    }

    /// Adds the equality row `a·x = b`.
    pub fn add_eq(&mut self, a: Vec<(usize, f64)>, b: f64) {
        self.eq.push((a, b));
    }

    /// Adds the inequality row `a·x ≤ b`.
    pub fn add_le(&mut self, a: Vec<(usize, f64)>, b: f64) {
        self.le.push((a, b));
    }

    /// Solves; returns the status and the primal solution.
    pub fn solve(&self, max_iter: u32) -> (QpStatus, Vec<f64>) {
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
        let settings = match DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iter)
            .presolve_enable(false)
            // SQP steps need a few digits, not eight: 1e-6 took a third more interior-point
            // iterations and a third more time over the bench, for the same verdicts.
            .tol_gap_abs(1e-4)
            .tol_gap_rel(1e-4)
            .tol_feas(1e-5)
            // Refinement cost a quarter of the solve time and changed no SQP step measurably.
            .iterative_refinement_enable(false)
            .build()
        {
            Ok(s) => s,
            Err(_) => return (QpStatus::Failed, vec![0.0; n]),
        };
        let mut solver = match DefaultSolver::new(&p, &self.c, &a, &b, &cones, settings) {
            Ok(s) => s,
            Err(_) => return (QpStatus::Failed, vec![0.0; n]),
        };
        solver.solve();
        let status = match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => QpStatus::Solved,
            _ => QpStatus::Failed,
        };
        (status, solver.solution.x.clone())
    }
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
