//! The view estimate (SPEC 4) on salsa frames projected under known views: its angular error.

mod common;

use glam::DVec2;
use pairlift_core::frame::LocalFrame;
use pairlift_core::skeleton::{NJ, NJ2};
use pairlift_core::view::{Camera, View, estimate_view};
use rand::{RngExt, SeedableRng};

#[test]
fn view_estimate_error_on_salsa() {
    let Some(takes) = common::salsa() else { return };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut err = Vec::new();
    for (_, pairs) in &takes {
        for pair in pairs.iter().step_by(10) {
            if (pair.0[0] - pair.0[NJ]).length() >= 1.0 {
                continue;
            }
            let Ok(frame) = LocalFrame::of(pair) else {
                continue;
            };
            // Cameras all round, at about eye height looking slightly down (elevation 0 to 0.35).
            let v = View::new(
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                std::f64::consts::FRAC_PI_2 - rng.random_range(0.0..0.35),
            );
            let mut pts = [DVec2::ZERO; NJ2];
            Camera::new(&frame, v).project_pair(&pair.0, &mut pts);
            // Pixels and back do not matter: the estimate is similarity invariant.
            err.push(estimate_view(&pts).expect("a view").angle_to(&v));
        }
    }
    err.sort_by(f64::total_cmp);
    let q = |p: f64| err[((err.len() - 1) as f64 * p).round() as usize];
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    eprintln!(
        "view estimate on {} salsa frames: angular error median {:.3} rad, mean {mean:.3}, p75 {:.3}, p90 {:.3}",
        err.len(),
        q(0.5),
        q(0.75),
        q(0.9)
    );
    assert!(q(0.5) < 0.5, "median error {}", q(0.5));
    assert!(q(0.9) < 1.2, "p90 error {}", q(0.9));
}
