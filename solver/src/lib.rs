//! Kinematic feasibility and kinodynamic trajectory optimisation of contact plans
//! (DESIGN.md sections 5 and 6); arrives with the kinematic-check and TO issues.
#![warn(missing_docs)]
