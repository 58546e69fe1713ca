//! Forward kinematics: world poses of every body and frame.

use crate::model::{BASE_NQ, JointKind, Model};
use crate::spatial::{Mat3, Se3, Vec3, axis_angle, quat_wxyz_to_matrix, sin_cos};

/// The FK workspace: world poses of bodies and frames and the world joint axes, written by
/// [`forward_kinematics`] and read by the Jacobian, CoM and centroidal algorithms.
#[derive(Clone, Debug)]
pub struct Data {
    /// World pose of each body frame.
    pub body_pose: Vec<Se3>,
    /// World pose of each frame (URDF link).
    pub frame_pose: Vec<Se3>,
    /// World direction of each joint axis.
    pub joint_axis_world: Vec<Vec3>,
}

impl Data {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Self {
        Data {
            body_pose: vec![Se3::IDENTITY; model.nbodies()],
            frame_pose: vec![Se3::IDENTITY; model.frames.len()],
            joint_axis_world: vec![Vec3::zeros(); model.njoints()],
        }
    }

    /// World pose of frame `f` (after [`forward_kinematics`]).
    pub fn frame(&self, f: usize) -> &Se3 {
        &self.frame_pose[f]
    }
}

/// `rot * R_axis(angle)` for a unit coordinate axis `k`, by mixing two columns (12 multiplies
/// instead of a 27-multiply matrix product).
#[inline]
fn rotate_columns(rot: &mut Mat3, k: usize, s: f64, c: f64) {
    let (i, j) = match k {
        0 => (1, 2),
        1 => (2, 0),
        _ => (0, 1),
    };
    let (ci, cj) = (rot.column(i).into_owned(), rot.column(j).into_owned());
    rot.set_column(i, &(ci * c + cj * s));
    rot.set_column(j, &(cj * c - ci * s));
}

/// Computes the world pose of every body and frame for configuration `q` (length `model.nq`).
/// The base quaternion is normalised here, so a slightly denormalised one is harmless.
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) {
    assert_eq!(
        q.len(),
        model.nq,
        "q has {} entries, the model needs nq = {}",
        q.len(),
        model.nq
    );
    let n = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
    data.body_pose[0] = Se3::new(
        quat_wxyz_to_matrix(q[3] / n, q[4] / n, q[5] / n, q[6] / n),
        Vec3::new(q[0], q[1], q[2]),
    );
    for j in 0..model.njoints() {
        let body = j + 1;
        let parent = data.body_pose[model.body_parent[body]];
        let place = &model.joint_placement[j];
        let axis = &model.joint_axis[j];
        let x = q[BASE_NQ + j];
        let trans = parent.rot * place.trans + parent.trans;
        let mut rot = if model.joint_placement_pure_translation[j] {
            parent.rot
        } else {
            parent.rot * place.rot
        };
        let pose = match (model.joint_kind[j], model.joint_axis_unit[j]) {
            (JointKind::Revolute, Some(k)) => {
                let (s, c) = sin_cos(x);
                rotate_columns(&mut rot, k, s, c);
                data.joint_axis_world[j] = rot.column(k).into_owned();
                Se3::new(rot, trans)
            }
            (JointKind::Revolute, None) => {
                let rot = rot * axis_angle(axis, x);
                data.joint_axis_world[j] = rot * axis;
                Se3::new(rot, trans)
            }
            (JointKind::Prismatic, _) => {
                let a = rot * axis;
                data.joint_axis_world[j] = a;
                Se3::new(rot, trans + a * x)
            }
        };
        data.body_pose[body] = pose;
    }
    for (f, frame) in model.frames.iter().enumerate() {
        // Most links are their body's frame: copy instead of composing with the identity.
        data.frame_pose[f] = if frame.placement == Se3::IDENTITY {
            data.body_pose[frame.body]
        } else {
            data.body_pose[frame.body].compose(&frame.placement)
        };
    }
}
