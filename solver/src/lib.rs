//! Kinematic feasibility and kinodynamic trajectory optimisation of contact plans
//! (DESIGN.md sections 5 and 6): the kinematic check in [`ik`], the TO in [`to`], both solved
//! by the SQP of [`sqp`] over clarabel QPs ([`qp`]).

#![warn(missing_docs)]

/// The solver crate's version (recorded with every episode).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

pub mod collision;
pub mod com_shift;
pub mod ik;
pub mod nlp;
pub mod qp;
pub mod sqp;
pub mod to;
