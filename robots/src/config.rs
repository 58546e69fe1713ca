//! Configurations: neutral and nominal ones, random samples, and the Lie-group operations of
//! the floating base (`q ⊕ v` and `q1 ⊖ q0`).

use crate::kinematics::{Data, forward_kinematics};
use crate::model::{BASE_NQ, BASE_NV, ContactFrame, Model};
use crate::spatial::{Mat3, Mat6, Vec3, quat_wxyz_to_matrix, skew};
use nalgebra::{Quaternion, Rotation3, UnitQuaternion};

/// Base at the origin, identity orientation, every joint at zero clamped into its limits.
pub fn neutral(model: &Model) -> Vec<f64> {
    let mut q = vec![0.0; model.nq];
    q[3] = 1.0;
    for j in 0..model.njoints() {
        q[BASE_NQ + j] = 0.0f64.clamp(model.lower[j], model.upper[j]);
    }
    q
}

/// The lowest world z of the corners of the contact rectangles that `which` selects, for
/// configuration `q`; `None` when it selects none.
pub fn lowest_contact_z(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    which: impl Fn(&ContactFrame) -> bool,
) -> Option<f64> {
    forward_kinematics(model, data, q);
    let mut low: Option<f64> = None;
    for c in model.contacts.iter().filter(|c| which(c)) {
        for p in c.corners(&data.body_pose[c.body]) {
            low = Some(low.map_or(p.z, |l: f64| l.min(p.z)));
        }
    }
    low
}

/// Standing configuration with the given joint positions: identity base orientation, base height
/// chosen so that the lowest sole corner touches z = 0 (base at 0 when there are no soles).
pub fn standing(model: &Model, joints: &[f64]) -> Vec<f64> {
    let mut q = neutral(model);
    q[BASE_NQ..].copy_from_slice(joints);
    let mut data = Data::new(model);
    if let Some(z) = lowest_contact_z(model, &mut data, &q, |c| c.channel.ends_with("_sole")) {
        q[2] = -z;
    }
    q
}

/// Puts the base of `q` at `(x, y)` (height kept) with a level orientation of heading `yaw`.
pub fn place_base(q: &mut [f64], x: f64, y: f64, yaw: f64) {
    q[0] = x;
    q[1] = y;
    q[3] = (yaw / 2.0).cos();
    q[4] = 0.0;
    q[5] = 0.0;
    q[6] = (yaw / 2.0).sin();
}

/// The nominal standing posture (side file `[nominal]`), soles on z = 0.
pub fn nominal(model: &Model) -> Vec<f64> {
    standing(model, &model.nominal)
}

/// A random configuration: base position in the box `[-1, 1]^2 × [0, 1.5]`, a uniformly random
/// orientation, joints uniform within their limits (`[-π, π]` when unlimited). `uniform` returns
/// samples in `[0, 1)`.
pub fn random(model: &Model, uniform: &mut impl FnMut() -> f64, q: &mut [f64]) {
    q[0] = 2.0 * uniform() - 1.0;
    q[1] = 2.0 * uniform() - 1.0;
    q[2] = 1.5 * uniform();
    // Shoemake's uniform quaternion.
    let (u1, u2, u3) = (uniform(), uniform(), uniform());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    q[3] = a * (tau * u2).sin();
    q[4] = a * (tau * u2).cos();
    q[5] = b * (tau * u3).sin();
    q[6] = b * (tau * u3).cos();
    for j in 0..model.njoints() {
        let (lo, hi) = (
            model.lower[j].max(-std::f64::consts::PI),
            model.upper[j].min(std::f64::consts::PI),
        );
        q[BASE_NQ + j] = lo + (hi - lo) * uniform();
    }
}

