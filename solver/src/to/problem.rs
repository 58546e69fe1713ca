//! The kinodynamic multiple-shooting problem over a whole plan (DESIGN.md section 6, paper
//! eq. 2): the kinematic rows of [`crate::ik`] on the TO's knots, plus per interval the
//! robot's integration and centroidal dynamics, every movable object's Newton-Euler dynamics,
//! friction cones, velocity limits, sticking contacts between knots, the stage durations and
//! the jerk cost.
//!
//! Variables, in order: the kinematic problem's (robot tangent and object poses per knot,
//! contact phases); per knot the robot velocity `v`, acceleration `a`, centroidal momentum `h`
//! (divided by the mass) and each object's twist (vx, vy, vz, ωz); per knot the contact forces in face coordinates (u, v, normal), in units
//! of the robot's weight; one duration per mode.
//!
//! Gradients are analytic: the contact points' and the CoM's Jacobians, the centroidal
//! momentum's configuration derivative and the Lie-group Jacobians of the configuration
//! difference and integration (all from `robots`), so a linearisation costs linear time in
//! the knots. Finite differences ([`Differences`]) remain as their test oracle and the bench's
//! baseline.

use nalgebra::{Matrix3xX, Matrix6xX};
use robots::spatial::{Mat3, Mat6, Vec3};
use robots::{Centroidal, Data, Jacobians};
use scenes::ContactValue;
use scenes::scene::ChannelKind;

use crate::ik::problem::{
    FaceRef, Label, Problem as Kinematic, Row, Square, State as KinState, What, object_pose,
};
use crate::qp::Qp;
use crate::sqp::Nlp;

use super::Settings;

mod fd;
pub use fd::Differences;
use fd::Jac;

/// A joint whose peak inside an interval comes within this of a limit (rad) gets a row.
const INTERVAL_LIMIT_NEAR: f64 = 0.05;

/// Gravity, m/s².
pub const GRAVITY: f64 = 9.81;

/// Where a contact force acts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Anchor {
    /// Corner `corner` of robot contact frame `contact` (a sole).
    Corner {
        /// Index into the model's contact frames.
        contact: usize,
        /// Corner, in [`robots::model::ContactFrame::corners`] order.
        corner: usize,
    },
    /// The origin of robot contact frame `contact` (a palm).
    Origin {
        /// Index into the model's contact frames.
        contact: usize,
    },
    /// A point fixed on movable object `slot` (a corner of its resting face), object frame.
    OnObject {
        /// Movable slot.
        slot: usize,
        /// Offset from the object's centre, object frame.
        local: Vec3,
    },
}

/// One contact force at one knot: three variables in the touched face's frame.
#[derive(Clone, Debug)]
pub struct ForcePoint {
    /// The channel making the contact.
    pub channel: usize,
    /// Where the force acts.
    pub anchor: Anchor,
    /// The face pushing back (its normal is the force's normal direction).
    pub face: FaceRef,
    /// The movable object the force acts on, `None` for the robot.
    pub on: Option<usize>,
    /// Index of the first of the three variables.
    pub offset: usize,
}

/// A robot contact that one phase pins at both knots of an interval.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pinned {
    /// The channel.
    pub channel: usize,
    /// Index into the model's contact frames.
    pub contact: usize,
    /// A sole (a flat contact) rather than a palm (a point).
    pub sole: bool,
    /// The movable slot holding the touched face, `None` for a fixed face.
    pub holder: Option<usize>,
}

/// The TO iterate.
#[derive(Clone, Debug)]
pub struct State {
    /// Configurations, object poses and phases (the kinematic problem's state).
    pub kin: KinState,
    /// Robot velocity per knot.
    pub v: Vec<Vec<f64>>,
    /// Robot acceleration per knot (the control of the interval that starts there).
    pub a: Vec<Vec<f64>>,
    /// Centroidal momentum per knot ([linear; angular about the CoM] / mass).
    pub h: Vec<[f64; 6]>,
    /// Twist (vx, vy, vz, ωz) of each movable object per knot.
    pub w: Vec<Vec<[f64; 4]>>,
    /// Forces (u, v, normal components, robot weights) per knot and force point.
    pub f: Vec<Vec<[f64; 3]>>,
    /// Duration of each mode, s.
    pub t: Vec<f64>,
}

/// Kinematic quantities of one knot that the dynamics rows read.
#[derive(Clone)]
struct Kin {
    /// Centroidal momentum matrix.
    ag: Matrix6xX<f64>,
    /// Centre of mass.
    com: Vec3,
    /// World position of each robot-anchored force point (zero for object anchors).
    points: Vec<Vec3>,
    /// With gradients: the 3 × nv Jacobian of each robot-anchored force point (zero for
    /// object anchors).
    point_jac: Vec<Matrix3xX<f64>>,
    /// With gradients: `∂(A_G(q) v)/∂q` at the knot's velocity.
    dh_dq: Matrix6xX<f64>,
}

/// How [`Problem`] fills the rows' gradients.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Gradients {
    /// Values only.
    None,
    /// Analytic derivatives.
    Analytic,
    /// The dynamics rows by finite differences (the rest analytic).
    Differences(Differences),
}

/// The TO problem.
pub struct Problem<'a> {
    /// Kinematic rows over the TO's knots.
    pub kin: Kinematic<'a>,
    /// Settings.
    pub settings: Settings,
    /// Knots per mode.
    pub per_mode: usize,
    /// Modes.
    pub modes: usize,
    /// Force points per knot.
    pub forces: Vec<Vec<ForcePoint>>,
    /// Per interval, the robot contacts one phase pins at both of its knots. They must not
    /// move between the knots either.
    pub pinned: Vec<Vec<Pinned>>,
    /// First TO-dynamics variable (after the kinematic ones).
    dyn_offset: usize,
    /// Dynamics variables per knot.
    dyn_stride: usize,
    /// End of each knot's force variables.
    force_end: Vec<usize>,
    /// First duration variable.
    dur_offset: usize,
    /// Total variables.
    n: usize,
    /// Robot mass, kg.
    mass: f64,
    /// Mass and principal inertia of each movable slot.
    objects: Vec<(f64, Vec3)>,
    /// Half-diagonal of each movable slot, m.
    radius: Vec<f64>,
    /// Durations of the warm start (a weak pull keeps them from drifting).
    pub t_guess: Vec<f64>,
    /// The goal's continuous targets (terminal cost).
    pub targets: Vec<scenes::scene::Target>,
}

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

impl<'a> Problem<'a> {
    /// The problem on the TO layout `kin.layout` (`per_mode` knots per mode).
    pub fn new(
        kin: Kinematic<'a>,
        modes: usize,
        targets: Vec<scenes::scene::Target>,
        settings: Settings,
    ) -> Self {
        let per_mode = settings.knots_per_mode;
        let scene = kin.scene;
        let model = kin.model;
        let nv = model.nv;
        let ns = kin.movables.len();
        let knots = kin.vars.knots;
        let dyn_offset = kin.vars.n;
        let dyn_stride = 2 * nv + 6 + 4 * ns;
        let mut next = dyn_offset + dyn_stride * knots;
        let mut forces = Vec::with_capacity(knots);
        let mut force_end = Vec::with_capacity(knots);
        for k in 0..knots {
            let mode = kin.layout.knots[k].mode;
            let mut pts = Vec::new();
            // The last knot ends the last interval: no force acts from it.
            if k + 1 < knots {
                for (c, ch) in scene.channels.iter().enumerate() {
                    // Forces follow the mode's own values: a contact lifted at this switch is
                    // still in place here but carries nothing.
                    let value = mode_value(&kin, mode, k, c);
                    for (anchor, face, on) in force_points(&kin, c, ch.kind, value) {
                        pts.push(ForcePoint {
                            channel: c,
                            anchor,
                            face,
                            on,
                            offset: next,
                        });
                        next += 3;
                    }
                }
            }
            forces.push(pts);
            force_end.push(next);
        }
        let layout = &kin.layout;
        let pinned = (0..knots.saturating_sub(1))
            .map(|k| {
                (0..scene.channels.len())
                    .filter_map(|c| {
                        let ph = layout.knot_phase[k][c]?;
                        if layout.knot_phase[k + 1][c] != Some(ph) {
                            return None;
                        }
                        let sole = match scene.channels[c].kind {
                            ChannelKind::Sole => true,
                            ChannelKind::Ee => false,
                            ChannelKind::Object(_) => return None,
                        };
                        let env_id = layout.phases[ph].value.env_id()?;
                        let holder = kin.face(env_id)?.slot;
                        let contact = model
                            .contacts
                            .iter()
                            .position(|f| f.channel == scene.channels[c].name)?;
                        Some(Pinned {
                            channel: c,
                            contact,
                            sole,
                            holder,
                        })
                    })
                    .collect()
            })
            .collect();
        let dur_offset = next;
        let n = next + modes;
        let objects = kin
            .movables
            .iter()
            .map(|&o| {
                let obj = &scene.objects[o];
                let h = obj.shape.half_extents();
                let m = obj.mass;
                let i = Vec3::new(
                    m / 3.0 * (h[1] * h[1] + h[2] * h[2]),
                    m / 3.0 * (h[0] * h[0] + h[2] * h[2]),
                    m / 3.0 * (h[0] * h[0] + h[1] * h[1]),
                );
                (m, i)
            })
            .collect();
        let radius = kin
            .movables
            .iter()
            .map(|&o| v3(scene.objects[o].shape.half_extents()).norm().max(1e-3))
            .collect();
        Problem {
            radius,
            mass: model.total_mass,
            kin,
            settings,
            per_mode,
            modes,
            forces,
            pinned,
            dyn_offset,
            dyn_stride,
            force_end,
            dur_offset,
            n,
            objects,
            t_guess: vec![1.0; modes],
            targets,
        }
    }

