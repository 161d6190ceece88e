//! Depth reflections (sampler v3): the kinematic jumps of Sminchisescu & Triggs ("Kinematic Jump
//! Processes for Monocular 3D Human Tracking", CVPR 2003) for the depth ambiguity of an
//! orthographic view (Taylor, CVIU 2000).
//!
//! A bone's world vector b is reflected in the plane through its parent joint orthogonal to a
//! view direction d, b -> b - 2 (b.d) d: the projection along d is unchanged. The bones below
//! keep their world vectors (their subtree is translated), or, for a limb chain, are reflected
//! too. Since a child's frame is built on its parent's (docs: pose.rs), every bone of the subtree
//! gets new local swing angles; they are computed here directly from the world vectors, never
//! through fk -> ik (which re-gauges the root), so that the map undoes itself exactly.
//!
//! Jacobian: a bone's swing angles w = (alpha, beta) are a rotation vector orthogonal to its rest
//! direction, and the area element of the bone's direction on the sphere is sinc|w| d^2 w. A
//! reflection or a rotation of directions keeps area, and the map is triangular in the joint
//! order (a bone's new angles depend on itself and its ancestors only), so
//! ln |det J| = sum over the changed bones of ln sinc|w| - ln sinc|w'|.

use crate::pose::{NP, REST_DIR, bone_offset, swing, swing_angles};
use crate::skeleton::{NJ, parent};
use glam::{DQuat, DVec3};
use std::f64::consts::PI;

/// A swing this close to pi (radians) is refused: there the angles stop being unique.
pub const PI_MARGIN: f64 = 1e-6;

/// One depth reflection of one person's bone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Reflection {
    /// The person, 0 (A) or 1 (B).
    pub person: usize,
    /// The bone, by its child joint (1..17).
    pub bone: usize,
    /// Whether every bone below is reflected too (a limb chain) rather than translated.
    pub chain: bool,
}

/// The limb chains reflected as a whole besides every bone alone: thigh and shin, upper arm and
/// forearm, neck and head.
pub const CHAINS: [usize; 5] = [2, 5, 12, 15, 9];

/// The reflections a sampler draws from: each of the 16 bones of each person alone, then each
/// of [`CHAINS`] as a chain (42 in all), in a fixed order.
pub fn all() -> Vec<Reflection> {
    let mut out = Vec::with_capacity(2 * (NJ - 1 + CHAINS.len()));
    for person in 0..2 {
        for bone in 1..NJ {
            out.push(Reflection {
                person,
                bone,
                chain: false,
            });
        }
        for &bone in &CHAINS {
            out.push(Reflection {
                person,
                bone,
                chain: true,
            });
        }
    }
    out
}

/// The kinds of reflection by bone (both persons counted together), in the order of the
/// statistics: every bone alone, then each chain.
pub const KINDS: usize = NJ - 1 + CHAINS.len();

/// The statistics' name of a reflection kind (see [`kind`]).
pub const KIND_NAMES: [&str; KINDS] = [
    "reflect-r_hip",
    "reflect-r_knee",
    "reflect-r_ankle",
    "reflect-l_hip",
    "reflect-l_knee",
    "reflect-l_ankle",
    "reflect-spine",
    "reflect-thorax",
    "reflect-neck",
    "reflect-head",
    "reflect-l_shoulder",
    "reflect-l_elbow",
    "reflect-l_wrist",
    "reflect-r_shoulder",
    "reflect-r_elbow",
    "reflect-r_wrist",
    "reflect-chain-r_knee",
    "reflect-chain-l_knee",
    "reflect-chain-l_elbow",
    "reflect-chain-r_elbow",
    "reflect-chain-neck",
];

/// The index of a reflection's kind in [`KIND_NAMES`].
pub fn kind(r: &Reflection) -> usize {
    if r.chain {
        NJ - 1
            + CHAINS
                .iter()
                .position(|&c| c == r.bone)
                .expect("a chain of CHAINS")
    } else {
        r.bone - 1
    }
}

