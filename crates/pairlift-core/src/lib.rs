//! pairlift-core: the method of Yin et al., "A Sampling Approach to Generating Closely
//! Interacting 3D Pose-pairs from 2D Annotations" (IEEE TVCG), as pinned by SPEC.md.

pub mod align;
pub mod completion;
pub mod demo;
pub mod frame;
pub mod interaction;
pub mod knowledge;
pub mod lift;
pub mod likelihood;
pub mod math;
pub mod pose;
pub mod posterior;
pub mod prior;
pub mod reflection;
pub mod retrieval;
pub mod sampler;
pub mod skeleton;
pub mod synth;
pub mod view;

#[cfg(test)]
pub(crate) mod testutil;

pub use skeleton::{NB, NJ, NJ2, Person, PosePair};
