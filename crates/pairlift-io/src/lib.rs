//! pairlift-io: every file format pairlift reads or writes.

pub mod akhter;
pub mod asfamc;
pub mod bvh;
pub mod bvh_write;
pub mod data;
pub mod index;
pub mod json;
pub mod keypoints;
pub mod mat5;
pub mod npy;
pub mod run;
pub mod salsa;
