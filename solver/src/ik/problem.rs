//! The joint multiple-shooting problem over a plan prefix: decision variables, the state they
//! act on, and the linearised constraint rows and cost terms at a state.
//!
//! Variables: per knot the robot tangent (35 for the G1) and a planar pose increment
//! (x, y, z, yaw) of every movable object (objects stay upright); per phase the contact's
//! location in its target frame (+ yaw for soles) or a resting object's place on its support.

use nalgebra::{Matrix3xX, Matrix6xX};
use robots::spatial::{Mat3, Se3, Vec3};
use robots::{Data, Jacobians, Model};
use scenes::scene::ChannelKind;
use scenes::{ContactValue, Scene};

use super::plan::{Layout, Phase};
use crate::collision::{Collidable, Proximity, point_proximity, proximity};

/// Gap between a resting object and its support (the scenes' 5 mm).
pub const REST_GAP: f64 = scenes::scene::REST_GAP;

/// What a constraint row asks for; feedback is written from it.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum What {
    /// A contact frame reaches its phase location.
    Reach,
    /// A contact's normal opposes the face's.
    Orientation,
    /// A contact (sole corners or palm point) lies inside its face.
    Inside,
    /// A sole keeps its phase's heading.
    Heading,
    /// A resting object sits on its support.
    Rest,
    /// A resting object's footprint lies inside its support face.
    RestInside,
    /// Two bodies keep apart (names of both).
    Collision(String, String),
    /// The start state of the scene.
    Start,
    /// TO: a dynamics row (`integration`, `velocity`, `momentum`, `object`, `at rest`).
    Dynamics(&'static str),
    /// TO: a contact force outside its friction cone or pulling.
    Friction,
    /// TO: a joint velocity over its limit.
    VelocityLimit,
    /// TO: a joint position over its limit between two knots.
    PositionLimit,
    /// The CoM over the support region of the knot's contacts (the balance option).
    Balance,
}

/// Where a row comes from.
#[derive(Clone, Debug)]
pub struct Label {
    /// Knot index.
    pub knot: usize,
    /// The channel concerned, if any.
    pub channel: Option<usize>,
    /// The feature concerned, if any.
    pub env_id: Option<u32>,
    /// The constraint.
    pub what: What,
}

/// One linearised constraint: `value + jac·δ = 0` (equality) or `≥ 0` (inequality).
#[derive(Clone, Debug)]
pub struct Row {
    /// Value at the current state.
    pub value: f64,
    /// Sparse gradient.
    pub jac: Vec<(usize, f64)>,
    /// Equality or inequality.
    pub eq: bool,
    /// Origin, for feedback.
    pub label: Label,
}

impl Row {
    /// The violation at the current state (0 when satisfied).
    pub fn violation(&self) -> f64 {
        if self.eq {
            self.value.abs()
        } else {
            (-self.value).max(0.0)
        }
    }
}

/// A cost term `½ w (value + jac·δ)²`.
#[derive(Clone, Debug)]
pub struct Square {
    /// Residual at the current state.
    pub value: f64,
    /// Sparse gradient.
    pub jac: Vec<(usize, f64)>,
    /// Weight.
    pub weight: f64,
}

/// An inequality row keeping two named bodies apart at knot `k`.
/// A contact frame's point (world) in its face's holder frame and its heading (world x axis)
/// as the angle from the face's `u` axis towards `v`: the coordinates of a sole's phase.
pub fn face_coords(face: &FaceRef, holder_inv: &Se3, point: &Vec3, heading: &Vec3) -> (Vec3, f64) {
    let h = holder_inv.rot * heading;
    (
        holder_inv.act_point(point),
        h.dot(&face.v).atan2(h.dot(&face.u)),
    )
}

/// Corners of a robot box within this distance of its nearest point become rows too, m.
const CORNER_BAND: f64 = 0.002;

/// Indices of the convex hull of the points' xy, counter-clockwise (monotone chain).
fn hull_xy(pts: &[(Vec3, usize)]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..pts.len()).collect();
    idx.sort_by(|&i, &j| {
        let (a, b) = (pts[i].0, pts[j].0);
        a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y))
    });
    let cross = |o: usize, a: usize, b: usize| {
        let (o, a, b) = (pts[o].0, pts[a].0, pts[b].0);
        (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
    };
    let mut h: Vec<usize> = Vec::new();
    for pass in 0..2 {
        let base = h.len();
        let order: Vec<usize> = if pass == 0 {
            idx.clone()
        } else {
            idx.iter().rev().copied().collect()
        };
        for &i in &order {
            while h.len() >= base + 2 && cross(h[h.len() - 2], h[h.len() - 1], i) <= 1e-12 {
                h.pop();
            }
            h.push(i);
        }
        h.pop();
    }
    h
}

/// A row of knot `k` that no channel or feature owns (collisions, balance, the CoM shift's).
pub(crate) fn knot_row(k: usize, value: f64, jac: Vec<(usize, f64)>, eq: bool, what: What) -> Row {
    Row {
        value,
        jac,
        eq,
        label: Label {
            knot: k,
            channel: None,
            env_id: None,
            what,
        },
    }
}

fn collision_row(k: usize, value: f64, jac: Vec<(usize, f64)>, a: String, b: String) -> Row {
    knot_row(k, value, jac, false, What::Collision(a, b))
}

/// Weights and margins of the problem.
#[derive(Clone, Debug)]
pub struct Weights {
    /// Smoothness between consecutive knots (per m² / rad²).
    pub smooth: f64,
    /// Joint posture towards the nominal one.
    pub posture: f64,
    /// Pelvis upright.
    pub upright: f64,
    /// Robot–scene clearance, m.
    pub clearance: f64,
    /// Self-collision clearance, m.
    pub self_clearance: f64,
    /// Distance below which collision pairs become rows, m.
    pub activation: f64,
    /// Margin of contact points inside their faces, m.
    pub inside_margin: f64,
    /// Quasi-static balance: the CoM at least this far inside the support region of each
    /// knot's contacts, m; `None` (the default) leaves balance to the TO.
    pub balance: Option<f64>,
}

impl Default for Weights {
    fn default() -> Self {
        Weights {
            smooth: 0.5,
            posture: 0.05,
            upright: 0.2,
            clearance: 0.005,
            self_clearance: 0.0,
            activation: 0.08,
            inside_margin: 0.01,
            balance: None,
        }
    }
}

