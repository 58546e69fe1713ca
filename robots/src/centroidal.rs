//! The centroidal momentum matrix `A_G(q)`: `h_G = A_G v`, with `h_G = [linear; angular]`
//! momentum about the centre of mass, world axes (Pinocchio's `computeCentroidalMap`).

use nalgebra::Matrix6xX;

use crate::kinematics::Data;
use crate::model::{BASE_BODY, BASE_NV, JointKind, Model};
use crate::spatial::{Mat3, Vec3, skew};

/// The centroidal workspace: composite inertias of every subtree at the world origin and the map.
#[derive(Clone, Debug)]
pub struct Centroidal {
    /// 6 × nv centroidal momentum matrix.
    pub map: Matrix6xX<f64>,
    /// World position of the centre of mass.
    pub com: Vec3,
    /// Subtree mass.
    mass: Vec<f64>,
    /// Subtree first moment (Σ m c, world).
    moment: Vec<Vec3>,
    /// Subtree rotational inertia about the world origin, world axes.
    inertia: Vec<Mat3>,
}

impl Centroidal {
    /// A workspace sized for `model`.
    pub fn new(model: &Model) -> Self {
        let nb = model.nbodies();
        Centroidal {
            map: Matrix6xX::zeros(model.nv),
            com: Vec3::zeros(),
            mass: vec![0.0; nb],
            moment: vec![Vec3::zeros(); nb],
            inertia: vec![Mat3::zeros(); nb],
        }
    }
}

/// Momentum `[linear; angular about the world origin]` of a composite body moving with
/// spatial velocity (`v` at the world origin, `w`).
#[inline]
fn momentum(m: f64, h: &Vec3, i: &Mat3, v: &Vec3, w: &Vec3) -> (Vec3, Vec3) {
    (v * m + w.cross(h), h.cross(v) + i * w)
}

/// Fills `ws.map` from the poses in `data` (call [`crate::forward_kinematics`] first).
pub fn centroidal_map(model: &Model, data: &Data, ws: &mut Centroidal) {
    for b in 0..model.nbodies() {
        let inr = &model.body_inertia[b];
        let pose = &data.body_pose[b];
        let c = pose.act_point(&inr.com);
        ws.mass[b] = inr.mass;
        ws.moment[b] = c * inr.mass;
        // Rotational inertia about the world origin: rotate, then shift by the parallel-axis term.
        ws.inertia[b] = pose.rot * inr.rot * pose.rot.transpose() - skew(&c) * skew(&c) * inr.mass;
    }
    for b in (1..model.nbodies()).rev() {
        let p = model.body_parent[b];
        ws.mass[p] += ws.mass[b];
        let (h, i) = (ws.moment[b], ws.inertia[b]);
        ws.moment[p] += h;
        ws.inertia[p] += i;
    }
    // A massless model has no momentum; pin its CoM to the base so the map stays finite (zero).
    let total = ws.mass[BASE_BODY];
    let g = if total > 0.0 {
        ws.moment[BASE_BODY] / total
    } else {
        data.body_pose[BASE_BODY].trans
    };
    ws.com = g;
    let base = data.body_pose[BASE_BODY];
    for k in 0..3 {
        let r = base.rot.column(k).into_owned();
        put_column(ws, g, k, BASE_BODY, r, Vec3::zeros());
        put_column(ws, g, 3 + k, BASE_BODY, base.trans.cross(&r), r);
    }
    for j in 0..model.njoints() {
        let b = j + 1;
        let a = data.joint_axis_world[j];
        let (v, w) = match model.joint_kind[j] {
            JointKind::Revolute => (data.body_pose[b].trans.cross(&a), a),
            JointKind::Prismatic => (a, Vec3::zeros()),
        };
        put_column(ws, g, BASE_NV + j, b, v, w);
    }
}

/// Column `k` of the map: the momentum about `g` of the subtree at body `b` moving with spatial
/// velocity (`v` at the world origin, `w`).
#[inline]
fn put_column(ws: &mut Centroidal, g: Vec3, k: usize, b: usize, v: Vec3, w: Vec3) {
    let (l, k_o) = momentum(ws.mass[b], &ws.moment[b], &ws.inertia[b], &v, &w);
    ws.map.fixed_view_mut::<3, 1>(0, k).copy_from(&l);
    ws.map
        .fixed_view_mut::<3, 1>(3, k)
        .copy_from(&(k_o - g.cross(&l)));
}
