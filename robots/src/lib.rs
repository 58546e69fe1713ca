//! Robot models and their kinematics, Pinocchio style: an immutable [`Model`] loaded from a URDF
//! plus a side file, and per-algorithm workspaces ([`Data`], [`Jacobians`], [`CenterOfMass`],
//! [`Centroidal`]) allocated once and reused, so no call in the hot path allocates.
//!
//! ```
//! let model = robots::g1::model();
//! let mut data = robots::Data::new(&model);
//! let q = robots::config::nominal(&model);
//! robots::forward_kinematics(&model, &mut data, &q);
//! let pelvis = model.frame_id("pelvis").unwrap();
//! assert!((data.frame(pelvis).trans.z - 0.757).abs() < 2e-3);
//! ```
#![warn(missing_docs)]

pub mod centroidal;
pub mod com;
pub mod config;
pub mod g1;
pub mod jacobian;
pub mod kinematics;
pub mod load;
pub mod model;
pub mod spatial;

pub use centroidal::{Centroidal, centroidal_map, centroidal_momentum_derivative};
pub use com::{CenterOfMass, center_of_mass, com_jacobian};
pub use jacobian::{
    Jacobians, ReferenceFrame, compute_joint_jacobians, frame_jacobian, point_jacobian,
    pose_jacobian,
};
pub use kinematics::{Data, forward_kinematics};
pub use load::{LoadError, from_path, from_urdf_str};
pub use model::{Model, Shape};
