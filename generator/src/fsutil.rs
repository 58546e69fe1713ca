//! Files that are never seen half-written (the dataset crate's writer, shared).

pub use datasets::io::write_atomic;