    /// Number of knots.
    pub fn knots(&self) -> usize {
        self.kin.vars.knots
    }

    /// Index of robot velocity `j` at knot `k`.
    pub fn v_var(&self, k: usize, j: usize) -> usize {
        self.dyn_offset + k * self.dyn_stride + j
    }

    /// Index of robot acceleration `j` at knot `k`.
    pub fn a_var(&self, k: usize, j: usize) -> usize {
        self.dyn_offset + k * self.dyn_stride + self.kin.model.nv + j
    }

    /// Index of momentum component `r` at knot `k`.
    pub fn h_var(&self, k: usize, r: usize) -> usize {
        self.dyn_offset + k * self.dyn_stride + 2 * self.kin.model.nv + r
    }

    /// Index of twist component `d` of movable slot `s` at knot `k`.
    pub fn w_var(&self, k: usize, s: usize, d: usize) -> usize {
        self.dyn_offset + k * self.dyn_stride + 2 * self.kin.model.nv + 6 + 4 * s + d
    }

    /// Index of mode `m`'s duration.
    pub fn t_var(&self, m: usize) -> usize {
        self.dur_offset + m
    }

    /// The interval step of knot `k` (the interval from `k` to `k + 1`), s.
    pub fn dt(&self, state: &State, k: usize) -> f64 {
        state.t[self.kin.layout.knots[k].mode] / self.per_mode as f64
    }

    /// Start time of every knot, s.
    pub fn times(&self, state: &State) -> Vec<f64> {
        let mut t = vec![0.0; self.knots()];
        for k in 1..self.knots() {
            t[k] = t[k - 1] + self.dt(state, k - 1);
        }
        t
    }

    /// Weight of the robot, N (the force unit).
    pub fn weight(&self) -> f64 {
        self.mass * GRAVITY
    }

    /// World axes (u, v, normal) of a face at knot `k`.
    pub fn face_axes(&self, state: &KinState, k: usize, face: &FaceRef) -> Mat3 {
        let r = self.kin.holder_pose(state, k, face).rot;
        Mat3::from_columns(&[r * face.u, r * face.v, r * face.normal])
    }

    /// The kinematics of knot `k` at configuration `q`; with `v`, also the force points'
    /// Jacobians and the momentum's derivative at velocity `v`.
    fn kinematics(
        &self,
        q: &[f64],
        k: usize,
        v: Option<&[f64]>,
        ws: &mut Workspace,
        out: &mut Kin,
    ) {
        let model = self.kin.model;
        robots::forward_kinematics(model, &mut ws.data, q);
        robots::centroidal_map(model, &ws.data, &mut ws.cm);
        out.ag.copy_from(&ws.cm.map);
        out.com = ws.cm.com;
        if let Some(v) = v {
            robots::compute_joint_jacobians(model, &ws.data, &mut ws.jac);
            robots::centroidal_momentum_derivative(model, &ws.data, &mut ws.cm, v);
            out.dh_dq.copy_from(&ws.cm.dh_dq);
        }
        for (i, fp) in self.forces[k].iter().enumerate() {
            let (body, point) = match fp.anchor {
                Anchor::Corner { contact, corner } => {
                    let c = &model.contacts[contact];
                    (c.body, c.corners(&ws.data.body_pose[c.body])[corner])
                }
                Anchor::Origin { contact } => {
                    let c = &model.contacts[contact];
                    (c.body, c.world_pose(&ws.data.body_pose[c.body]).trans)
                }
                Anchor::OnObject { .. } => continue,
            };
            out.points[i] = point;
            if v.is_some() {
                robots::point_jacobian(model, &ws.jac, body, &point, &mut out.point_jac[i]);
            }
        }
    }

    fn empty_kin(&self, k: usize) -> Kin {
        let nv = self.kin.model.nv;
        Kin {
            ag: Matrix6xX::zeros(nv),
            com: Vec3::zeros(),
            points: vec![Vec3::zeros(); self.forces[k].len()],
            point_jac: vec![Matrix3xX::zeros(nv); self.forces[k].len()],
            dh_dq: Matrix6xX::zeros(nv),
        }
    }

    /// Rows of interval `k` (knot `k` to `k + 1`) from the local quantities, in the order:
    /// integration (nv), velocity (nv), momentum (6), then per movable slot position (4),
    /// linear (3) and angular (3) Newton-Euler rows.
    fn interval(&self, st: &State, k: usize, diff: &[f64], ki: &Kin, out: &mut Vec<f64>) {
        out.clear();
        let nv = self.kin.model.nv;
        let dt = self.dt(st, k);
        let (v0, v1, a) = (&st.v[k], &st.v[k + 1], &st.a[k]);
        for j in 0..nv {
            out.push(diff[j] - dt * v0[j] - 0.5 * dt * dt * a[j]);
        }
        for j in 0..nv {
            out.push(v1[j] - v0[j] - dt * a[j]);
        }
        // Wrench on the robot (world, about its CoM) and on every movable object (about its
        // centre), from the forces of knot k.
        let w0 = self.weight();
        let mut force = Vec3::new(0.0, 0.0, -w0);
        let mut torque = Vec3::zeros();
        let ns = self.kin.movables.len();
        let mut obj_force: Vec<Vec3> = (0..ns)
            .map(|s| Vec3::new(0.0, 0.0, -self.objects[s].0 * GRAVITY))
            .collect();
        let mut obj_torque = vec![Vec3::zeros(); ns];
        for (i, fp) in self.forces[k].iter().enumerate() {
            let axes = self.face_axes(&st.kin, k, &fp.face);
            let f = axes * v3(st.f[k][i]) * w0;
            let point = match fp.anchor {
                Anchor::OnObject { slot, local } => {
                    let pose = object_pose(&st.kin.obj[k][slot]);
                    pose.trans + pose.rot * local
                }
                _ => ki.points[i],
            };
            match fp.on {
                None => {
                    force += f;
                    torque += (point - ki.com).cross(&f);
                }
                Some(s) => {
                    obj_force[s] += f;
                    obj_torque[s] += (point - v3_of(&st.kin.obj[k][s])).cross(&f);
                }
            }
            // The face's holder, when movable, is pushed back.
            if let Some(h) = fp.face.slot {
                obj_force[h] -= f;
                obj_torque[h] -= (point - v3_of(&st.kin.obj[k][h])).cross(&f);
            }
        }
        let (h0, h1) = (&st.h[k], &st.h[k + 1]);
        for r in 0..3 {
            out.push(h1[r] - h0[r] - dt * force[r] / self.mass);
        }
        for r in 0..3 {
            out.push(h1[3 + r] - h0[3 + r] - dt * torque[r] / self.mass);
        }
        for s in 0..ns {
            let (p0, p1) = (st.kin.obj[k][s], st.kin.obj[k + 1][s]);
            let (t0, t1) = (st.w[k][s], st.w[k + 1][s]);
            for d in 0..4 {
                out.push(p1[d] - p0[d] - 0.5 * dt * (t0[d] + t1[d]));
            }
            let (m, inertia) = self.objects[s];
            for r in 0..3 {
                out.push(t1[r] - t0[r] - dt * obj_force[s][r] / m);
            }
            // Objects stay upright (their roll and pitch rates are zero), so the torque about
            // those axes must vanish; about z it turns the object. In angular momentum over
            // m·r (r the half-diagonal), m/s like the linear rows: in rad/s a small box's
            // inertia would make these rows a hundred times stiffer than the rest.
            let mr = m * self.radius[s];
            out.push(-dt * obj_torque[s][0] / mr);
            out.push(-dt * obj_torque[s][1] / mr);
            out.push((inertia[2] * (t1[3] - t0[3]) - dt * obj_torque[s][2]) / mr);
        }
    }

