//! Lifting + IK (`pairlift seed`'s method) on salsa frames projected under known views: how
//! many give a valid seed, and how close the lifted pair is to the truth (PA-MPJPE).

mod common;

use glam::DVec2;
use pairlift_core::frame::LocalFrame;
use pairlift_core::lift::{LiftSettings, lift};
use pairlift_core::skeleton::{NJ, NJ2};
use pairlift_core::synth::realistic_view;
use pairlift_core::view::Camera;
use pairlift_eval::metrics::pa_mpjpe;
use rand::{RngExt, SeedableRng};

#[test]
fn lifting_salsa_frames() {
    let Some(takes) = common::salsa() else { return };
    let prior = pairlift::default_prior();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let (mut n, mut valid) = (0, 0);
    let (mut pair_err, mut person_err, mut reproj) = (Vec::new(), Vec::new(), Vec::new());
    for (_, pairs) in &takes {
        for _ in 0..3 {
            let p = pairs[rng.random_range(0..pairs.len())];
            if (p.0[0] - p.0[NJ]).length() >= 1.0 {
                continue;
            }
            let Ok(f) = LocalFrame::of(&p) else { continue };
            let mut pts = [DVec2::ZERO; NJ2];
            Camera::new(&f, realistic_view(&mut rng)).project_pair(&p.0, &mut pts);
            n += 1;
            if let Ok(l) = lift(&pts.map(|x| x * 400.0), &prior, &LiftSettings::default()) {
                valid += 1;
                reproj.push(l.reprojection_rms);
                pair_err.push(pa_mpjpe(&p.0, &l.pair.0));
                for k in 0..2 {
                    person_err.push(pa_mpjpe(
                        &p.0[k * NJ..(k + 1) * NJ],
                        &l.pair.0[k * NJ..(k + 1) * NJ],
                    ));
                }
            }
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    eprintln!(
        "lifting + IK on {n} salsa frames: {valid} valid seeds; PA-MPJPE pair mean {:.3} m (median {:.3}), per person mean {:.3} m (median {:.3}); reprojection median {:.1} px at 400 px/m",
        mean(&pair_err),
        med(&mut pair_err.clone()),
        mean(&person_err),
        med(&mut person_err.clone()),
        med(&mut reproj)
    );
    assert!(valid as f64 >= 0.8 * n as f64, "{valid} of {n} valid");
    assert!(
        med(&mut person_err) < 0.15,
        "lifted persons are far from the truth"
    );
}
