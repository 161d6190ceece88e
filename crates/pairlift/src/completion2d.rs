//! Hidden joints of a 2D annotation completed from a run (issue 16, the paper's Fig. 12 recipe
//! in 2D): the samples nearest in d_I over the seen points, found through the run's retrieval
//! index, placed in the annotation's camera; their median pose-pair, deformed onto the seen
//! points by Gaussian-weighted linear blending ([`pairlift_core::completion`]).

use glam::{DVec2, DVec3};
use pairlift_core::completion::{Completed2d, complete_2d, median_pair};
use pairlift_core::interaction::{Ic, Seen};
use pairlift_core::retrieval::{Hit, Index, Sample, Scratch, SearchSettings, place_seen};
use pairlift_core::skeleton::{NJ2, PosePair};

/// How a 2D completion searches and blends.
///
/// The consensus is over `nearest` distinct samples, each at its best view of the index.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CompleteSettings {
    /// Nearest (sample, view) hits the consensus is the median of.
    pub nearest: usize,
    /// Width of the blending Gaussian, metres (at the samples' scale).
    pub sigma: f64,
    /// Coarse lists scanned (retrieval).
    pub probe: usize,
    /// Candidates re-ranked by exact d_I over what is seen; at least `8 x nearest` is used.
    pub shortlist: usize,
}

impl Default for CompleteSettings {
    fn default() -> Self {
        let s = SearchSettings::default();
        CompleteSettings {
            nearest: pairlift_core::completion::NEAREST,
            sigma: pairlift_core::completion::BLEND_SIGMA,
            probe: s.probe,
            shortlist: s.shortlist,
        }
    }
}

/// One annotation completed: the 3D pair and 2D points of [`Completed2d`] and the hits the
/// median was taken over, nearest first.
#[derive(Clone, Debug, PartialEq)]
pub struct Completion {
    /// The completed pose-pair and points.
    pub completed: Completed2d,
    /// The nearest hits (sample, index view, d_I over what is seen).
    pub hits: Vec<Hit>,
}

/// Reusable buffers of [`complete_annotation`].
#[derive(Default)]
pub struct CompleteScratch {
    scratch: Scratch,
    hits: Vec<Hit>,
    placed: Vec<PosePair>,
}

/// The `nearest` hits for an annotation (`obs`: camera plane, y up; `seen` its seen points),
/// each placed in its camera and centred on its seen joints (kept in `buf`, see [`placed`]);
/// `None` where the seen points coincide or nothing is found.
pub fn nearest_placed(
    samples: &[Sample],
    index: &Index,
    obs: &[DVec2; NJ2],
    seen: &Seen,
    settings: &CompleteSettings,
    buf: &mut CompleteScratch,
) -> Option<Vec<Hit>> {
    let q = Ic::from_raw_seen(obs, seen)?;
    // A sample seen under neighbouring views is one pose-pair: each counts once, at its
    // best view, so ask for more hits than pose-pairs wanted.
    let s = SearchSettings {
        probe: settings.probe,
        shortlist: settings.shortlist.max(8 * settings.nearest),
        exact: 3 * settings.nearest.max(1),
    };
    index.search_seen(samples, &q, seen, &s, &mut buf.scratch, &mut buf.hits);
    buf.placed.clear();
    let views = index.views();
    let mut kept = Vec::with_capacity(buf.hits.len());
    for h in &buf.hits {
        if kept.len() == settings.nearest.max(1) {
            break;
        }
        if kept.iter().any(|k: &Hit| k.sample == h.sample) {
            continue;
        }
        if let Some(p) = place_seen(&samples[h.sample], views[h.view], &q, seen) {
            // Centred on the seen joints, so that the median compares like with like.
            let n = seen.iter().filter(|s| **s).count() as f64;
            let c = (0..NJ2).filter(|j| seen[*j]).map(|j| p.0[j]).sum::<DVec3>() / n;
            buf.placed.push(PosePair(p.0.map(|x| x - c)));
            kept.push(*h);
        }
    }
    (!kept.is_empty()).then_some(kept)
}

/// The pose-pairs [`nearest_placed`] placed last, in hit order.
pub fn placed(buf: &CompleteScratch) -> &[PosePair] {
    &buf.placed
}

/// Completes an annotation from a run's samples (see the module docs); `None` where its seen
/// points coincide or the index finds nothing.
pub fn complete_annotation(
    samples: &[Sample],
    index: &Index,
    obs: &[DVec2; NJ2],
    seen: &Seen,
    settings: &CompleteSettings,
    buf: &mut CompleteScratch,
) -> Option<Completion> {
    let hits = nearest_placed(samples, index, obs, seen, settings, buf)?;
    let median = median_pair(&buf.placed)?;
    let completed = complete_2d(&median, obs, seen, settings.sigma)?;
    Some(Completion { completed, hits })
}
