//! d_I over what is seen (docs/SPEC.md 5a) against the number of hidden joints, on salsa: the
//! measurement behind docs/results/hidden.md. Run with `--nocapture` to see the table.

mod common;

use glam::DVec2;
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::{ALL_SEEN, Seen, d_i_seen};
use pairlift_core::knowledge::TORSO;
use pairlift_core::skeleton::{NJ, NJ2, PosePair};
use pairlift_core::synth::realistic_view;
use pairlift_core::view::{Camera, View};
use rand::{RngExt, SeedableRng};

fn project(p: &PosePair, v: View) -> [DVec2; NJ2] {
    let f = LocalFrame::of(p).unwrap();
    let mut out = [DVec2::ZERO; NJ2];
    Camera::new(&f, v).project_pair(&p.0, &mut out);
    out
}

fn median(mut x: Vec<f64>) -> f64 {
    x.sort_by(f64::total_cmp);
    x[x.len() / 2]
}

#[test]
fn d_i_against_hidden_joints_on_salsa() {
    let Some(takes) = common::salsa() else {
        return;
    };
    let pairs: Vec<PosePair> = takes
        .iter()
        .flat_map(|(_, ps)| ps.iter().step_by(40).filter(|p| common::close(p)).copied())
        .collect();
    assert!(pairs.len() > 300, "{}", pairs.len());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1216);
    let limbs: Vec<usize> = (0..NJ2).filter(|k| !TORSO.contains(&(k % NJ))).collect();
    println!(
        "| hidden joints | seen | median d_I, same pose, view 0.05 rad off | median d_I, another pose | ratio |"
    );
    println!("|---|---|---|---|---|");
    for k in [0usize, 2, 4, 8, 12] {
        let (mut near, mut far) = (Vec::new(), Vec::new());
        for _ in 0..400 {
            let a = pairs[rng.random_range(0..pairs.len())];
            let b = pairs[rng.random_range(0..pairs.len())];
            let v = realistic_view(&mut rng);
            let mut seen: Seen = ALL_SEEN;
            while seen.iter().filter(|s| !**s).count() < k {
                seen[limbs[rng.random_range(0..limbs.len())]] = false;
            }
            let ann = project(&a, v);
            let off = View::new(v.psi + 0.05, v.phi);
            let n = d_i_seen(&ann, &project(&a, off), &seen).unwrap();
            let f = d_i_seen(&ann, &project(&b, v), &seen).unwrap();
            assert!(n.is_finite() && f.is_finite());
            near.push(n);
            far.push(f);
        }
        let (mn, mf) = (median(near), median(far));
        println!("| {k} | {} | {mn:.4} | {mf:.4} | {:.2} |", NJ2 - k, mf / mn);
    }
}

/// Hidden limb joints of a random pattern with `k` hidden.
fn hide(k: usize, limbs: &[usize], rng: &mut rand_chacha::ChaCha8Rng) -> Seen {
    let mut seen: Seen = ALL_SEEN;
    while seen.iter().filter(|s| !**s).count() < k {
        seen[limbs[rng.random_range(0..limbs.len())]] = false;
    }
    seen
}

/// The calibration measurement (docs/results/hidden.md): in a knowledge base of which half the
/// annotations have `k` hidden joints, the share of held-out poses whose best annotation is a
/// gapped one. Unbiased is one half; the table gives it uncalibrated and under
/// `interaction::hidden_scale`, and the factor s that would make it one half.
#[test]
fn gapped_annotations_win_share_on_salsa() {
    let Some(takes) = common::salsa() else {
        return;
    };
    let pick = |r: std::ops::Range<usize>| -> Vec<PosePair> {
        takes[r]
            .iter()
            .flat_map(|(_, ps)| ps.iter().step_by(20).filter(|p| common::close(p)).copied())
            .collect()
    };
    let (queries, base) = (pick(0..7), pick(7..14));
    let limbs: Vec<usize> = (0..NJ2).filter(|k| !TORSO.contains(&(k % NJ))).collect();
    // With FIT set: the three samples hidden_scale was fitted on (the mean of their s(k)).
    // Otherwise a fresh sample that checks the fit.
    let fit = std::env::var_os("FIT").is_some();
    let (nq, nb, seeds) = if fit {
        (1000, 1000, vec![1217u64, 1218, 1219])
    } else {
        (400, 800, vec![1220])
    };
    for seed in seeds {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        println!("seed {seed}:");
        println!(
            "| hidden joints k | share won by gapped, uncalibrated | d_I x hidden_scale(k) | s(k) for one half | hidden_scale(k) |"
        );
        println!("|---|---|---|---|---|");
        for k in [2usize, 4, 8, 12, 16, 22] {
            let kb: Vec<([DVec2; NJ2], Seen, bool)> = (0..nb)
                .map(|i| {
                    let p = base[rng.random_range(0..base.len())];
                    let gapped = i % 2 == 1;
                    let seen = if gapped {
                        hide(k, &limbs, &mut rng)
                    } else {
                        ALL_SEEN
                    };
                    (project(&p, realistic_view(&mut rng)), seen, gapped)
                })
                .collect();
            // Each query's best full and best gapped d_I.
            let best: Vec<(f64, f64)> = (0..nq)
                .map(|_| {
                    let q = project(
                        &queries[rng.random_range(0..queries.len())],
                        realistic_view(&mut rng),
                    );
                    let (mut full, mut gap) = (f64::INFINITY, f64::INFINITY);
                    for (a, seen, gapped) in &kb {
                        let d = d_i_seen(a, &q, seen).unwrap();
                        if *gapped {
                            gap = gap.min(d);
                        } else {
                            full = full.min(d);
                        }
                    }
                    (full, gap)
                })
                .collect();
            let share = |s: f64| best.iter().filter(|(f, g)| s * g < *f).count() as f64 / nq as f64;
            let (mut lo, mut hi) = (0.5, 4.0);
            for _ in 0..40 {
                let mid = 0.5 * (lo + hi);
                if share(mid) > 0.5 { lo = mid } else { hi = mid }
            }
            let h = pairlift_core::interaction::hidden_scale(k);
            println!(
                "| {k} | {:.3} | {:.3} | {:.3} | {h:.3} |",
                share(1.0),
                share(h),
                0.5 * (lo + hi)
            );
            assert!(
                share(1.0) > 0.5,
                "uncalibrated, gapped annotations should win more often"
            );
            assert!(
                fit || (share(h) - 0.5).abs() < 0.1,
                "calibrated share {:.3} at k = {k}",
                share(h)
            );
        }
    }
}
