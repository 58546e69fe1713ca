//! Signed-distance queries between robot primitives and scene boxes (parry3d, f64).
//!
//! Shapes carry no pose; every query takes the poses. A query returns the signed distance
//! (negative = penetration depth), the witness point on each shape and the unit normal
//! pointing from the first shape towards the second, all in world coordinates.

use parry3d_f64::glamx::DMat3;
use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Cylinder, Shape, SharedShape};
use robots::spatial::{Mat3, Se3, Vec3};

/// A shape ready for queries.
#[derive(Clone)]
pub struct Collidable {
    /// The parry shape in its own frame.
    pub shape: SharedShape,
    /// Rotation applied before the placement (parry cylinders run along y, ours along z).
    pub local: Se3,
    /// Radius of a sphere about the placement's origin that holds the shape: pairs farther
    /// apart than it allows are answered without parry.
    pub radius: f64,
}

impl Collidable {
    /// From a robot collider shape.
    pub fn from_robot(shape: &robots::Shape) -> Self {
        match *shape {
            robots::Shape::Sphere { radius } => Collidable {
                shape: SharedShape::new(Ball::new(radius)),
                local: Se3::IDENTITY,
                radius,
            },
            robots::Shape::Capsule {
                half_length,
                radius,
            } => Collidable {
                shape: SharedShape::new(Capsule::new_z(half_length, radius)),
                local: Se3::IDENTITY,
                radius: half_length + radius,
            },
            robots::Shape::Cuboid { half_extents: h } => Collidable {
                shape: SharedShape::new(Cuboid::new(Vector::new(h.x, h.y, h.z))),
                local: Se3::IDENTITY,
                radius: h.norm(),
            },
            robots::Shape::Cylinder {
                half_length,
                radius,
            } => Collidable {
                shape: SharedShape::new(Cylinder::new(half_length, radius)),
                // Rotate parry's y axis onto our z axis.
                local: Se3::new(
                    Mat3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0),
                    Vec3::zeros(),
                ),
                radius: half_length.hypot(radius),
            },
        }
    }

    /// The eight corners of a cuboid placed at `pose`, world; `None` for other shapes.
    pub fn corners(&self, pose: &Se3) -> Option<[Vec3; 8]> {
        let h = self.shape.as_cuboid()?.half_extents;
        let at = pose.compose(&self.local);
        Some(std::array::from_fn(|i| {
            let sign = |bit: usize| if i & bit == 0 { -1.0 } else { 1.0 };
            at.act_point(&Vec3::new(sign(1) * h.x, sign(2) * h.y, sign(4) * h.z))
        }))
    }

    /// An axis-aligned box of the given half extents.
    pub fn cuboid(half: Vec3) -> Self {
        Collidable {
            shape: SharedShape::new(Cuboid::new(Vector::new(half.x, half.y, half.z))),
            local: Se3::IDENTITY,
            radius: half.norm(),
        }
    }
}

/// Result of a proximity query.
#[derive(Clone, Copy, Debug)]
pub struct Proximity {
    /// Signed distance, m (negative: penetration depth).
    pub distance: f64,
    /// Witness point on the first shape, world.
    pub point_a: Vec3,
    /// Witness point on the second shape, world.
    pub point_b: Vec3,
    /// Unit normal from the first shape towards the second, world.
    pub normal: Vec3,
}

fn parry_pose(p: &Se3) -> Pose {
    let r = &p.rot;
    let m = DMat3::from_cols_array(&[
        r[(0, 0)],
        r[(1, 0)],
        r[(2, 0)],
        r[(0, 1)],
        r[(1, 1)],
        r[(2, 1)],
        r[(0, 2)],
        r[(1, 2)],
        r[(2, 2)],
    ]);
    Pose::from_parts(
        Vector::new(p.trans.x, p.trans.y, p.trans.z),
        Rotation::from_mat3(&m),
    )
}

fn v3(v: Vector) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

/// A lower bound on the distance between `a` at `pose_a` and `b` at `pose_b`: from one
/// shape's centre to the other's box (or bounding sphere), less the first's bounding radius.
fn distance_bound(a: &Collidable, pose_a: &Se3, b: &Collidable, pose_b: &Se3) -> f64 {
    // Every point of a shape lies within its radius of its centre, so no two points of the
    // shapes are closer than the centre's distance to the other shape less that radius.
    let a_to_b = distance_bound_point(&pose_a.trans, b, pose_b) - a.radius;
    let b_to_a = distance_bound_point(&pose_b.trans, a, pose_a) - b.radius;
    a_to_b.max(b_to_a)
}

