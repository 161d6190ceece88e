//! pairlift-eval: 3D dissimilarities and coverage (SPEC 8), reports and pictures.

pub mod coverage;
pub mod delaunay3;
pub mod metrics;
pub mod sheet;
