//! Kinematic feasibility and kinodynamic trajectory optimisation of contact plans
//! (DESIGN.md sections 5 and 6). The kinematic check lives in [`ik`]; the TO arrives with
//! its issue.
#![warn(missing_docs)]

pub mod collision;
pub mod ik;
pub mod qp;
