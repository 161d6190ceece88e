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
