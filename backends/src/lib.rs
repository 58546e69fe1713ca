//! Proposal backends (DESIGN.md section 10): hosted APIs, local servers, replay files,
//! plugins and the builtin planner; arrives with the backends issue.
#![warn(missing_docs)]