/// SO(3) exponential and its left Jacobian `V(w)`, so that `exp([v, w]) = (exp(w), V(w) v)`.
fn exp_so3_and_v(w: &Vec3) -> (Mat3, Mat3) {
    let t2 = w.norm_squared();
    let t = t2.sqrt();
    let k = skew(w);
    let (a, b, c) = if t < 1e-4 {
        // Taylor series keep full precision near zero.
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        (t.sin() / t, (1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let r = Mat3::identity() + k * a + k * k * b;
    let v = Mat3::identity() + k * b + k * k * c;
    (r, v)
}

/// `q ⊕ v`: the configuration reached by following tangent `v` for unit time (base twist in the
/// base frame, Pinocchio's `integrate`). Writes `out` (length nq).
pub fn integrate(model: &Model, q: &[f64], v: &[f64], out: &mut [f64]) {
    assert_eq!(
        (q.len(), v.len(), out.len()),
        (model.nq, model.nv, model.nq),
        "integrate: wrong lengths"
    );
    let n = (q[3] * q[3] + q[4] * q[4] + q[5] * q[5] + q[6] * q[6]).sqrt();
    let r0 = quat_wxyz_to_matrix(q[3] / n, q[4] / n, q[5] / n, q[6] / n);
    let (dr, vmat) = exp_so3_and_v(&Vec3::new(v[3], v[4], v[5]));
    let p = Vec3::new(q[0], q[1], q[2]) + r0 * (vmat * Vec3::new(v[0], v[1], v[2]));
    let q0 = UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[4], q[5], q[6]));
    let q1 = q0 * UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(dr));
    let c = q1.quaternion();
    // Keep the hemisphere of the input so that small steps give small changes in q.
    let s = if c.w * q[3] + c.i * q[4] + c.j * q[5] + c.k * q[6] < 0.0 {
        -1.0
    } else {
        1.0
    };
    out[..7].copy_from_slice(&[p.x, p.y, p.z, s * c.w, s * c.i, s * c.j, s * c.k]);
    for j in 0..model.njoints() {
        out[BASE_NQ + j] = q[BASE_NQ + j] + v[BASE_NV + j];
    }
}

/// Rotation vector of a unit quaternion (w, xyz), the shortest arc. Uses atan2, not acos, so
/// that micro-radian rotations keep full precision.
fn quat_log(w: f64, xyz: Vec3) -> Vec3 {
    let (w, xyz) = if w < 0.0 { (-w, -xyz) } else { (w, xyz) };
    let s = xyz.norm();
    if s < 1e-8 {
        // 2 atan2(s, w) / s → 2/w (1 - s²/(3w²)) as s → 0.
        return xyz * (2.0 / w) * (1.0 - s * s / (3.0 * w * w));
    }
    xyz * (2.0 * s.atan2(w) / s)
}

/// The base's relative transform `T0⁻¹ T1` of two configurations: the relative rotation as a
/// unit quaternion (w, x, y, z), its rotation vector (the shortest arc) and the translation.
fn relative_base(q0: &[f64], q1: &[f64]) -> (Quaternion<f64>, Vec3, Vec3) {
    let uq = |q: &[f64]| UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[4], q[5], q[6]));
    let (a, b) = (uq(q0), uq(q1));
    let rel = (a.inverse() * b).into_inner();
    let w = quat_log(rel.w, Vec3::new(rel.i, rel.j, rel.k));
    let dp = a.inverse_transform_vector(
        &(Vec3::new(q1[0], q1[1], q1[2]) - Vec3::new(q0[0], q0[1], q0[2])),
    );
    (rel, w, dp)
}

/// `q1 ⊖ q0`: the tangent `v` with `q0 ⊕ v = q1` (Pinocchio's `difference`). Writes `out` (nv).
pub fn difference(model: &Model, q0: &[f64], q1: &[f64], out: &mut [f64]) {
    assert_eq!(
        (q0.len(), q1.len(), out.len()),
        (model.nq, model.nq, model.nv),
        "difference: wrong lengths"
    );
    let (_, w, dp) = relative_base(q0, q1);
    let (_, vmat) = exp_so3_and_v(&w);
    // V(w) is invertible for |w| < 2π, which the shortest-arc log guarantees.
    let lin = vmat.try_inverse().unwrap_or_else(Mat3::identity) * dp;
    out[..6].copy_from_slice(&[lin.x, lin.y, lin.z, w.x, w.y, w.z]);
    for j in 0..model.njoints() {
        out[BASE_NV + j] = q1[BASE_NQ + j] - q0[BASE_NQ + j];
    }
}

