//! A built-in, procedurally generated two-person interaction: a couple in closed dance hold,
//! turning slowly, swaying and stepping (no downloaded data). The demo renders it to 2D clips.

use crate::skeleton::{NJ, Person, PosePair, joint::*, parent};
use crate::view::TEMPLATE_BONE_LENGTHS;
use glam::{DQuat, DVec3};
use std::f64::consts::TAU;

/// Frames a second of the animation.
pub const FPS: f64 = 30.0;

/// Bone directions of one dancer in their own frame (x left, y up, z forward), by child joint.
fn directions(t: f64, lead: bool) -> [DVec3; NJ] {
    let v = |x: f64, y: f64, z: f64| DVec3::new(x, y, z).normalize();
    let step = (TAU * t / 2.0).sin(); // one step each way every 2 s
    let s = if lead { step } else { -step }; // the follow mirrors the lead's steps
    let mut d = [DVec3::ZERO; NJ];
    d[R_HIP] = DVec3::NEG_X;
    d[L_HIP] = DVec3::X;
    // Thighs swing forward and back in turn; knees bend more on the back leg.
    d[R_KNEE] = v(-0.05, -1.0, 0.35 * s);
    d[L_KNEE] = v(0.05, -1.0, -0.35 * s);
    d[R_ANKLE] = v(-0.02, -1.0, -0.25 - 0.2 * s.max(0.0));
    d[L_ANKLE] = v(0.02, -1.0, -0.25 - 0.2 * (-s).max(0.0));
    d[SPINE] = DVec3::Y;
    d[THORAX] = v(0.03 * step, 1.0, 0.08);
    d[NECK] = v(0.0, 1.0, 0.15);
    d[HEAD] = v(0.0, 0.8, 0.6 + 0.1 * (TAU * t / 4.0).sin());
    d[L_SHOULDER] = v(1.0, 0.05, 0.0);
    d[R_SHOULDER] = v(-1.0, 0.05, 0.0);
    if lead {
        // Right arm round the partner's back, left hand holding hers out to the side.
        d[R_ELBOW] = v(-0.45, -0.25, 0.85);
        d[R_WRIST] = v(0.55, 0.0, 0.85);
        d[L_ELBOW] = v(0.8, -0.35, 0.5);
        d[L_WRIST] = v(0.45, 0.85, 0.25);
    } else {
        // Left hand on his right shoulder, right hand in his left.
        d[L_ELBOW] = v(0.45, 0.3, 0.85);
        d[L_WRIST] = v(-0.35, 0.3, 0.9);
        d[R_ELBOW] = v(-0.8, -0.35, 0.5);
        d[R_WRIST] = v(-0.05, 0.9, 0.45);
    }
    d
}

fn dancer(t: f64, lead: bool, scale: f64) -> Person {
    let d = directions(t, lead);
    let mut p = [DVec3::ZERO; NJ];
    for c in 1..NJ {
        p[c] = p[parent(c)] + d[c] * TEMPLATE_BONE_LENGTHS[c] * scale;
    }
    p
}

/// The couple at time `t` seconds: A (lead) and B (follow) face each other 0.42 m apart,
/// the pair turning about its centre (a quarter turn in 4 s) and swaying side to side.
pub fn couple(t: f64) -> PosePair {
    let turn = DQuat::from_rotation_y(TAU / 16.0 * t);
    let sway = DVec3::new(0.04 * (TAU * t / 2.0).sin(), 0.0, 0.0);
    let lift = DVec3::Y * 0.95;
    let place = |p: Person, yaw: f64, at: DVec3| -> Person {
        let r = turn * DQuat::from_rotation_y(yaw);
        p.map(|x| turn * (at + sway) + r * x + lift)
    };
    let gap = 0.21;
    let a = place(dancer(t, true, 1.0), 0.0, DVec3::new(0.0, 0.0, -gap));
    let b = place(
        dancer(t, false, 0.94),
        std::f64::consts::PI,
        DVec3::new(0.0, 0.0, gap),
    );
    PosePair::from_persons(&a, &b)
}

/// The animation: `seconds` of the couple at [`FPS`].
pub fn animation(seconds: f64) -> Vec<PosePair> {
    let n = (seconds * FPS).round() as usize;
    (0..n).map(|k| couple(k as f64 / FPS)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::LocalFrame;
    use crate::pose::bone_lengths;
    use crate::prior::{Anatomical, Capsules, SelfPairs};

    #[test]
    fn the_demo_couple_is_a_valid_close_pair() {
        let m = Anatomical::built_in();
        let caps = Capsules::new(SelfPairs::OneBoneApart);
        let frames = animation(8.0);
        let l0 = bone_lengths(&frames[0].person(0));
        let mut worst: f64 = 0.0;
        for (k, f) in frames.iter().enumerate() {
            for p in 0..2 {
                assert_eq!(
                    m.violations_of(&f.person(p)),
                    vec![],
                    "frame {k}, person {p}"
                );
            }
            assert!(LocalFrame::of(f).is_ok());
            let d = (f.0[PELVIS] - f.0[NJ + PELVIS]).length();
            assert!((0.3..0.6).contains(&d), "pelvises {d} m apart");
            worst = worst.max(caps.penetration(f));
            let l = bone_lengths(&f.person(0));
            assert!(l.iter().zip(&l0).all(|(a, b)| (a - b).abs() < 1e-12));
        }
        // The held hands touch: their forearm capsules overlap by 1 to 3 cm as the couple sways.
        assert!(worst < 0.05, "penetration up to {worst} m");
    }
}
