//! The double-support CoM shift: the G1 stands on flat ground with both soles fixed, moves its
//! centre of mass sideways by a given amount and comes to rest. It is a small kinodynamic
//! problem in the TO's terms (integration, centroidal momentum driven by sole-corner forces in
//! friction pyramids, contacts held, joint limits, jerk cost) that `bench/ipopt_com_shift.py`
//! solves with CasADi + IPOPT as well, so the SQP of [`crate::sqp`] can be compared with the
//! field's standard tool on one problem. The base orientation is roll-pitch-yaw here (not the
//! model's quaternion) so that both solvers share one plain coordinate vector.

use nalgebra::{Matrix6xX, UnitQuaternion};
use robots::model::{BASE_NQ, ContactFrame};
use robots::spatial::{Mat3, Vec3, rpy_to_matrix};
use robots::{Centroidal, Data, Model, centroidal_map, forward_kinematics};
use serde_json::{Value, json};

use crate::ik::problem::{Row, Square, What, knot_row};
use crate::qp::Qp;
use crate::sqp::{self, Nlp};
use crate::to::problem::GRAVITY;

/// Coordinates per knot: base position, base roll-pitch-yaw, the joints.
pub const NQ: usize = 35;
/// Sole corners carrying a force (four per sole).
pub const CORNERS: usize = 8;
/// Values of [`Problem::knot_values_at`]: corners (24), CoM (3), sole poses (12), momentum (6).
pub const KNOT_VALUES: usize = 45;
const STRIDE: usize = NQ + NQ + 3 * CORNERS + NQ;
/// Forward-difference step of the configuration derivatives.
const FD: f64 = 1e-7;

/// The problem's figures. The weights are the TO's where the TO has the term.
#[derive(Clone, Debug)]
pub struct Settings {
    /// Intervals (the problem has `intervals + 1` knots).
    pub intervals: usize,
    /// Interval length, s.
    pub dt: f64,
    /// CoM displacement at the end, world (x, y), m.
    pub shift: [f64; 2],
    /// Friction coefficient of the pyramids.
    pub mu: f64,
    /// Weight of the squared joint-space jerk.
    pub w_jerk: f64,
    /// Weight of the squared joint deviation from the nominal posture (keeps the redundant
    /// joints' solution unique).
    pub w_posture: f64,
    /// Weight of the squared corner forces (in robot weights).
    pub w_force: f64,
    /// SQP settings: the TO's, set to minimise (below).
    pub sqp: sqp::Settings,
}

impl Default for Settings {
    fn default() -> Self {
        let to = crate::to::Settings::default();
        Settings {
            intervals: 20,
            dt: 0.05,
            shift: [0.0, 0.04],
            mu: to.mu,
            w_jerk: to.w_jerk,
            w_posture: 1e-2,
            w_force: to.w_force,
            sqp: sqp::Settings {
                // Minimise to a KKT point, as IPOPT does: the TO stops at the first feasible
                // iterate, 9.7 % above this problem's optimum.
                optimality: Some(1e-8),
                // Clarabel: at the minimisation's tight tolerances the structured interior
                // point failed about one QP in three here (46 iterations and 35 s to the
                // optimum, clarabel 7 and 2.0 s).
                structured: false,
                // The check's first penalty: at the TO's 50 the cost, scaled to order one,
                // held the rows 0.018 off for five iterations until ρ rose (11 iterations
                // against 7).
                rho: sqp::Settings::default().rho,
                // Every QP here is answered by its predicted active set (the soles' and the
                // momentum rows met, no cone face binding) in one factorisation: 0.18 s for
                // the 21-knot shift against 2.0 s through clarabel, the same 7 iterations.
                active_set: true,
                ..to.sqp
            },
        }
    }
}

/// The CoM-shift problem over a model with `left_sole` and `right_sole` contact frames.
pub struct Problem<'a> {
    /// The robot.
    pub model: &'a Model,
    /// Settings.
    pub settings: Settings,
    /// The start configuration (nominal standing posture), [`NQ`] coordinates.
    pub start: Vec<f64>,
    /// The sole contact frames, left then right.
    soles: [&'a ContactFrame; 2],
    /// Knot values at the start (the soles' poses are held at these).
    start_values: [f64; KNOT_VALUES],
}

