//! Robot models: URDF loading, kinematics (FK, Jacobians, CoM), contact frames and
//! collision primitives. The Unitree G1 model lands with the robot-model issue.
#![warn(missing_docs)]
