//! `pairlift complete --pairs`: 3D pose-pairs with missing joints (a depth sensor's), completed
//! from the run's samples nearest in D_I3 over the observed joints (paper Fig. 12).

use anyhow::{Result, bail};
use std::path::Path;

/// What a 3D completion reads and writes.
pub struct PairsJob<'a> {
    /// The run folder whose samples complete the pairs.
    pub run: &'a Path,
    /// pairlift.posepairs3d, version 2 where joints are missing (null).
    pub pairs: &'a Path,
    /// Where the completed pairs go (pairlift.posepairs3d with a "complete" section).
    pub out: &'a Path,
    /// Nearest samples the consensus is taken over.
    pub nearest: usize,
    /// Width of the blending Gaussian, metres.
    pub sigma: f64,
}

/// Completes every pair of `job.pairs` and writes `job.out`.
pub fn run(job: &PairsJob) -> Result<()> {
    bail!(
        "{}: 3D completion is not built yet (pairlift complete --pairs)",
        job.pairs.display()
    )
}
