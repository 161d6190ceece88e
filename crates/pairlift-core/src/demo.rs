//! A built-in, procedurally generated two-person interaction: a salsa-like couple that dances
//! through a basic step in closed hold, an underarm turn of the follow, an open break with
//! free arms raised, a dip and a recovery, the couple turning all the while (no downloaded
//! data). The demo renders it to 2D clips.

use crate::skeleton::{NJ, Person, PosePair, joint::*, parent};
use crate::view::TEMPLATE_BONE_LENGTHS;
use glam::{DQuat, DVec3};
use std::f64::consts::{PI, TAU};

/// Frames a second of the animation.
pub const FPS: f64 = 30.0;

/// Seconds the whole routine lasts.
pub const SECONDS: f64 = 10.0;

/// 0 before `a`, 1 after `b`, smooth in between.
fn ramp(t: f64, a: f64, b: f64) -> f64 {
    let x = ((t - a) / (b - a)).clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// Up from 0 to 1 over [a, a + r], down again over [b - r, b].
fn bump(t: f64, a: f64, b: f64, r: f64) -> f64 {
    ramp(t, a, a + r) * (1.0 - ramp(t, b - r, b))
}

/// How far the routine is into each figure at time `t`: the underarm turn (2-4 s), the open
/// break (4-6.5 s) and the dip (7-9 s), each 0 outside it.
struct Figures {
    turn: f64,
    open: f64,
    dip: f64,
}

fn figures(t: f64) -> Figures {
    Figures {
        turn: bump(t, 1.6, 4.2, 0.5),
        open: bump(t, 4.0, 6.8, 0.6),
        dip: bump(t, 6.9, 9.2, 0.7),
    }
}

/// `a` blended towards `b` by `w`, as a direction.
fn towards(a: DVec3, b: DVec3, w: f64) -> DVec3 {
    a.lerp(b, w).normalize()
}

/// Bone directions of one dancer in their own frame (x left, y up, z forward), by child joint.
fn directions(t: f64, lead: bool) -> [DVec3; NJ] {
    let v = |x: f64, y: f64, z: f64| DVec3::new(x, y, z).normalize();
    let f = figures(t);
    let step = (TAU * t / 2.0).sin(); // one step each way every 2 s
    let s = if lead { step } else { -step }; // the follow mirrors the lead's steps
    let mut d = [DVec3::ZERO; NJ];
    d[R_HIP] = DVec3::NEG_X;
    d[L_HIP] = DVec3::X;
    // Thighs swing forward and back in turn; knees bend more on the back leg, and both bend
    // as the lead lowers the follow into the dip.
    let bend = 0.35 * f.dip;
    d[R_KNEE] = v(-0.05, -1.0, 0.35 * s * (1.0 - f.dip) + bend);
    d[L_KNEE] = v(0.05, -1.0, -0.35 * s * (1.0 - f.dip) + bend);
    d[R_ANKLE] = v(-0.02, -1.0, -0.25 - 0.2 * s.max(0.0) - bend);
    d[L_ANKLE] = v(0.02, -1.0, -0.25 - 0.2 * (-s).max(0.0) - bend);
    // The spine: upright, the follow arching back in the dip and the lead leaning over her.
    let lean = if lead { 0.35 } else { -0.7 } * f.dip;
    d[SPINE] = v(0.0, 1.0, 0.5 * lean);
    d[THORAX] = v(0.03 * step, 1.0, 0.08 + lean);
    d[NECK] = v(0.0, 1.0, 0.15 + 0.8 * lean);
    d[HEAD] = v(0.0, 0.8, 0.6 + 0.1 * (TAU * t / 4.0).sin() + 0.8 * lean);
    d[L_SHOULDER] = v(1.0, 0.05, 0.0);
    d[R_SHOULDER] = v(-1.0, 0.05, 0.0);
    if lead {
        // Closed hold: right arm round the partner's back, left hand holding hers out to the
        // side. The turn raises the left hand over her head; the open break lets go with the
        // right and raises it out to the side.
        let (re, rw) = (v(-0.45, -0.25, 0.85), v(0.55, 0.0, 0.85));
        let (le, lw) = (v(0.8, -0.35, 0.5), v(0.45, 0.85, 0.25));
        let release = f.turn.max(f.open);
        // In the dip his right hand holds her lower back.
        let (re, rw) = (
            towards(
                towards(re, v(-0.9, -0.45, 0.1), release),
                v(-0.4, -0.5, 0.75),
                f.dip,
            ),
            towards(
                towards(rw, v(-0.3, -0.9, 0.3), release),
                v(0.6, -0.35, 0.7),
                f.dip,
            ),
        );
        d[R_ELBOW] = towards(re, v(-0.75, 0.6, 0.2), f.open);
        d[R_WRIST] = towards(rw, v(-0.5, 0.85, 0.1), f.open);
        d[L_ELBOW] = towards(
            towards(le, v(0.75, 0.6, 0.3), f.turn),
            v(0.4, -0.6, 0.7),
            f.open,
        );
        d[L_WRIST] = towards(
            towards(lw, v(-0.1, 1.0, 0.1), f.turn),
            v(0.1, 0.0, 1.0),
            f.open,
        );
    } else {
        // Closed hold: left hand on his right shoulder, right hand in his left. The turn raises
        // the right hand into his and drops the left; the open break holds the right out to
        // him and raises the left.
        let (le, lw) = (v(0.45, 0.3, 0.85), v(-0.35, 0.3, 0.9));
        let (re, rw) = (v(-0.8, -0.35, 0.5), v(-0.05, 0.9, 0.45));
        // Off his shoulder to her side as the turn begins, tucked in while she spins.
        let tuck = bump(t, 1.9, 3.9, 0.3);
        let le = towards(
            towards(le, v(0.9, 0.3, 0.0), f.turn),
            v(0.25, -0.95, 0.1),
            tuck,
        );
        let lw = towards(
            towards(lw, v(0.9, 0.4, -0.1), f.turn),
            v(-0.3, 0.2, 0.9),
            tuck,
        );
        d[L_ELBOW] = towards(le, v(0.7, 0.7, 0.1), f.open);
        d[L_WRIST] = towards(lw, v(0.4, 0.9, 0.0), f.open);
        d[R_ELBOW] = towards(
            towards(re, v(-0.2, 1.0, 0.05), f.turn),
            v(-0.4, -0.6, 0.7),
            f.open,
        );
        d[R_WRIST] = towards(
            towards(rw, v(0.05, 1.0, 0.05), f.turn),
            v(-0.1, 0.0, 1.0),
            f.open,
        );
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

/// The couple at time `t` seconds: A (lead) and B (follow) face each other 0.42 m apart in
/// closed hold, twice that in the open break; the pair turns about its centre (a full turn over
/// the routine) and sways side to side, and the follow spins once under the lead's arm.
pub fn couple(t: f64) -> PosePair {
    let f = figures(t);
    let turn = DQuat::from_rotation_y(TAU / SECONDS * t);
    let sway = DVec3::new(0.04 * (TAU * t / 2.0).sin(), 0.0, 0.0);
    // The dip lowers both a little (bent knees); the follow's hips move back under her arch.
    let lift = DVec3::Y * (0.95 - 0.06 * f.dip);
    let place = |p: Person, yaw: f64, at: DVec3| -> Person {
        let r = turn * DQuat::from_rotation_y(yaw);
        p.map(|x| turn * (at + sway) + r * x + lift)
    };
    let gap = 0.21 + 0.27 * f.open + 0.05 * f.dip;
    let a = place(dancer(t, true, 1.0), 0.0, DVec3::new(0.0, 0.0, -gap));
    let spin = TAU * ramp(t, 2.0, 3.8);
    let b = place(dancer(t, false, 0.94), PI + spin, DVec3::new(0.0, 0.0, gap));
    PosePair::from_persons(&a, &b)
}

/// When in the routine the demo's seed is: t = 1 s, closed hold, mid basic step.
pub const SEED_TIME: f64 = 1.0;

/// The demo's seed pose-pair: the couple at [`SEED_TIME`].
pub fn seed() -> PosePair {
    couple(SEED_TIME)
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
        let frames = animation(SECONDS);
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
            assert!((0.3..1.1).contains(&d), "pelvises {d} m apart");
            worst = worst.max(caps.penetration(f));
            let l = bone_lengths(&f.person(0));
            assert!(l.iter().zip(&l0).all(|(a, b)| (a - b).abs() < 1e-12));
        }
        // The held hands touch: their forearm capsules overlap by 1 to 3 cm as the couple sways.
        assert!(worst < 0.05, "penetration up to {worst} m");
    }
}