/// A face in the frame of what holds it: the world for fixed objects, the object for movable ones.
#[derive(Clone, Copy, Debug)]
pub struct FaceRef {
    /// Scene object index.
    pub object: usize,
    /// Movable slot of the object, `None` when fixed.
    pub slot: Option<usize>,
    /// Centre in the holder frame.
    pub center: Vec3,
    /// Outward normal, holder frame.
    pub normal: Vec3,
    /// First in-plane axis.
    pub u: Vec3,
    /// Second in-plane axis.
    pub v: Vec3,
    /// Half-lengths along u, v.
    pub half: [f64; 2],
}

fn v3(a: [f64; 3]) -> Vec3 {
    Vec3::new(a[0], a[1], a[2])
}

/// Rotation about z.
pub fn rot_z(psi: f64) -> Mat3 {
    let (s, c) = psi.sin_cos();
    Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
}

/// Pose of an upright object `(x, y, z, yaw)`.
pub fn object_pose(p: &[f64; 4]) -> Se3 {
    Se3::new(rot_z(p[3]), Vec3::new(p[0], p[1], p[2]))
}

/// The decision-variable map.
#[derive(Clone, Debug)]
pub struct Vars {
    /// Variables per knot.
    pub stride: usize,
    /// Robot tangent size.
    pub nv: usize,
    /// Number of knots.
    pub knots: usize,
    /// Offset of each phase's variables.
    pub phase_offset: Vec<usize>,
    /// Size of each phase's variables.
    pub phase_size: Vec<usize>,
    /// Total.
    pub n: usize,
}

impl Vars {
    /// Index of robot tangent `j` at knot `k`.
    pub fn robot(&self, k: usize, j: usize) -> usize {
        k * self.stride + j
    }

    /// Index of pose component `d` of movable slot `s` at knot `k`.
    pub fn object(&self, k: usize, s: usize, d: usize) -> usize {
        k * self.stride + self.nv + 4 * s + d
    }

    /// Index of variable `d` of phase `p`.
    pub fn phase(&self, p: usize, d: usize) -> usize {
        self.phase_offset[p] + d
    }
}

/// The iterate: robot configurations, object poses per knot, phase variables.
#[derive(Clone, Debug)]
pub struct State {
    /// Robot configuration per knot.
    pub q: Vec<Vec<f64>>,
    /// Pose (x, y, z, yaw) of each movable object per knot.
    pub obj: Vec<Vec<[f64; 4]>>,
    /// Phase variables.
    pub phase: Vec<Vec<f64>>,
}

/// Everything fixed while solving one prefix.
pub struct Problem<'a> {
    /// The scene.
    pub scene: &'a Scene,
    /// The robot.
    pub model: &'a Model,
    /// Knots and phases.
    pub layout: Layout,
    /// Variable map.
    pub vars: Vars,
    /// Scene object index of each movable slot.
    pub movables: Vec<usize>,
    /// Movable slot of each scene object.
    pub slot_of: Vec<Option<usize>>,
    /// Weights and margins.
    pub weights: Weights,
    /// The mode whose newly made contacts are softened (see [`Problem::row_weight`]).
    pub soft_mode: Option<usize>,
    robot_shapes: Vec<Collidable>,
    object_shapes: Vec<Collidable>,
    contact_of_channel: Vec<Option<usize>>,
    /// World pose of each sole channel's frame in the nominal stance at the scene's start.
    start_soles: Vec<Option<Se3>>,
}

/// Kinematics workspace for linearising knots one at a time ([`Problem::workspace`]).
pub struct Workspace {
    kin: KnotKin,
    com: robots::CenterOfMass,
}

/// Per-knot kinematics workspace.
struct KnotKin {
    data: Data,
    jac: Jacobians,
    j6: Matrix6xX<f64>,
    j3a: Matrix3xX<f64>,
    j3b: Matrix3xX<f64>,
}

impl<'a> Problem<'a> {
    /// Sets up the problem for the plan prefix whose layout is given.
    pub fn new(scene: &'a Scene, model: &'a Model, layout: Layout, weights: Weights) -> Self {
        let movables: Vec<usize> = (0..scene.objects.len())
            .filter(|&o| scene.objects[o].is_movable())
            .collect();
        let mut slot_of = vec![None; scene.objects.len()];
        for (s, &o) in movables.iter().enumerate() {
            slot_of[o] = Some(s);
        }
        let nv = model.nv;
        let stride = nv + 4 * movables.len();
        let mut phase_offset = Vec::new();
        let mut phase_size = Vec::new();
        let mut n = stride * layout.knots.len();
        for ph in &layout.phases {
            let size = match scene.channels[ph.channel].kind {
                ChannelKind::Sole => 4,
                ChannelKind::Ee => 3,
                ChannelKind::Object(_) => 3,
            };
            phase_offset.push(n);
            phase_size.push(size);
            n += size;
        }
        let robot_shapes = model
            .colliders
            .iter()
            .map(|c| Collidable::from_robot(&c.shape))
            .collect();
        let object_shapes = scene
            .objects
            .iter()
            .map(|o| {
                let h = o.shape.half_extents();
                // A floor is a slab 10 cm thick under its top.
                Collidable::cuboid(Vec3::new(h[0], h[1], if h[2] > 0.0 { h[2] } else { 0.05 }))
            })
            .collect();
        let contact_of_channel: Vec<Option<usize>> = scene
            .channels
            .iter()
            .map(|c| model.contacts.iter().position(|f| f.channel == c.name))
            .collect();
        let mut stance = robots::config::nominal(model);
        let [x, y, _] = scene.robot.base_xyz;
        robots::config::place_base(&mut stance, x, y, scene.robot.base_yaw);
        let mut data = robots::Data::new(model);
        robots::forward_kinematics(model, &mut data, &stance);
        let start_soles = scene
            .channels
            .iter()
            .zip(&contact_of_channel)
            .map(|(ch, f)| match (ch.kind, f) {
                (ChannelKind::Sole, Some(f)) => {
                    let frame = &model.contacts[*f];
                    Some(frame.world_pose(&data.body_pose[frame.body]))
                }
                _ => None,
            })
            .collect();
        Problem {
            scene,
            model,
            vars: Vars {
                stride,
                nv,
                knots: layout.knots.len(),
                phase_offset,
                phase_size,
                n,
            },
            layout,
            movables,
            slot_of,
            weights,
            soft_mode: None,
            robot_shapes,
            object_shapes,
            contact_of_channel,
            start_soles,
        }
    }

    /// Relative weight of a row's violation in the merit. Rows of the contacts that
    /// `soft_mode` makes (channels whose value changes there) weigh a tenth, so that when the
    /// prefix ending at that mode is infeasible, the violation gathers on the new contact and
    /// the feedback names it, instead of spreading to contacts that were fine before.
    pub fn row_weight(&self, r: &Row) -> f64 {
        let (Some(m), Some(c)) = (self.soft_mode, r.label.channel) else {
            return 1.0;
        };
        let k = r.label.knot;
        if self.layout.knots[k].mode == m && self.layout.changes_at(k, c) {
            0.1
        } else {
            1.0
        }
    }

