//! The evolutionary search, prompts, scoring and the sweep driver behind `motiondisco`.
#![warn(missing_docs)]

pub mod driver;
pub mod evaluate;
pub mod fsutil;
pub mod inspect;
pub mod plots;
pub mod prompt;
pub mod robot_fk;
pub mod scoring;
pub mod search;
pub mod sweep;
