//! Rigid transforms and rotation helpers shared by the model and the algorithms.

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// 3-vector of f64.
pub type Vec3 = Vector3<f64>;
/// 3×3 matrix of f64.
pub type Mat3 = Matrix3<f64>;
/// 6×6 matrix of f64 (a Jacobian between base twists, `[linear; angular]`).
pub type Mat6 = nalgebra::Matrix6<f64>;

/// A rigid transform: `x_parent = rot * x_child + trans` (Pinocchio's SE3, rotation as a matrix
/// because composing matrices is cheaper than composing quaternions in the FK loop).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Se3 {
    /// Rotation, child axes expressed in the parent frame.
    pub rot: Mat3,
    /// Origin of the child frame in the parent frame.
    pub trans: Vec3,
}

impl Se3 {
    /// The identity transform.
    pub const IDENTITY: Se3 = Se3 {
        rot: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        trans: Vector3::new(0.0, 0.0, 0.0),
    };

    /// A transform from rotation and translation.
    pub fn new(rot: Mat3, trans: Vec3) -> Self {
        Se3 { rot, trans }
    }

    /// URDF `<origin xyz rpy>`: `rot = Rz(yaw) * Ry(pitch) * Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Self {
        Se3 {
            rot: rpy_to_matrix(rpy),
            trans: Vec3::from(xyz),
        }
    }

    /// `self * other`.
    #[inline]
    pub fn compose(&self, other: &Se3) -> Se3 {
        Se3 {
            rot: self.rot * other.rot,
            trans: self.rot * other.trans + self.trans,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Se3 {
        let rt = self.rot.transpose();
        Se3 {
            rot: rt,
            trans: -(rt * self.trans),
        }
    }

    /// Maps a point of the child frame into the parent frame.
    #[inline]
    pub fn act_point(&self, p: &Vec3) -> Vec3 {
        self.rot * p + self.trans
    }

    /// Maps a point of the parent frame into the child frame, `rotᵀ (p − trans)`, without
    /// forming the inverse (Pinocchio's `actInv`).
    #[inline]
    pub fn act_inv_point(&self, p: &Vec3) -> Vec3 {
        self.rot.tr_mul(&(p - self.trans))
    }

    /// The rotation as a unit quaternion.
    pub fn quaternion(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_matrix_eps(&self.rot, 1e-15, 100, UnitQuaternion::identity())
    }
}

/// URDF roll-pitch-yaw to a rotation matrix (`Rz(y) * Ry(p) * Rx(r)`).
pub fn rpy_to_matrix([r, p, y]: [f64; 3]) -> Mat3 {
    let (sr, cr) = r.sin_cos();
    let (sp, cp) = p.sin_cos();
    let (sy, cy) = y.sin_cos();
    Mat3::new(
        cy * cp,
        cy * sp * sr - sy * cr,
        cy * sp * cr + sy * sr,
        sy * cp,
        sy * sp * sr + cy * cr,
        sy * sp * cr - cy * sr,
        -sp,
        cp * sr,
        cp * cr,
    )
}

/// Rotation matrix of a unit quaternion given as (w, x, y, z). The caller normalises.
#[inline]
pub fn quat_wxyz_to_matrix(w: f64, x: f64, y: f64, z: f64) -> Mat3 {
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, xz, yz) = (x * y, x * z, y * z);
    let (wx, wy, wz) = (w * x, w * y, w * z);
    Mat3::new(
        1.0 - 2.0 * (yy + zz),
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        1.0 - 2.0 * (xx + zz),
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        1.0 - 2.0 * (xx + yy),
    )
}

/// Rotation of `angle` about the unit `axis` (Rodrigues).
pub fn axis_angle(axis: &Vec3, angle: f64) -> Mat3 {
    let (s, c) = angle.sin_cos();
    let k = skew(axis);
    Mat3::identity() + k * s + k * k * (1.0 - c)
}