/// Below this rotation angle (rad) the Lie-group Jacobians use their Taylor series: the closed
/// forms cancel digits near zero (β′/θ subtracts two terms of size 2/θ⁴ to leave about 1/360,
/// losing a factor 2/(θ⁴/360) of ε: 4e-11 relative at 0.25). The series below, cut after
/// their θ⁸ to θ¹² terms, are off by less than 1e-15 relative up to 0.25.
const SERIES_ANGLE: f64 = 0.25;

/// Coefficients of SO(3)'s log Jacobian at angle `t`: `(d, β, β′/θ)` with
/// `Jlog3(w) = d I + ½[w]× + β w wᵀ`, `d = (θ/2) cot(θ/2)` and `β = (1 − d)/θ²`.
fn log_coefficients(t: f64) -> (f64, f64, f64) {
    let t2 = t * t;
    if t < SERIES_ANGLE {
        // The Taylor series of (θ/2) cot(θ/2), of (1 − d)/θ² and of its derivative over θ.
        let (t4, t6) = (t2 * t2, t2 * t2 * t2);
        let t8 = t4 * t4;
        (
            1.0 - t2 / 12.0
                - t4 / 720.0
                - t6 / 30240.0
                - t8 / 1_209_600.0
                - t8 * t2 / 47_900_160.0
                - 691.0 * t8 * t4 / 1_307_674_368_000.0,
            1.0 / 12.0
                + t2 / 720.0
                + t4 / 30240.0
                + t6 / 1_209_600.0
                + t8 / 47_900_160.0
                + 691.0 * t8 * t2 / 1_307_674_368_000.0,
            1.0 / 360.0
                + t2 / 7560.0
                + t4 / 201_600.0
                + t6 / 5_987_520.0
                + 691.0 * t8 / 130_767_436_800.0,
        )
    } else {
        let (s, c) = t.sin_cos();
        let d = 0.5 * t * s / (1.0 - c);
        let beta = (1.0 - d) / t2;
        let beta_dot_over_t = -2.0 / (t2 * t2) + (1.0 + s / t) / (2.0 * t2 * (1.0 - c));
        (d, beta, beta_dot_over_t)
    }
}

/// SO(3)'s log right Jacobian at rotation vector `w`, the inverse of [`jexp3`] (Pinocchio's
/// `Jlog3`).
fn jlog3(w: &Vec3) -> Mat3 {
    let (d, beta, _) = log_coefficients(w.norm());
    Mat3::identity() * d + skew(w) * 0.5 + w * w.transpose() * beta
}

/// SO(3)'s exp right Jacobian `I − (1 − cos θ)/θ² [w]× + (θ − sin θ)/θ³ [w]×²`.
fn jexp3(w: &Vec3) -> Mat3 {
    let t = w.norm();
    let t2 = t * t;
    let (a, b) = if t < SERIES_ANGLE {
        let (t4, t6) = (t2 * t2, t2 * t2 * t2);
        (
            0.5 - t2 / 24.0 + t4 / 720.0 - t6 / 40320.0 + t4 * t4 / 3_628_800.0
                - t4 * t6 / 479_001_600.0,
            1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0 - t6 / 362_880.0 + t4 * t4 / 39_916_800.0
                - t4 * t6 / 6_227_020_800.0,
        )
    } else {
        let (s, c) = t.sin_cos();
        ((1.0 - c) / t2, (t - s) / (t2 * t))
    };
    let k = skew(w);
    Mat3::identity() - k * a + k * k * b
}

/// The translation-rotation coupling of SE(3)'s log Jacobian at rotation vector `w` and
/// translation `p` (Pinocchio's `Jlog6`: its upper right block is this times `Jlog3(w)`).
fn log6_coupling(w: &Vec3, p: &Vec3) -> Mat3 {
    let (_, beta, bdt) = log_coefficients(w.norm());
    let wp = w.dot(p);
    w * w.transpose() * (bdt * wp) - p * w.transpose() * (w.norm_squared() * bdt + 2.0 * beta)
        + w * p.transpose() * beta
        + Mat3::identity() * (wp * beta)
        + skew(p) * 0.5
}