    fn interval_label(&self, k: usize, row: usize) -> Label {
        let nv = self.kin.model.nv;
        let what = if row < nv {
            What::Dynamics("integration")
        } else if row < 2 * nv {
            What::Dynamics("velocity")
        } else if row < 2 * nv + 6 {
            What::Dynamics("momentum")
        } else {
            What::Dynamics("object")
        };
        let channel = (row >= 2 * nv + 6).then(|| {
            let s = (row - 2 * nv - 6) / 10;
            self.kin.scene.object_channel(self.kin.movables[s])
        });
        Label {
            knot: k,
            channel: channel.flatten(),
            env_id: None,
            what,
        }
    }

    /// The interval rows of `k` with their gradients, then the centroidal-map rows of knot
    /// `k` (and of the last knot after the last interval).
    fn interval_rows(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        rows: &mut Vec<Row>,
        grad: Gradients,
    ) {
        let model = self.kin.model;
        let (qi, qj) = (&st.kin.q[k], &st.kin.q[k + 1]);
        let mut diff = vec![0.0; model.nv];
        robots::config::difference(model, qi, qj, &mut diff);
        let mut ki = self.empty_kin(k);
        let analytic = grad == Gradients::Analytic;
        self.kinematics(qi, k, analytic.then_some(&st.v[k][..]), ws, &mut ki);
        let mut base = Vec::new();
        self.interval(st, k, &diff, &ki, &mut base);
        let mut map_base = Vec::new();
        self.map_residual(st, k, &ki, &mut map_base);
        let (jac, map_jac) = match grad {
            Gradients::None => (vec![Vec::new(); base.len()], vec![Vec::new(); 6]),
            Gradients::Analytic => (
                self.interval_jacobian(st, k, &ki),
                self.map_jacobian(k, &ki),
            ),
            Gradients::Differences(scheme) => {
                self.interval_differences(st, k, ws, (&base, &map_base), scheme)
            }
        };
        for (r, (value, jac)) in base.into_iter().zip(jac).enumerate() {
            rows.push(Row {
                value,
                jac,
                eq: true,
                label: self.interval_label(k, r),
            });
        }
        self.push_map_rows(k, map_base, map_jac, rows);
        if k + 2 == self.knots() {
            // The last knot's map.
            let mut kl = self.empty_kin(k + 1);
            self.kinematics(qj, k + 1, analytic.then_some(&st.v[k + 1][..]), ws, &mut kl);
            let mut lb = Vec::new();
            self.map_residual(st, k + 1, &kl, &mut lb);
            let lj = match grad {
                Gradients::None => vec![Vec::new(); 6],
                Gradients::Analytic => self.map_jacobian(k + 1, &kl),
                Gradients::Differences(scheme) => self.map_differences(st, k + 1, ws, &lb, scheme),
            };
            self.push_map_rows(k + 1, lb, lj, rows);
        }
    }

    /// The gradient of the map rows of knot `k` along `h_k` and `v_k`, where they are linear.
    fn map_linear_part(&self, k: usize, ki: &Kin, jac: &mut Jac) {
        for (r, row) in jac.iter_mut().enumerate() {
            row.push((self.h_var(k, r), 1.0));
            for j in 0..self.kin.model.nv {
                let x = -ki.ag[(r, j)] / self.mass;
                if x != 0.0 {
                    row.push((self.v_var(k, j), x));
                }
            }
        }
    }

    /// Analytic gradient of the map rows `h_k − A_G(q_k) v_k / m` of knot `k` (`ki` with
    /// gradients).
    fn map_jacobian(&self, k: usize, ki: &Kin) -> Jac {
        let mut jac: Jac = vec![Vec::new(); 6];
        self.map_linear_part(k, ki, &mut jac);
        for (r, row) in jac.iter_mut().enumerate() {
            for j in 0..self.kin.model.nv {
                let x = -ki.dh_dq[(r, j)] / self.mass;
                if x != 0.0 {
                    row.push((self.kin.vars.robot(k, j), x));
                }
            }
        }
        jac
    }

    /// Analytic gradient of interval `k`'s rows, in [`Problem::interval`]'s order (`ki` with
    /// gradients).
    fn interval_jacobian(&self, st: &State, k: usize, ki: &Kin) -> Jac {
        let model = self.kin.model;
        let nv = model.nv;
        let ns = self.kin.movables.len();
        let dt = self.dt(st, k);
        // dt = T / N: the duration's derivative of anything proportional to dt.
        let ddt = 1.0 / self.per_mode as f64;
        let tv = self.t_var(self.kin.layout.knots[k].mode);
        let mut jac: Jac = vec![Vec::new(); 2 * nv + 6 + 10 * ns];
        let (v0, a) = (&st.v[k], &st.a[k]);
        // Integration: q_{k+1} ⊖ q_k − dt v_k − ½ dt² a_k.
        let (d0, d1) = robots::config::difference_base_jacobians(&st.kin.q[k], &st.kin.q[k + 1]);
        for (kk, d) in [(k, d0), (k + 1, d1)] {
            for r in 0..6 {
                for c in 0..6 {
                    jac[r].push((self.kin.vars.robot(kk, c), d[(r, c)]));
                }
            }
        }
        for j in 0..nv {
            if j >= 6 {
                jac[j].push((self.kin.vars.robot(k, j), -1.0));
                jac[j].push((self.kin.vars.robot(k + 1, j), 1.0));
            }
            jac[j].push((self.v_var(k, j), -dt));
            jac[j].push((self.a_var(k, j), -0.5 * dt * dt));
            jac[j].push((tv, -(v0[j] + dt * a[j]) * ddt));
            // Velocity: v_{k+1} − v_k − dt a_k.
            let r = nv + j;
            jac[r].push((self.v_var(k + 1, j), 1.0));
            jac[r].push((self.v_var(k, j), -1.0));
            jac[r].push((self.a_var(k, j), -dt));
            jac[r].push((tv, -a[j] * ddt));
        }
        // The wrenches on the robot and on every movable object, with their derivatives.
        let w0 = self.weight();
        let ez = Vec3::z();
        let obj_xyz = |s: usize| v3_of(&st.kin.obj[k][s]);
        let mut robot = Sink::new(Vec3::new(0.0, 0.0, -w0), nv);
        let mut objects: Vec<Sink> = (0..ns)
            .map(|s| Sink::new(Vec3::new(0.0, 0.0, -self.objects[s].0 * GRAVITY), nv))
            .collect();
        // The CoM's Jacobian: the map's linear rows over the mass.
        let com_jac: Matrix3xX<f64> = ki.ag.fixed_rows::<3>(0) / self.mass;
        let robot_center = Motion {
            robot: Some(&com_jac),
            coords: Vec::new(),
        };
        let object_center = |s: usize| Motion {
            robot: None,
            coords: (0..3)
                .map(|d| (self.kin.vars.object(k, s, d), Vec3::ith(d, 1.0)))
                .collect(),
        };
        for (i, fp) in self.forces[k].iter().enumerate() {
            let axes = self.face_axes(&st.kin, k, &fp.face);
            let f = axes * v3(st.f[k][i]) * w0;
            let mut df: Vec<(usize, Vec3)> = (0..3)
                .map(|d| (fp.offset + d, axes.column(d) * w0))
                .collect();
            if let Some(h) = fp.face.slot {
                // The face turns with its holder's yaw: d(R_z(ψ) x)/dψ = e_z × R_z(ψ) x.
                df.push((self.kin.vars.object(k, h, 3), ez.cross(&f)));
            }
            let (point, dp) = match fp.anchor {
                Anchor::OnObject { slot, local } => {
                    let pose = object_pose(&st.kin.obj[k][slot]);
                    let arm = pose.rot * local;
                    let mut m = object_center(slot);
                    m.coords
                        .push((self.kin.vars.object(k, slot, 3), ez.cross(&arm)));
                    (pose.trans + arm, m)
                }
                _ => (
                    ki.points[i],
                    Motion {
                        robot: Some(&ki.point_jac[i]),
                        coords: Vec::new(),
                    },
                ),
            };
            let force = Force {
                f,
                df: &df,
                point,
                dp: &dp,
            };
            match fp.on {
                None => robot.add(1.0, &force, ki.com, &robot_center),
                Some(s) => objects[s].add(1.0, &force, obj_xyz(s), &object_center(s)),
            }
            if let Some(h) = fp.face.slot {
                objects[h].add(-1.0, &force, obj_xyz(h), &object_center(h));
            }
        }
        let robot_var = |j: usize| self.kin.vars.robot(k, j);
        let r0 = 2 * nv;
        let m = self.mass;
        for r in 0..3 {
            jac[r0 + r].push((self.h_var(k + 1, r), 1.0));
            jac[r0 + r].push((self.h_var(k, r), -1.0));
            jac[r0 + r].push((tv, -robot.force[r] / m * ddt));
            jac[r0 + 3 + r].push((self.h_var(k + 1, 3 + r), 1.0));
            jac[r0 + 3 + r].push((self.h_var(k, 3 + r), -1.0));
            jac[r0 + 3 + r].push((tv, -robot.torque[r] / m * ddt));
        }
        robot.scatter(&mut jac, r0, -dt / m, robot_var);
        for (s, obj) in objects.iter().enumerate() {
            let o0 = 2 * nv + 6 + 10 * s;
            let (t0, t1) = (st.w[k][s], st.w[k + 1][s]);
            for d in 0..4 {
                jac[o0 + d].extend([
                    (self.kin.vars.object(k + 1, s, d), 1.0),
                    (self.kin.vars.object(k, s, d), -1.0),
                    (self.w_var(k, s, d), -0.5 * dt),
                    (self.w_var(k + 1, s, d), -0.5 * dt),
                    (tv, -0.5 * (t0[d] + t1[d]) * ddt),
                ]);
            }
            let (mass, inertia) = self.objects[s];
            // The angular rows are scaled by 1/(m r) where the linear ones are by 1/m.
            let mr = mass * self.radius[s];
            for r in 0..3 {
                jac[o0 + 4 + r].extend([
                    (self.w_var(k + 1, s, r), 1.0),
                    (self.w_var(k, s, r), -1.0),
                    (tv, -obj.force[r] / mass * ddt),
                ]);
                jac[o0 + 7 + r].push((tv, -obj.torque[r] / mr * ddt));
            }
            jac[o0 + 9].push((self.w_var(k + 1, s, 3), inertia[2] / mr));
            jac[o0 + 9].push((self.w_var(k, s, 3), -inertia[2] / mr));
            scatter(&mut jac, o0 + 4, -dt / mass, &obj.dforce);
            scatter(&mut jac, o0 + 7, -dt / mr, &obj.dtorque);
            scatter_dense(&mut jac, o0 + 7, -dt / mr, &obj.dtorque_q, robot_var);
        }
        jac.into_iter().map(merged).collect()
    }