/// The cross-product matrix: `skew(a) * b == a × b`.
#[inline]
pub fn skew(a: &Vec3) -> Mat3 {
    Mat3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// A unit quaternion (w, x, y, z) as nalgebra's type.
pub fn unit_quaternion_wxyz(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// Sine and cosine with one shared range reduction (fdlibm's kernels, error ≤ 1 ulp for
/// |x| < 1e5; larger arguments fall back to the standard library). Joint angles go through
/// here: two libm calls per joint were a third of the FK time.
// The constants are fdlibm's as published; their extra digits are harmless.
#[allow(clippy::excessive_precision)]
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() >= 1.0e5 {
        return x.sin_cos();
    }
    // π/2 split into a 33-bit head and its tail (Cody–Waite), exact products for |k| < 2^20.
    const PIO2_HI: f64 = 1.570_796_326_734_125_614_17;
    const PIO2_LO: f64 = 6.077_100_506_506_192_249_32e-11;
    let k = (x * std::f64::consts::FRAC_2_PI).round();
    let r = (x - k * PIO2_HI) - k * PIO2_LO;
    let z = r * r;
    let s = r + r
        * z
        * (-1.666_666_666_666_663_243_48e-1
            + z * (8.333_333_333_322_489_461_24e-3
                + z * (-1.984_126_982_985_794_931_34e-4
                    + z * (2.755_731_370_707_006_767_89e-6
                        + z * (-2.505_076_025_340_686_341_95e-8
                            + z * 1.589_690_995_211_550_102_21e-10)))));
    let p = z
        * z
        * (4.166_666_666_666_660_190_37e-2
            + z * (-1.388_888_888_887_410_957_49e-3
                + z * (2.480_158_728_947_672_941_78e-5
                    + z * (-2.755_731_435_139_066_330_35e-7
                        + z * (2.087_572_321_298_174_827_90e-9
                            + z * -1.135_964_755_778_819_482_65e-11)))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + p);
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn act_inv_point_undoes_act_point_as_the_inverse_does() {
        let m = Se3::from_xyz_rpy([0.3, -1.2, 0.8], [0.4, -0.7, 2.1]);
        let p = Vec3::new(0.05, 0.9, -0.4);
        let back = m.act_inv_point(&m.act_point(&p));
        assert!((back - p).norm() < 1e-15, "{back}");
        let via_inverse = m.inverse().act_point(&p);
        assert!((m.act_inv_point(&p) - via_inverse).norm() < 1e-15);
        // Not the forward map.
        assert!((m.act_inv_point(&p) - m.act_point(&p)).norm() > 0.1);
    }

    #[test]
    fn sin_cos_agrees_with_the_standard_library() {
        let mut worst: f64 = 0.0;
        for i in -200_000..=200_000 {
            let x = i as f64 * 1.37e-4;
            let ((a, b), (c, d)) = (sin_cos(x), x.sin_cos());
            worst = worst.max((a - c).abs()).max((b - d).abs());
        }
        assert!(worst <= 2.3e-16, "worst difference {worst:e}");
        assert_eq!(sin_cos(1e6), 1e6f64.sin_cos());
        assert!(sin_cos(f64::NAN).0.is_nan());
    }

    #[test]
    fn rpy_matches_the_product_of_elementary_rotations() {
        let rpy = [0.3, -0.7, 1.9];
        let r = axis_angle(&Vec3::z(), rpy[2])
            * axis_angle(&Vec3::y(), rpy[1])
            * axis_angle(&Vec3::x(), rpy[0]);
        assert!((rpy_to_matrix(rpy) - r).abs().max() < 1e-15);
    }

    #[test]
    fn quaternion_matrix_agrees_with_nalgebra() {
        let q = unit_quaternion_wxyz([0.4, -0.2, 0.7, 0.1]);
        let c = q.quaternion();
        let m = quat_wxyz_to_matrix(c.w, c.i, c.j, c.k);
        assert!((m - *q.to_rotation_matrix().matrix()).abs().max() < 1e-15);
    }

    #[test]
    fn compose_then_inverse_is_identity() {
        let a = Se3::from_xyz_rpy([0.1, -0.2, 0.3], [0.5, 0.1, -1.2]);
        let b = Se3::from_xyz_rpy([-0.4, 0.0, 0.9], [-0.3, 1.1, 0.2]);
        let i = a.compose(&b).compose(&b.inverse()).compose(&a.inverse());
        assert!((i.rot - Mat3::identity()).abs().max() < 1e-15);
        assert!(i.trans.norm() < 1e-15);
    }
}
