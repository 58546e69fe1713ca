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
    /// 6 × nv derivative of the momentum `A_G(q) v` along the configuration at fixed `v`
    /// (filled by [`centroidal_momentum_derivative`]).
    pub dh_dq: Matrix6xX<f64>,
    /// Spatial velocity (at the world origin) of each body.
    velocity: Vec<(Vec3, Vec3)>,
    /// Spatial momentum (about the world origin) of each subtree.
    subtree_momentum: Vec<(Vec3, Vec3)>,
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
            dh_dq: Matrix6xX::zeros(model.nv),
            velocity: vec![(Vec3::zeros(), Vec3::zeros()); nb],
            subtree_momentum: vec![(Vec3::zeros(), Vec3::zeros()); nb],
        }
    }
}

/// Momentum `[linear; angular about the world origin]` of a composite body moving with
/// spatial velocity (`v` at the world origin, `w`).
#[inline]
fn momentum(m: f64, h: &Vec3, i: &Mat3, v: &Vec3, w: &Vec3) -> (Vec3, Vec3) {
    (v * m + w.cross(h), h.cross(v) + i * w)
}

/// Body `b`'s mass, first moment and rotational inertia about the world origin (world axes).
#[inline]
fn world_inertia(model: &Model, data: &Data, b: usize) -> (f64, Vec3, Mat3) {
    let inr = &model.body_inertia[b];
    let pose = &data.body_pose[b];
    let c = pose.act_point(&inr.com);
    // Rotate, then shift by the parallel-axis term.
    let i = pose.rot * inr.rot * pose.rot.transpose() - skew(&c) * skew(&c) * inr.mass;
    (inr.mass, c * inr.mass, i)
}

/// Fills `ws.map` from the poses in `data` (call [`crate::forward_kinematics`] first).
pub fn centroidal_map(model: &Model, data: &Data, ws: &mut Centroidal) {
    for b in 0..model.nbodies() {
        (ws.mass[b], ws.moment[b], ws.inertia[b]) = world_inertia(model, data, b);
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
    for k in 0..model.nv {
        let (b, v, w) = motion_column(model, data, k);
        put_column(ws, g, k, b, v, w);
    }
}

/// Tangent direction `k`'s world spatial motion (linear part at the world origin, angular) and
/// the body it moves (with its subtree): the base's six move everything.
#[inline]
fn motion_column(model: &Model, data: &Data, k: usize) -> (usize, Vec3, Vec3) {
    if k < BASE_NV {
        let base = &data.body_pose[BASE_BODY];
        let r = base.rot.column(k % 3).into_owned();
        return if k < 3 {
            (BASE_BODY, r, Vec3::zeros())
        } else {
            (BASE_BODY, base.trans.cross(&r), r)
        };
    }
    let j = k - BASE_NV;
    let b = j + 1;
    let a = data.joint_axis_world[j];
    match model.joint_kind[j] {
        JointKind::Revolute => (b, data.body_pose[b].trans.cross(&a), a),
        JointKind::Prismatic => (b, a, Vec3::zeros()),
    }
}

/// Spatial motion cross product `(v, ω) × (v', ω')`.
#[inline]
fn cross_motion(v: &Vec3, w: &Vec3, v2: &Vec3, w2: &Vec3) -> (Vec3, Vec3) {
    (w.cross(v2) + v.cross(w2), w.cross(w2))
}

/// Fills `ws.dh_dq` with `∂(A_G(q) v)/∂q` at fixed `v`, along the tangent (Pinocchio's
/// `dh_dq` of `computeCentroidalDynamicsDerivatives`). Call [`centroidal_map`] at the same
/// configuration first.
///
/// Moving tangent direction `j` with world motion `S_j` moves its subtree rigidly: a body's
/// inertia changes by `S_j ×* I − I S_j ×` and its velocity by `S_j × (v_b − v_λ)` (`v_λ` the
/// velocity of the joint's parent body, zero for the base), so the world-origin momentum
/// changes by `S_j ×* H_sub − I_sub (S_j × v_λ)` over the subtree, and the momentum about
/// the CoM picks up the CoM's own motion.
pub fn centroidal_momentum_derivative(model: &Model, data: &Data, ws: &mut Centroidal, v: &[f64]) {
    assert_eq!(v.len(), model.nv, "v has the wrong length");
    let mut base = (Vec3::zeros(), Vec3::zeros());
    for (k, vk) in v.iter().enumerate().take(BASE_NV) {
        let (_, l, a) = motion_column(model, data, k);
        base = (base.0 + l * *vk, base.1 + a * *vk);
    }
    ws.velocity[BASE_BODY] = base;
    for b in 1..model.nbodies() {
        let (_, l, a) = motion_column(model, data, BASE_NV + b - 1);
        let (pl, pa) = ws.velocity[model.body_parent[b]];
        let x = v[BASE_NV + b - 1];
        ws.velocity[b] = (pl + l * x, pa + a * x);
    }
    for b in 0..model.nbodies() {
        let (m, h, i) = world_inertia(model, data, b);
        let (vl, va) = ws.velocity[b];
        ws.subtree_momentum[b] = momentum(m, &h, &i, &vl, &va);
    }
    for b in (1..model.nbodies()).rev() {
        let p = model.body_parent[b];
        let (l, a) = ws.subtree_momentum[b];
        ws.subtree_momentum[p].0 += l;
        ws.subtree_momentum[p].1 += a;
    }
    let total = ws.mass[BASE_BODY].max(f64::MIN_POSITIVE);
    let (g, lin) = (ws.com, ws.subtree_momentum[BASE_BODY].0);
    for k in 0..model.nv {
        let (b, sl, sa) = motion_column(model, data, k);
        let (hl, ha) = ws.subtree_momentum[b];
        // S ×* H: (ω × l, ω × k + v × l).
        let (mut dl, mut dk) = (sa.cross(&hl), sa.cross(&ha) + sl.cross(&hl));
        if b != BASE_BODY {
            let (pl, pa) = ws.velocity[model.body_parent[b]];
            let (ml, ma) = cross_motion(&sl, &sa, &pl, &pa);
            let (il, ik) = momentum(ws.mass[b], &ws.moment[b], &ws.inertia[b], &ml, &ma);
            dl -= il;
            dk -= ik;
        }
        let dg = ws.map.fixed_view::<3, 1>(0, k).into_owned() / total;
        ws.dh_dq.fixed_view_mut::<3, 1>(0, k).copy_from(&dl);
        ws.dh_dq
            .fixed_view_mut::<3, 1>(3, k)
            .copy_from(&(dk - dg.cross(&lin) - g.cross(&dl)));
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
