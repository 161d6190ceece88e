//! What the density itself allows (sampler v2, docs/sampler.md): where real salsa pose-pairs
//! stand against the truncation window of a run seeded at take 01 frame 1200. A pose-pair's
//! level is log prior + its best l over all views - log m (the level of a state holding it on
//! its dominant view); it can be sampled only if that is at or above the floor log f0 - log c.
//! Knowledge base: 60 clips of 20 frames from takes 01-07; "held-in" pairs are the clips' own
//! middles (their annotations are in the knowledge base), "held-out" ones come from takes 09-15
//! (indices 8..14 of the 15 takes).

mod common;

use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::pose::gauge_params;
use pairlift_core::posterior::reference_level;
use pairlift_core::sampler::run::REFERENCE_MARGIN;
use rand::SeedableRng;

#[test]
fn real_pairs_against_the_truncation_window() {
    let Some(takes) = common::salsa() else { return };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let (seqs, members) = common::salsa_clips(&takes, 60, |c| c % 7, &mut rng);
    let kb = KnowledgeBase::new(&seqs).unwrap();
    let lik = Likelihood::new(&kb, Candidates::Exact);
    let prior = pairlift::default_prior();
    let m = 16;
    let seed = gauge_params(&takes[0].1[1200]);
    let (f0, _) = reference_level(&prior, Some(&lik), &seed, m, REFERENCE_MARGIN).unwrap();
    let floor = f0 - 100f64.ln();
    let level = |p: &pairlift_core::PosePair| {
        reference_level(&prior, Some(&lik), &gauge_params(p), m, 0.0)
            .map_or(f64::NEG_INFINITY, |r| r.0)
    };
    let held_out: Vec<_> = (8..14)
        .flat_map(|t| {
            takes[t]
                .1
                .iter()
                .step_by(997)
                .filter(|p| common::close(p))
                .take(2)
        })
        .copied()
        .collect();
    let mut inside = Vec::new();
    for (what, pairs) in [("held-in", &members[..12]), ("held-out", &held_out[..])] {
        let levels: Vec<f64> = pairs.iter().map(level).collect();
        let n_in = levels.iter().filter(|l| **l >= floor).count();
        let mut sorted = levels.clone();
        sorted.sort_by(f64::total_cmp);
        eprintln!(
            "{what}: {n_in} of {} real pairs inside the window (floor {floor:.1}); levels median {:.1}, min {:.1}, max {:.1}",
            levels.len(),
            sorted[sorted.len() / 2],
            sorted[0],
            sorted[sorted.len() - 1]
        );
        inside.push((n_in, levels.len()));
    }
    // The held-in pairs match their own annotations exactly (up to their prior): most are inside.
    assert!(inside[0].0 * 2 > inside[0].1, "{inside:?}");
}
