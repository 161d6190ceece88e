//! What the `pairlift` binary shares with its benchmarks: the default model and the salsa
//! reference data (the knowledge base `pairlift prepare salsa` builds, and a seed pair).

pub mod model;
pub mod reference;