/// Why a problem could not be built.
#[derive(Debug, thiserror::Error)]
#[error("the model has no {0} contact frame")]
pub struct MissingSole(&'static str);

/// Roll, pitch and yaw of a rotation `R = Rz(y) Ry(p) Rx(r)` (URDF's convention).
fn matrix_to_rpy(r: &Mat3) -> [f64; 3] {
    [
        r[(2, 1)].atan2(r[(2, 2)]),
        (-r[(2, 0)]).atan2((r[(2, 1)].powi(2) + r[(2, 2)].powi(2)).sqrt()),
        r[(1, 0)].atan2(r[(0, 0)]),
    ]
}

/// The model configuration (position, quaternion w x y z, joints) of coordinates `x`.
pub fn model_configuration(x: &[f64]) -> Vec<f64> {
    let rot = rpy_to_matrix([x[3], x[4], x[5]]);
    let u = UnitQuaternion::from_matrix(&rot);
    let mut q = Vec::with_capacity(NQ + 1);
    q.extend_from_slice(&x[..3]);
    q.extend_from_slice(&[u.w, u.i, u.j, u.k]);
    q.extend_from_slice(&x[6..]);
    q
}

/// Per-knot scratch of the kinematics.
struct Work {
    data: Data,
    cent: Centroidal,
    /// `A_G M / m`: momentum over mass per coordinate rate.
    amap: Matrix6xX<f64>,
}

impl<'a> Problem<'a> {
    /// The problem from the nominal standing posture of `model`.
    pub fn new(model: &'a Model, settings: Settings) -> Result<Self, MissingSole> {
        let left = model
            .contact_for_channel("left_sole")
            .ok_or(MissingSole("left_sole"))?;
        let right = model
            .contact_for_channel("right_sole")
            .ok_or(MissingSole("right_sole"))?;
        let q = robots::config::nominal(model);
        let rot = robots::spatial::quat_wxyz_to_matrix(q[3], q[4], q[5], q[6]);
        let mut start = q[..3].to_vec();
        start.extend_from_slice(&matrix_to_rpy(&rot));
        start.extend_from_slice(&q[BASE_NQ..]);
        let mut p = Problem {
            model,
            settings,
            start,
            soles: [left, right],
            start_values: [0.0; KNOT_VALUES],
        };
        let mut w = p.work();
        p.start_values = p.knot_values(&p.start, &vec![0.0; NQ], &mut w, false);
        Ok(p)
    }

    fn work(&self) -> Work {
        Work {
            data: Data::new(self.model),
            cent: Centroidal::new(self.model),
            amap: Matrix6xX::zeros(NQ),
        }
    }

    /// Knots.
    pub fn knots(&self) -> usize {
        self.settings.intervals + 1
    }

    /// First variable of knot `k`'s coordinates; its rates follow at `+ NQ`.
    pub fn q_var(&self, k: usize) -> usize {
        k * STRIDE
    }

    /// First variable of knot `k`'s rates.
    pub fn v_var(&self, k: usize) -> usize {
        k * STRIDE + NQ
    }

    /// First variable of knot `k`'s corner forces (x, y, z per corner, robot weights); the
    /// last knot has none.
    pub fn f_var(&self, k: usize) -> usize {
        k * STRIDE + 2 * NQ
    }

    /// First variable of knot `k`'s accelerations (the control of interval `k`); the last knot
    /// has none.
    pub fn a_var(&self, k: usize) -> usize {
        k * STRIDE + 2 * NQ + 3 * CORNERS
    }

    /// The warm start both solvers begin from: standing still, the weight spread over the
    /// eight corners.
    pub fn initial(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.n()];
        for k in 0..self.knots() {
            x[self.q_var(k)..self.q_var(k) + NQ].copy_from_slice(&self.start);
            if k < self.settings.intervals {
                for c in 0..CORNERS {
                    x[self.f_var(k) + 3 * c + 2] = 1.0 / CORNERS as f64;
                }
            }
        }
        x
    }

    /// The CoM the end must reach, world (x, y).
    pub fn target(&self) -> [f64; 2] {
        let c = &self.start_values[24..27];
        [c[0] + self.settings.shift[0], c[1] + self.settings.shift[1]]
    }

    /// The [`KNOT_VALUES`] at coordinates `x` and rates `v`: corners, CoM, sole poses, momentum.
    pub fn knot_values_at(&self, x: &[f64], v: &[f64]) -> [f64; KNOT_VALUES] {
        self.knot_values(x, v, &mut self.work(), false)
    }

    /// At coordinates `x` and rates `v`: the eight sole corners (left sole first, in
    /// [`ContactFrame::corners`] order), the CoM, per sole its origin and rotation entries
    /// (2,0), (2,1), (1,0), and the centroidal momentum over the mass. With `with_map`,
    /// `w.amap` receives the momentum's derivative in the rates.
    fn knot_values(
        &self,
        x: &[f64],
        v: &[f64],
        w: &mut Work,
        with_map: bool,
    ) -> [f64; KNOT_VALUES] {
        let model = self.model;
        let q = model_configuration(x);
        forward_kinematics(model, &mut w.data, &q);
        centroidal_map(model, &w.data, &mut w.cent);
        let mut out = [0.0; KNOT_VALUES];
        for (s, sole) in self.soles.iter().enumerate() {
            let body = &w.data.body_pose[sole.body];
            for (c, p) in sole.corners(body).iter().enumerate() {
                out[3 * (4 * s + c)..3 * (4 * s + c) + 3].copy_from_slice(p.as_slice());
            }
            let pose = sole.world_pose(body);
            let o = 27 + 6 * s;
            out[o..o + 3].copy_from_slice(pose.trans.as_slice());
            out[o + 3] = pose.rot[(2, 0)];
            out[o + 4] = pose.rot[(2, 1)];
            out[o + 5] = pose.rot[(1, 0)];
        }
        out[24..27].copy_from_slice(w.cent.com.as_slice());
        // The model's tangent is the base twist in the base frame: map coordinate rates to it.
        let rot = w.data.body_pose[0].rot;
        let (sp, cp) = x[4].sin_cos();
        let (sy, cy) = x[5].sin_cos();
        // World angular velocity = E·(ṙ, ṗ, ẏ), columns Rz·Ry·e_x, Rz·e_y, e_z.
        let e = Mat3::new(cy * cp, -sy, 0.0, sy * cp, cy, 0.0, -sp, 0.0, 1.0);
        let rt = rot.transpose();
        let rte = rt * e;
        let a = &w.cent.map;
        let m = model.total_mass;
        let mut h = [0.0; 6];
        for r in 0..6 {
            let mut sum = 0.0;
            for j in 0..3 {
                let lin: f64 = (0..3).map(|i| a[(r, i)] * rt[(i, j)]).sum();
                let ang: f64 = (0..3).map(|i| a[(r, 3 + i)] * rte[(i, j)]).sum();
                if with_map {
                    w.amap[(r, j)] = lin / m;
                    w.amap[(r, 3 + j)] = ang / m;
                }
                sum += lin * v[j] + ang * v[3 + j];
            }
            for j in 6..NQ {
                if with_map {
                    w.amap[(r, j)] = a[(r, j)] / m;
                }
                sum += a[(r, j)] * v[j];
            }
            h[r] = sum / m;
        }
        out[39..45].copy_from_slice(&h);
        out
    }

    /// Knot values at `x` and, with `jac`, their forward-difference derivatives in the
    /// coordinates (`[value][coordinate]`) and `w.amap`.
    fn knot(
        &self,
        x: &[f64],
        v: &[f64],
        w: &mut Work,
        jac: bool,
    ) -> ([f64; KNOT_VALUES], Vec<[f64; NQ]>) {
        let base = self.knot_values(x, v, w, jac);
        if !jac {
            return (base, Vec::new());
        }
        // The differences leave `w.amap` (the base point's) as it is: they skip the map.
        let mut d = vec![[0.0; NQ]; KNOT_VALUES];
        let mut xp = x.to_vec();
        for i in 0..NQ {
            xp[i] = x[i] + FD;
            let out = self.knot_values(&xp, v, w, false);
            xp[i] = x[i];
            for (r, (o, b)) in out.iter().zip(&base).enumerate() {
                d[r][i] = (o - b) / FD;
            }
        }
        (base, d)
    }

    fn rows_and_costs(&self, x: &[f64], jac: bool) -> (Vec<Row>, Vec<Square>) {
        let s = &self.settings;
        let (n_int, dt) = (s.intervals, s.dt);
        let mut w = self.work();
        let mut rows = Vec::new();
        let mut costs = Vec::new();
        let push = |rows: &mut Vec<Row>, value, j: Vec<(usize, f64)>, eq, (k, what)| {
            let j = if jac { j } else { Vec::new() };
            rows.push(knot_row(k, value, j, eq, what))
        };
        let knots: Vec<_> = (0..self.knots())
            .map(|k| {
                let (q, v) = (self.q_var(k), self.v_var(k));
                let (vals, d) = self.knot(&x[q..q + NQ], &x[v..v + NQ], &mut w, jac);
                (vals, d, w.amap.clone())
            })
            .collect();
        // The start: the nominal posture at rest.
        for i in 0..NQ {
            let (q, v) = (self.q_var(0) + i, self.v_var(0) + i);
            push(
                &mut rows,
                x[q] - self.start[i],
                vec![(q, 1.0)],
                true,
                (0, What::Start),
            );
            push(&mut rows, x[v], vec![(v, 1.0)], true, (0, What::Start));
        }
        for k in 0..n_int {
            let (q0, v0, a0, q1, v1) = (
                self.q_var(k),
                self.v_var(k),
                self.a_var(k),
                self.q_var(k + 1),
                self.v_var(k + 1),
            );
            for i in 0..NQ {
                let value = x[q1 + i] - x[q0 + i] - dt * x[v0 + i] - 0.5 * dt * dt * x[a0 + i];
                let j = vec![
                    (q1 + i, 1.0),
                    (q0 + i, -1.0),
                    (v0 + i, -dt),
                    (a0 + i, -0.5 * dt * dt),
                ];
                push(
                    &mut rows,
                    value,
                    j,
                    true,
                    (k, What::Dynamics("integration")),
                );
                let value = x[v1 + i] - x[v0 + i] - dt * x[a0 + i];
                let j = vec![(v1 + i, 1.0), (v0 + i, -1.0), (a0 + i, -dt)];
                push(&mut rows, value, j, true, (k, What::Dynamics("velocity")));
            }
            // Momentum over mass: h₁ − h₀ = dt·g·[Σf − e_z; Σ (p − c) × f].
            let (vk, dk, mk) = &knots[k];
            let (vn, dn, mn) = &knots[k + 1];
            let f0 = self.f_var(k);
            let c = Vec3::new(vk[24], vk[25], vk[26]);
            let mut force = Vec3::new(0.0, 0.0, -1.0);
            let mut torque = Vec3::zeros();
            for p in 0..CORNERS {
                let f = Vec3::new(x[f0 + 3 * p], x[f0 + 3 * p + 1], x[f0 + 3 * p + 2]);
                let arm = Vec3::new(vk[3 * p], vk[3 * p + 1], vk[3 * p + 2]) - c;
                force += f;
                torque += arm.cross(&f);
            }
            let g = dt * GRAVITY;
            for r in 0..6 {
                let rhs = if r < 3 { force[r] } else { torque[r - 3] };
                let value = vn[39 + r] - vk[39 + r] - g * rhs;
                let mut j = Vec::new();
                if jac {
                    for i in 0..NQ {
                        j.push((q1 + i, dn[39 + r][i]));
                        j.push((v1 + i, mn[(r, i)]));
                        j.push((v0 + i, -mk[(r, i)]));
                        let mut dq = -dk[39 + r][i];
                        if r >= 3 {
                            // d/dq of −g Σ (p − c) × f, component r − 3.
                            let mut dt_i = Vec3::zeros();
                            for p in 0..CORNERS {
                                let f =
                                    Vec3::new(x[f0 + 3 * p], x[f0 + 3 * p + 1], x[f0 + 3 * p + 2]);
                                let darm = Vec3::new(
                                    dk[3 * p][i] - dk[24][i],
                                    dk[3 * p + 1][i] - dk[25][i],
                                    dk[3 * p + 2][i] - dk[26][i],
                                );
                                dt_i += darm.cross(&f);
                            }
                            dq -= g * dt_i[r - 3];
                        }
                        j.push((q0 + i, dq));
                    }
                    for p in 0..CORNERS {
                        let arm = Vec3::new(vk[3 * p], vk[3 * p + 1], vk[3 * p + 2]) - c;
                        for d in 0..3 {
                            let mut e = Vec3::zeros();
                            e[d] = 1.0;
                            let coef = if r < 3 {
                                if r == d { 1.0 } else { 0.0 }
                            } else {
                                arm.cross(&e)[r - 3]
                            };
                            if coef != 0.0 {
                                j.push((f0 + 3 * p + d, -g * coef));
                            }
                        }
                    }
                }
                push(&mut rows, value, j, true, (k, What::Dynamics("momentum")));
            }
            // Friction pyramids and unilateral normals: μ f_z ± f_x ≥ 0, μ f_z ± f_y ≥ 0, f_z ≥ 0.
            for p in 0..CORNERS {
                let o = f0 + 3 * p;
                let (fx, fy, fz) = (x[o], x[o + 1], x[o + 2]);
                for (t, sign) in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)] {
                    let ft = if t == 0 { fx } else { fy };
                    let j = vec![(o + 2, s.mu), (o + t, sign)];
                    push(
                        &mut rows,
                        s.mu * fz + sign * ft,
                        j,
                        false,
                        (k, What::Friction),
                    );
                }
                push(
                    &mut rows,
                    fz,
                    vec![(o + 2, 1.0)],
                    false,
                    (k, What::Friction),
                );
            }
        }
        // The soles stay where they started.
        for (k, (vals, d, _)) in knots.iter().enumerate().skip(1) {
            let q = self.q_var(k);
            for r in 27..39 {
                let j = if jac {
                    (0..NQ)
                        .filter(|&i| d[r][i].abs() > 1e-12)
                        .map(|i| (q + i, d[r][i]))
                        .collect()
                } else {
                    Vec::new()
                };
                push(
                    &mut rows,
                    vals[r] - self.start_values[r],
                    j,
                    true,
                    (k, What::Reach),
                );
            }
        }
        // The end: at rest with the CoM shifted.
        let last = self.settings.intervals;
        for i in 0..NQ {
            let v = self.v_var(last) + i;
            push(
                &mut rows,
                x[v],
                vec![(v, 1.0)],
                true,
                (last, What::Dynamics("at rest")),
            );
        }
        let target = self.target();
        let (vals, d, _) = &knots[last];
        for (r, t) in target.iter().enumerate() {
            let q = self.q_var(last);
            let j = if jac {
                (0..NQ).map(|i| (q + i, d[24 + r][i])).collect()
            } else {
                Vec::new()
            };
            push(
                &mut rows,
                vals[24 + r] - t,
                j,
                true,
                (last, What::Dynamics("com target")),
            );
        }
        // Costs: jerk, posture, forces.
        let jw = |v: Vec<(usize, f64)>| if jac { v } else { Vec::new() };
        for k in 0..n_int.saturating_sub(1) {
            for i in 0..NQ {
                let (a0, a1) = (self.a_var(k) + i, self.a_var(k + 1) + i);
                costs.push(Square {
                    value: (x[a1] - x[a0]) / dt,
                    jac: jw(vec![(a1, 1.0 / dt), (a0, -1.0 / dt)]),
                    weight: s.w_jerk * dt,
                });
            }
        }
        for k in 1..self.knots() {
            for i in 6..NQ {
                let q = self.q_var(k) + i;
                costs.push(Square {
                    value: x[q] - self.start[i],
                    jac: jw(vec![(q, 1.0)]),
                    weight: s.w_posture * dt,
                });
            }
        }
        for k in 0..n_int {
            for i in 0..3 * CORNERS {
                let f = self.f_var(k) + i;
                costs.push(Square {
                    value: x[f],
                    jac: jw(vec![(f, 1.0)]),
                    weight: s.w_force * dt,
                });
            }
        }
        (rows, costs)
    }

    /// The objective `Σ ½ w r²` of the cost terms at `x`.
    pub fn objective(&self, x: &[f64]) -> f64 {
        let (_, costs) = self.rows_and_costs(x, false);
        costs
            .iter()
            .map(|c| 0.5 * c.weight * c.value * c.value)
            .sum()
    }

    /// The largest constraint violation at `x`, joint limits included.
    pub fn max_violation(&self, x: &[f64]) -> f64 {
        let (rows, _) = self.rows_and_costs(x, false);
        let mut worst = rows.iter().map(Row::violation).fold(0.0, f64::max);
        for k in 0..self.knots() {
            for j in 0..self.model.njoints() {
                let v = x[self.q_var(k) + 6 + j];
                worst = worst
                    .max(self.model.lower[j] - v)
                    .max(v - self.model.upper[j]);
            }
        }
        worst
    }
}

