//! pairlift-eval: 3D dissimilarities, coverage and gap closed (SPEC 8), reports and pictures.

pub mod coverage;
pub mod delaunay3;
pub mod gap;
pub mod mds;
pub mod metrics;
pub mod plots;
pub mod sheet;