    /// The points of interval `k`'s pinned contacts at configuration `q` (three corners of
    /// a sole, which fix its pose; a palm's origin), appended to `out`.
    fn pinned_points(&self, k: usize, q: &[f64], data: &mut Data, out: &mut Vec<Vec3>) {
        let model = self.kin.model;
        robots::forward_kinematics(model, data, q);
        for pin in &self.pinned[k] {
            let c = &model.contacts[pin.contact];
            if pin.sole {
                out.extend(c.corners(&data.body_pose[c.body]).into_iter().take(3));
            } else {
                out.push(c.world_pose(&data.body_pose[c.body]).trans);
            }
        }
    }

    /// For every pinned point of interval `k`: where it is at the interval's midpoint less
    /// where it is at knot `k`, in the frame of what holds its face (the world, or the
    /// movable object, whose midpoint pose follows the TO's trapezoid), flattened.
    fn sticking_residual(&self, st: &State, k: usize, ws: &mut Workspace, out: &mut Vec<f64>) {
        let model = self.kin.model;
        let dt = self.dt(st, k);
        let tau = 0.5 * dt;
        let (v, a) = (&st.v[k], &st.a[k]);
        let delta: Vec<f64> = (0..model.nv)
            .map(|j| v[j] * tau + 0.5 * a[j] * tau * tau)
            .collect();
        let mut q = vec![0.0; model.nq];
        robots::config::integrate(model, &st.kin.q[k], &delta, &mut q);
        let (mut at, mut mid) = (Vec::new(), Vec::new());
        self.pinned_points(k, &st.kin.q[k], &mut ws.data, &mut at);
        self.pinned_points(k, &q, &mut ws.data, &mut mid);
        // A point in the frame of an upright object pose (x, y, z, yaw).
        let local = |o: &[f64; 4], p: &Vec3| object_pose(o).act_inv_point(p);
        out.clear();
        let mut points = at.iter().zip(&mid);
        for pin in &self.pinned[k] {
            for (p0, pm) in points.by_ref().take(if pin.sole { 3 } else { 1 }) {
                let d = match pin.holder {
                    None => pm - p0,
                    Some(s) => local(&self.om(st, k, s), pm) - local(&st.kin.obj[k][s], p0),
                };
                out.extend(d.iter());
            }
        }
    }

    /// Sticking rows of interval `k`: every pinned contact point is where it was at knot `k`
    /// at the interval's midpoint too. With the kinematic rows pinning it at both knots and
    /// the motion quadratic in τ between them, the point then stays put through the
    /// interval to first order (its velocity and acceleration along the contact vanish).
    fn sticking_rows(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        rows: &mut Vec<Row>,
        grad: Gradients,
    ) {
        if self.pinned[k].is_empty() {
            return;
        }
        let mut base = Vec::new();
        self.sticking_residual(st, k, ws, &mut base);
        let mut jac = match grad {
            Gradients::None => vec![Vec::new(); base.len()],
            Gradients::Analytic => self.sticking_jacobian(st, k, ws),
            Gradients::Differences(scheme) => self.sticking_differences(st, k, ws, scheme),
        };
        let mut r = 0;
        for pin in &self.pinned[k] {
            for _ in 0..if pin.sole { 9 } else { 3 } {
                rows.push(Row {
                    value: base[r],
                    jac: std::mem::take(&mut jac[r]),
                    eq: true,
                    label: Label {
                        knot: k,
                        channel: Some(pin.channel),
                        env_id: None,
                        what: What::Dynamics("sticking"),
                    },
                });
                r += 1;
            }
        }
    }

    /// The movable slots holding interval `k`'s pinned faces, each once.
    fn sticking_holders(&self, k: usize) -> Vec<usize> {
        let mut slots: Vec<usize> = self.pinned[k].iter().filter_map(|x| x.holder).collect();
        slots.sort_unstable();
        slots.dedup();
        slots
    }

    /// The pinned points of interval `k` at configuration `q` with their 3 × nv Jacobians.
    fn pinned_point_jacobians(
        &self,
        k: usize,
        q: &[f64],
        ws: &mut Workspace,
    ) -> Vec<(Vec3, Matrix3xX<f64>)> {
        let model = self.kin.model;
        let mut points = Vec::new();
        self.pinned_points(k, q, &mut ws.data, &mut points);
        robots::compute_joint_jacobians(model, &ws.data, &mut ws.jac);
        let bodies = self.pinned[k].iter().flat_map(|pin| {
            let body = model.contacts[pin.contact].body;
            std::iter::repeat_n(body, if pin.sole { 3 } else { 1 })
        });
        points
            .into_iter()
            .zip(bodies)
            .map(|(p, body)| {
                let mut j = Matrix3xX::zeros(model.nv);
                robots::point_jacobian(model, &ws.jac, body, &p, &mut j);
                (p, j)
            })
            .collect()
    }