    /// The contact frame serving a robot channel.
    pub fn contact_frame(&self, channel: usize) -> Option<&robots::model::ContactFrame> {
        self.contact_of_channel[channel].map(|i| &self.model.contacts[i])
    }

    /// The face of feature `env_id` in its holder's frame.
    pub fn face(&self, env_id: u32) -> Option<FaceRef> {
        let f = self.scene.feature(env_id)?;
        let o = &self.scene.objects[f.object];
        let r = o.rect(f.face);
        let slot = self.slot_of[f.object];
        let center = match slot {
            Some(_) => v3(r.center) - v3(o.xyz),
            None => v3(r.center),
        };
        Some(FaceRef {
            object: f.object,
            slot,
            center,
            normal: v3(r.normal),
            u: v3(r.u),
            v: v3(r.v),
            half: r.half,
        })
    }

    /// World pose of a face's holder at knot `k`.
    pub fn holder_pose(&self, state: &State, k: usize, face: &FaceRef) -> Se3 {
        match face.slot {
            Some(s) => object_pose(&state.obj[k][s]),
            None => Se3::IDENTITY,
        }
    }

    /// World pose of scene object `o` at knot `k`.
    pub fn scene_object_pose(&self, state: &State, k: usize, o: usize) -> Se3 {
        let obj = &self.scene.objects[o];
        match self.slot_of[o] {
            Some(s) => object_pose(&state.obj[k][s]),
            None => {
                let c = v3(obj.xyz);
                match obj.shape {
                    scenes::geometry::Shape::Floor { .. } => {
                        Se3::new(Mat3::identity(), c - Vec3::new(0.0, 0.0, 0.05))
                    }
                    scenes::geometry::Shape::Box { .. } => Se3::new(Mat3::identity(), c),
                }
            }
        }
    }

    /// A kinematics workspace for linearising knots.
    pub fn workspace(&self) -> Workspace {
        Workspace {
            kin: KnotKin {
                data: Data::new(self.model),
                jac: Jacobians::new(self.model),
                j6: Matrix6xX::zeros(self.model.nv),
                j3a: Matrix3xX::zeros(self.model.nv),
                j3b: Matrix3xX::zeros(self.model.nv),
            },
            com: robots::CenterOfMass::new(self.model),
        }
    }

    /// Constraint rows and cost terms at `state`.
    pub fn linearize(&self, state: &State) -> (Vec<Row>, Vec<Square>) {
        let mut rows = Vec::new();
        let mut costs = Vec::new();
        let mut ws = self.workspace();
        for k in 0..self.vars.knots {
            self.knot_terms(state, k, &mut ws, &mut rows, &mut costs);
            if k + 1 < self.vars.knots {
                self.smooth_costs(state, k, &mut costs);
            }
        }
        self.start_rows(state, &mut rows);
        self.phase_rows(state, None, &mut rows);
        (rows, costs)
    }

    /// The rows and costs that involve the variables of knots `a..=b` or of the phases that
    /// start there, the other knots counted fixed where they meet them (the smoothness
    /// toward knots `a-1` and `b+1`; the objects' sweep into `b+1` is that knot's): what a solve of those
    /// knots alone, the rest fixed, minimises and must meet. Column indices are the whole
    /// problem's.
    pub fn linearize_window(
        &self,
        state: &State,
        a: usize,
        b: usize,
        ws: &mut Workspace,
    ) -> (Vec<Row>, Vec<Square>) {
        let mut rows = Vec::new();
        let mut costs = Vec::new();
        for k in a..=b {
            self.knot_terms(state, k, ws, &mut rows, &mut costs);
        }
        for k in a.saturating_sub(1)..(b + 1).min(self.vars.knots - 1) {
            self.smooth_costs(state, k, &mut costs);
        }
        if a == 0 {
            self.start_rows(state, &mut rows);
        }
        self.phase_rows(state, Some(a..=b), &mut rows);
        (rows, costs)
    }

    /// Knot `k`'s own rows (contacts, objects, collisions, balance, the objects' sweep
    /// from knot `k-1`) and its posture costs.
    fn knot_terms(
        &self,
        state: &State,
        k: usize,
        ws: &mut Workspace,
        rows: &mut Vec<Row>,
        costs: &mut Vec<Square>,
    ) {
        let Workspace { kin, com } = ws;
        robots::forward_kinematics(self.model, &mut kin.data, &state.q[k]);
        robots::compute_joint_jacobians(self.model, &kin.data, &mut kin.jac);
        self.contact_rows(state, k, kin, rows);
        self.object_rows(state, k, rows);
        self.collision_rows(state, k, kin, rows);
        self.balance_rows(k, kin, com, rows);
        if k > 0 {
            self.sweep_rows(state, k, rows);
        }
        self.posture_costs(state, k, kin, costs);
    }

