//! pairlift-core: the method of Yin et al., "A Sampling Approach to Generating Closely
//! Interacting 3D Pose-pairs from 2D Annotations" (IEEE TVCG), as pinned by SPEC.md.

pub mod skeleton;
pub mod prior;

pub use skeleton::{NJ, NJ2, NB, Person, PosePair};
