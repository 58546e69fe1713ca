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

use nalgebra::Matrix6xX;
use robots::spatial::{Mat3, Vec3};
use robots::{Centroidal, Data};
use scenes::ContactValue;
use scenes::scene::ChannelKind;

use crate::ik::problem::{
    FaceRef, Label, Problem as Kinematic, Row, Square, State as KinState, What, object_pose,
};
use crate::qp::Qp;
use crate::sqp::Nlp;

use super::Settings;

/// A joint whose peak inside an interval comes within this of a limit (rad) gets a row.
const INTERVAL_LIMIT_NEAR: f64 = 0.05;

/// Appends to each row of `jac` the forward difference `(out − base) / h` for `var`,
/// leaving out entries too small to matter.
fn push_differences(jac: &mut [Vec<(usize, f64)>], var: usize, out: &[f64], base: &[f64], h: f64) {
    for (r, (&o, &b)) in out.iter().zip(base).enumerate() {
        let d = (o - b) / h;
        if d.abs() > 1e-9 {
            jac[r].push((var, d));
        }
    }
}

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

    fn kinematics(&self, q: &[f64], k: usize, data: &mut Data, cm: &mut Centroidal, out: &mut Kin) {
        let model = self.kin.model;
        robots::forward_kinematics(model, data, q);
        robots::centroidal_map(model, data, cm);
        out.ag.copy_from(&cm.map);
        out.com = cm.com;
        for (i, fp) in self.forces[k].iter().enumerate() {
            out.points[i] = match fp.anchor {
                Anchor::Corner { contact, corner } => {
                    let c = &model.contacts[contact];
                    c.corners(&data.body_pose[c.body])[corner]
                }
                Anchor::Origin { contact } => {
                    let c = &model.contacts[contact];
                    c.world_pose(&data.body_pose[c.body]).trans
                }
                Anchor::OnObject { .. } => Vec3::zeros(),
            };
        }
    }

    fn empty_kin(&self, k: usize) -> Kin {
        Kin {
            ag: Matrix6xX::zeros(self.kin.model.nv),
            com: Vec3::zeros(),
            points: vec![Vec3::zeros(); self.forces[k].len()],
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

    /// The interval rows of `k` with their gradients (forward differences: the configuration
    /// directions of knot `k` recompute its kinematics, the others reuse them), then the
    /// centroidal-map rows of knot `k` (and of the last knot after the last interval).
    fn interval_rows(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        rows: &mut Vec<Row>,
        with_jac: bool,
    ) {
        let model = self.kin.model;
        let nv = model.nv;
        let (qi, qj) = (&st.kin.q[k], &st.kin.q[k + 1]);
        let mut diff = vec![0.0; nv];
        robots::config::difference(model, qi, qj, &mut diff);
        let mut ki = self.empty_kin(k);
        self.kinematics(qi, k, &mut ws.data, &mut ws.cm, &mut ki);
        let mut base = Vec::new();
        self.interval(st, k, &diff, &ki, &mut base);
        let mut jac: Vec<Vec<(usize, f64)>> = vec![Vec::new(); base.len()];
        let h = 1e-6;
        let mut map_base = Vec::new();
        self.map_residual(st, k, &ki, &mut map_base);
        let mut map_jac: Vec<Vec<(usize, f64)>> = vec![Vec::new(); 6];
        if with_jac {
            let mut out = Vec::new();
            let mut map_out = Vec::new();
            let mut q = vec![0.0; model.nq];
            let mut e = vec![0.0; nv];
            let mut dd = vec![0.0; nv];
            let mut kp = self.empty_kin(k);
            for j in 0..nv {
                e.iter_mut().for_each(|x| *x = 0.0);
                e[j] = h;
                robots::config::integrate(model, qi, &e, &mut q);
                robots::config::difference(model, &q, qj, &mut dd);
                self.kinematics(&q, k, &mut ws.data, &mut ws.cm, &mut kp);
                self.interval(st, k, &dd, &kp, &mut out);
                push_differences(&mut jac, self.kin.vars.robot(k, j), &out, &base, h);
                self.map_residual(st, k, &kp, &mut map_out);
                push_differences(
                    &mut map_jac,
                    self.kin.vars.robot(k, j),
                    &map_out,
                    &map_base,
                    h,
                );
                // Knot k + 1's configuration enters through the difference alone.
                robots::config::integrate(model, qj, &e, &mut q);
                robots::config::difference(model, qi, &q, &mut dd);
                self.interval(st, k, &dd, &ki, &mut out);
                push_differences(&mut jac, self.kin.vars.robot(k + 1, j), &out, &base, h);
            }
            // The other local variables: the kinematics do not move.
            let mut t = st.clone();
            let ns = self.kin.movables.len();
            let mut local: Vec<usize> = Vec::new();
            for kk in [k, k + 1] {
                local.extend((0..nv).map(|j| self.v_var(kk, j)));
                local.extend((0..6).map(|r| self.h_var(kk, r)));
                for s in 0..ns {
                    local.extend((0..4).map(|d| self.kin.vars.object(kk, s, d)));
                    local.extend((0..4).map(|d| self.w_var(kk, s, d)));
                }
            }
            local.extend((0..nv).map(|j| self.a_var(k, j)));
            for fp in &self.forces[k] {
                local.extend(fp.offset..fp.offset + 3);
            }
            local.push(self.t_var(self.kin.layout.knots[k].mode));
            for var in local {
                self.nudge(&mut t, k, var, h);
                self.interval(&t, k, &diff, &ki, &mut out);
                push_differences(&mut jac, var, &out, &base, h);
                self.nudge(&mut t, k, var, -h);
            }
            // The map is linear in v and h.
            for r in 0..6 {
                map_jac[r].push((self.h_var(k, r), 1.0));
                for j in 0..nv {
                    let x = -ki.ag[(r, j)] / self.mass;
                    if x != 0.0 {
                        map_jac[r].push((self.v_var(k, j), x));
                    }
                }
            }
        }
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
            self.kinematics(qj, k + 1, &mut ws.data, &mut ws.cm, &mut kl);
            let mut lb = Vec::new();
            self.map_residual(st, k + 1, &kl, &mut lb);
            let mut lj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); 6];
            if with_jac {
                let mut q = vec![0.0; model.nq];
                let mut e = vec![0.0; nv];
                let mut out = Vec::new();
                for j in 0..nv {
                    e.iter_mut().for_each(|x| *x = 0.0);
                    e[j] = h;
                    robots::config::integrate(model, qj, &e, &mut q);
                    self.kinematics(&q, k + 1, &mut ws.data, &mut ws.cm, &mut kl);
                    self.map_residual(st, k + 1, &kl, &mut out);
                    push_differences(&mut lj, self.kin.vars.robot(k + 1, j), &out, &lb, h);
                }
                self.kinematics(qj, k + 1, &mut ws.data, &mut ws.cm, &mut kl);
                for r in 0..6 {
                    lj[r].push((self.h_var(k + 1, r), 1.0));
                    for j in 0..nv {
                        let x = -kl.ag[(r, j)] / self.mass;
                        if x != 0.0 {
                            lj[r].push((self.v_var(k + 1, j), x));
                        }
                    }
                }
            }
            self.push_map_rows(k + 1, lb, lj, rows);
        }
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
                    Some(s) => {
                        let o0 = st.kin.obj[k][s];
                        let (w0, w1) = (st.w[k][s], st.w[k + 1][s]);
                        let om: [f64; 4] = std::array::from_fn(|d| {
                            o0[d] + w0[d] * tau + (w1[d] - w0[d]) * tau * tau / (2.0 * dt)
                        });
                        local(&om, pm) - local(&o0, p0)
                    }
                };
                out.extend(d.iter());
            }
        }
    }

    /// Sticking rows of interval `k`: every pinned contact point is where it was at knot `k`
    /// at the interval's midpoint too. With the kinematic rows pinning it at both knots and
    /// the motion quadratic in τ between them, the point then stays put through the
    /// interval to first order (its velocity and acceleration along the contact vanish).
    /// Gradients by forward differences over the interval's variables.
    fn sticking_rows(
        &self,
        st: &State,
        k: usize,
        ws: &mut Workspace,
        rows: &mut Vec<Row>,
        with_jac: bool,
    ) {
        if self.pinned[k].is_empty() {
            return;
        }
        let model = self.kin.model;
        let nv = model.nv;
        let mut base = Vec::new();
        self.sticking_residual(st, k, ws, &mut base);
        let mut jac: Vec<Vec<(usize, f64)>> = vec![Vec::new(); base.len()];
        if with_jac {
            let h = 1e-6;
            let mut out = Vec::new();
            let mut t = st.clone();
            let mut e = vec![0.0; nv];
            for j in 0..nv {
                e.iter_mut().for_each(|x| *x = 0.0);
                e[j] = h;
                robots::config::integrate(model, &st.kin.q[k], &e, &mut t.kin.q[k]);
                self.sticking_residual(&t, k, ws, &mut out);
                push_differences(&mut jac, self.kin.vars.robot(k, j), &out, &base, h);
            }
            t.kin.q[k].copy_from_slice(&st.kin.q[k]);
            let mut local: Vec<usize> = (0..nv)
                .flat_map(|j| [self.v_var(k, j), self.a_var(k, j)])
                .collect();
            local.push(self.t_var(self.kin.layout.knots[k].mode));
            let mut slots: Vec<usize> = self.pinned[k].iter().filter_map(|x| x.holder).collect();
            slots.sort_unstable();
            slots.dedup();
            for s in slots {
                for d in 0..4 {
                    local.extend([
                        self.kin.vars.object(k, s, d),
                        self.w_var(k, s, d),
                        self.w_var(k + 1, s, d),
                    ]);
                }
            }
            for var in local {
                self.nudge(&mut t, k, var, h);
                self.sticking_residual(&t, k, ws, &mut out);
                push_differences(&mut jac, var, &out, &base, h);
                self.nudge(&mut t, k, var, -h);
            }
        }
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

    /// Adds `h` to variable `var` (one of interval `k`'s non-configuration variables).
    fn nudge(&self, st: &mut State, k: usize, var: usize, h: f64) {
        let nv = self.kin.model.nv;
        if var >= self.dur_offset {
            st.t[var - self.dur_offset] += h;
        } else if var >= self.dyn_offset + self.dyn_stride * self.knots() {
            for kk in [k, k + 1].into_iter().filter(|&kk| kk < self.knots()) {
                for (i, fp) in self.forces[kk].iter().enumerate() {
                    if (fp.offset..fp.offset + 3).contains(&var) {
                        st.f[kk][i][var - fp.offset] += h;
                        return;
                    }
                }
            }
        } else if var >= self.dyn_offset {
            let rel = var - self.dyn_offset;
            let (kk, j) = (rel / self.dyn_stride, rel % self.dyn_stride);
            if j < nv {
                st.v[kk][j] += h;
            } else if j < 2 * nv {
                st.a[kk][j - nv] += h;
            } else if j < 2 * nv + 6 {
                st.h[kk][j - 2 * nv] += h;
            } else {
                let x = j - 2 * nv - 6;
                st.w[kk][x / 4][x % 4] += h;
            }
        } else {
            let stride = self.kin.vars.stride;
            let (kk, j) = (var / stride, var % stride);
            let x = j - nv;
            st.kin.obj[kk][x / 4][x % 4] += h;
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

    fn all(&self, st: &State, with_jac: bool) -> (Vec<Row>, Vec<Square>) {
        let (mut rows, mut costs) = self.kin.linearize(&st.kin);
        let mut ws = Workspace {
            data: Data::new(self.kin.model),
            cm: Centroidal::new(self.kin.model),
        };
        for k in 0..self.knots() {
            if k + 1 < self.knots() {
                self.interval_rows(st, k, &mut ws, &mut rows, with_jac);
                if self.settings.sticking {
                    self.sticking_rows(st, k, &mut ws, &mut rows, with_jac);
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

struct Workspace {
    data: Data,
    cm: Centroidal,
}

impl Nlp for Problem<'_> {
    type State = State;

    fn n(&self) -> usize {
        self.n
    }

    fn linearize(&self, state: &State) -> (Vec<Row>, Vec<Square>) {
        self.all(state, true)
    }

    fn values(&self, state: &State) -> Option<(Vec<Row>, Vec<Square>)> {
        Some(self.all(state, false))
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

    /// Every row's and cost's gradient against central differences of the state update, on
    /// a step with the box resting (knots 3 and 4) and on the box held up by the palms
    /// (knots 16 and 17).
    #[test]
    fn row_gradients_match_finite_differences() {
        gradients(3, 3);
        gradients(5, 16);
    }

    fn gradients(modes: usize, knot: usize) {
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
        let st = crate::sqp::check::bump(&p, &st, 11, 0.02);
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
        let worst = crate::sqp::check::worst_gradient_error(&p, &st, &vars, |r| {
            !matches!(r.label.what, crate::ik::What::Collision(..))
        });
        assert!(
            worst.0 < 1e-4,
            "{modes} modes, knot {knot}: worst gradient error {:e}: {}",
            worst.0,
            worst.1
        );
    }
}
