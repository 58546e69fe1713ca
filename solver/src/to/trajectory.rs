//! The optimised motion resampled at a fixed rate (DESIGN.md section 9): what the dataset
//! writes, frame by frame.
//!
//! Between knots the motion follows the TO's own discretisation: `q(τ) = q_k ⊕ (v_k τ +
//! ½ a_k τ²)`, `v(τ) = v_k + a_k τ`, forces held from knot `k`, object twists linear.

use robots::spatial::{Se3, Vec3};
use scenes::scene::ChannelKind;

use super::problem::{Anchor, Problem, State};

/// The dataset's frame rate, Hz.
pub const FPS: f64 = 50.0;

/// One frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Time, s.
    pub t: f64,
    /// Root (pelvis) position, world.
    pub root_pos: [f64; 3],
    /// Root orientation, quaternion wxyz.
    pub root_quat_wxyz: [f64; 4],
    /// Joint positions in [`Trajectory::joint_names`] order, rad.
    pub joint_pos: Vec<f64>,
    /// Joint velocities, same order, rad/s.
    pub joint_vel: Vec<f64>,
    /// Root linear velocity, world axes, m/s.
    pub root_lin_vel: [f64; 3],
    /// Root angular velocity, world axes, rad/s.
    pub root_ang_vel: [f64; 3],
    /// Position of every body, world, in [`Trajectory::body_names`] order.
    pub body_pos: Vec<[f64; 3]>,
    /// Orientation of every body, wxyz.
    pub body_quat_wxyz: Vec<[f64; 4]>,
    /// Linear velocity of every body's origin, world axes, m/s.
    pub body_lin_vel: Vec<[f64; 3]>,
    /// Angular velocity of every body, world axes, rad/s.
    pub body_ang_vel: Vec<[f64; 3]>,
    /// In contact: left foot, right foot, left palm, right palm.
    pub contact: [bool; 4],
    /// Total contact force on the robot per contact (same order), world, N.
    pub contact_force: [[f64; 3]; 4],
    /// Centre of every movable object, world, in [`Trajectory::object_names`] order.
    pub object_pos: Vec<[f64; 3]>,
    /// Orientation of every movable object, wxyz.
    pub object_quat_wxyz: Vec<[f64; 4]>,
    /// Index of the plan mode the frame lies in.
    pub mode: usize,
}

/// A resampled trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// Frames per second.
    pub fps: f64,
    /// Joint names, in the order of every frame's joint arrays (Unitree SDK order for the G1).
    pub joint_names: Vec<String>,
    /// Body names, in the order of every frame's body arrays.
    pub body_names: Vec<String>,
    /// Movable object names.
    pub object_names: Vec<String>,
    /// Stage durations, s.
    pub durations: Vec<f64>,
    /// The frames, from t = 0 every 1/fps s to the end.
    pub frames: Vec<Frame>,
}

fn quat(p: &Se3) -> [f64; 4] {
    let q = p.quaternion();
    let c = q.quaternion();
    [c.w, c.i, c.j, c.k]
}

fn yaw_quat(psi: f64) -> [f64; 4] {
    let (s, c) = (psi / 2.0).sin_cos();
    [c, 0.0, 0.0, s]
}

/// Which of the four robot contacts a channel is (left foot, right foot, left palm, right
/// palm), by channel name.
fn slot_of_channel(name: &str) -> Option<usize> {
    scenes::scene::ROBOT_CHANNELS
        .iter()
        .position(|c| *c == name)
}