/// A lower bound on the distance from the point `p` to `b` at `pose_b`: exact to a box, to
/// the bounding sphere for the other shapes.
fn distance_bound_point(p: &Vec3, b: &Collidable, pose_b: &Se3) -> f64 {
    let at = pose_b.compose(&b.local);
    match b.shape.as_cuboid() {
        Some(cube) => {
            let h = cube.half_extents;
            let local = at.rot.transpose() * (p - at.trans);
            let out = |x: f64, half: f64| (x.abs() - half).max(0.0);
            Vec3::new(out(local.x, h.x), out(local.y, h.y), out(local.z, h.z)).norm()
        }
        None => (p - at.trans).norm() - b.radius,
    }
}

/// Pairs whose distance bound exceeds `within` by more than this are skipped: the margin
/// keeps rounding in the bound from dropping a pair parry would report.
const BOUND_MARGIN: f64 = 1e-9;

/// Signed distance between `a` at `pose_a` and `b` at `pose_b`, when below `within`.
pub fn proximity(
    a: &Collidable,
    pose_a: &Se3,
    b: &Collidable,
    pose_b: &Se3,
    within: f64,
) -> Option<Proximity> {
    if distance_bound(a, pose_a, b, pose_b) > within + BOUND_MARGIN {
        return None;
    }
    let pa = parry_pose(&pose_a.compose(&a.local));
    contact(&pa, a.shape.as_ref(), b, pose_b, within)
}

/// parry's contact between `shape_a` at `pa` and `b` at `pose_b`, when below `within`.
fn contact(
    pa: &Pose,
    shape_a: &dyn Shape,
    b: &Collidable,
    pose_b: &Se3,
    within: f64,
) -> Option<Proximity> {
    let pb = parry_pose(&pose_b.compose(&b.local));
    let c = parry3d_f64::query::contact(pa, shape_a, &pb, b.shape.as_ref(), within).ok()??;
    Some(Proximity {
        distance: c.dist,
        point_a: v3(c.point1),
        point_b: v3(c.point2),
        normal: v3(c.normal1),
    })
}