    /// Analytic gradient of interval `k`'s sticking rows, in [`Problem::sticking_residual`]'s
    /// order.
    fn sticking_jacobian(&self, st: &State, k: usize, ws: &mut Workspace) -> Jac {
        let model = self.kin.model;
        let nv = model.nv;
        let dt = self.dt(st, k);
        let tau = 0.5 * dt;
        let n = self.per_mode as f64;
        let tv = self.t_var(self.kin.layout.knots[k].mode);
        let (v, a) = (&st.v[k], &st.a[k]);
        let delta: Vec<f64> = (0..nv)
            .map(|j| v[j] * tau + 0.5 * a[j] * tau * tau)
            .collect();
        // dδ/dT through τ = T / 2N.
        let ddelta: Vec<f64> = (0..nv).map(|j| (v[j] + a[j] * tau) / (2.0 * n)).collect();
        let mut q = vec![0.0; model.nq];
        robots::config::integrate(model, &st.kin.q[k], &delta, &mut q);
        let at = self.pinned_point_jacobians(k, &st.kin.q[k], ws);
        let mid = self.pinned_point_jacobians(k, &q, ws);
        // The midpoint's Jacobians along q_k ⊕ ε and along δ: the base columns go through
        // dIntegrate's base blocks, the joints' are identities.
        let (dq, dd) = robots::config::integrate_base_jacobians(&delta);
        let through = |j: &Matrix3xX<f64>, b: &Mat6| {
            let mut out = j.clone();
            let base = j.fixed_view::<3, 6>(0, 0) * b;
            out.fixed_view_mut::<3, 6>(0, 0).copy_from(&base);
            out
        };
        let ez = Vec3::z();
        let mut jac: Jac = Vec::new();
        let mut points = at.iter().zip(&mid);
        for pin in &self.pinned[k] {
            for ((p0, j0), (pm, jm)) in points.by_ref().take(if pin.sole { 3 } else { 1 }) {
                let (jq, jd) = (through(jm, &dq), through(jm, &dd));
                // The residual is r_m(pm) − r_0(p0) with r = R_ᵀ (p − o) in the holder's frame
                // (the world when fixed).
                let (rm, r0) = match pin.holder {
                    None => (Mat3::identity(), Mat3::identity()),
                    Some(s) => (
                        rot_z_of(&self.om(st, k, s)).transpose(),
                        rot_z_of(&st.kin.obj[k][s]).transpose(),
                    ),
                };
                let mut entries: Vec<(usize, Vec3)> = Vec::new();
                entries.push((
                    tv,
                    rm * (&jd * nalgebra::DVector::from_column_slice(&ddelta)),
                ));
                if let Some(s) = pin.holder {
                    let om = self.om(st, k, s);
                    let o0 = st.kin.obj[k][s];
                    // ∂r/∂o: −Rᵀ for the position, −Rᵀ (e_z × (p − o)) for the yaw.
                    let dm: [Vec3; 4] = std::array::from_fn(|d| {
                        if d < 3 {
                            -(rm * Vec3::ith(d, 1.0))
                        } else {
                            -(rm * ez.cross(&(pm - v3_of(&om))))
                        }
                    });
                    let d0: [Vec3; 4] = std::array::from_fn(|d| {
                        if d < 3 {
                            -(r0 * Vec3::ith(d, 1.0))
                        } else {
                            -(r0 * ez.cross(&(p0 - v3_of(&o0))))
                        }
                    });
                    // om = o_k + w_k τ + (w_{k+1} − w_k) τ² / 2dt, with τ² / 2dt = dt / 8.
                    let (c0, c1) = (tau - dt / 8.0, dt / 8.0);
                    let (w0, w1) = (st.w[k][s], st.w[k + 1][s]);
                    for d in 0..4 {
                        entries.push((self.kin.vars.object(k, s, d), dm[d] - d0[d]));
                        entries.push((self.w_var(k, s, d), dm[d] * c0));
                        entries.push((self.w_var(k + 1, s, d), dm[d] * c1));
                        let dom = (w0[d] / 2.0 + (w1[d] - w0[d]) / 8.0) / n;
                        entries.push((tv, dm[d] * dom));
                    }
                }
                let r = jac.len();
                jac.extend([Vec::new(), Vec::new(), Vec::new()]);
                scatter(&mut jac, r, 1.0, &entries);
                let jd = rm * jd;
                let jq = rm * jq - r0 * j0;
                scatter_dense(&mut jac, r, 1.0, &jq, |j| self.kin.vars.robot(k, j));
                scatter_dense(&mut jac, r, tau, &jd, |j| self.v_var(k, j));
                scatter_dense(&mut jac, r, 0.5 * tau * tau, &jd, |j| self.a_var(k, j));
            }
        }
        jac.into_iter().map(merged).collect()
    }

    /// Pose of movable slot `s` at interval `k`'s midpoint (the trapezoid of the twists).
    fn om(&self, st: &State, k: usize, s: usize) -> [f64; 4] {
        let dt = self.dt(st, k);
        let tau = 0.5 * dt;
        let o0 = st.kin.obj[k][s];
        let (w0, w1) = (st.w[k][s], st.w[k + 1][s]);
        std::array::from_fn(|d| o0[d] + w0[d] * tau + (w1[d] - w0[d]) * tau * tau / (2.0 * dt))
    }

    /// `h_k − A_G(q_k) v_k / m`: the momentum variables are the kinematics' momentum.
    fn map_residual(&self, st: &State, k: usize, kin: &Kin, out: &mut Vec<f64>) {
        out.clear();
        let hv = &kin.ag * nalgebra::DVector::from_column_slice(&st.v[k]);
        for r in 0..6 {
            out.push(st.h[k][r] - hv[r] / self.mass);
        }
    }

    fn push_map_rows(
        &self,
        k: usize,
        values: Vec<f64>,
        jac: Vec<Vec<(usize, f64)>>,
        rows: &mut Vec<Row>,
    ) {
        for (value, jac) in values.into_iter().zip(jac) {
            rows.push(Row {
                value,
                jac,
                eq: true,
                label: Label {
                    knot: k,
                    channel: None,
                    env_id: None,
                    what: What::Dynamics("centroidal map"),
                },
            });
        }
    }

    /// Rows of knot `k` alone: friction cones, objects at rest, velocity limits, boundary
    /// velocities.
    fn knot_rows(&self, st: &State, k: usize, rows: &mut Vec<Row>) {
        let mu = self.settings.mu;
        let label = |what: What, channel: Option<usize>| Label {
            knot: k,
            channel,
            env_id: None,
            what,
        };
        for (i, fp) in self.forces[k].iter().enumerate() {
            let [fu, fv, fnn] = st.f[k][i];
            let (iu, iv, in_) = (fp.offset, fp.offset + 1, fp.offset + 2);
            rows.push(Row {
                value: fnn,
                jac: vec![(in_, 1.0)],
                eq: false,
                label: label(What::Friction, Some(fp.channel)),
            });
            for (x, ix) in [(fu, iu), (fv, iv)] {
                for sign in [1.0, -1.0] {
                    rows.push(Row {
                        value: mu * fnn - sign * x,
                        jac: vec![(in_, mu), (ix, -sign)],
                        eq: false,
                        label: label(What::Friction, Some(fp.channel)),
                    });
                }
            }
        }
        let mode = self.kin.layout.knots[k].mode;
        for (s, &o) in self.kin.movables.iter().enumerate() {
            let Some(c) = self.kin.scene.object_channel(o) else {
                continue;
            };
            // A resting object does not move (its mode value, or at the switch the value of
            // either side: setting down ends at rest, lifting starts from rest).
            let resting = matches!(
                mode_value(&self.kin, mode, k, c),
                ContactValue::Object { .. }
            ) || matches!(
                self.kin.layout.knots[k].values[c],
                ContactValue::Object { .. }
            ) && self.kin.layout.knots[k].kind
                == crate::ik::plan::KnotKind::Switch;
            // Everything ends at rest, as it starts (a soft row: a held object comes to rest
            // with the hands that hold it).
            let end = k + 1 == self.knots() && !resting;
            if resting || end {
                let what = if end { "end at rest" } else { "at rest" };
                for d in 0..4 {
                    rows.push(Row {
                        value: st.w[k][s][d],
                        jac: vec![(self.w_var(k, s, d), 1.0)],
                        eq: true,
                        label: label(What::Dynamics(what), Some(c)),
                    });
                }
            }
        }
        let model = self.kin.model;
        let nv = model.nv;
        if k == 0 || k + 1 == self.knots() {
            for j in 0..nv {
                rows.push(Row {
                    value: st.v[k][j],
                    jac: vec![(self.v_var(k, j), 1.0)],
                    eq: true,
                    label: label(What::Dynamics("at rest"), None),
                });
            }
        }
        for j in 0..model.njoints() {
            let lim = model.velocity_limit[j];
            let x = st.v[k][model.idx_v(j)];
            if !lim.is_finite() || x.abs() < 0.5 * lim {
                continue;
            }
            let i = self.v_var(k, model.idx_v(j));
            for sign in [1.0, -1.0] {
                rows.push(Row {
                    value: lim - sign * x,
                    jac: vec![(i, -sign)],
                    eq: false,
                    label: label(What::VelocityLimit, None),
                });
            }
        }
        if k + 1 < self.knots() {
            self.interval_limit_rows(st, k, rows);
        }
    }

