//! Integration tests of the robots crate: the G1 model's published facts, finite-difference
//! checks of every derivative, loader behaviour and errors, and the cross-check against
//! Pinocchio.

mod derivatives;
mod facts;
mod loading;
mod no_alloc;
mod pinocchio;
mod support;
