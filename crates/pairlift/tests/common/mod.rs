//! Shared loaders for the tests that read the real data in place.
#![allow(dead_code)]

use pairlift_core::PosePair;
use pairlift_io::bvh::{JointMapping, load_pair};

/// The 14 salsa takes present in the data (take 08 is missing).
pub const TAKES: [&str; 14] = [
    "01", "02", "03", "04", "05", "06", "07", "09", "10", "11", "12", "13", "14", "15",
];

/// Every salsa take as pose-pairs (lead = A, follow = B), or `None` with a skip message.
pub fn salsa() -> Option<Vec<(String, Vec<PosePair>)>> {
    let dir = pairlift_io::data::test_data("cmu-salsa")?;
    let m = JointMapping::cmu_salsa();
    Some(
        TAKES
            .iter()
            .map(|t| {
                let a = dir.join(format!("60/60_{t}_scaled.bvh"));
                let b = dir.join(format!("61/61_{t}_scaled.bvh"));
                (
                    t.to_string(),
                    load_pair(&a, &b, &m).expect("salsa take loads"),
                )
            })
            .collect(),
    )
}
