//! The Parquet dataset in the LeRobot v3 layout and its exports (DESIGN.md section 9).
#![warn(missing_docs)]

pub mod nodes;