    /// Joint position limits inside interval `k`: the knots are bounded (and clamped), but
    /// `q(τ) = q_k + v_k τ + ½ a_k τ²` can peak between them. One row per joint whose
    /// peak `τ* = −v/a` falls inside the interval near a limit, at `τ*`; with `τ*` held
    /// (its own first-order change does not move the peak's value) the row is linear.
    fn interval_limit_rows(&self, st: &State, k: usize, rows: &mut Vec<Row>) {
        let model = self.kin.model;
        let dt = self.dt(st, k);
        for j in 0..model.njoints() {
            let (iv, iq) = (model.idx_v(j), model.idx_q(j));
            let (v, a) = (st.v[k][iv], st.a[k][iv]);
            if a == 0.0 {
                continue;
            }
            let tau = -v / a;
            if !(tau > 0.0 && tau < dt) {
                continue;
            }
            let peak = st.kin.q[k][iq] + v * tau + 0.5 * a * tau * tau;
            for (sign, margin) in [(1.0, peak - model.lower[j]), (-1.0, model.upper[j] - peak)] {
                if !margin.is_finite() || margin > INTERVAL_LIMIT_NEAR {
                    continue;
                }
                rows.push(Row {
                    value: margin,
                    jac: vec![
                        (self.kin.vars.robot(k, iv), sign),
                        (self.v_var(k, iv), sign * tau),
                        (self.a_var(k, iv), sign * 0.5 * tau * tau),
                    ],
                    eq: false,
                    label: Label {
                        knot: k,
                        channel: None,
                        env_id: None,
                        what: What::PositionLimit,
                    },
                });
            }
        }
    }

    /// The jerk part of the cost (paper eq. 3): `w_j Σ ‖(a_k − a_{k−1}) / dt‖² dt` over the
    /// actuated joints.
    pub fn jerk(&self, st: &State) -> f64 {
        self.jerk_terms(st)
            .iter()
            .map(|s| 0.5 * s.weight * s.value * s.value)
            .sum::<f64>()
    }

    fn jerk_terms(&self, st: &State) -> Vec<Square> {
        let model = self.kin.model;
        let mut out = Vec::new();
        // a_k is the control of interval k; the last knot has none.
        for k in 1..self.knots().saturating_sub(1) {
            let dt = self.dt(st, k);
            let mode = self.kin.layout.knots[k].mode;
            for j in 0..model.njoints() {
                let jv = model.idx_v(j);
                let da = st.a[k][jv] - st.a[k - 1][jv];
                out.push(Square {
                    value: da / dt,
                    jac: vec![
                        (self.a_var(k, jv), 1.0 / dt),
                        (self.a_var(k - 1, jv), -1.0 / dt),
                        (self.t_var(mode), -da / (dt * st.t[mode])),
                    ],
                    weight: 2.0 * self.settings.w_jerk * dt,
                });
            }
        }
        out
    }

    fn costs(&self, st: &State, costs: &mut Vec<Square>) {
        costs.extend(self.jerk_terms(st));
        for (k, pts) in self.forces.iter().enumerate() {
            for (i, fp) in pts.iter().enumerate() {
                for d in 0..3 {
                    costs.push(Square {
                        value: st.f[k][i][d],
                        jac: vec![(fp.offset + d, 1.0)],
                        weight: self.settings.w_force,
                    });
                }
            }
        }
        for m in 0..self.modes {
            costs.push(Square {
                value: st.t[m] - self.t_guess[m],
                jac: vec![(self.t_var(m), 1.0)],
                weight: self.settings.w_duration,
            });
        }
        // The continuous goal at the last knot.
        let last = self.knots() - 1;
        for target in &self.targets {
            match *target {
                scenes::scene::Target::ObjectXyz { object, xyz } => {
                    let Some(s) = self.kin.slot_of[object] else {
                        continue;
                    };
                    for d in 0..3 {
                        costs.push(Square {
                            value: st.kin.obj[last][s][d] - xyz[d],
                            jac: vec![(self.kin.vars.object(last, s, d), 1.0)],
                            weight: self.settings.w_goal,
                        });
                    }
                }
                scenes::scene::Target::BaseXy { xy } => {
                    let q = &st.kin.q[last];
                    let rot = robots::spatial::quat_wxyz_to_matrix(q[3], q[4], q[5], q[6]);
                    for r in 0..2 {
                        costs.push(Square {
                            value: q[r] - xy[r],
                            jac: (0..3)
                                .map(|a| (self.kin.vars.robot(last, a), rot[(r, a)]))
                                .collect(),
                            weight: self.settings.w_goal,
                        });
                    }
                }
            }
        }
    }

    /// The linearisation with the dynamics rows' gradients by finite differences (`scheme`),
    /// in the order and with the values of [`Nlp::linearize`]: the oracle the analytic
    /// gradients are tested against and the baseline of the linearisation bench.
    pub fn linearize_by_differences(
        &self,
        st: &State,
        scheme: Differences,
    ) -> (Vec<Row>, Vec<Square>) {
        self.all(st, Gradients::Differences(scheme))
    }

    fn all(&self, st: &State, grad: Gradients) -> (Vec<Row>, Vec<Square>) {
        let (mut rows, mut costs) = self.kin.linearize(&st.kin);
        let mut ws = Workspace {
            data: Data::new(self.kin.model),
            cm: Centroidal::new(self.kin.model),
            jac: Jacobians::new(self.kin.model),
        };
        for k in 0..self.knots() {
            if k + 1 < self.knots() {
                self.interval_rows(st, k, &mut ws, &mut rows, grad);
                if self.settings.sticking {
                    self.sticking_rows(st, k, &mut ws, &mut rows, grad);
                }
            }
            self.knot_rows(st, k, &mut rows);
        }
        self.costs(st, &mut costs);
        (rows, costs)
    }

    /// The L1 norm of every row's violation (the residual part of paper eq. 3).
    pub fn residual(&self, rows: &[Row]) -> f64 {
        rows.iter().map(Row::violation).sum()
    }
}

/// The position part of an object pose.
fn v3_of(p: &[f64; 4]) -> Vec3 {
    Vec3::new(p[0], p[1], p[2])
}

/// The value of channel `c` inside `mode` (the switch knot carries both modes' contacts; the
/// forces follow the mode's own).
pub(crate) fn mode_value(kin: &Kinematic, mode: usize, k: usize, c: usize) -> ContactValue {
    kin.layout
        .knots
        .iter()
        .skip(k)
        .find(|kn| kn.mode == mode && kn.kind == crate::ik::plan::KnotKind::Interior)
        .or_else(|| {
            kin.layout.knots[..k]
                .iter()
                .rev()
                .find(|kn| kn.mode == mode)
        })
        .map_or(ContactValue::Free, |kn| kn.values[c])
}

/// The force points a channel's value makes.
fn force_points(
    kin: &Kinematic,
    c: usize,
    kind: ChannelKind,
    value: ContactValue,
) -> Vec<(Anchor, FaceRef, Option<usize>)> {
    let mut out = Vec::new();
    match (kind, value) {
        (ChannelKind::Sole | ChannelKind::Ee, ContactValue::Env { env_id }) => {
            let (Some(face), Some(ci)) = (
                kin.face(env_id),
                kin.model
                    .contacts
                    .iter()
                    .position(|f| f.channel == kin.scene.channels[c].name),
            ) else {
                return out;
            };
            if kind == ChannelKind::Sole {
                for corner in 0..4 {
                    out.push((
                        Anchor::Corner {
                            contact: ci,
                            corner,
                        },
                        face,
                        None,
                    ));
                }
            } else {
                out.push((Anchor::Origin { contact: ci }, face, None));
            }
        }
        (ChannelKind::Object(o), ContactValue::Object { self_id, env_id }) => {
            let (Some(face), Some(slot)) = (kin.face(env_id), kin.slot_of[o]) else {
                return out;
            };
            let obj = &kin.scene.objects[o];
            let Some(own) = obj.face(self_id) else {
                return out;
            };
            let r = obj.rect(own);
            let center = v3(r.center) - v3(obj.xyz);
            let (u, w) = (v3(r.u), v3(r.v));
            for (a, b) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
                let local = center + u * (a * r.half[0]) + w * (b * r.half[1]);
                out.push((Anchor::OnObject { slot, local }, face, Some(slot)));
            }
        }
        _ => {}
    }
    out
}

/// Kinematics workspaces, allocated once per linearisation.
struct Workspace {
    data: Data,
    cm: Centroidal,
    jac: Jacobians,
}