    fn contact_rows(&self, state: &State, k: usize, kin: &mut KnotKin, rows: &mut Vec<Row>) {
        let nv = self.model.nv;
        for (c, ch) in self.scene.channels.iter().enumerate() {
            let ContactValue::Env { env_id } = self.layout.knots[k].values[c] else {
                continue;
            };
            let (Some(p), Some(frame), Some(face)) = (
                self.layout.knot_phase[k][c],
                self.contact_frame(c),
                self.face(env_id),
            ) else {
                continue;
            };
            let sole = ch.kind == ChannelKind::Sole;
            let pose = frame.world_pose(&kin.data.body_pose[frame.body]);
            robots::pose_jacobian(
                self.model,
                &kin.jac,
                frame.body,
                &pose,
                robots::ReferenceFrame::LocalWorldAligned,
                &mut kin.j6,
            );
            let holder = self.holder_pose(state, k, &face);
            let ph = &state.phase[p];
            let local = Vec3::new(ph[0], ph[1], ph[2]);
            let target = holder.act_point(&local);
            let label = |what: What| Label {
                knot: k,
                channel: Some(c),
                env_id: Some(env_id),
                what,
            };
            // Position: contact point − holder · P = 0.
            for r in 0..3 {
                let mut jac = Vec::with_capacity(nv + 7);
                for j in 0..nv {
                    let x = kin.j6[(r, j)];
                    if x != 0.0 {
                        jac.push((self.vars.robot(k, j), x));
                    }
                }
                if let Some(s) = face.slot {
                    jac.push((self.vars.object(k, s, r), -1.0));
                    // d(Rz(ψ) P)/dψ = ez × (R P).
                    let d = Vec3::z().cross(&(holder.rot * local));
                    jac.push((self.vars.object(k, s, 3), -d[r]));
                }
                for d in 0..3 {
                    jac.push((self.vars.phase(p, d), -holder.rot[(r, d)]));
                }
                rows.push(Row {
                    value: pose.trans[r] - target[r],
                    jac,
                    eq: true,
                    label: label(What::Reach),
                });
            }
            // Orientation: the contact normal is perpendicular to both face axes.
            let n_c = pose.rot.column(2).into_owned();
            let world = |a: &Vec3| holder.rot * a;
            for axis in [face.u, face.v] {
                let a = world(&axis);
                let g = n_c.cross(&a);
                let mut jac = self.angular_row(k, &kin.j6, &g);
                if let Some(s) = face.slot {
                    jac.push((self.vars.object(k, s, 3), n_c.dot(&Vec3::z().cross(&a))));
                }
                rows.push(Row {
                    value: n_c.dot(&a),
                    jac,
                    eq: true,
                    label: label(What::Orientation),
                });
            }
            // ... and points against the face (not out of it): n_c · n_face ≤ -0.5.
            let nf = world(&face.normal);
            let g = n_c.cross(&nf);
            let mut jac: Vec<(usize, f64)> = self
                .angular_row(k, &kin.j6, &g)
                .into_iter()
                .map(|(i, x)| (i, -x))
                .collect();
            if let Some(s) = face.slot {
                jac.push((self.vars.object(k, s, 3), -n_c.dot(&Vec3::z().cross(&nf))));
            }
            rows.push(Row {
                value: -0.5 - n_c.dot(&nf),
                jac,
                eq: false,
                label: label(What::Orientation),
            });
            if sole {
                // Heading: sole tangent ⟂ face-frame direction at ψ + 90°.
                let psi = ph[3];
                let (s, co) = psi.sin_cos();
                let t_c = pose.rot.column(0).into_owned();
                let e = world(&(face.u * -s + face.v * co));
                let d_e = world(&(face.u * -co - face.v * s));
                let mut jac = self.angular_row(k, &kin.j6, &t_c.cross(&e));
                jac.push((self.vars.phase(p, 3), t_c.dot(&d_e)));
                if let Some(sl) = face.slot {
                    jac.push((self.vars.object(k, sl, 3), t_c.dot(&Vec3::z().cross(&e))));
                }
                rows.push(Row {
                    value: t_c.dot(&e),
                    jac,
                    eq: true,
                    label: label(What::Heading),
                });
            }
        }
    }

    /// The balance option: the CoM's ground projection inside the convex hull of the knot's
    /// supporting points (sole corners, palms on upward faces), one row per hull edge.
    fn balance_rows(
        &self,
        k: usize,
        kin: &mut KnotKin,
        com: &mut robots::CenterOfMass,
        rows: &mut Vec<Row>,
    ) {
        let Some(margin) = self.weights.balance else {
            return;
        };
        let mut pts: Vec<(Vec3, usize)> = Vec::new();
        for (c, ch) in self.scene.channels.iter().enumerate() {
            let ContactValue::Env { env_id } = self.layout.knots[k].values[c] else {
                continue;
            };
            let (Some(frame), Some(face)) = (self.contact_frame(c), self.face(env_id)) else {
                continue;
            };
            // Holders turn about z only: the face's normal z is the world's.
            if face.normal.z < 0.7 {
                continue;
            }
            let body_pose = &kin.data.body_pose[frame.body];
            if ch.kind == ChannelKind::Sole {
                for p in frame.corners(body_pose) {
                    pts.push((p, frame.body));
                }
            } else {
                pts.push((frame.world_pose(body_pose).trans, frame.body));
            }
        }
        let hull = hull_xy(&pts);
        if hull.len() < 3 {
            return;
        }
        robots::com_jacobian(self.model, &kin.data, com);
        let c = com.com;
        let nv = self.model.nv;
        for e in 0..hull.len() {
            let (a, ba) = pts[hull[e]];
            let (b, bb) = pts[hull[(e + 1) % hull.len()]];
            let d = Vec3::new(b.x - a.x, b.y - a.y, 0.0);
            let l = d.norm();
            if l < 1e-9 {
                continue;
            }
            // Counter-clockwise hull: the inside is on the left. The value is the CoM's
            // distance from the edge's line, (d × w) / |d| with w = c − a, differentiated
            // in c, a and b (the edge turns as its corners move).
            let n = Vec3::new(-d.y / l, d.x / l, 0.0);
            let w = Vec3::new(c.x - a.x, c.y - a.y, 0.0);
            let dist = n.dot(&w);
            robots::point_jacobian(self.model, &kin.jac, ba, &a, &mut kin.j3a);
            robots::point_jacobian(self.model, &kin.jac, bb, &b, &mut kin.j3b);
            let mut jac = Vec::with_capacity(nv);
            for j in 0..nv {
                let (ja, jb) = (
                    Vec3::new(kin.j3a[(0, j)], kin.j3a[(1, j)], 0.0),
                    Vec3::new(kin.j3b[(0, j)], kin.j3b[(1, j)], 0.0),
                );
                let jc = Vec3::new(com.jacobian[(0, j)], com.jacobian[(1, j)], 0.0);
                let dd = jb - ja;
                let x =
                    n.dot(&(jc - ja)) + (w.y * dd.x - w.x * dd.y) / l - dist * d.dot(&dd) / (l * l);
                if x != 0.0 {
                    jac.push((self.vars.robot(k, j), x));
                }
            }
            rows.push(knot_row(k, dist - margin, jac, false, What::Balance));
        }
    }

    /// Gradient row of `g · ω` over the robot tangent at knot `k` (ω = angular rows of `j6`).
    fn angular_row(&self, k: usize, j6: &Matrix6xX<f64>, g: &Vec3) -> Vec<(usize, f64)> {
        let mut jac = Vec::new();
        for j in 0..self.model.nv {
            let x = g.x * j6[(3, j)] + g.y * j6[(4, j)] + g.z * j6[(5, j)];
            if x != 0.0 {
                jac.push((self.vars.robot(k, j), x));
            }
        }
        jac
    }

