//! How noisy log L is when the m view samples are drawn afresh (the reason views are fixed per
//! chain): one pose-pair, 8 re-estimates with 16 fresh views each, against the +-4.6 window.

mod common;

use pairlift_core::knowledge::{KnowledgeBase, Sequence};
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::skeleton::NJ;
use pairlift_core::synth::{Pixels, realistic_view, render_clip};
use pairlift_core::view::{SIGMA_V, ViewKde};
use rand::{RngExt, SeedableRng};

#[test]
fn fresh_views_make_log_l_noisy() {
    let Some(takes) = common::salsa() else { return };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let close = |p: &pairlift_core::PosePair| (p.0[0] - p.0[NJ]).length() < 1.0;
    let mut seqs = Vec::new();
    let mut members = Vec::new();
    for c in 0..100 {
        let (_, pairs) = &takes[c % 10];
        let s = loop {
            let s = rng.random_range(0..pairs.len() - 80);
            if (0..20).all(|k| close(&pairs[s + 4 * k])) {
                break s;
            }
        };
        let clip: Vec<_> = (0..20).map(|k| pairs[s + 4 * k]).collect();
        members.push(clip[10]);
        let r = render_clip(&clip, realistic_view(&mut rng), Pixels::default(), 0).unwrap();
        seqs.push(Sequence {
            name: format!("c{c}"),
            frames: r.frames,
        });
    }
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