/// How a point moves with the variables: densely along the knot's robot tangent (a
/// 3 × nv Jacobian) and sparsely along other coordinates.
struct Motion<'m> {
    /// Jacobian along the robot tangent of the knot, if the point is on the robot.
    robot: Option<&'m Matrix3xX<f64>>,
    /// (variable, derivative) along other coordinates.
    coords: Vec<(usize, Vec3)>,
}

/// A contact force at its point, with their derivatives.
struct Force<'m> {
    /// World force, N.
    f: Vec3,
    /// (variable, derivative) of the force.
    df: &'m [(usize, Vec3)],
    /// World point it acts at.
    point: Vec3,
    /// How the point moves.
    dp: &'m Motion<'m>,
}

/// The wrench on one body (the robot about its CoM, an object about its centre), summed over
/// forces, with its derivatives.
struct Sink {
    force: Vec3,
    torque: Vec3,
    dforce: Vec<(usize, Vec3)>,
    dtorque: Vec<(usize, Vec3)>,
    /// Torque's derivative along the knot's robot tangent.
    dtorque_q: Matrix3xX<f64>,
}

impl Sink {
    fn new(weight: Vec3, nv: usize) -> Self {
        Sink {
            force: weight,
            torque: Vec3::zeros(),
            dforce: Vec::new(),
            dtorque: Vec::new(),
            dtorque_q: Matrix3xX::zeros(nv),
        }
    }

    /// Adds `sign` times the force about `center` (which moves as `dc`).
    fn add(&mut self, sign: f64, fo: &Force, center: Vec3, dc: &Motion) {
        let (f, arm) = (fo.f, fo.point - center);
        self.force += f * sign;
        self.torque += arm.cross(&f) * sign;
        self.dforce
            .extend(fo.df.iter().map(|(v, x)| (*v, x * sign)));
        self.dtorque
            .extend(fo.df.iter().map(|(v, x)| (*v, arm.cross(x) * sign)));
        // d(arm) × f = −[f]× d(arm), with d(arm) = dp − dc.
        let fx = robots::spatial::skew(&f) * sign;
        for (m, s) in [(fo.dp, -1.0), (dc, 1.0)] {
            self.dtorque
                .extend(m.coords.iter().map(|(v, x)| (*v, fx * x * s)));
            if let Some(j) = m.robot {
                self.dtorque_q += fx * j * s;
            }
        }
    }

    /// The force's derivative into rows `r0..r0 + 3` and the torque's into the next three,
    /// both times `scale` (the robot's layout).
    fn scatter(&self, jac: &mut Jac, r0: usize, scale: f64, robot_var: impl Fn(usize) -> usize) {
        scatter(jac, r0, scale, &self.dforce);
        scatter(jac, r0 + 3, scale, &self.dtorque);
        scatter_dense(jac, r0 + 3, scale, &self.dtorque_q, robot_var);
    }
}

/// Adds `scale` times the 3 × nv `m` to rows `r0..r0 + 3`, column `j` on `var(j)`.
fn scatter_dense(
    jac: &mut Jac,
    r0: usize,
    scale: f64,
    m: &Matrix3xX<f64>,
    var: impl Fn(usize) -> usize,
) {
    for (j, col) in m.column_iter().enumerate() {
        for d in 0..3 {
            if col[d] != 0.0 {
                jac[r0 + d].push((var(j), scale * col[d]));
            }
        }
    }
}

/// Adds `scale` times each (variable, vector) entry to rows `r0..r0 + 3`.
fn scatter(jac: &mut Jac, r0: usize, scale: f64, entries: &[(usize, Vec3)]) {
    for (var, x) in entries {
        for d in 0..3 {
            if x[d] != 0.0 {
                jac[r0 + d].push((*var, scale * x[d]));
            }
        }
    }
}

/// A row's gradient with each variable once (repeated entries summed, zeros dropped).
fn merged(mut row: Vec<(usize, f64)>) -> Vec<(usize, f64)> {
    row.sort_unstable_by_key(|e| e.0);
    let mut out: Vec<(usize, f64)> = Vec::with_capacity(row.len());
    for (var, x) in row {
        match out.last_mut() {
            Some(last) if last.0 == var => last.1 += x,
            _ => out.push((var, x)),
        }
    }
    out.retain(|e| e.1 != 0.0);
    out
}

/// Rotation of an upright object pose (x, y, z, yaw).
fn rot_z_of(p: &[f64; 4]) -> Mat3 {
    crate::ik::problem::rot_z(p[3])
}

impl Nlp for Problem<'_> {
    type State = State;

    fn n(&self) -> usize {
        self.n
    }

    fn linearize(&self, state: &State) -> (Vec<Row>, Vec<Square>) {
        self.all(state, Gradients::Analytic)
    }

    fn values(&self, state: &State) -> Option<(Vec<Row>, Vec<Square>)> {
        Some(self.all(state, Gradients::None))
    }

    fn step(&self, state: &State, delta: &[f64], scale: f64) -> State {
        let kin = self.kin.step(&state.kin, &delta[..self.kin.vars.n], scale);
        let mut next = state.clone();
        next.kin = kin;
        let nv = self.kin.model.nv;
        for k in 0..self.knots() {
            for j in 0..nv {
                next.v[k][j] += scale * delta[self.v_var(k, j)];
                next.a[k][j] += scale * delta[self.a_var(k, j)];
            }
            for r in 0..6 {
                next.h[k][r] += scale * delta[self.h_var(k, r)];
            }
            for s in 0..self.kin.movables.len() {
                for d in 0..4 {
                    next.w[k][s][d] += scale * delta[self.w_var(k, s, d)];
                }
            }
            for (i, fp) in self.forces[k].iter().enumerate() {
                for d in 0..3 {
                    next.f[k][i][d] += scale * delta[fp.offset + d];
                }
            }
        }
        for m in 0..self.modes {
            next.t[m] = (next.t[m] + scale * delta[self.t_var(m)])
                .clamp(self.settings.t_min, self.settings.t_max);
        }
        next
    }

    fn bounds(&self, state: &State, qp: &mut Qp) {
        for k in 0..self.knots() {
            crate::ik::solve::joint_limit_rows(
                &self.kin,
                &state.kin.q[k],
                self.kin.vars.robot(k, 0),
                qp,
            );
        }
        for m in 0..self.modes {
            let i = self.t_var(m);
            qp.add_le(vec![(i, 1.0)], self.settings.t_max - state.t[m]);
            qp.add_le(vec![(i, -1.0)], state.t[m] - self.settings.t_min);
        }
    }

    fn name(&self) -> &'static str {
        "to"
    }

    fn stage(&self, i: usize) -> Option<usize> {
        let kin_end = self.kin.vars.stride * self.knots();
        let force_start = self.dyn_offset + self.dyn_stride * self.knots();
        if i < kin_end {
            Some(i / self.kin.vars.stride)
        } else if i < self.dyn_offset {
            None
        } else if i < force_start {
            Some((i - self.dyn_offset) / self.dyn_stride)
        } else if i < self.dur_offset {
            Some(self.force_end.partition_point(|&e| e <= i))
        } else {
            None
        }
    }

    fn damping_scale(&self, i: usize) -> f64 {
        if i >= self.dur_offset {
            self.settings.duration_damping
        } else {
            1.0
        }
    }

    fn describe_var(&self, i: usize) -> String {
        let nv = self.kin.model.nv;
        if i >= self.dur_offset {
            format!("duration of mode {}", i - self.dur_offset)
        } else if i >= self.dyn_offset + self.dyn_stride * self.knots() {
            let k = self
                .forces
                .iter()
                .position(|f| f.iter().any(|p| (p.offset..p.offset + 3).contains(&i)));
            format!("a force at knot {k:?}")
        } else if i >= self.dyn_offset {
            let (k, j) = (
                (i - self.dyn_offset) / self.dyn_stride,
                (i - self.dyn_offset) % self.dyn_stride,
            );
            let part = if j < nv {
                "v"
            } else if j < 2 * nv {
                "a"
            } else if j < 2 * nv + 6 {
                "h"
            } else {
                "w"
            };
            format!("{part} at knot {k}, component {j}")
        } else if i < self.kin.vars.stride * self.knots() {
            format!(
                "configuration at knot {}, component {}",
                i / self.kin.vars.stride,
                i % self.kin.vars.stride
            )
        } else {
            "a phase variable".into()
        }
    }

    fn elastic(&self, row: &Row) -> bool {
        // A distance between convex shapes is piecewise smooth (its witness points jump
        // between features) and vanishes out of range: as a constraint its slack stops every
        // step at the boundary from a start that penetrates.
        matches!(row.label.what, What::Collision(..))
    }

    fn hard(&self, row: &Row) -> bool {
        // Integration and velocity rows chain through free accelerations, map rows set the
        // momentum variables, twist-at-rest rows
        // touch only the twist, cones only the forces: each set can always be met. The
        // momentum, object and kinematic rows can conflict and keep their slacks.
        matches!(
            row.label.what,
            What::Dynamics("integration" | "velocity" | "centroidal map") | What::Friction
        ) || (row.label.what == What::Dynamics("at rest") && row.label.channel.is_some())
    }
}