    fn object_rows(&self, state: &State, k: usize, rows: &mut Vec<Row>) {
        for (c, ch) in self.scene.channels.iter().enumerate() {
            let ChannelKind::Object(o) = ch.kind else {
                continue;
            };
            let ContactValue::Object { env_id, .. } = self.layout.knots[k].values[c] else {
                continue;
            };
            let (Some(p), Some(s), Some(face)) = (
                self.layout.knot_phase[k][c],
                self.slot_of[o],
                self.face(env_id),
            ) else {
                continue;
            };
            let holder = self.holder_pose(state, k, &face);
            let ph = &state.phase[p];
            let hz = self.scene.objects[o].shape.half_extents()[2];
            let local =
                face.center + face.u * ph[0] + face.v * ph[1] + face.normal * (hz + REST_GAP);
            let target = holder.act_point(&local);
            let pose = state.obj[k][s];
            let holder_yaw = face.slot.map_or(0.0, |hs| state.obj[k][hs][3]);
            let label = Label {
                knot: k,
                channel: Some(c),
                env_id: Some(env_id),
                what: What::Rest,
            };
            for r in 0..3 {
                let mut jac = vec![(self.vars.object(k, s, r), 1.0)];
                let du = holder.rot * face.u;
                let dv = holder.rot * face.v;
                jac.push((self.vars.phase(p, 0), -du[r]));
                jac.push((self.vars.phase(p, 1), -dv[r]));
                if let Some(hs) = face.slot {
                    jac.push((self.vars.object(k, hs, r), -1.0));
                    let d = Vec3::z().cross(&(holder.rot * local));
                    jac.push((self.vars.object(k, hs, 3), -d[r]));
                }
                rows.push(Row {
                    value: pose[r] - target[r],
                    jac,
                    eq: true,
                    label: label.clone(),
                });
            }
            let mut jac = vec![
                (self.vars.object(k, s, 3), 1.0),
                (self.vars.phase(p, 2), -1.0),
            ];
            if let Some(hs) = face.slot {
                jac.push((self.vars.object(k, hs, 3), -1.0));
            }
            rows.push(Row {
                value: pose[3] - holder_yaw - ph[2],
                jac,
                eq: true,
                label,
            });
        }
    }

    fn collision_rows(&self, state: &State, k: usize, kin: &mut KnotKin, rows: &mut Vec<Row>) {
        let w = &self.weights;
        let knot = &self.layout.knots[k];
        // Contacts excuse their own link and its parent against the touched object.
        let mut excused: Vec<(usize, usize)> = Vec::new();
        for (c, v) in knot.values.iter().enumerate() {
            let ContactValue::Env { env_id } = *v else {
                continue;
            };
            let (Some(frame), Some(f)) = (self.contact_frame(c), self.scene.feature(env_id)) else {
                continue;
            };
            excused.push((frame.body, f.object));
            excused.push((self.model.body_parent[frame.body], f.object));
            // A sole flat on a top face also lies flat on any fixed top level with it (a floor
            // that runs on into an exit area): resting across the seam is not a collision.
            let rect = self.scene.objects[f.object].rect(f.face);
            let face_z = rect.center[2];
            if self.scene.channels[c].kind == ChannelKind::Sole && rect.normal[2] > 0.99 {
                for (o, other) in self.scene.objects.iter().enumerate() {
                    if o != f.object && !other.is_movable() && (other.top_z() - face_z).abs() < 1e-3
                    {
                        excused.push((frame.body, o));
                    }
                }
            }
        }
        let obj_poses: Vec<Se3> = (0..self.scene.objects.len())
            .map(|o| self.scene_object_pose(state, k, o))
            .collect();
        for (ci, col) in self.model.colliders.iter().enumerate() {
            let pa = kin.data.body_pose[col.body].compose(&col.placement);
            let corners = self.robot_shapes[ci].corners(&pa);
            for o in 0..self.scene.objects.len() {
                if excused.contains(&(col.body, o)) {
                    continue;
                }
                let Some(prox) = proximity(
                    &self.robot_shapes[ci],
                    &pa,
                    &self.object_shapes[o],
                    &obj_poses[o],
                    w.activation,
                ) else {
                    continue;
                };
                let nearest = prox.distance;
                let mut push = |prox: &Proximity, kin: &mut KnotKin| {
                    let jac = self.robot_object_jac(k, kin, col.body, o, &obj_poses[o], prox);
                    rows.push(collision_row(
                        k,
                        prox.distance - w.clearance,
                        jac,
                        col.name.clone(),
                        self.scene.objects[o].name.clone(),
                    ));
                };
                push(&prox, kin);
                // A box face flush with another (a foot over the floor) has many nearest
                // points and the witness is any one of them: linearised alone, tilting the
                // box about it looks like clearing it. The corners near the nearest distance
                // are rows too, so only a motion that clears all of them counts.
                for c in corners.iter().flatten() {
                    if let Some(cp) =
                        point_proximity(c, &self.object_shapes[o], &obj_poses[o], w.activation)
                        && cp.distance < nearest + CORNER_BAND
                    {
                        push(&cp, kin);
                    }
                }
            }
        }
        for &(i, j) in &self.model.collision_pairs {
            let (a, b) = (&self.model.colliders[i], &self.model.colliders[j]);
            let pa = kin.data.body_pose[a.body].compose(&a.placement);
            let pb = kin.data.body_pose[b.body].compose(&b.placement);
            let Some(prox) = proximity(
                &self.robot_shapes[i],
                &pa,
                &self.robot_shapes[j],
                &pb,
                w.activation,
            ) else {
                continue;
            };
            robots::point_jacobian(self.model, &kin.jac, a.body, &prox.point_a, &mut kin.j3a);
            robots::point_jacobian(self.model, &kin.jac, b.body, &prox.point_b, &mut kin.j3b);
            let n = prox.normal;
            let mut jac = Vec::new();
            for t in 0..self.model.nv {
                let x = (0..3)
                    .map(|r| n[r] * (kin.j3b[(r, t)] - kin.j3a[(r, t)]))
                    .sum::<f64>();
                if x != 0.0 {
                    jac.push((self.vars.robot(k, t), x));
                }
            }
            rows.push(collision_row(
                k,
                prox.distance - w.self_clearance,
                jac,
                a.name.clone(),
                b.name.clone(),
            ));
        }
        // Objects against the scene, except their support and what rests on them.
        let supports = self.supports_at(k);
        for (s, &o) in self.movables.iter().enumerate() {
            for other in 0..self.scene.objects.len() {
                if other == o || supports.contains(&(o, other)) || supports.contains(&(other, o)) {
                    continue;
                }
                // Each movable pair once.
                if self.slot_of[other].is_some_and(|t| t < s) {
                    continue;
                }
                let Some(prox) = proximity(
                    &self.object_shapes[o],
                    &obj_poses[o],
                    &self.object_shapes[other],
                    &obj_poses[other],
                    w.activation,
                ) else {
                    continue;
                };
                let mut jac = Vec::new();
                self.push_object_point(
                    &mut jac,
                    k,
                    s,
                    &obj_poses[o],
                    &prox.point_a,
                    &prox.normal,
                    -1.0,
                );
                if let Some(t) = self.slot_of[other] {
                    self.push_object_point(
                        &mut jac,
                        k,
                        t,
                        &obj_poses[other],
                        &prox.point_b,
                        &prox.normal,
                        1.0,
                    );
                }
                rows.push(collision_row(
                    k,
                    prox.distance - w.clearance,
                    jac,
                    self.scene.objects[o].name.clone(),
                    self.scene.objects[other].name.clone(),
                ));
            }
        }
    }

