//! The Parquet dataset in the LeRobot v3 layout and its exports (DESIGN.md section 9);
//! arrives with the generator issue.
#![warn(missing_docs)]
