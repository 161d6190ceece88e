//! The view-restricted candidate set (the paper's speed-up) measured against the exact
//! likelihood on salsa: how often it finds the same best annotation, and what it costs in l_i.

mod common;

use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::view::{SIGMA_V, ViewKde};
use rand::{RngExt, SeedableRng};

#[test]
fn restricted_candidates_against_exact() {
    let Some(takes) = common::salsa() else { return };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    // A knowledge base of 60 clips x 20 frames from the even takes; query pairs from the odd ones.
    let close = common::close;
    let (seqs, _) = common::salsa_clips(&takes, 60, |c| 2 * (c % 7), &mut rng);
    let kb = KnowledgeBase::new(&seqs).unwrap();
    let kde = ViewKde::new(kb.views(), SIGMA_V).unwrap();
    let exact = Likelihood::new(&kb, Candidates::Exact);
    let fast = Likelihood::new(&kb, Candidates::DEFAULT_RESTRICTED);
    let (mut same, mut n, mut scored) = (0usize, 0usize, 0usize);
    let mut dl = Vec::new();
    let (mut me, mut mf) = (Vec::new(), Vec::new());
    for t in (1..14).step_by(2) {
        for pair in takes[t].1.iter().step_by(97).filter(|p| close(p)) {
            let views: Vec<_> = (0..16).map(|_| kde.sample(&mut rng)).collect();
            exact.log_likelihood(pair, &views, &mut me).unwrap();
            fast.log_likelihood(pair, &views, &mut mf).unwrap();
            for (e, f) in me.iter().zip(&mf) {
                assert!(f.l <= e.l + 1e-9, "a subset never beats the exact best");
                n += 1;
                scored += f.scored;
                same += (e.best == f.best) as usize;
                dl.push(e.l - f.l);
            }
        }
    }
    dl.sort_by(f64::total_cmp);
    let q = |p: f64| dl[((dl.len() - 1) as f64 * p).round() as usize];
    let mean = dl.iter().sum::<f64>() / dl.len() as f64;
    eprintln!(
        "restricted (0.5 rad) vs exact over {n} view samples, {} annotations: same best {:.1} %, candidates scored {:.1} % of exact; l_i loss mean {mean:.1}, median {:.1}, p90 {:.1}, max {:.1}",
        kb.len(),
        100.0 * same as f64 / n as f64,
        100.0 * scored as f64 / (n * kb.len()) as f64,
        q(0.5),
        q(0.9),
        q(1.0)
    );
    assert!(n > 500);
}

#[test]
fn pruned_exact_search_equals_brute_force_on_salsa() {
    // The knowledge base of `pairlift prepare salsa` (first 100 clips' worth: 2,000 annotations),
    // queries from every take under random views, hints from nowhere, a neighbour and random.
    let Some(dir) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let takes = pairlift::reference::all_takes(&dir).unwrap();
    // 30 fps clips (the exact index does not pay there and is left out), and 120 fps clips
    // (it is kept: most annotations in bounded groups).
    for (clips, stride, indexed) in [(100, 4, false), (50, 1, true)] {
        let fx = pairlift::reference::fixture_at(&takes, clips, stride).unwrap();
        exact_searches(&takes, &fx.kb, indexed);
    }
}

/// Every search (all views at once with random hints; one view with no, a neighbour's and a
/// random hint; exact and restricted candidates) equals brute force on `kb`; `indexed`: the
/// likelihood keeps its exact index and it sets candidates aside.
fn exact_searches(takes: &[pairlift_io::salsa::Take], kb: &KnowledgeBase, indexed: bool) {
    use pairlift_core::frame::LocalFrame;
    use pairlift_core::interaction::Query;
    use pairlift_core::likelihood::InteractionCoordinates;
    let kde = ViewKde::new(kb.views(), SIGMA_V).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let n = kb.len();
    use pairlift_core::likelihood::{Resolve, contributes, least_exact};
    let (mut checked, mut evaluated, mut grouped) = (0usize, 0usize, 0usize);
    let (mut lazy_views, mut lazy_bounded) = (0usize, 0usize);
    for cands in [Candidates::Exact, Candidates::DEFAULT_RESTRICTED] {
        let lik = Likelihood::new(kb, cands);
        assert_eq!(lik.groups().is_some(), indexed, "{} annotations", n);
        for t in takes {
            for pair in t.pairs.iter().step_by(401) {
                let Ok(f) = LocalFrame::of(pair) else {
                    continue;
                };
                // All views at once (as the sampler asks), against brute force view by view.
                let views: Vec<_> = (0..12).map(|_| kde.sample(&mut rng)).collect();
                let hints: Vec<usize> = (0..12).map(|_| rng.random_range(0..n)).collect();
                let mut all = Vec::new();
                lik.log_likelihood_from(pair, &views, &hints, &mut all)
                    .unwrap();
                for (v, got) in views.iter().zip(&all) {
                    let q = Likelihood::<InteractionCoordinates>::project(pair, &f, *v);
                    let brute = lik.best_match_brute_force(&q, *v);
                    assert_eq!((got.best, got.d.to_bits()), (brute.best, brute.d.to_bits()));
                    checked += 1;
                    evaluated += got.evaluated;
                    grouped += got.grouped;
                }
                // Only the contributing views resolved (as the sampler asks), from the random
                // hints and from the best ones: those views exact, the rest proved negligible,
                // log L the same bits.
                let best: Vec<usize> = all.iter().map(|m| m.best).collect();
                let margin = lik.negligible_margin();
                let least = least_exact(&all);
                for h in [&hints, &best] {
                    let mut lazy = Vec::new();
                    let ll = lik
                        .log_likelihood_resolved(pair, &views, h, Resolve::Contributing, &mut lazy)
                        .unwrap();
                    assert_eq!(ll.to_bits(), lik.combine(&all).to_bits());
                    for (e, z) in all.iter().zip(&lazy) {
                        if z.bounded {
                            assert!(e.d > z.d && !contributes(e, least, margin));
                            lazy_bounded += 1;
                        } else {
                            assert_eq!((z.best, z.d.to_bits()), (e.best, e.d.to_bits()));
                        }
                        lazy_views += 1;
                    }
                }
                for _ in 0..4 {
                    let v = kde.sample(&mut rng);
                    let q = Likelihood::<InteractionCoordinates>::project(pair, &f, v);
                    let brute = lik.best_match_brute_force(&q, v);
                    let qy = Query::new(q);
                    let near = (brute.best + 1).min(n - 1);
                    for hint in [None, Some(near), Some(rng.random_range(0..n))] {
                        let got = lik.best_match_from(&qy, v, hint);
                        assert_eq!((got.best, got.d.to_bits()), (brute.best, brute.d.to_bits()));
                        checked += 1;
                        evaluated += got.evaluated;
                        grouped += got.grouped;
                    }
                }
            }
        }
    }
    eprintln!(
        "pruned search = brute force on {checked} searches of {n} annotations; {:.2} % of candidates evaluated in full, {:.2} % set aside by the index",
        100.0 * evaluated as f64 / (checked * n) as f64,
        100.0 * grouped as f64 / (checked * n) as f64
    );
    eprintln!(
        "contributing views only: {lazy_bounded} of {lazy_views} view searches left bounded, the rest and log L equal to the exhaustive search"
    );
    assert!(checked > 500);
    assert!(
        lazy_bounded > lazy_views / 2,
        "most views are negligible on salsa"
    );
    assert_eq!(
        grouped > checked * n / 4,
        indexed,
        "the index sets most candidates aside"
    );
}
