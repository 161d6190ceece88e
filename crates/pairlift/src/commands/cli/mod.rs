//! What the commands share: argument checks, output files, memory estimates, joint mappings.

pub mod args;
pub mod mapping;
pub mod memory;
pub mod output;
pub mod pair_check;
