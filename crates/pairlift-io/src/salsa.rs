//! The CMU salsa couple (SPEC 9): each take's two BVH files (60 lead, 61 follow) as pose-pairs.

use crate::bvh::{BvhError, JointMapping, load_pair};
use pairlift_core::PosePair;
use std::path::{Path, PathBuf};

/// The takes present in the data (take 08 is missing from it).
pub const TAKES: [&str; 14] = [
    "01", "02", "03", "04", "05", "06", "07", "09", "10", "11", "12", "13", "14", "15",
];

/// One take: its number and its frames as pose-pairs (A = lead 60, B = follow 61).
#[derive(Clone, Debug)]
pub struct Take {
    /// The take's number, e.g. "01" (of 60_01 and 61_01).
    pub name: String,
    /// One pose-pair a mocap frame, metres (SPEC 9).
    pub pairs: Vec<PosePair>,
}

/// The two files of a take inside the `cmu-salsa` folder.
pub fn take_paths(dir: &Path, take: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("60/60_{take}_scaled.bvh")),
        dir.join(format!("61/61_{take}_scaled.bvh")),
    )
}

/// Loads the named takes from the `cmu-salsa` folder.
pub fn load_takes(dir: &Path, takes: &[String]) -> Result<Vec<Take>, BvhError> {
    let m = JointMapping::cmu_salsa();
    takes
        .iter()
        .map(|t| {
            let (a, b) = take_paths(dir, t);
            Ok(Take {
                name: t.clone(),
                pairs: load_pair(&a, &b, &m)?,
            })
        })
        .collect()
}