    /// Gradient of the distance from a point on robot body `body` to scene object `o`.
    fn robot_object_jac(
        &self,
        k: usize,
        kin: &mut KnotKin,
        body: usize,
        o: usize,
        obj_pose: &Se3,
        prox: &Proximity,
    ) -> Vec<(usize, f64)> {
        robots::point_jacobian(self.model, &kin.jac, body, &prox.point_a, &mut kin.j3a);
        let mut jac = Vec::new();
        for j in 0..self.model.nv {
            let x = -(prox.normal.x * kin.j3a[(0, j)]
                + prox.normal.y * kin.j3a[(1, j)]
                + prox.normal.z * kin.j3a[(2, j)]);
            if x != 0.0 {
                jac.push((self.vars.robot(k, j), x));
            }
        }
        if let Some(s) = self.slot_of[o] {
            self.push_object_point(&mut jac, k, s, obj_pose, &prox.point_b, &prox.normal, 1.0);
        }
        jac
    }

    /// (object, support) pairs of the resting objects at knot `k`.
    fn supports_at(&self, k: usize) -> Vec<(usize, usize)> {
        let knot = &self.layout.knots[k];
        self.scene
            .channels
            .iter()
            .enumerate()
            .filter_map(|(c, ch)| match (ch.kind, knot.values[c]) {
                (ChannelKind::Object(o), ContactValue::Object { env_id, .. }) => {
                    self.scene.feature(env_id).map(|f| (o, f.object))
                }
                _ => None,
            })
            .collect()
    }

    /// Movable objects between knots `k - 1` and `k`: poses along the straight line between
    /// them must clear the fixed scene too, so that a box cannot pass through a table top
    /// between two knots.
    fn sweep_rows(&self, state: &State, k: usize, rows: &mut Vec<Row>) {
        let (before, after) = (self.supports_at(k - 1), self.supports_at(k));
        for (s, &o) in self.movables.iter().enumerate() {
            let (a, b) = (state.obj[k - 1][s], state.obj[k][s]);
            if (0..4).map(|d| (a[d] - b[d]).abs()).fold(0.0, f64::max) < 1e-3 {
                continue;
            }
            // Samples every 8 cm of travel (at most 8), so thin slabs cannot slip between them.
            let travel =
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
            let n = ((travel / 0.08).ceil() as usize).clamp(1, 8);
            for i in 1..=n {
                let t = i as f64 / (n + 1) as f64;
                let at = [
                    a[0] + t * (b[0] - a[0]),
                    a[1] + t * (b[1] - a[1]),
                    a[2] + t * (b[2] - a[2]),
                    a[3] + t * (b[3] - a[3]),
                ];
                let pose = object_pose(&at);
                for other in 0..self.scene.objects.len() {
                    if other == o || self.slot_of[other].is_some() {
                        continue;
                    }
                    // The path must not pass through its supports either (no setting a box down
                    // through the table it ends on), but may cut the support's edge by 3 cm:
                    // knots are straight-line samples of a motion that would round that corner.
                    let support = before.contains(&(o, other)) || after.contains(&(o, other));
                    let clearance = if support {
                        -0.03
                    } else {
                        self.weights.clearance
                    };
                    let other_pose = self.scene_object_pose(state, k, other);
                    let Some(prox) = proximity(
                        &self.object_shapes[o],
                        &pose,
                        &self.object_shapes[other],
                        &other_pose,
                        self.weights.activation,
                    ) else {
                        continue;
                    };
                    // The sample moves by (1 - t) of knot k-1's increment and t of knot k's.
                    let mut unit = Vec::new();
                    self.push_object_point(
                        &mut unit,
                        k,
                        s,
                        &pose,
                        &prox.point_a,
                        &prox.normal,
                        -1.0,
                    );
                    let mut jac = Vec::new();
                    for &(i, x) in &unit {
                        jac.push((i, t * x));
                        jac.push((i - self.vars.stride, (1.0 - t) * x));
                    }
                    rows.push(collision_row(
                        k,
                        prox.distance - clearance,
                        jac,
                        self.scene.objects[o].name.clone(),
                        self.scene.objects[other].name.clone(),
                    ));
                }
            }
        }
    }

    /// Adds `sign · n · ∂p/∂(object pose)` for a point `p` fixed on movable slot `s`.
    #[allow(clippy::too_many_arguments)]
    fn push_object_point(
        &self,
        jac: &mut Vec<(usize, f64)>,
        k: usize,
        s: usize,
        pose: &Se3,
        p: &Vec3,
        n: &Vec3,
        sign: f64,
    ) {
        for r in 0..3 {
            jac.push((self.vars.object(k, s, r), sign * n[r]));
        }
        let d = Vec3::z().cross(&(p - pose.trans));
        jac.push((self.vars.object(k, s, 3), sign * n.dot(&d)));
    }

    /// Posture toward the nominal joints and an upright pelvis at knot `k`.
    fn posture_costs(&self, state: &State, k: usize, kin: &KnotKin, costs: &mut Vec<Square>) {
        let w = &self.weights;
        let m = self.model;
        let q = &state.q[k];
        for j in 0..m.njoints() {
            costs.push(Square {
                value: q[m.idx_q(j)] - m.nominal[j],
                jac: vec![(self.vars.robot(k, m.idx_v(j)), 1.0)],
                weight: w.posture,
            });
        }
        // Upright pelvis: the horizontal components of its z axis.
        let base = &kin.data.body_pose[robots::model::BASE_BODY];
        let z = base.rot.column(2).into_owned();
        for r in 0..2 {
            let jac = (0..3)
                .map(|a| {
                    (
                        self.vars.robot(k, 3 + a),
                        (base.rot.column(a).into_owned().cross(&z))[r],
                    )
                })
                .collect();
            costs.push(Square {
                value: z[r],
                jac,
                weight: w.upright,
            });
        }
    }