/// Signed distance from the point `p` (world) to `b` at `pose_b`, when below `within`.
/// `point_a` is `p`; the normal points from `p` towards `b` (from `b`'s surface out through
/// `p` when `p` is inside), so moving `p` along `-normal` increases the distance.
pub fn point_proximity(p: &Vec3, b: &Collidable, pose_b: &Se3, within: f64) -> Option<Proximity> {
    if distance_bound_point(p, b, pose_b) > within + BOUND_MARGIN {
        return None;
    }
    // A ball of radius zero, on the stack: a corner query per box face in every linearisation.
    let at = parry_pose(&Se3::new(Mat3::identity(), *p));
    contact(&at, &Ball::new(0.0), b, pose_b, within).map(|c| Proximity { point_a: *p, ..c })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separated_and_penetrating_boxes_give_signed_distances() {
        let a = Collidable::cuboid(Vec3::new(0.5, 0.5, 0.5));
        let ball = Collidable::from_robot(&robots::Shape::Sphere { radius: 0.1 });
        let at = |x: f64| Se3::new(Mat3::identity(), Vec3::new(x, 0.0, 0.0));
        let far = proximity(&ball, &at(1.0), &a, &at(0.0), 1.0).expect("within range");
        assert!((far.distance - 0.4).abs() < 1e-12);
        assert!(
            (far.normal - Vec3::new(-1.0, 0.0, 0.0)).norm() < 1e-12,
            "{:?}",
            far.normal
        );
        let deep = proximity(&ball, &at(0.55), &a, &at(0.0), 1.0).expect("touching");
        assert!((deep.distance + 0.05).abs() < 1e-12);
        assert!(proximity(&ball, &at(3.0), &a, &at(0.0), 0.5).is_none());
    }

    #[test]
    fn a_flush_box_has_four_corners_at_zero_distance() {
        // A foot-sized box resting flat on a slab: the witness point alone is one of many
        // equally close points, the corners are all of them.
        let foot = Collidable::cuboid(Vec3::new(0.1, 0.04, 0.01));
        let slab = Collidable::cuboid(Vec3::new(2.0, 2.0, 0.05));
        let on = Se3::new(Mat3::identity(), Vec3::new(0.3, 0.0, 0.01));
        let under = Se3::new(Mat3::identity(), Vec3::new(0.0, 0.0, -0.05));
        let corners = foot.corners(&on).expect("a cuboid");
        let d: Vec<f64> = corners
            .iter()
            .map(|c| point_proximity(c, &slab, &under, 0.1).map_or(f64::NAN, |p| p.distance))
            .collect();
        assert_eq!(d.iter().filter(|x| x.abs() < 1e-12).count(), 4, "{d:?}");
        assert_eq!(
            d.iter().filter(|x| (**x - 0.02).abs() < 1e-12).count(),
            4,
            "{d:?}"
        );
        // A corner pushed 1 cm into the slab: negative distance, normal pointing down into it.
        let inside = point_proximity(&Vec3::new(0.0, 0.0, -0.01), &slab, &under, 0.1).expect("in");
        assert!(
            (inside.distance + 0.01).abs() < 1e-12,
            "{}",
            inside.distance
        );
        assert!(
            (inside.normal - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-12,
            "{:?}",
            inside.normal
        );
        let above = point_proximity(&Vec3::new(0.0, 0.0, 0.03), &slab, &under, 0.1).expect("near");
        assert!((above.normal - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        assert!(
            Collidable::from_robot(&robots::Shape::Sphere { radius: 0.1 })
                .corners(&on)
                .is_none()
        );
    }

    /// The distance bound only skips pairs parry would not report: over seeded random poses
    /// of every shape against every other, the culled query answers exactly as parry does,
    /// and the bound never exceeds a distance parry reports.
    #[test]
    fn the_distance_bound_skips_only_pairs_parry_would_not_report() {
        let shapes = [
            Collidable::from_robot(&robots::Shape::Sphere { radius: 0.05 }),
            Collidable::from_robot(&robots::Shape::Capsule {
                half_length: 0.12,
                radius: 0.04,
            }),
            Collidable::from_robot(&robots::Shape::Cuboid {
                half_extents: Vec3::new(0.1, 0.04, 0.02),
            }),
            Collidable::from_robot(&robots::Shape::Cylinder {
                half_length: 0.08,
                radius: 0.03,
            }),
            // A table top: long and thin, where a bounding sphere alone would skip nothing.
            Collidable::cuboid(Vec3::new(0.6, 0.4, 0.02)),
        ];
        let mut seed = 7u64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let within = 0.08;
        let (mut skipped, mut reported) = (0, 0);
        for _ in 0..400 {
            let mut pose = || {
                let axis = Vec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
                let axis = axis / axis.norm().max(1e-9);
                let rot = robots::spatial::axis_angle(&axis, 6.3 * uniform());
                let at = Vec3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5) * 1.2;
                Se3::new(rot, at)
            };
            let (pose_a, pose_b) = (pose(), pose());
            for a in &shapes {
                for b in &shapes {
                    let pa = parry_pose(&pose_a.compose(&a.local));
                    let exact = contact(&pa, a.shape.as_ref(), b, &pose_b, within);
                    let culled = proximity(a, &pose_a, b, &pose_b, within);
                    assert_eq!(
                        exact.map(|c| (c.distance, c.point_a, c.point_b)),
                        culled.map(|c| (c.distance, c.point_a, c.point_b))
                    );
                    let bound = distance_bound(a, &pose_a, b, &pose_b);
                    if bound > within + BOUND_MARGIN {
                        skipped += 1;
                    }
                    if let Some(c) = exact {
                        reported += 1;
                        assert!(
                            bound <= c.distance.max(0.0) + 1e-12,
                            "{bound} > {}",
                            c.distance
                        );
                    }
                }
            }
            // The same for a point (a box corner) against each shape.
            let p = pose_a.trans;
            let at = parry_pose(&Se3::new(Mat3::identity(), p));
            for b in &shapes {
                let exact = contact(&at, &Ball::new(0.0), b, &pose_b, within);
                assert_eq!(
                    exact.map(|c| c.distance),
                    point_proximity(&p, b, &pose_b, within).map(|c| c.distance)
                );
            }
        }
        // Both branches ran: the test would pass vacuously if the bound skipped nothing or
        // everything.
        assert!(
            skipped > 2000 && reported > 500,
            "skipped {skipped}, reported {reported}"
        );
    }

    #[test]
    fn cylinders_run_along_z() {
        let c = Collidable::from_robot(&robots::Shape::Cylinder {
            half_length: 0.5,
            radius: 0.1,
        });
        let floor = Collidable::cuboid(Vec3::new(2.0, 2.0, 0.1));
        let up = Se3::new(Mat3::identity(), Vec3::new(0.0, 0.0, 0.7));
        let slab = Se3::new(Mat3::identity(), Vec3::new(0.0, 0.0, -0.1));
        let p = proximity(&c, &up, &floor, &slab, 1.0).expect("in range");
        assert!((p.distance - 0.2).abs() < 1e-9, "{}", p.distance);
    }
}
