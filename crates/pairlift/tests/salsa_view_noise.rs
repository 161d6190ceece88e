//! How noisy log L is when the m view samples are drawn afresh (the reason a chain holds its
//! views as auxiliary variables, and f0 is not such an estimate): one pose-pair, 8 re-estimates
//! with 16 fresh views each, against the +-4.6 window.

mod common;

use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::view::{SIGMA_V, ViewKde};
use rand::SeedableRng;

#[test]
fn fresh_views_make_log_l_noisy() {
    let Some(takes) = common::salsa() else { return };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let close = common::close;
    let (seqs, members) = common::salsa_clips(&takes, 100, |c| c % 10, &mut rng);
    let kb = KnowledgeBase::new(&seqs).unwrap();
    let kde = ViewKde::new(kb.views(), SIGMA_V).unwrap();
    let lik = Likelihood::new(&kb, Candidates::Exact);
    let held_out = takes[12].1.iter().find(|p| close(p)).copied().unwrap();
    let mut m = Vec::new();
    for (what, pair) in [
        ("knowledge-base pair", members[0]),
        ("held-out pair", held_out),
    ] {
        let ll: Vec<f64> = (0..8)
            .map(|_| {
                let views: Vec<_> = (0..16).map(|_| kde.sample(&mut rng)).collect();
                lik.log_likelihood(&pair, &views, &mut m).unwrap()
            })
            .collect();
        let (lo, hi) = ll
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                (a.min(*x), b.max(*x))
            });
        eprintln!(
            "{what}: log L over 8 draws of 16 fresh views ranges from {lo:.0} to {hi:.0} (spread {:.0} nats; the truncation window is +-{:.1})",
            hi - lo,
            100f64.ln()
        );
        assert!(
            hi - lo > 2.0 * 100f64.ln(),
            "fresh views move log L by more than the whole window"
        );
    }
}