impl Nlp for Problem<'_> {
    type State = Vec<f64>;

    fn n(&self) -> usize {
        self.settings.intervals * STRIDE + 2 * NQ
    }

    fn linearize(&self, x: &Vec<f64>) -> (Vec<Row>, Vec<Square>) {
        self.rows_and_costs(x, true)
    }

    fn values(&self, x: &Vec<f64>) -> Option<(Vec<Row>, Vec<Square>)> {
        Some(self.rows_and_costs(x, false))
    }

    fn step(&self, x: &Vec<f64>, delta: &[f64], scale: f64) -> Vec<f64> {
        x.iter().zip(delta).map(|(a, d)| a + scale * d).collect()
    }

    fn hard(&self, row: &Row) -> bool {
        // Linear rows with a free control or a free force each, and the start: the TO's hard rows.
        matches!(
            row.label.what,
            What::Start
                | What::Friction
                | What::Dynamics("integration")
                | What::Dynamics("velocity")
                | What::Dynamics("at rest")
        )
    }

    fn bounds(&self, x: &Vec<f64>, qp: &mut Qp) {
        for k in 0..self.knots() {
            for j in 0..self.model.njoints() {
                let i = self.q_var(k) + 6 + j;
                qp.add_le(vec![(i, 1.0)], self.model.upper[j] - x[i]);
                qp.add_le(vec![(i, -1.0)], x[i] - self.model.lower[j]);
            }
        }
    }

    fn stage(&self, i: usize) -> Option<usize> {
        Some(i / STRIDE)
    }

    fn name(&self) -> &'static str {
        "com_shift"
    }
}