/// A 6 × 6 block matrix `[[a, b], [0, d]]`.
fn upper_blocks(a: &Mat3, b: &Mat3, d: &Mat3) -> Mat6 {
    let mut m = Mat6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(a);
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(b);
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(d);
    m
}

/// The adjoint of the inverse of the transform (`r`, `p`): `[[rᵀ, −rᵀ[p]×], [0, rᵀ]]`, which maps
/// a twist in the transform's parent frame into its child frame.
fn adjoint_inverse(r: &Mat3, p: &Vec3) -> Mat6 {
    let rt = r.transpose();
    upper_blocks(&rt, &(-rt * skew(p)), &rt)
}

/// The base blocks of the Jacobians of `q1 ⊖ q0` ([`difference`]) along right perturbations
/// `q0 ⊕ ε` and `q1 ⊕ ε` (Pinocchio's `dDifference`, ARG0 and ARG1). The joints' blocks are
/// −I and I, and the base rows do not depend on the joints.
pub fn difference_base_jacobians(q0: &[f64], q1: &[f64]) -> (Mat6, Mat6) {
    let (rel, w, p) = relative_base(q0, q1);
    let a = jlog3(&w);
    let d1 = upper_blocks(&a, &(log6_coupling(&w, &p) * a), &a);
    // q0 ⊕ ε moves T0⁻¹T1 to exp(−ε) T0⁻¹T1 = T0⁻¹T1 exp(−Ad(T1⁻¹T0) ε).
    let r = quat_wxyz_to_matrix(rel.w, rel.i, rel.j, rel.k);
    let d0 = -(d1 * adjoint_inverse(&r, &p));
    (d0, d1)
}

/// The base blocks of the Jacobians of `q ⊕ v` ([`integrate`]) along a right perturbation
/// `q ⊕ ε` and along `v`, as tangents at the result (Pinocchio's `dIntegrate`, ARG0 and ARG1:
/// `Ad(exp(v)⁻¹)` and SE(3)'s exp right Jacobian). The joints' blocks are identities.
pub fn integrate_base_jacobians(v: &[f64]) -> (Mat6, Mat6) {
    let (lin, w) = (Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5]));
    let (r, vmat) = exp_so3_and_v(&w);
    let dq = adjoint_inverse(&r, &(vmat * lin));
    let a = jexp3(&w);
    let dv = upper_blocks(&a, &(-a * log6_coupling(&w, &(a.transpose() * lin))), &a);
    (dq, dv)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The series and the closed forms meet at the switch angle, so neither side of it is off.
    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        let (below, above) = (SERIES_ANGLE * (1.0 - 1e-12), SERIES_ANGLE);
        let (a, b) = (log_coefficients(below), log_coefficients(above));
        for (x, y) in [(a.0, b.0), (a.1, b.1), (a.2, b.2)] {
            assert!((x - y).abs() < 1e-9 * y.abs(), "{x} vs {y}");
        }
        let w = Vec3::new(0.6, -0.8, 0.0) * SERIES_ANGLE;
        let jump = (jexp3(&(w * (1.0 - 1e-12))) - jexp3(&w)).abs().max();
        assert!(jump < 1e-12, "{jump:e}");
    }

    /// `Jlog3` inverts `Jexp3` at small, moderate and large angles.
    #[test]
    fn the_log_jacobian_inverts_the_exp_jacobian() {
        for t in [0.0, 1e-7, 3e-3, 0.02, 0.7, 2.0, 3.1] {
            let w = Vec3::new(0.2, -0.5, 0.84).normalize() * t;
            let err = (jlog3(&w) * jexp3(&w) - Mat3::identity()).abs().max();
            assert!(err < 1e-12, "angle {t}: {err:e}");
        }
    }
}