/// The bones whose local angles a reflection of `bone` changes: the bone and every bone below.
pub fn subtree(bone: usize) -> [bool; NJ] {
    let mut s = [false; NJ];
    s[bone] = true;
    // Parents come before children in the joint order (SPEC 1).
    for k in bone + 1..NJ {
        s[k] = s[parent(k)];
    }
    s
}

/// Whether a reflection moves the person's thorax (so the pair's frame, and what a view means,
/// change): the spine and thorax bones.
pub fn moves_thorax(bone: usize) -> bool {
    bone == crate::skeleton::joint::SPINE || bone == crate::skeleton::joint::THORAX
}

/// ln(sin x / x), even in x, accurate near 0.
pub fn ln_sinc(x: f64) -> f64 {
    let x = x.abs();
    if x < 1e-4 {
        -x * x / 6.0
    } else {
        (x.sin() / x).ln()
    }
}

/// Reflects bone `bone` of one person (its 54 plain parameters `p`, not in a chart) in the
/// plane through its parent joint orthogonal to the unit world direction `d`; with `chain`,
/// every bone below too. Returns the new parameters and ln |det J| (see the module's docs), or
/// `None` where a swing of the subtree reaches pi (less [`PI_MARGIN`]) before or after. Bone
/// lengths and the root never change.
pub fn reflect(p: &[f64], bone: usize, chain: bool, d: DVec3) -> Option<([f64; NP], f64)> {
    debug_assert!((1..NJ).contains(&bone) && p.len() == NP);
    let mut out = [0.0; NP];
    out.copy_from_slice(p);
    let mut frame = [DQuat::IDENTITY; NJ];
    frame[0] = DQuat::from_scaled_axis(DVec3::new(p[0], p[1], p[2]));
    for c in 1..NJ {
        let o = bone_offset(c);
        frame[c] = frame[parent(c)] * swing(c, p[o], p[o + 1]);
    }
    let sub = subtree(bone);
    let mut new = frame;
    let mut log_j = 0.0;
    for c in (bone..NJ).filter(|&c| sub[c]) {
        let o = bone_offset(c);
        let w = p[o].hypot(p[o + 1]);
        if !w.is_finite() || w >= PI - PI_MARGIN {
            return None;
        }
        let u = frame[c] * REST_DIR[c];
        let u2 = if c == bone || chain {
            u - 2.0 * u.dot(d) * d
        } else {
            u
        };
        let local = new[parent(c)].inverse() * u2;
        let (a2, b2) = swing_angles(c, local.normalize());
        let w2 = a2.hypot(b2);
        if !w2.is_finite() || w2 >= PI - PI_MARGIN {
            return None;
        }
        log_j += ln_sinc(w) - ln_sinc(w2);
        new[c] = new[parent(c)] * swing(c, a2, b2);
        out[o] = a2;
        out[o + 1] = b2;
    }
    Some((out, log_j))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::fk_person;
    use crate::skeleton::NAMES;
    use crate::testutil::standing;
    use proptest::prelude::*;

    fn person_params(bend: &[f64]) -> [f64; NP] {
        let mut p = [0.0; NP];
        crate::pose::ik_person(&standing(), &mut p);
        for (k, b) in bend.iter().enumerate() {
            let c = 1 + k % (NJ - 1);
            let o = bone_offset(c) + k / (NJ - 1);
            p[o] += b;
        }
        p
    }

    fn unit(a: f64, b: f64) -> DVec3 {
        DVec3::new(a.cos() * b.sin(), b.cos(), a.sin() * b.sin())
    }

    proptest! {
        /// The projection along d is unchanged, bone lengths are kept, the map undoes itself,
        /// and its log Jacobian changes sign.
        #[test]
        fn a_reflection_keeps_the_projection_and_undoes_itself(
            bend in proptest::collection::vec(-0.6f64..0.6, 32),
            rot in proptest::collection::vec(-2.0f64..2.0, 3),
            (a, b) in (-3.1f64..3.1, 0.1f64..3.0),
            k in 0usize..(NJ - 1 + CHAINS.len()),
        ) {
            let mut p = person_params(&bend);
            p[..3].copy_from_slice(&rot);
            let d = unit(a, b);
            let (bone, chain) = if k < NJ - 1 { (k + 1, false) } else { (CHAINS[k - NJ + 1], true) };
            let Some((q, lj)) = reflect(&p, bone, chain, d) else { return Ok(()) };
            let (x, y) = (fk_person(&p), fk_person(&q));
            let (e1, e2) = d.any_orthonormal_pair();
            for j in 0..NJ {
                let dv = y[j] - x[j];
                prop_assert!(dv.dot(e1).abs() < 1e-9 && dv.dot(e2).abs() < 1e-9, "joint {j} moved across the view");
            }
            for c in 1..NJ {
                let l0 = (x[c] - x[parent(c)]).length();
                let l1 = (y[c] - y[parent(c)]).length();
                prop_assert!((l0 - l1).abs() < 1e-12);
            }
            let (back, lj2) = reflect(&q, bone, chain, d).expect("the reverse is defined");
            for (u, v) in back.iter().zip(&p) {
                prop_assert!((u - v).abs() < 1e-9, "{u} against {v}");
            }
            prop_assert!((lj + lj2).abs() < 1e-9);
        }
    }

    #[test]
    fn a_bone_alone_moves_its_end_in_depth_and_keeps_the_bones_below() {
        let p = person_params(&[0.2; 32]);
        let d = unit(0.4, 1.2);
        let elbow = crate::skeleton::joint::L_ELBOW;
        let (q, _) = reflect(&p, elbow, false, d).unwrap();
        let (x, y) = (fk_person(&p), fk_person(&q));
        let wrist = crate::skeleton::joint::L_WRIST;
        let b0 = x[elbow] - x[parent(elbow)];
        let b1 = y[elbow] - y[parent(elbow)];
        assert!((b0.dot(d) + b1.dot(d)).abs() < 1e-12 && b0.dot(d).abs() > 1e-3);
        // The forearm keeps its world vector: translated, not turned.
        assert!(((y[wrist] - y[elbow]) - (x[wrist] - x[elbow])).length() < 1e-12);
        // Nothing outside the subtree moved.
        for j in [0, 1, 2, 3, 7, 8, 9, 10, 11, 14, 15, 16] {
            assert!((x[j] - y[j]).length() < 1e-12, "joint {j}");
        }
    }

    #[test]
    fn the_jacobian_is_the_ratio_of_sphere_areas() {
        // A bone of no children: ln|J| = ln sinc|w| - ln sinc|w'|, checked against a numerical
        // determinant of the map (alpha, beta) -> (alpha', beta').
        let p = person_params(&[0.3; 32]);
        let d = unit(-0.7, 1.0);
        let wrist = crate::skeleton::joint::L_WRIST;
        let o = bone_offset(wrist);
        let (q, lj) = reflect(&p, wrist, false, d).unwrap();
        let h = 1e-6;
        let mut jac = [[0.0; 2]; 2];
        for (k, row) in jac.iter_mut().enumerate() {
            let mut pp = p;
            pp[o + k] += h;
            let (qq, _) = reflect(&pp, wrist, false, d).unwrap();
            row[0] = (qq[o] - q[o]) / h;
            row[1] = (qq[o + 1] - q[o + 1]) / h;
        }
        let det = (jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0]).abs();
        assert!(
            (det.ln() - lj).abs() < 1e-4,
            "numerical {} against {lj}",
            det.ln()
        );
    }

    #[test]
    fn a_swing_at_pi_is_refused() {
        let mut p = person_params(&[]);
        let o = bone_offset(crate::skeleton::joint::L_WRIST);
        p[o] = PI;
        assert!(reflect(&p, crate::skeleton::joint::L_WRIST, false, DVec3::Z).is_none());
    }

    #[test]
    fn kinds_are_named_after_their_bones() {
        for r in all() {
            let name = KIND_NAMES[kind(&r)];
            assert!(
                name.ends_with(NAMES[r.bone]),
                "{name} for {}",
                NAMES[r.bone]
            );
            assert_eq!(name.contains("chain"), r.chain);
        }
        assert_eq!(all().len(), 2 * KINDS);
    }
}
