//! What the density itself allows (sampler v2, docs/sampler.md): where real salsa pose-pairs
//! stand against the truncation window of a run seeded at take 01 frame 1200. A pose-pair's
//! level is log prior + its best l over all views - log m (the level of a state holding it on
//! its dominant view); it can be sampled only if that is at or above the floor log f0 - log c.
//! Knowledge base: 60 clips of 20 frames from takes 01-07; "held-in" pairs are the clips' own
//! middles (their annotations are in the knowledge base), "held-out" ones come from takes 09-15
//! (indices 8..14 of the 15 takes). The best d_I over views does not depend on sigma_l, so one
//! search gives the window at every sigma_l.

mod common;

use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::pose::{fk, gauge_params};
use pairlift_core::posterior::{BEST_VIEW_GRID, BEST_VIEW_TOLERANCE, best_view};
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
    let (m, log_c) = (16f64, 100f64.ln());
    // (log prior, best d_I over all views) of a pose-pair.
    let score = |p: &pairlift_core::PosePair| {
        let theta = gauge_params(p);
        let lp = prior.evaluate(&fk(&theta), &theta).log_prior;
        let (_, l) = best_view(&lik, &fk(&theta), BEST_VIEW_GRID, BEST_VIEW_TOLERANCE).unwrap();
        (lp, -l * 2.0 * lik.sigma_l() * lik.sigma_l())
    };
    let (seed_lp, seed_d) = score(&takes[0].1[1200]);
    let held_out: Vec<_> = (8..14)
        .flat_map(|t| {
            takes[t]
                .1
                .iter()
                .step_by(997)
                .filter(|p| common::close(p))
                .take(3)
        })
        .copied()
        .collect();
    let sets = [("held-in", members[..12].to_vec()), ("held-out", held_out)];
    let scored: Vec<Vec<(f64, f64)>> = sets
        .iter()
        .map(|(_, p)| p.iter().map(score).collect())
        .collect();
    eprintln!("seed: log prior {seed_lp:.2}, best d_I {seed_d:.4}");
    for ((what, _), s) in sets.iter().zip(&scored) {
        let mut d: Vec<f64> = s.iter().map(|x| x.1).collect();
        d.sort_by(f64::total_cmp);
        eprintln!(
            "{what}: best d_I median {:.4}, min {:.4}, max {:.4}",
            d[d.len() / 2],
            d[0],
            d[d.len() - 1]
        );
    }
    let mut inside_at_paper = (0, 0);
    for sigma_l in [0.01, 0.02, 0.05, 0.1] {
        let s2 = 2.0 * sigma_l * sigma_l;
        let floor = seed_lp - (seed_d + REFERENCE_MARGIN) / s2 - m.ln() - log_c;
        let counts: Vec<(usize, usize)> = scored
            .iter()
            .map(|s| {
                let n = s
                    .iter()
                    .filter(|(lp, d)| lp - d / s2 - m.ln() >= floor)
                    .count();
                (n, s.len())
            })
            .collect();
        eprintln!(
            "sigma_l {sigma_l}: inside the window: held-in {} of {}, held-out {} of {}",
            counts[0].0, counts[0].1, counts[1].0, counts[1].1
        );
        if sigma_l == 0.01 {
            inside_at_paper = counts[0];
        }
    }
    // The held-in pairs match their own annotations exactly (up to their prior): most are inside.
    assert!(
        inside_at_paper.0 * 2 > inside_at_paper.1,
        "{inside_at_paper:?}"
    );
}
