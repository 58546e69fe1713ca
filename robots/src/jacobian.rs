//! Jacobians: the world-frame joint Jacobian of the whole tree and frame/point Jacobians
//! extracted from it.
//!
//! Convention (Pinocchio's): a 6-row Jacobian is `[linear; angular]`. Columns follow the tangent
//! `v` of [`crate::model`], so the base columns map the base twist in the base frame.

use nalgebra::{Matrix3xX, Matrix6xX};

use crate::kinematics::Data;
use crate::model::{BASE_BODY, BASE_NV, JointKind, Model};
use crate::spatial::{Se3, Vec3};

/// In which frame a frame Jacobian expresses the velocity.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceFrame {
    /// Spatial velocity at the world origin, world axes.
    World,
    /// Velocity of the frame's origin, world axes (what IK on positions wants).
    LocalWorldAligned,
    /// Velocity of the frame's origin, the frame's own axes.
    Local,
}

/// The joint-Jacobian workspace: column `k` is the world spatial motion (at the world origin)
/// produced by unit tangent velocity `k`.
#[derive(Clone, Debug)]
pub struct Jacobians {
    /// 6 × nv world joint Jacobian.
    pub world: Matrix6xX<f64>,
}

impl Jacobians {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Self {
        Jacobians {
            world: Matrix6xX::zeros(model.nv),
        }
    }
}

/// Fills `jac.world` from the poses in `data` (call [`crate::forward_kinematics`] first).
pub fn compute_joint_jacobians(model: &Model, data: &Data, jac: &mut Jacobians) {
    let base = &data.body_pose[BASE_BODY];
    let p = base.trans;
    for k in 0..3 {
        let r = base.rot.column(k).into_owned();
        let mut lin = jac.world.fixed_view_mut::<6, 1>(0, k);
        lin.fixed_rows_mut::<3>(0).copy_from(&r);
        lin.fixed_rows_mut::<3>(3).fill(0.0);
        let mut ang = jac.world.fixed_view_mut::<6, 1>(0, 3 + k);
        ang.fixed_rows_mut::<3>(0).copy_from(&p.cross(&r));
        ang.fixed_rows_mut::<3>(3).copy_from(&r);
    }
    for j in 0..model.njoints() {
        let a = data.joint_axis_world[j];
        let mut col = jac.world.fixed_view_mut::<6, 1>(0, BASE_NV + j);
        match model.joint_kind[j] {
            JointKind::Revolute => {
                let pj = data.body_pose[j + 1].trans;
                col.fixed_rows_mut::<3>(0).copy_from(&pj.cross(&a));
                col.fixed_rows_mut::<3>(3).copy_from(&a);
            }
            JointKind::Prismatic => {
                col.fixed_rows_mut::<3>(0).copy_from(&a);
                col.fixed_rows_mut::<3>(3).fill(0.0);
            }
        }
    }
}

/// Visits the tangent columns that move `body`: the base's six and one per supporting joint.
#[inline]
fn for_each_support(model: &Model, mut body: usize, mut f: impl FnMut(usize)) {
    while body != BASE_BODY {
        f(BASE_NV + body - 1);
        body = model.body_parent[body];
    }
    for k in 0..BASE_NV {
        f(k);
    }
}

/// 6 × nv Jacobian of a frame placed at `pose` (world) on `body`, in reference frame `rf`.
/// Columns of joints that do not move the body are zero.
pub fn pose_jacobian(
    model: &Model,
    jac: &Jacobians,
    body: usize,
    pose: &Se3,
    rf: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) {
    assert_eq!(
        out.ncols(),
        model.nv,
        "the output Jacobian needs nv = {} columns",
        model.nv
    );
    out.as_mut_slice().fill(0.0);
    let x = pose.trans;
    let rt = pose.rot.transpose();
    // Column-major 6 × nv storage: column k is the contiguous slice [6k, 6k + 6).
    let src = jac.world.as_slice();
    let dst = out.as_mut_slice();
    for_each_support(model, body, |k| {
        let c = &src[6 * k..6 * k + 6];
        let (lin, ang) = (Vec3::new(c[0], c[1], c[2]), Vec3::new(c[3], c[4], c[5]));
        let (lin, ang) = match rf {
            ReferenceFrame::World => (lin, ang),
            ReferenceFrame::LocalWorldAligned => (lin + ang.cross(&x), ang),
            ReferenceFrame::Local => (rt * (lin + ang.cross(&x)), rt * ang),
        };
        dst[6 * k..6 * k + 6].copy_from_slice(&[lin.x, lin.y, lin.z, ang.x, ang.y, ang.z]);
    });
}

/// 6 × nv Jacobian of model frame `frame` (a URDF link) in reference frame `rf`.
pub fn frame_jacobian(
    model: &Model,
    data: &Data,
    jac: &Jacobians,
    frame: usize,
    rf: ReferenceFrame,
    out: &mut Matrix6xX<f64>,
) {
    pose_jacobian(
        model,
        jac,
        model.frames[frame].body,
        &data.frame_pose[frame],
        rf,
        out,
    );
}

/// 3 × nv Jacobian of the world velocity of a point rigidly attached to `body`, given by its
/// world position (collision witness points, palm corners, sole corners).
pub fn point_jacobian(
    model: &Model,
    jac: &Jacobians,
    body: usize,
    point: &Vec3,
    out: &mut Matrix3xX<f64>,
) {
    assert_eq!(
        out.ncols(),
        model.nv,
        "the output Jacobian needs nv = {} columns",
        model.nv
    );
    out.as_mut_slice().fill(0.0);
    let src = jac.world.as_slice();
    let dst = out.as_mut_slice();
    for_each_support(model, body, |k| {
        let c = &src[6 * k..6 * k + 6];
        let v = Vec3::new(c[0], c[1], c[2]) + Vec3::new(c[3], c[4], c[5]).cross(point);
        dst[3 * k..3 * k + 3].copy_from_slice(&[v.x, v.y, v.z]);
    });
}
