//! pairlift-eval: reading run folders into reports and pictures.

pub mod sheet;
