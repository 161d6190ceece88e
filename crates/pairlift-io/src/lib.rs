//! pairlift-io: every file format pairlift reads or writes.

pub mod akhter;
pub mod data;
pub mod mat5;
