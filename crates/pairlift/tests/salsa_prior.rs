//! The physical prior on real dancers (CMU salsa, SPEC 9): the joint-limit model must accept at
//! least 99.9 % of the frames, and the capsules must leave real poses nearly penetration-free.

mod common;

use pairlift_core::prior::{Anatomical, Capsules, JointLimits, SelfPairs};
use pairlift_core::skeleton::NAMES;

fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn joint_limits_accept_the_salsa_frames() {
    let Some(takes) = common::salsa() else { return };
    let model = Anatomical::built_in();
    let (mut n, mut rejected) = (0usize, Vec::new());
    for (take, pairs) in &takes {
        for (f, pair) in pairs.iter().enumerate() {
            n += 1;
            let why: Vec<String> = (0..2)
                .flat_map(|p| {
                    let who = ["lead 60", "follow 61"][p];
                    model
                        .violations_of(&pair.person(p))
                        .into_iter()
                        .map(move |v| format!("{who} {}: {}", NAMES[v.joint], v.why))
                })
                .collect();
            if !why.is_empty() {
                rejected.push(format!("take {take} frame {f}: {}", why.join("; ")));
            }
        }
    }
    let rate = 1.0 - rejected.len() as f64 / n as f64;
    eprintln!(
        "anatomical limits: {} of {n} salsa frames accepted ({:.3} %); rejected:",
        n - rejected.len(),
        100.0 * rate
    );
    for r in &rejected {
        eprintln!("  {r}");
    }
    assert!(rate >= 0.999, "only {:.3} % accepted", 100.0 * rate);
    // The trait's view agrees.
    let (take, pairs) = &takes[0];
    assert_eq!(
        model.violations(&pairs[1000].person(0)),
        0,
        "take {take} frame 1000"
    );
}

#[test]
fn real_poses_hardly_penetrate() {
    let Some(takes) = common::salsa() else { return };
    for rule in [SelfPairs::SharedJoint, SelfPairs::OneBoneApart] {
        let caps = Capsules::new(rule);
        let mut eta: Vec<f64> = takes
            .iter()
            .flat_map(|(_, p)| p.iter().step_by(5))
            .map(|p| caps.penetration(p))
            .collect();
        let nonzero = eta.iter().filter(|e| **e > 0.0).count() as f64 / eta.len() as f64;
        let mean = eta.iter().sum::<f64>() / eta.len() as f64;
        let (p50, p95, max) = (
            quantile(&mut eta, 0.5),
            quantile(&mut eta, 0.95),
            quantile(&mut eta, 1.0),
        );
        eprintln!(
            "eta on salsa, {rule:?} ({} pairs tested): mean {mean:.4} m, median {p50:.4}, p95 {p95:.4}, max {max:.4}, nonzero in {:.1} % of {} frames",
            caps.n_pairs(),
            100.0 * nonzero,
            eta.len()
        );
        if rule == SelfPairs::OneBoneApart {
            assert!(
                p50 < 0.06 && p95 < 0.25,
                "real dancers penetrate too much: median {p50}, p95 {p95}"
            );
        } else {
            // SPEC 7's rule tests bones joined through a short bone (a thigh and the pelvis ->
            // spine bone): every real frame penetrates. This is why the default is OneBoneApart.
            assert!(p50 > 0.5);
        }
    }
}

#[test]
fn akhter_black_on_the_salsa_frames() {
    let Some(takes) = common::salsa() else { return };
    let Some(dir) = pairlift_io::data::test_data("akhter-black-poseprior") else {
        return;
    };
    let model = pairlift_io::akhter::load_akhter_black(dir.join("jointAngleModel_v2.mat")).unwrap();
    let (mut n, mut ok) = (0usize, 0usize);
    let mut per_bone = [0usize; 17];
    for (_, pairs) in &takes {
        for pair in pairs.iter().step_by(5) {
            n += 1;
            let mut good = true;
            for p in 0..2 {
                let bad = model.invalid_joints(&pair.person(p));
                for (j, b) in bad.iter().enumerate() {
                    if *b {
                        per_bone[j] += 1;
                        good = false;
                    }
                }
            }
            ok += good as usize;
        }
    }
    let worst: Vec<String> = per_bone
        .iter()
        .enumerate()
        .filter(|(_, c)| **c > 0)
        .map(|(j, c)| format!("{} {c}", NAMES[j]))
        .collect();
    eprintln!(
        "akhter-black limits: {ok} of {n} salsa frames accepted ({:.1} %); invalid bones: {}",
        100.0 * ok as f64 / n as f64,
        worst.join(", ")
    );
    // The model comes from other people's motion capture: it is reported, not required to accept salsa.
    assert!(n > 5000);
}