/// The world velocity of every body (its origin's linear velocity and its angular velocity)
/// for tangent velocity `v`: the sum of the joint Jacobian's columns along the body's support.
fn body_velocities(
    model: &robots::Model,
    data: &robots::Data,
    jac: &robots::jacobian::Jacobians,
    v: &[f64],
) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let nb = model.nbodies();
    // Spatial velocity at the world origin, accumulated from the root outwards: a body's is
    // its parent's plus its own joint's column.
    let col = |k: usize| {
        let c = jac.world.column(k);
        (
            Vec3::new(c[0], c[1], c[2]) * v[k],
            Vec3::new(c[3], c[4], c[5]) * v[k],
        )
    };
    let mut spatial = vec![(Vec3::zeros(), Vec3::zeros()); nb];
    let base = robots::model::BASE_BODY;
    for k in 0..robots::model::BASE_NV {
        let (l, a) = col(k);
        spatial[base].0 += l;
        spatial[base].1 += a;
    }
    for b in 0..nb {
        if b == base {
            continue;
        }
        // Bodies come after their parents (body b is moved by tangent column BASE_NV + b - 1).
        let (l, a) = col(robots::model::BASE_NV + b - 1);
        let (pl, pa) = spatial[model.body_parent[b]];
        spatial[b] = (pl + l, pa + a);
    }
    spatial
        .iter()
        .zip(&data.body_pose)
        .map(|((l, a), pose)| {
            let lin = l + a.cross(&pose.trans);
            ([lin.x, lin.y, lin.z], [a.x, a.y, a.z])
        })
        .unzip()
}

/// Resamples the TO solution `st` of `p` at `fps`.
pub fn resample(p: &Problem, st: &State, fps: f64) -> Trajectory {
    let model = p.kin.model;
    let scene = p.kin.scene;
    // SDK order when the model has those joints (the G1), else the model's own order.
    let sdk: Option<Vec<usize>> = robots::g1::SDK_JOINT_ORDER
        .iter()
        .map(|n| model.joint_id(n))
        .collect();
    let order: Vec<usize> = match sdk {
        Some(o) if o.len() == model.njoints() => o,
        _ => (0..model.njoints()).collect(),
    };
    let times = p.times(st);
    let nk = p.knots();
    let end = times[nk - 1];
    let frames_n = (end * fps + 1e-9).floor() as usize + 1;
    let mut data = robots::Data::new(model);
    let mut jac = robots::jacobian::Jacobians::new(model);
    let mut frames = Vec::with_capacity(frames_n);
    let mut q = vec![0.0; model.nq];
    let mut tan = vec![0.0; model.nv];
    let mut k = 0;
    for i in 0..frames_n {
        let t = (i as f64 / fps).min(end);
        while k + 2 < nk && times[k + 1] <= t {
            k += 1;
        }
        let tau = (t - times[k]).max(0.0);
        let dt = p.dt(st, k).max(1e-9);
        let (v0, a0) = (&st.v[k], &st.a[k]);
        for j in 0..model.nv {
            tan[j] = v0[j] * tau + 0.5 * a0[j] * tau * tau;
        }
        robots::config::integrate(model, &st.kin.q[k], &tan, &mut q);
        let v: Vec<f64> = (0..model.nv).map(|j| v0[j] + a0[j] * tau).collect();
        robots::forward_kinematics(model, &mut data, &q);
        robots::jacobian::compute_joint_jacobians(model, &data, &mut jac);
        let (body_lin_vel, body_ang_vel) = body_velocities(model, &data, &jac, &v);
        let base = data.body_pose[robots::model::BASE_BODY];
        let lin = base.rot * Vec3::new(v[0], v[1], v[2]);
        let ang = base.rot * Vec3::new(v[3], v[4], v[5]);
        let mode = p.kin.layout.knots[k].mode;
        let mut contact = [false; 4];
        let mut contact_force = [[0.0; 3]; 4];
        for (c, ch) in scene.channels.iter().enumerate() {
            if matches!(ch.kind, ChannelKind::Object(_)) {
                continue;
            }
            if let Some(sl) = slot_of_channel(&ch.name) {
                contact[sl] = p.forces[k].iter().any(|f| f.channel == c && f.on.is_none());
            }
        }
        for (fi, fp) in p.forces[k].iter().enumerate() {
            if fp.on.is_some() || matches!(fp.anchor, Anchor::OnObject { .. }) {
                continue;
            }
            let Some(sl) = slot_of_channel(&scene.channels[fp.channel].name) else {
                continue;
            };
            let f = p.face_axes(&st.kin, k, &fp.face)
                * Vec3::new(st.f[k][fi][0], st.f[k][fi][1], st.f[k][fi][2])
                * p.weight();
            for d in 0..3 {
                contact_force[sl][d] += f[d];
            }
        }
        // Objects integrate their twist, linear over the interval (the trapezoid rule of the
        // TO is this integral at τ = dt).
        let tau = tau.min(dt);
        let (object_pos, object_quat_wxyz) = (0..p.kin.movables.len())
            .map(|o| {
                let (a, w0, w1) = (st.kin.obj[k][o], st.w[k][o], st.w[k + 1][o]);
                let x: [f64; 4] = std::array::from_fn(|d| {
                    a[d] + w0[d] * tau + (w1[d] - w0[d]) * tau * tau / (2.0 * dt)
                });
                ([x[0], x[1], x[2]], yaw_quat(x[3]))
            })
            .unzip();
        frames.push(Frame {
            t,
            root_pos: [q[0], q[1], q[2]],
            root_quat_wxyz: [q[3], q[4], q[5], q[6]],
            joint_pos: order.iter().map(|&j| q[model.idx_q(j)]).collect(),
            joint_vel: order.iter().map(|&j| v[model.idx_v(j)]).collect(),
            root_lin_vel: [lin.x, lin.y, lin.z],
            root_ang_vel: [ang.x, ang.y, ang.z],
            body_pos: data
                .body_pose
                .iter()
                .map(|b| [b.trans.x, b.trans.y, b.trans.z])
                .collect(),
            body_quat_wxyz: data.body_pose.iter().map(quat).collect(),
            body_lin_vel,
            body_ang_vel,
            contact,
            contact_force,
            object_pos,
            object_quat_wxyz,
            mode,
        });
    }
    Trajectory {
        fps,
        joint_names: order
            .iter()
            .map(|&j| model.joint_names[j].clone())
            .collect(),
        body_names: model.body_name.clone(),
        object_names: p
            .kin
            .movables
            .iter()
            .map(|&o| scene.objects[o].name.clone())
            .collect(),
        durations: st.t.clone(),
        frames,
    }
}