/// Solves the problem with the SQP from [`Problem::initial`].
pub fn solve(p: &Problem) -> sqp::Outcome<Vec<f64>> {
    sqp::solve(p, p.initial(), &p.settings.sqp)
}

fn mat(m: &Mat3) -> Value {
    json!(
        (0..3)
            .map(|r| (0..3).map(|c| m[(r, c)]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

fn vec3(v: &Vec3) -> Value {
    json!([v.x, v.y, v.z])
}

/// The problem and a solution of it as JSON for `bench/ipopt_com_shift.py`: the model as
/// loaded (joints, body inertias, soles), the settings, the start, the target, the warm start,
/// the knot values at a check point off the nominal posture and the solver's figures.
pub fn document(p: &Problem, res: &sqp::Outcome<Vec<f64>>) -> Value {
    let model = p.model;
    let x = &res.state;
    let objective = p.objective(x);
    // A check point off the nominal posture, for the other side's kinematics.
    let mut cx = p.start.clone();
    let mut cv = vec![0.0; NQ];
    for i in 0..NQ {
        let s = ((i as f64) * 1.7).sin();
        cx[i] += 0.1 * s;
        cv[i] = 0.3 * ((i as f64) * 0.9).cos();
    }
    let check = p.knot_values_at(&cx, &cv);
    let joints: Vec<Value> = (0..model.njoints())
        .map(|j| {
            let pl = &model.joint_placement[j];
            json!({
                "name": model.joint_names[j],
                "parent": model.body_parent[j + 1],
                "rot": mat(&pl.rot),
                "trans": vec3(&pl.trans),
                "axis": vec3(&model.joint_axis[j]),
                "revolute": model.joint_kind[j] == robots::model::JointKind::Revolute,
                "lower": model.lower[j],
                "upper": model.upper[j],
            })
        })
        .collect();
    let bodies: Vec<Value> = model
        .body_inertia
        .iter()
        .map(|i| json!({"mass": i.mass, "com": vec3(&i.com), "inertia": mat(&i.rot)}))
        .collect();
    let soles: Vec<Value> = ["left_sole", "right_sole"]
        .iter()
        .filter_map(|c| model.contact_for_channel(c))
        .map(|c| {
            json!({
                "body": c.body,
                "rot": mat(&c.placement.rot),
                "trans": vec3(&c.placement.trans),
                "half_extents": c.half_extents,
            })
        })
        .collect();
    let s = &p.settings;
    json!({
        "model": {"joints": joints, "bodies": bodies, "soles": soles, "mass": model.total_mass},
        "settings": {
            "intervals": s.intervals, "dt": s.dt, "shift": s.shift, "mu": s.mu,
            "w_jerk": s.w_jerk, "w_posture": s.w_posture, "w_force": s.w_force,
            "gravity": GRAVITY,
        },
        "start": p.start,
        "target": p.target(),
        "initial": p.initial(),
        "check": {"x": cx, "v": cv, "values": check.to_vec()},
        "sqp": {
            "status": format!("{:?}", res.status),
            "iterations": res.info.iterations,
            "objective": objective,
            "max_violation": p.max_violation(x),
            "solve_time_s": res.info.solve_time,
            "qps": res.info.qps,
            "active_set_qps": res.info.active_set_qps,
            "tol": s.sqp.tol,
            "x": x,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use robots::spatial::Vec3;

    #[test]
    fn the_rows_gradients_match_central_differences() {
        let model = robots::g1::model();
        let settings = Settings {
            intervals: 3,
            ..Settings::default()
        };
        let p = Problem::new(&model, settings).expect("the G1 has both soles");
        let x = crate::sqp::check::bump(&p, &p.initial(), 5, 0.05);
        // Every coordinate, rate and force of knot 1 and an acceleration of knot 0.
        let vars: Vec<usize> = (p.q_var(1)..p.a_var(1)).chain([p.a_var(0) + 9]).collect();
        let (err, at) = crate::sqp::check::worst_gradient_error(&p, &x, &vars, |_| true);
        assert!(err < 1e-5, "worst gradient error {err:.2e} at {at}");
    }

    /// The SQP's minimisation of a short CoM shift, re-evaluated with the robot's own
    /// kinematics: the CoM ends on target at rest, the soles never move, the forces stay in
    /// their pyramids and carry the weight on average, the joints within limits; and its
    /// objective is below the first feasible iterate's.
    #[test]
    fn the_minimised_shift_keeps_the_soles_and_reaches_the_target_below_the_first_feasible_cost() {
        let model = robots::g1::model();
        let settings = Settings {
            intervals: 8,
            dt: 0.1,
            ..Settings::default()
        };
        let p = Problem::new(&model, settings.clone()).expect("the G1 has both soles");
        let out = solve(&p);
        assert_eq!(out.status, sqp::Status::Feasible, "{:?}", out.info);
        let x = &out.state;
        let mut data = Data::new(&model);
        let mut com = robots::CenterOfMass::new(&model);
        let corners = |data: &Data| -> Vec<Vec3> {
            ["left_sole", "right_sole"]
                .iter()
                .flat_map(|c| {
                    let c = model.contact_for_channel(c).expect("sole");
                    c.corners(&data.body_pose[c.body])
                })
                .collect()
        };
        forward_kinematics(&model, &mut data, &model_configuration(&p.start));
        let start_corners = corners(&data);
        let start_com = robots::center_of_mass(&model, &data, &mut com);
        for k in 0..p.knots() {
            let q = &x[p.q_var(k)..p.q_var(k) + NQ];
            forward_kinematics(&model, &mut data, &model_configuration(q));
            for (a, b) in corners(&data).iter().zip(&start_corners) {
                assert!(
                    (a - b).norm() < 1e-6,
                    "knot {k}: a sole corner moved {:.2e} m",
                    (a - b).norm()
                );
            }
            for j in 0..model.njoints() {
                assert!(q[6 + j] >= model.lower[j] - 1e-9 && q[6 + j] <= model.upper[j] + 1e-9);
            }
            if k == p.settings.intervals {
                let c = robots::center_of_mass(&model, &data, &mut com);
                let moved = [c.x - start_com.x, c.y - start_com.y];
                assert!(
                    (moved[0] - settings.shift[0]).abs() < 1e-6
                        && (moved[1] - settings.shift[1]).abs() < 1e-6,
                    "the CoM moved {moved:?}"
                );
                let v = &x[p.v_var(k)..p.v_var(k) + NQ];
                assert!(v.iter().all(|r| r.abs() < 1e-8), "not at rest");
                continue;
            }
            let mut weight = 0.0;
            for c in 0..CORNERS {
                let f = &x[p.f_var(k) + 3 * c..p.f_var(k) + 3 * c + 3];
                let mu = settings.mu * f[2] + 1e-9;
                assert!(
                    f[2] >= -1e-9 && f[0].abs() <= mu && f[1].abs() <= mu,
                    "knot {k}: {f:?}"
                );
                weight += f[2];
            }
            // The CoM starts and ends at rest, so on average the soles carry the weight.
            assert!(
                weight > 0.5 && weight < 1.5,
                "knot {k}: the soles carry {weight} weights"
            );
        }
        // Net vertical impulse over the motion balances gravity's: Σ (f_z − 1)·dt = Δ(ż)·m/m = 0.
        let impulse: f64 = (0..p.settings.intervals)
            .map(|k| (0..CORNERS).map(|c| x[p.f_var(k) + 3 * c + 2]).sum::<f64>() - 1.0)
            .sum();
        assert!(
            impulse.abs() < 1e-6,
            "net vertical impulse {impulse:.2e} weights·intervals"
        );
        // Every QP was answered by its predicted active set, and clarabel's interior point
        // finds the same optimum (1.2e-6 apart when this was written: the SQPs stop on a
        // relative change of 1e-8, their QPs solved exactly and to 1e-9).
        assert_eq!(out.info.active_set_qps, out.info.qps, "{:?}", out.info);
        let mut interior = p.settings.clone();
        interior.sqp.active_set = false;
        let r = Problem::new(&model, interior).expect("soles");
        let by_clarabel = solve(&r);
        assert_eq!(by_clarabel.info.active_set_qps, 0);
        let (a, b) = (p.objective(x), r.objective(&by_clarabel.state));
        assert!(
            (a - b).abs() <= 1e-5 * b,
            "active set {a:.9e}, clarabel {b:.9e}"
        );
        let mut first = p.settings.clone();
        first.sqp.optimality = None;
        let q = Problem::new(&model, first).expect("soles");
        let feasible = solve(&q);
        assert_eq!(feasible.status, sqp::Status::Feasible);
        let (best, stopped) = (p.objective(x), q.objective(&feasible.state));
        assert!(
            best < stopped,
            "minimised {best:.6e}, first feasible {stopped:.6e}"
        );
    }
}