    /// Smoothness between knots `k` and `k+1`.
    fn smooth_costs(&self, state: &State, k: usize, costs: &mut Vec<Square>) {
        let w = &self.weights;
        let m = self.model;
        {
            let mut diff = vec![0.0; m.nv];
            robots::config::difference(m, &state.q[k], &state.q[k + 1], &mut diff);
            // Base position in world axes (exact first order: dp = R dv); the rotation and the
            // joints through the tangent difference (exact for joints, first order for rotation).
            let (qa, qb) = (&state.q[k], &state.q[k + 1]);
            let ra = robots::spatial::quat_wxyz_to_matrix(qa[3], qa[4], qa[5], qa[6]);
            let rb = robots::spatial::quat_wxyz_to_matrix(qb[3], qb[4], qb[5], qb[6]);
            for r in 0..3 {
                let mut jac: Vec<(usize, f64)> = (0..3)
                    .map(|a| (self.vars.robot(k + 1, a), rb[(r, a)]))
                    .collect();
                jac.extend((0..3).map(|a| (self.vars.robot(k, a), -ra[(r, a)])));
                costs.push(Square {
                    value: qb[r] - qa[r],
                    jac,
                    weight: w.smooth,
                });
            }
            // Rotation: chordal distance between the axes (exact derivatives: d(Re) = ω × Re).
            for a in 0..3 {
                let (ca, cb) = (ra.column(a).into_owned(), rb.column(a).into_owned());
                for r in 0..3 {
                    let mut jac: Vec<(usize, f64)> = (0..3)
                        .map(|b| {
                            (
                                self.vars.robot(k + 1, 3 + b),
                                rb.column(b).into_owned().cross(&cb)[r],
                            )
                        })
                        .collect();
                    jac.extend((0..3).map(|b| {
                        (
                            self.vars.robot(k, 3 + b),
                            -ra.column(b).into_owned().cross(&ca)[r],
                        )
                    }));
                    costs.push(Square {
                        value: cb[r] - ca[r],
                        jac,
                        weight: 0.5 * w.smooth,
                    });
                }
            }
            for (j, d) in diff.iter().enumerate().skip(6) {
                costs.push(Square {
                    value: *d,
                    jac: vec![
                        (self.vars.robot(k + 1, j), 1.0),
                        (self.vars.robot(k, j), -1.0),
                    ],
                    weight: w.smooth,
                });
            }
            for s in 0..self.movables.len() {
                for d in 0..4 {
                    let value = state.obj[k + 1][s][d] - state.obj[k][s][d];
                    costs.push(Square {
                        value,
                        jac: vec![
                            (self.vars.object(k + 1, s, d), 1.0),
                            (self.vars.object(k, s, d), -1.0),
                        ],
                        weight: w.smooth,
                    });
                }
            }
        }
    }

    /// The scene's start: the base where the scene puts it at knot 0, and resting objects where
    /// the scene puts them.
    fn start_rows(&self, state: &State, rows: &mut Vec<Row>) {
        let start = &self.scene.robot;
        let q = &state.q[0];
        // Base rows have no channel; a start sole's and a resting object's name theirs.
        let label = |channel: Option<usize>| Label {
            knot: 0,
            channel,
            env_id: None,
            what: What::Start,
        };
        for r in 0..2 {
            // d(base position) = R δv_lin.
            let rot = robots::spatial::quat_wxyz_to_matrix(q[3], q[4], q[5], q[6]);
            let jac = (0..3)
                .map(|a| (self.vars.robot(0, a), rot[(r, a)]))
                .collect();
            rows.push(Row {
                value: q[r] - start.base_xyz[r],
                jac,
                eq: true,
                label: label(None),
            });
        }
        let rot = robots::spatial::quat_wxyz_to_matrix(q[3], q[4], q[5], q[6]);
        let x = rot.column(0).into_owned();
        let side = Vec3::new(-start.base_yaw.sin(), start.base_yaw.cos(), 0.0);
        let jac = (0..3)
            .map(|a| {
                (
                    self.vars.robot(0, 3 + a),
                    side.dot(&rot.column(a).into_owned().cross(&x)),
                )
            })
            .collect();
        rows.push(Row {
            value: x.dot(&side),
            jac,
            eq: true,
            label: label(None),
        });
        // The soles start where the nominal stance at the start base puts them: mode 0 is the
        // scene's initial state, not a stance of the solver's choosing.
        for (c, pose) in self.start_soles.iter().enumerate() {
            let (Some((p, face)), Some(pose)) = (self.start_phase(c), pose) else {
                continue;
            };
            let inv = self.holder_pose(state, 0, &face).inverse();
            let (at, yaw) = face_coords(&face, &inv, &pose.trans, &pose.rot.column(0).into_owned());
            let now = Vec3::new(state.phase[p][0], state.phase[p][1], state.phase[p][2]);
            for axis in [face.u, face.v] {
                rows.push(Row {
                    value: (now - at).dot(&axis),
                    jac: (0..3).map(|d| (self.vars.phase(p, d), axis[d])).collect(),
                    eq: true,
                    label: label(Some(c)),
                });
            }
            let turn = state.phase[p][3] - yaw;
            rows.push(Row {
                value: turn.sin().atan2(turn.cos()),
                jac: vec![(self.vars.phase(p, 3), 1.0)],
                eq: true,
                label: label(Some(c)),
            });
        }
        for (c, ch) in self.scene.channels.iter().enumerate() {
            let (ChannelKind::Object(o), Some((p, face))) = (ch.kind, self.start_phase(c)) else {
                continue;
            };
            let obj = &self.scene.objects[o];
            let off = v3(obj.xyz) - face.center;
            let want = [off.dot(&face.u), off.dot(&face.v), 0.0];
            for (d, w) in want.iter().enumerate() {
                rows.push(Row {
                    value: state.phase[p][d] - w,
                    jac: vec![(self.vars.phase(p, d), 1.0)],
                    eq: true,
                    label: label(Some(c)),
                });
            }
        }
    }

    /// The phase of channel `c` at knot 0 and the face it is on, when in contact there.
    fn start_phase(&self, c: usize) -> Option<(usize, FaceRef)> {
        let p = self.layout.knot_phase[0][c]?;
        let face = self.layout.knots[0].values[c]
            .env_id()
            .and_then(|e| self.face(e))?;
        Some((p, face))
    }

