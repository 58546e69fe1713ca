//! The evolutionary search, prompts, scoring and the sweep driver behind `motiondisco`.
#![warn(missing_docs)]

pub mod prompt;
pub mod robot_fk;
pub mod scoring;
