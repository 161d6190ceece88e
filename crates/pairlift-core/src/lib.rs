//! pairlift-core: the method of Yin et al., "A Sampling Approach to Generating Closely
//! Interacting 3D Pose-pairs from 2D Annotations" (IEEE TVCG), as pinned by SPEC.md.

pub mod prior;
pub mod skeleton;

pub use skeleton::{NB, NJ, NJ2, Person, PosePair};
