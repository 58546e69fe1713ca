//! The project's Unitree G1 29-DoF model (`robots/g1/`), built into the library.

use crate::load::{LoadError, from_urdf_str};
use crate::model::Model;

/// The URDF text of `robots/g1/g1_29dof.urdf`.
pub const URDF: &str = include_str!("../g1/g1_29dof.urdf");
/// The side file `robots/g1/g1_29dof.toml`.
pub const SIDE: &str = include_str!("../g1/g1_29dof.toml");

/// The 29 joint names in the Unitree SDK order (also LAFAN1-CSV and MJCF order).
pub const SDK_JOINT_ORDER: [&str; 29] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
];

/// The 29 joint names in Isaac Lab's breadth-first order (BeyondMimic npz files and their
/// policies). The bodies follow the same pattern: `pelvis`, then the child link of each joint
/// in this order.
pub const ISAAC_JOINT_ORDER: [&str; 29] = [
    "left_hip_pitch_joint",
    "right_hip_pitch_joint",
    "waist_yaw_joint",
    "left_hip_roll_joint",
    "right_hip_roll_joint",
    "waist_roll_joint",
    "left_hip_yaw_joint",
    "right_hip_yaw_joint",
    "waist_pitch_joint",
    "left_knee_joint",
    "right_knee_joint",
    "left_shoulder_pitch_joint",
    "right_shoulder_pitch_joint",
    "left_ankle_pitch_joint",
    "right_ankle_pitch_joint",
    "left_shoulder_roll_joint",
    "right_shoulder_roll_joint",
    "left_ankle_roll_joint",
    "right_ankle_roll_joint",
    "left_shoulder_yaw_joint",
    "right_shoulder_yaw_joint",
    "left_elbow_joint",
    "right_elbow_joint",
    "left_wrist_roll_joint",
    "right_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "right_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_wrist_yaw_joint",
];

/// Loads the built-in G1 model.
pub fn try_model() -> Result<Model, LoadError> {
    from_urdf_str(
        URDF,
        "robots/g1/g1_29dof.urdf",
        Some((SIDE, "robots/g1/g1_29dof.toml")),
    )
}

/// The built-in G1 model. The files are part of the crate and checked by its tests.
pub fn model() -> Model {
    match try_model() {
        Ok(m) => m,
        Err(e) => panic!("the built-in G1 model does not load: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_isaac_order_is_the_sdk_joints_breadth_first() {
        let m = model();
        let mut sdk: Vec<&str> = SDK_JOINT_ORDER.to_vec();
        let mut isaac: Vec<&str> = ISAAC_JOINT_ORDER.to_vec();
        sdk.sort_unstable();
        isaac.sort_unstable();
        assert_eq!(sdk, isaac, "the same 29 joints");
        // Breadth-first: a joint's depth in the tree never drops along the order.
        let depth = |name: &str| {
            let j = m.joint_id(name).expect("a G1 joint");
            let mut b = j + 1;
            let mut d = 0;
            while b != crate::model::BASE_BODY {
                b = m.body_parent[b];
                d += 1;
            }
            d
        };
        let depths: Vec<usize> = ISAAC_JOINT_ORDER.iter().map(|n| depth(n)).collect();
        assert!(
            depths.windows(2).all(|w| w[0] <= w[1]),
            "depths along the Isaac order: {depths:?}"
        );
        assert_eq!(depths[0], 1);
        assert_eq!(
            *depths.last().unwrap_or(&0),
            10,
            "the wrist yaw joints are 10 deep"
        );
    }
}
