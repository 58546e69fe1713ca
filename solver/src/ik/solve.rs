//! The kinematic check as an [`Nlp`]: the shared SQP of [`crate::sqp`] over the prefix's
//! [`Problem`], with the joint limits as hard bounds on each step.

use super::problem::{Problem, Row, Square, State};
use crate::qp::Qp;
use crate::sqp::{self, Nlp};
pub use crate::sqp::{Info, Outcome, Settings, Status};

/// Joints closer than this to a limit (rad or m) get a limit row in the QP.
const LIMIT_NEAR: f64 = 0.3;

/// Hard joint-limit rows on the robot tangent of knot `k` whose variables start at `offset`.
pub(crate) fn joint_limit_rows(p: &Problem, q: &[f64], offset: usize, qp: &mut Qp) {
    let m = p.model;
    for j in 0..m.njoints() {
        let i = offset + m.idx_v(j);
        let x = q[m.idx_q(j)];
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

impl Nlp for Problem<'_> {
    type State = State;

    fn n(&self) -> usize {
        self.vars.n
    }

    fn linearize(&self, state: &State) -> (Vec<Row>, Vec<Square>) {
        Problem::linearize(self, state)
    }

    fn step(&self, state: &State, delta: &[f64], scale: f64) -> State {
        Problem::step(self, state, delta, scale)
    }

    fn row_weight(&self, row: &Row) -> f64 {
        Problem::row_weight(self, row)
    }

    fn bounds(&self, state: &State, qp: &mut Qp) {
        for k in 0..self.vars.knots {
            joint_limit_rows(self, &state.q[k], self.vars.robot(k, 0), qp);
        }
    }

    fn stage(&self, i: usize) -> Option<usize> {
        (i < self.vars.stride * self.vars.knots).then(|| i / self.vars.stride)
    }

    fn name(&self) -> &'static str {
        "ik"
    }
}

/// Solves `p` from `state`.
pub fn solve(p: &Problem, state: State, settings: &Settings) -> Outcome<State> {
    sqp::solve(p, state, settings)
}
