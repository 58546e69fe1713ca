//! The G1 model against the published figures (SUMMARY of the official files).
// The limits are the published figures (0.5236 is not meant as π/6).
#![allow(clippy::approx_constant)]

use parry3d_f64::math::{Pose, Rotation, Vector};
use parry3d_f64::shape::{Ball, Capsule, Cuboid, Shape as ParryShape};
use robots::spatial::{Se3, Vec3};
use robots::{Data, Model, Shape, forward_kinematics, g1};

fn fk(model: &Model, q: &[f64]) -> Data {
    let mut d = Data::new(model);
    forward_kinematics(model, &mut d, q);
    d
}

fn frame(model: &Model, name: &str) -> usize {
    model
        .frame_id(name)
        .unwrap_or_else(|| panic!("no frame {name}"))
}

#[test]
fn joints_come_in_the_sdk_order_with_the_published_limits() {
    let m = g1::model();
    assert_eq!(m.joint_names, g1::SDK_JOINT_ORDER);
    assert_eq!((m.nq, m.nv, m.nbodies(), m.frames.len()), (36, 35, 30, 39));
    let limit = |n: &str| {
        let j = m.joint_id(n).unwrap();
        (
            m.lower[j],
            m.upper[j],
            m.effort_limit[j],
            m.velocity_limit[j],
        )
    };
    assert_eq!(limit("left_knee_joint"), (-0.087267, 2.8798, 139.0, 20.0));
    assert_eq!(
        limit("right_hip_roll_joint"),
        (-2.9671, 0.5236, 139.0, 20.0)
    );
    assert_eq!(
        limit("left_ankle_pitch_joint"),
        (-0.87267, 0.5236, 35.0, 30.0)
    );
    assert_eq!(
        limit("right_shoulder_roll_joint"),
        (-2.2515, 1.5882, 25.0, 37.0)
    );
    assert_eq!(
        limit("left_wrist_yaw_joint"),
        (-1.614429558, 1.614429558, 5.0, 22.0)
    );
}

#[test]
fn total_mass_is_the_published_33_34_kg() {
    let m = g1::model();
    assert!((m.total_mass - 33.341).abs() < 5e-4, "{}", m.total_mass);
    let torso = &m.body_inertia[m.frames[frame(&m, "torso_link")].body];
    // The torso body carries head and logo: 6.78 + 1.036 + 0.001.
    assert!((torso.mass - 7.817).abs() < 1e-3, "{}", torso.mass);
}

#[test]
fn zero_pose_stands_at_the_published_pelvis_height() {
    let m = g1::model();
    let q = robots::config::standing(&m, &vec![0.0; 29]);
    assert!(
        (q[2] - 0.7919).abs() < 5e-5,
        "zero-pose pelvis height {}",
        q[2]
    );
    let d = fk(&m, &q);
    // Both soles flat on the ground: every corner of both rectangles at z = 0.
    for c in &m.contacts[..2] {
        for p in c.corners(&d.body_pose[c.body]) {
            assert!(p.z.abs() < 1e-5, "{} corner at z {}", c.name, p.z);
        }
    }
    // Published zero-pose positions in the pelvis frame: ankle roll and wrist yaw.
    let rel = |n: &str| d.frame(frame(&m, n)).trans - Vec3::new(0.0, 0.0, q[2]);
    assert!((rel("left_ankle_roll_link") - Vec3::new(0.0, 0.1185, -0.7569)).norm() < 1e-4);
    assert!((rel("right_wrist_yaw_link") - Vec3::new(0.1998, -0.1487, 0.0952)).norm() < 1e-4);
    assert!((rel("left_rubber_hand") - Vec3::new(0.2413, 0.1517, 0.0952)).norm() < 1e-4);
}

#[test]
fn nominal_posture_bends_the_knees_and_keeps_the_soles_flat() {
    let m = g1::model();
    let q = robots::config::nominal(&m);
    assert!(
        (q[2] - 0.757).abs() < 1e-3,
        "nominal pelvis height {}",
        q[2]
    );
    assert!(m.nominal[m.joint_id("left_knee_joint").unwrap()] > 0.5);
    let d = fk(&m, &q);
    for c in &m.contacts[..2] {
        let n = d.body_pose[c.body].rot * c.placement.rot.column(2);
        assert!(n.z < -0.9999, "{} normal {n:?} is not facing down", c.name);
    }
}

#[test]
fn contact_frames_serve_the_four_plan_channels() {
    let m = g1::model();
    let channels: Vec<&str> = m.contacts.iter().map(|c| c.channel.as_str()).collect();
    assert_eq!(channels, ["left_sole", "right_sole", "left_ee", "right_ee"]);
    let d = fk(&m, &robots::config::neutral(&m));
    let world_normal = |ch: &str| {
        let c = m.contact_for_channel(ch).unwrap();
        d.body_pose[c.body].rot * c.placement.rot.column(2)
    };
    // At zero wrist angles the palms face each other (box-hold posture).
    assert!((world_normal("left_ee") - Vec3::new(0.0, -1.0, 0.0)).norm() < 1e-3);
    assert!((world_normal("right_ee") - Vec3::new(0.0, 1.0, 0.0)).norm() < 1e-3);
    let palm = m.contact_for_channel("left_ee").unwrap();
    assert_eq!(m.frames[palm.frame].name, "left_wrist_yaw_link");
    assert_eq!(palm.placement.trans, Vec3::new(0.105, -0.025, 0.0));
}

