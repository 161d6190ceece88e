//! Retrieval over samples (issue 6): the (sample, view) whose projection is nearest in d_I to a
//! 2D pose-pair, among millions of (sample, view) projections, in milliseconds.
//!
//! The database is every sample projected under a fixed set of V views ([`ViewSetSpec`], a
//! Fibonacci lattice over a zone of the view sphere). Each projection is normalised (SPEC 5),
//! rotated in the image plane onto a reference shape (the normalised mean of the database's
//! projections), so that the descriptor is invariant to translation, scale and image rotation as
//! d_I is, then reduced to [`DIM`] principal components. A coarse quantiser (k-means lists) finds
//! a shortlist of candidates nearest in that space, and exact d_I re-ranks them.
//!
//! Why a hand-written coarse quantiser and not a kd-tree crate: at 16 dimensions a kd-tree visits
//! most of its leaves for an exact answer, and the re-ranking by exact d_I makes an approximate
//! shortlist enough; the lists are also plain arrays that serialise as they are.

use crate::frame::LocalFrame;
use crate::interaction::{self, ALL_SEEN, Ic, Seen};
use crate::skeleton::{NJ2, PosePair};
use crate::view::{Camera, View};
use glam::{DVec2, DVec3};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use std::f64::consts::PI;

mod encoder;
mod index;
pub(crate) mod kmeans;
mod refine;
#[cfg(test)]
mod tests;

pub use encoder::Encoder;
pub use index::{BuildSettings, Hit, Index, IndexParts, Scratch, SearchSettings};
pub use refine::{brute_force, brute_force_seen, place, place_seen, refine_view, refine_view_seen};

/// One sample as stored in a run folder: 34 joints, metres, float32.
pub type Sample = crate::skeleton::StoredPair;
/// Dimensions of the descriptor (principal components kept).
pub const DIM: usize = 16;
/// Coordinates of a normalised 2D pose-pair.
const FULL: usize = 2 * NJ2;
/// Projections used to fit the reference shape and the principal components.
const TRAIN: usize = 50_000;
/// Lloyd iterations of the coarse quantiser.
const KMEANS_ITERS: usize = 10;

/// The database's fixed views: `count` points of a Fibonacci lattice, uniform in area over the
/// zone `phi_min <= phi <= phi_max` of the view sphere (SPEC 4), psi all round.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewSetSpec {
    /// Views in the lattice.
    pub count: usize,
    /// Lowest elevation phi, radians (SPEC 4).
    pub phi_min: f64,
    /// Highest elevation phi, radians.
    pub phi_max: f64,
}

impl Default for ViewSetSpec {
    /// 64 views from 60 degrees above the pair's horizon to 15 degrees below it.
    fn default() -> Self {
        ViewSetSpec {
            count: 64,
            phi_min: PI / 6.0,
            phi_max: 7.0 * PI / 12.0,
        }
    }
}

impl ViewSetSpec {
    /// The views, in lattice order (deterministic).
    pub fn views(&self) -> Vec<View> {
        let golden = PI * (3.0 - 5f64.sqrt());
        let (b0, b1) = (self.phi_min.cos(), self.phi_max.cos());
        (0..self.count)
            .map(|k| {
                let b = b0 + (b1 - b0) * (k as f64 + 0.5) / self.count as f64;
                let psi = (k as f64 * golden).rem_euclid(2.0 * PI) - PI;
                View::new(psi, b.clamp(-1.0, 1.0).acos())
            })
            .collect()
    }
}

/// The cameras of a pose-pair under each view, or `None` where its local frame is undefined.
fn cameras(pair: &PosePair, views: &[View], out: &mut Vec<Camera>) -> Option<()> {
    let f = LocalFrame::of(pair).ok()?;
    out.clear();
    out.extend(views.iter().map(|v| Camera::new(&f, *v)));
    Some(())
}

/// Which samples repeat an earlier one bit for bit (a rejected Metropolis-Hastings step keeps
/// its chain's state, and a run's rows interleave its chains, so the copy is rarely the row
/// just before): such a sample gets no entry, it would only crowd shortlists with copies.
/// `true` marks a repeat; the first occurrence is kept.
pub fn repeats(samples: &[Sample]) -> Vec<bool> {
    let mut first = std::collections::HashSet::with_capacity(samples.len());
    samples
        .iter()
        .map(|s| {
            let bits: [[u32; 3]; NJ2] = s.map(|j| j.map(f32::to_bits));
            !first.insert(bits)
        })
        .collect()
}

/// The projection of a pair by a camera normalised over the `seen` points, `None` if
/// degenerate there (SPEC 5, 5a).
fn projection(pair: &PosePair, cam: &Camera, seen: &Seen) -> Option<[DVec2; NJ2]> {
    let mut pts = [DVec2::ZERO; NJ2];
    cam.project_pair(&pair.0, &mut pts);
    interaction::normalize_seen(&pts, seen)
}

/// The prepared projection (IC) of `sample` under `view`, `None` if it has no frame or is degenerate.
pub fn project(sample: &Sample, view: View) -> Option<Ic> {
    project_seen(sample, view, &ALL_SEEN)
}

/// [`project`] over the `seen` points alone (docs/SPEC.md 5a): what a query with those points
/// hidden is compared with.
pub fn project_seen(sample: &Sample, view: View, seen: &Seen) -> Option<Ic> {
    let pair = PosePair::from_stored(sample);
    let f = LocalFrame::of(&pair).ok()?;
    let mut pts = [DVec2::ZERO; NJ2];
    Camera::new(&f, view).project_pair(&pair.0, &mut pts);
    Ic::from_raw_seen(&pts, seen)
}

/// Why an index could not be built or read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RetrievalError {
    /// No sample can be indexed.
    #[error("no sample has a defined local frame and a non-degenerate projection")]
    Empty,
    /// No views to project under.
    #[error("the view set is empty")]
    NoViews,
    #[error("{samples} samples x {views} views is more than 2^32 entries")]
    /// More entries than the index addresses.
    TooLarge {
        /// Samples given.
        samples: usize,
        /// Views given.
        views: usize,
    },
    /// A stored index whose parts do not fit together.
    #[error("inconsistent index: {0}")]
    Inconsistent(String),
}