#[cfg(test)]
mod tests {
    use scenes::program::{Limits, evaluate};

    use super::{Differences, Problem, State};
    use crate::ik::What;
    use crate::sqp::Nlp;

    /// Every row's and cost's gradient against central differences of the state update, on
    /// a step with the box resting (knots 3 and 4) and on the box held up by the palms
    /// (knots 16 and 17).
    #[test]
    fn row_gradients_match_finite_differences() {
        let bumped = |p: &Problem, st: &State| crate::sqp::check::bump(p, st, 11, 0.02);
        with_box_lift(3, |p, st| gradients(p, &bumped(p, st), 3, 1e-4));
        with_box_lift(5, |p, st| gradients(p, &bumped(p, st), 16, 1e-4));
    }

    /// The first `modes` modes of PPP2's reference plan (step, palms on the box, the box
    /// lifted), set up for the TO from its kinematic check, handed to `f`.
    fn with_box_lift(modes: usize, f: impl FnOnce(&Problem, &State)) {
        let lib = scenes::SceneLibrary::builtin().expect("scenes");
        let task = lib
            .task(
                &scenes::TaskId::parse("parkour_pick_place_2/default/place_box_on_table")
                    .expect("id"),
            )
            .expect("task");
        let src = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/fixtures/plans/parkour_pick_place_2.py"
        ))
        .expect("fixture");
        let (mut plan, _) = evaluate(&task.scene, &src, &Limits::default()).expect("runs");
        plan.modes.truncate(modes);
        let model = robots::g1::model();
        let ik = crate::ik::check(&task.scene, &model, &plan, &crate::ik::Settings::default());
        assert!(ik.feasible, "{}", ik.feedback);
        let settings = super::super::Settings::default();
        let (p, st) = super::super::setup(
            &task.scene,
            &model,
            &plan,
            &task.goal().targets,
            &ik,
            &settings,
        )
        .expect("setup");
        f(&p, &st);
    }

    /// Every row and cost (collisions aside: their witness points jump) at a random state,
    /// through the state update, on the knots where the palms hold the box up.
    #[test]
    fn every_row_matches_central_differences_at_a_random_state() {
        with_box_lift(5, |p, st| gradients(p, &random_state(p, st, 5), 16, 1e-6));
    }

    fn gradients(p: &Problem, st: &State, knot: usize, tol: f64) {
        // Every variable of knots `knot` and `knot + 1` and the forces, twists, momentum and
        // durations around them; a joint at its limit is clamped by the step on one side, so
        // it gets no central difference.
        let k = knot;
        let model = p.kin.model;
        let at_limit = |i: usize| {
            let (kk, j) = (i / p.kin.vars.stride, i % p.kin.vars.stride);
            (6..model.nv).contains(&j) && {
                let x = st.kin.q[kk][model.idx_q(j - 6)];
                x - model.lower[j - 6] < 1e-5 || model.upper[j - 6] - x < 1e-5
            }
        };
        let vars: Vec<usize> = (k * p.kin.vars.stride..(k + 2) * p.kin.vars.stride)
            .filter(|&i| !at_limit(i))
            .chain((0..model.nv).map(|j| p.v_var(k, j)))
            .chain((0..model.nv).map(|j| p.a_var(k, j)))
            .chain((0..6).map(|r| p.h_var(k, r)))
            .chain((0..4).map(|d| p.w_var(k + 1, 0, d)))
            .chain(p.forces[k].iter().flat_map(|f| f.offset..f.offset + 3))
            .chain((0..p.modes).map(|m| p.t_var(m)))
            .collect();
        let worst = crate::sqp::check::worst_gradient_error(p, st, &vars, |r| {
            !matches!(r.label.what, crate::ik::What::Collision(..))
        });
        assert!(
            worst.0 < tol,
            "knot {knot}: worst gradient error {:e}: {}",
            worst.0,
            worst.1
        );
    }

    /// A state far from the warm start: every variable bumped (configurations by up to
    /// ±0.15 rad or m, which turns the base and the joints well off the check's poses), then
    /// velocities, accelerations, momenta, twists and forces drawn afresh at the sizes a
    /// solve passes through (rad/s and rad/s² of order one, forces of order the weight).
    fn random_state(p: &Problem, st: &State, seed: u64) -> State {
        let mut st = crate::sqp::check::bump(p, st, seed, 0.3);
        let mut s = seed ^ 0x9e37_79b9_7f4a_7c15;
        let mut uniform = |half: f64| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * half
        };
        for k in 0..p.knots() {
            st.v[k].iter_mut().for_each(|x| *x = uniform(1.0));
            st.a[k].iter_mut().for_each(|x| *x = uniform(2.0));
            st.h[k].iter_mut().for_each(|x| *x = uniform(0.5));
            st.w[k].iter_mut().flatten().for_each(|x| *x = uniform(0.5));
            st.f[k].iter_mut().flatten().for_each(|x| *x = uniform(0.3));
        }
        st.t.iter_mut().for_each(|t| *t *= 1.0 + uniform(0.2));
        st
    }

    /// Central-difference step: it balances truncation (h²) against rounding (ε/h), leaving
    /// both near ε^(2/3) ≈ 4e-11 relative on the rows' unit-scale terms.
    fn central_step() -> f64 {
        f64::EPSILON.cbrt()
    }

    /// Every dynamics row family's analytic gradient against central differences of the
    /// rows themselves (each configuration direction moved along the tangent, the others
    /// along their coordinate) at random states: worst error relative to the row's largest
    /// entry below 1e-6 (the task's bound, far above the step's 4e-11 floor). Each family
    /// has to occur: the box lift has integration, velocity, momentum, object, centroidal-map
    /// and sticking rows, palms on a movable face, a box resting on a fixed one and sticking
    /// on both.
    #[test]
    fn analytic_dynamics_gradients_match_central_differences() {
        with_box_lift(5, |p, st0| {
            let mut worst: Vec<(&'static str, f64, String)> = Vec::new();
            for seed in [3, 4] {
                let st = random_state(p, st0, seed);
                let (an, _) = p.linearize(&st);
                let (fd, _) = p.linearize_by_differences(&st, Differences::Central(central_step()));
                assert_eq!(an.len(), fd.len());
                for (r, (a, f)) in an.iter().zip(&fd).enumerate() {
                    assert_eq!(
                        (a.value, &a.label.what, a.label.knot),
                        (f.value, &f.label.what, f.label.knot),
                        "row {r}"
                    );
                    let What::Dynamics(family) = a.label.what else {
                        continue;
                    };
                    let dense = |jac: &[(usize, f64)]| {
                        let mut m = std::collections::BTreeMap::new();
                        for &(i, x) in jac {
                            *m.entry(i).or_insert(0.0) += x;
                        }
                        m
                    };
                    let (da, df) = (dense(&a.jac), dense(&f.jac));
                    let scale = df.values().fold(0.0f64, |m, x| m.max(x.abs()));
                    let err = da
                        .keys()
                        .chain(df.keys())
                        .map(|i| (da.get(i).unwrap_or(&0.0) - df.get(i).unwrap_or(&0.0)).abs())
                        .fold(0.0, f64::max)
                        / scale.max(f64::MIN_POSITIVE);
                    let entry = match worst.iter_mut().find(|w| w.0 == family) {
                        Some(e) => e,
                        None => {
                            worst.push((family, 0.0, String::new()));
                            worst.last_mut().expect("pushed")
                        }
                    };
                    if err > entry.1 {
                        *entry = (family, err, format!("row {r} {:?}", a.label));
                    }
                }
            }
            eprintln!("worst relative gradient error per row family: {worst:?}");
            for family in [
                "integration",
                "velocity",
                "momentum",
                "object",
                "centroidal map",
                "sticking",
            ] {
                assert!(worst.iter().any(|w| w.0 == family), "no {family} rows");
            }
            for (family, err, at) in &worst {
                assert!(*err < 1e-6, "{family}: relative error {err:e} at {at}");
            }
        });
    }
}