/// The largest slip of a robot contact within one of its contact phases, measured on the
/// frames (between the knots, where the TO's rows do not reach).
#[derive(Clone, Debug, PartialEq)]
pub struct Drift {
    /// How far the contact point moved from where its phase began, m (in the frame of what
    /// it touches: the world, or the movable object it holds).
    pub distance: f64,
    /// The channel (`left_sole`, ...).
    pub channel: String,
    /// The plan mode of the frame where it is largest.
    pub mode: usize,
    /// The time of that frame, s.
    pub t: f64,
}

/// The worst [`Drift`] of the frames of `tr`, recomputed from each frame's configuration
/// (forward kinematics of the frame's root and joints) and object poses; `None` when no
/// contact is held over two frames.
pub fn contact_drift(p: &Problem, tr: &Trajectory) -> Option<Drift> {
    let model = p.kin.model;
    let scene = p.kin.scene;
    let joints: Vec<usize> = tr
        .joint_names
        .iter()
        .map(|n| model.joint_id(n))
        .collect::<Option<_>>()?;
    // Robot contact channels: (channel, frame slot, model contact frame).
    let contacts: Vec<(usize, usize, &robots::model::ContactFrame)> = scene
        .channels
        .iter()
        .enumerate()
        .filter_map(|(c, ch)| {
            let slot = slot_of_channel(&ch.name)?;
            Some((c, slot, model.contact_for_channel(&ch.name)?))
        })
        .collect();
    let mut data = robots::Data::new(model);
    let mut q = vec![0.0; model.nq];
    // Per contact: the phase's feature and where the point was at its first frame.
    let mut held: Vec<Option<(u32, Vec3)>> = vec![None; contacts.len()];
    let mut worst: Option<Drift> = None;
    for f in &tr.frames {
        q[..3].copy_from_slice(&f.root_pos);
        q[3..7].copy_from_slice(&f.root_quat_wxyz);
        for (&j, &x) in joints.iter().zip(&f.joint_pos) {
            q[model.idx_q(j)] = x;
        }
        robots::forward_kinematics(model, &mut data, &q);
        for (i, &(c, slot, frame)) in contacts.iter().enumerate() {
            let env = super::problem::mode_value(&p.kin, f.mode, 0, c).env_id();
            let (Some(env), true) = (env, f.contact[slot]) else {
                held[i] = None;
                continue;
            };
            let mut at = frame.world_pose(&data.body_pose[frame.body]).trans;
            // On a movable object, in the object's (upright) frame.
            let holder = scene
                .feature(env)
                .and_then(|feat| p.kin.movables.iter().position(|&o| o == feat.object));
            if let Some(s) = holder {
                let [w, _, _, z] = f.object_quat_wxyz[s];
                let [x, y, h] = f.object_pos[s];
                at = crate::ik::problem::object_pose(&[x, y, h, 2.0 * z.atan2(w)])
                    .act_inv_point(&at);
            }
            match held[i] {
                Some((e, p0)) if e == env => {
                    let d = (at - p0).norm();
                    if worst.as_ref().is_none_or(|w| d > w.distance) {
                        worst = Some(Drift {
                            distance: d,
                            channel: scene.channels[c].name.clone(),
                            mode: f.mode,
                            t: f.t,
                        });
                    }
                }
                _ => held[i] = Some((env, at)),
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_velocities_are_the_derivative_of_the_body_poses() {
        let model = robots::g1::model();
        let mut q = robots::config::neutral(&model);
        let mut v = vec![0.0; model.nv];
        // A fixed, irregular state (no randomness needed: every coordinate moves).
        for (i, x) in v.iter_mut().enumerate() {
            *x = 0.3 * ((i as f64) * 1.7).sin();
        }
        for j in 0..model.njoints() {
            q[7 + j] = 0.2 * ((j as f64) * 0.9).cos();
        }
        let (qw, qx, qy, qz) = (0.9f64, 0.1, -0.2, 0.3);
        let n = (qw * qw + qx * qx + qy * qy + qz * qz).sqrt();
        q[3..7].copy_from_slice(&[qw / n, qx / n, qy / n, qz / n]);
        let mut data = robots::Data::new(&model);
        let mut jac = robots::jacobian::Jacobians::new(&model);
        robots::forward_kinematics(&model, &mut data, &q);
        robots::jacobian::compute_joint_jacobians(&model, &data, &mut jac);
        let (lin, ang) = body_velocities(&model, &data, &jac, &v);
        let eps = 1e-6;
        let pose = |s: f64| {
            let dv: Vec<f64> = v.iter().map(|x| s * eps * x).collect();
            let mut qs = vec![0.0; model.nq];
            robots::config::integrate(&model, &q, &dv, &mut qs);
            let mut d = robots::Data::new(&model);
            robots::forward_kinematics(&model, &mut d, &qs);
            d.body_pose
        };
        let (p, m) = (pose(1.0), pose(-1.0));
        for b in 0..model.nbodies() {
            let fd = (p[b].trans - m[b].trans) / (2.0 * eps);
            let l = Vec3::new(lin[b][0], lin[b][1], lin[b][2]);
            assert!(
                (fd - l).norm() < 1e-6,
                "body {b} ({}): linear {fd:?} vs {l:?}",
                model.body_name[b]
            );
            // The skew part of R₊ R₋ᵀ = exp(2ε [ω]×) is sin(2ε|ω|) ω/|ω| (acos of the trace
            // would lose half the digits at this angle).
            let r = p[b].rot * m[b].rot.transpose();
            let w = Vec3::new(
                r[(2, 1)] - r[(1, 2)],
                r[(0, 2)] - r[(2, 0)],
                r[(1, 0)] - r[(0, 1)],
            ) / (4.0 * eps);
            let a = Vec3::new(ang[b][0], ang[b][1], ang[b][2]);
            assert!(
                (w - a).norm() < 1e-6,
                "body {b} ({}): angular {w:?} vs {a:?}",
                model.body_name[b]
            );
        }
    }
}
