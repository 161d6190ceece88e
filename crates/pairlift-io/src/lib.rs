//! pairlift-io: every file format pairlift reads or writes.

pub mod bvh;
pub mod data;
pub mod json;
pub mod run;
pub mod salsa;
