//! Centre of mass and its Jacobian.

use nalgebra::Matrix3xX;

use crate::kinematics::Data;
use crate::model::{BASE_BODY, BASE_NV, JointKind, Model};
use crate::spatial::Vec3;

/// The CoM workspace: subtree sums and the results.
#[derive(Clone, Debug)]
pub struct CenterOfMass {
    /// World position of the centre of mass.
    pub com: Vec3,
    /// 3 × nv Jacobian of the CoM (filled by [`com_jacobian`]).
    pub jacobian: Matrix3xX<f64>,
    /// Mass of the subtree rooted at each body.
    subtree_mass: Vec<f64>,
    /// Mass-weighted world CoM (first moment) of each subtree.
    subtree_moment: Vec<Vec3>,
}

impl CenterOfMass {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Self {
        CenterOfMass {
            com: Vec3::zeros(),
            jacobian: Matrix3xX::zeros(model.nv),
            subtree_mass: vec![0.0; model.nbodies()],
            subtree_moment: vec![Vec3::zeros(); model.nbodies()],
        }
    }
}

/// Computes the world CoM from the poses in `data`; returns it and keeps the subtree sums.
/// A model without mass has its CoM at the base origin.
pub fn center_of_mass(model: &Model, data: &Data, ws: &mut CenterOfMass) -> Vec3 {
    for b in 0..model.nbodies() {
        let i = &model.body_inertia[b];
        ws.subtree_mass[b] = i.mass;
        ws.subtree_moment[b] = data.body_pose[b].act_point(&i.com) * i.mass;
    }
    // Bodies come parent-first, so one reverse sweep accumulates every subtree.
    for b in (1..model.nbodies()).rev() {
        let p = model.body_parent[b];
        ws.subtree_mass[p] += ws.subtree_mass[b];
        let m = ws.subtree_moment[b];
        ws.subtree_moment[p] += m;
    }
    let total = ws.subtree_mass[BASE_BODY];
    ws.com = if total > 0.0 {
        ws.subtree_moment[BASE_BODY] / total
    } else {
        data.body_pose[BASE_BODY].trans
    };
    ws.com
}

/// Computes the CoM and its 3 × nv Jacobian into `ws.jacobian`.
pub fn com_jacobian(model: &Model, data: &Data, ws: &mut CenterOfMass) {
    let com = center_of_mass(model, data, ws);
    // Without mass the CoM is pinned to the base; keep the joint columns finite (zero).
    let total = ws.subtree_mass[BASE_BODY].max(f64::MIN_POSITIVE);
    let base = &data.body_pose[BASE_BODY];
    let arm = com - base.trans;
    for k in 0..3 {
        let r = base.rot.column(k).into_owned();
        ws.jacobian.fixed_view_mut::<3, 1>(0, k).copy_from(&r);
        ws.jacobian
            .fixed_view_mut::<3, 1>(0, 3 + k)
            .copy_from(&r.cross(&arm));
    }
    for j in 0..model.njoints() {
        let b = j + 1;
        let a = data.joint_axis_world[j];
        let col = match model.joint_kind[j] {
            // Moving joint j moves its subtree's CoM about the joint's axis.
            JointKind::Revolute => {
                a.cross(&(ws.subtree_moment[b] - data.body_pose[b].trans * ws.subtree_mass[b]))
                    / total
            }
            JointKind::Prismatic => a * (ws.subtree_mass[b] / total),
        };
        ws.jacobian
            .fixed_view_mut::<3, 1>(0, BASE_NV + j)
            .copy_from(&col);
    }
}
