//! The Parquet dataset in the LeRobot v3 layout and its exports (DESIGN.md section 9).
#![warn(missing_docs)]

pub mod distinct;
pub mod episodes;
pub mod export;
pub mod frames;
pub mod io;
pub mod lerobot;
pub mod nodes;
pub mod npz;
pub mod stats;