    /// Rows on phase variables alone: on the face plane and inside the face; with
    /// `first` only those of the phases that start at those knots.
    fn phase_rows(
        &self,
        state: &State,
        first: Option<std::ops::RangeInclusive<usize>>,
        rows: &mut Vec<Row>,
    ) {
        let margin = self.weights.inside_margin;
        for (p, ph) in self.layout.phases.iter().enumerate() {
            if first.as_ref().is_some_and(|r| !r.contains(&ph.knots[0])) {
                continue;
            }
            let Some(env_id) = ph.value.env_id() else {
                continue;
            };
            let Some(face) = self.face(env_id) else {
                continue;
            };
            let knot = ph.knots[0];
            let label = |what: What| Label {
                knot,
                channel: Some(ph.channel),
                env_id: Some(env_id),
                what,
            };
            let x = &state.phase[p];
            match self.scene.channels[ph.channel].kind {
                ChannelKind::Sole | ChannelKind::Ee => {
                    let local = Vec3::new(x[0], x[1], x[2]);
                    let rel = local - face.center;
                    let n = face.normal;
                    rows.push(Row {
                        value: rel.dot(&n),
                        jac: (0..3).map(|d| (self.vars.phase(p, d), n[d])).collect(),
                        eq: true,
                        label: label(What::Reach),
                    });
                    let corners: Vec<(f64, f64)> = match (
                        self.scene.channels[ph.channel].kind,
                        self.contact_frame(ph.channel),
                    ) {
                        (ChannelKind::Sole, Some(f)) => {
                            let [a, b] = f.half_extents;
                            vec![(-a, -b), (-a, b), (a, -b), (a, b)]
                        }
                        _ => vec![(0.0, 0.0)],
                    };
                    let psi = if x.len() > 3 { x[3] } else { 0.0 };
                    let (s, c) = psi.sin_cos();
                    for (ca, cb) in corners {
                        // Corner in face coordinates: P + ca·d(ψ) + cb·e(ψ), d = (c, s), e = (-s, c).
                        let cu = rel.dot(&face.u) + ca * c - cb * s;
                        let cv = rel.dot(&face.v) + ca * s + cb * c;
                        let dcu = -ca * s - cb * c;
                        let dcv = ca * c - cb * s;
                        for (axis, val, dpsi, half) in [
                            (face.u, cu, dcu, face.half[0]),
                            (face.v, cv, dcv, face.half[1]),
                        ] {
                            for sign in [1.0, -1.0] {
                                let mut jac: Vec<(usize, f64)> = (0..3)
                                    .map(|d| (self.vars.phase(p, d), -sign * axis[d]))
                                    .collect();
                                if x.len() > 3 {
                                    jac.push((self.vars.phase(p, 3), -sign * dpsi));
                                }
                                rows.push(Row {
                                    value: half - margin - sign * val,
                                    jac,
                                    eq: false,
                                    label: label(What::Inside),
                                });
                            }
                        }
                    }
                }
                ChannelKind::Object(o) => {
                    let h = self.scene.objects[o].shape.half_extents();
                    let (s, c) = x[2].sin_cos();
                    for (ca, cb) in [(-h[0], -h[1]), (-h[0], h[1]), (h[0], -h[1]), (h[0], h[1])] {
                        let cu = x[0] + ca * c - cb * s;
                        let cv = x[1] + ca * s + cb * c;
                        let dcu = -ca * s - cb * c;
                        let dcv = ca * c - cb * s;
                        for (d, val, dpsi, half) in
                            [(0, cu, dcu, face.half[0]), (1, cv, dcv, face.half[1])]
                        {
                            for sign in [1.0, -1.0] {
                                let jac = vec![
                                    (self.vars.phase(p, d), -sign),
                                    (self.vars.phase(p, 2), -sign * dpsi),
                                ];
                                rows.push(Row {
                                    value: half - sign * val,
                                    jac,
                                    eq: false,
                                    label: label(What::RestInside),
                                });
                            }
                        }
                    }
                }
            }
        }
    }

    /// Applies a step: robot tangents through `integrate`, the rest additively.
    pub fn step(&self, state: &State, delta: &[f64], scale: f64) -> State {
        let phases: Vec<usize> = (0..state.phase.len()).collect();
        self.step_window(state, (0, self.vars.knots - 1), &phases, delta, scale)
    }

    /// [`Problem::step`] on the variables of knots `a..=b` and phases `phases` alone;
    /// `delta` is over the whole problem's variables.
    pub fn step_window(
        &self,
        state: &State,
        (a, b): (usize, usize),
        phases: &[usize],
        delta: &[f64],
        scale: f64,
    ) -> State {
        let mut next = state.clone();
        let nv = self.model.nv;
        let mut v = vec![0.0; nv];
        for k in a..=b {
            for (j, vj) in v.iter_mut().enumerate() {
                *vj = scale * delta[self.vars.robot(k, j)];
            }
            robots::config::integrate(self.model, &state.q[k], &v, &mut next.q[k]);
            for j in 0..self.model.njoints() {
                let i = self.model.idx_q(j);
                next.q[k][i] = next.q[k][i].clamp(self.model.lower[j], self.model.upper[j]);
            }
            for s in 0..self.movables.len() {
                for d in 0..4 {
                    next.obj[k][s][d] += scale * delta[self.vars.object(k, s, d)];
                }
            }
        }
        for &p in phases {
            for (d, xd) in next.phase[p].iter_mut().enumerate() {
                *xd += scale * delta[self.vars.phase(p, d)];
            }
        }
        next
    }

    /// Phases of the layout.
    pub fn phases(&self) -> &[Phase] {
        &self.layout.phases
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use scenes::program::{Limits, evaluate};

    /// Every row's and cost's gradient against central differences of the state update.
    #[test]
    fn row_gradients_match_finite_differences() {
        gradients(Weights::default(), |r| {
            !matches!(r.label.what, What::Collision(..))
        });
    }

    #[test]
    fn balance_row_gradients_match_finite_differences() {
        let w = Weights {
            balance: Some(0.02),
            ..Weights::default()
        };
        gradients(w, |r| r.label.what == What::Balance);
    }

    /// The worst gradient error of the rows `keep` picks, on the PPP2 reference plan's
    /// perturbed warm start.
    fn gradients(weights: Weights, keep: impl Fn(&Row) -> bool) {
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
        let (plan, _) = evaluate(&task.scene, &src, &Limits::default()).expect("runs");
        let model = robots::g1::model();
        let layout = super::super::plan::layout(&plan.modes);
        let p = Problem::new(&task.scene, &model, layout, weights);
        let state = super::super::guess::warm_start(&p, &plan);
        let state = crate::sqp::check::bump(&p, &state, 7, 0.05);
        let (rows, _) = p.linearize(&state);
        assert!(rows.iter().any(&keep), "no row to check");
        // Every variable of a few knots and every phase variable.
        let vars: Vec<usize> = (0..p.vars.stride)
            .chain(6 * p.vars.stride..7 * p.vars.stride)
            .chain(p.vars.phase_offset[0]..p.vars.n)
            .collect();
        let worst = crate::sqp::check::worst_gradient_error(&p, &state, &vars, keep);
        assert!(
            worst.0 < 1e-5,
            "worst gradient error {:e}: {}",
            worst.0,
            worst.1
        );
    }
}