fn parry_pose(p: &Se3) -> Pose {
    let r = parry3d_f64::glamx::DMat3::from_cols_array(&[
        p.rot[(0, 0)],
        p.rot[(1, 0)],
        p.rot[(2, 0)],
        p.rot[(0, 1)],
        p.rot[(1, 1)],
        p.rot[(2, 1)],
        p.rot[(0, 2)],
        p.rot[(1, 2)],
        p.rot[(2, 2)],
    ]);
    Pose::from_parts(
        Vector::new(p.trans.x, p.trans.y, p.trans.z),
        Rotation::from_mat3(&r),
    )
}

fn parry_shape(s: &Shape) -> Box<dyn ParryShape> {
    match *s {
        Shape::Sphere { radius } => Box::new(Ball::new(radius)),
        Shape::Capsule {
            half_length,
            radius,
        } => Box::new(Capsule::new_z(half_length, radius)),
        Shape::Cuboid { half_extents: h } => Box::new(Cuboid::new(Vector::new(h.x, h.y, h.z))),
        Shape::Cylinder { .. } => panic!("the G1 has no cylinders"),
    }
}

/// Smallest distance over the checked self-collision pairs, with the pair's names.
fn closest_pair(m: &Model, q: &[f64]) -> (f64, String) {
    pairs_within(m, q, f64::INFINITY)
        .into_iter()
        .next()
        .unwrap_or((f64::INFINITY, String::new()))
}

/// The checked pairs closer than `limit`, nearest first.
fn pairs_within(m: &Model, q: &[f64], limit: f64) -> Vec<(f64, String)> {
    let d = fk(m, q);
    let mut out = Vec::new();
    for &(i, j) in &m.collision_pairs {
        let (a, b) = (&m.colliders[i], &m.colliders[j]);
        let pa = parry_pose(&d.body_pose[a.body].compose(&a.placement));
        let pb = parry_pose(&d.body_pose[b.body].compose(&b.placement));
        let dist = parry3d_f64::query::distance(
            &pa,
            parry_shape(&a.shape).as_ref(),
            &pb,
            parry_shape(&b.shape).as_ref(),
        )
        .expect("supported shapes")
        .distance;
        if dist < limit {
            out.push((dist, format!("{} – {}", a.name, b.name)));
        }
    }
    out.sort_by(|x, y| x.0.total_cmp(&y.0));
    out
}

#[test]
fn standing_postures_are_free_of_self_collision() {
    let m = g1::model();
    for (what, q) in [
        ("zero", robots::config::standing(&m, &vec![0.0; 29])),
        ("nominal", robots::config::nominal(&m)),
    ] {
        let close = pairs_within(&m, &q, 0.005);
        assert!(
            close.is_empty(),
            "{what} posture: pairs closer than 5 mm: {close:?}"
        );
    }
}

#[test]
fn collision_filter_skips_adjacent_links_and_keeps_limb_pairs() {
    let m = g1::model();
    let named = |a: &str, b: &str| {
        m.collision_pairs.iter().any(|&(i, j)| {
            let (x, y) = (&m.colliders[i].name, &m.colliders[j].name);
            (x == a && y == b) || (x == b && y == a)
        })
    };
    // Adjacent, directly or through links without geometry.
    assert!(!named("pelvis", "left_hip"));
    assert!(!named("left_shin", "left_foot"));
    assert!(!named("pelvis", "torso"));
    assert!(!named("left_forearm", "left_wrist_pitch"));
    // Limbs against each other and against the body are checked.
    assert!(named("left_foot", "right_foot"));
    assert!(named("left_palm", "right_palm"));
    assert!(named("left_palm", "torso"));
    assert!(named("left_forearm", "left_thigh"));
    assert!(named("head", "right_palm"));
}

/// A folded arm driven into the torso must register: the filter does not hide real contacts.
#[test]
fn arm_folded_into_the_torso_collides() {
    let m = g1::model();
    let mut q = robots::config::nominal(&m);
    let set = |q: &mut Vec<f64>, n: &str, x: f64| q[7 + m.joint_id(n).unwrap()] = x;
    set(&mut q, "left_shoulder_roll_joint", -1.5);
    set(&mut q, "left_shoulder_pitch_joint", 0.0);
    set(&mut q, "left_elbow_joint", 1.4);
    let (dist, pair) = closest_pair(&m, &q);
    assert!(
        dist <= 0.0,
        "expected a self-collision, closest {pair} at {dist}"
    );
}
