//! The 108-number parameter vector of a pose-pair (SPEC 7) and its forward and inverse kinematics.
//!
//! A person is 54 numbers: the root rotation as a rotation vector (radians) and the root
//! translation (metres), then for each of the 16 non-root joints, in joint order, two swing
//! angles and a bone length. A joint's frame is its parent's frame times a pure swing (no
//! twist) `exp(alpha e1 + beta e2)` that turns the bone's rest direction `r` (a T-pose, in the
//! parent's frame) to the bone's direction; `e1, e2` span the plane orthogonal to `r`. Joint
//! positions carry no twist, so positions -> parameters -> positions is exact; the root frame is
//! fixed by the hip line and the pelvis -> spine bone.

use crate::skeleton::{NB, NJ, Person, PosePair, joint, parent};
use glam::{DMat3, DQuat, DVec3};

/// Parameters a person.
pub const NP: usize = 6 + 3 * NB;
/// Parameters a pose-pair.
pub const NP2: usize = 2 * NP;

/// Offset of bone `child`'s three parameters (alpha, beta, length) within a person.
#[inline]
pub const fn bone_offset(child: usize) -> usize {
    6 + 3 * (child - 1)
}

/// The 108 parameters of a pose-pair: person A's 54, then person B's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params(pub [f64; NP2]);

impl Params {
    /// Person `p`'s 54 parameters.
    pub fn person(&self, p: usize) -> &[f64] {
        &self.0[p * NP..(p + 1) * NP]
    }
    /// Whether every parameter is finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|x| x.is_finite())
    }
}

/// Rest (T-pose) direction of each bone, by child joint, in the root frame convention:
/// x to the person's left, y up, z forward.
pub const REST_DIR: [DVec3; NJ] = {
    let l = DVec3::X;
    let r = DVec3::NEG_X;
    let up = DVec3::Y;
    let dn = DVec3::NEG_Y;
    [
        DVec3::ZERO,
        r,
        dn,
        dn,
        l,
        dn,
        dn,
        up,
        up,
        up,
        up,
        l,
        l,
        l,
        r,
        r,
        r,
    ]
};

/// The swing basis (e1, e2) orthogonal to a rest direction.
#[inline]
pub fn swing_basis(rest: DVec3) -> (DVec3, DVec3) {
    if rest.x.abs() > 0.5 {
        (DVec3::Y, DVec3::Z)
    } else {
        (DVec3::X, DVec3::Z)
    }
}

/// The swing rotation of bone `child` for angles (alpha, beta).
#[inline]
pub fn swing(child: usize, alpha: f64, beta: f64) -> DQuat {
    let (e1, e2) = swing_basis(REST_DIR[child]);
    DQuat::from_scaled_axis(e1 * alpha + e2 * beta)
}

/// Swing angles (alpha, beta) turning bone `child`'s rest direction onto the unit vector `dir`.
pub fn swing_angles(child: usize, dir: DVec3) -> (f64, f64) {
    let rest = REST_DIR[child];
    let (e1, e2) = swing_basis(rest);
    let axis = rest.cross(dir);
    let s = axis.length();
    let c = rest.dot(dir);
    let w = if s < 1e-12 {
        if c >= 0.0 {
            DVec3::ZERO
        } else {
            e1 * std::f64::consts::PI
        }
    } else {
        axis * (s.atan2(c) / s)
    };
    (w.dot(e1), w.dot(e2))
}

/// Forward kinematics of one person: 54 parameters to 17 joint positions.
pub fn fk_person(p: &[f64]) -> Person {
    let mut pos = [DVec3::ZERO; NJ];
    let mut frame = [DQuat::IDENTITY; NJ];
    frame[0] = DQuat::from_scaled_axis(DVec3::new(p[0], p[1], p[2]));
    pos[0] = DVec3::new(p[3], p[4], p[5]);
    for c in 1..NJ {
        let o = bone_offset(c);
        let par = parent(c);
        let f = frame[par] * swing(c, p[o], p[o + 1]);
        frame[c] = f;
        pos[c] = pos[par] + f * (REST_DIR[c] * p[o + 2]);
    }
    pos
}

/// The root frame of a person (columns: left, up, forward) from its positions.
///
/// Up is pelvis -> spine (thorax where that is degenerate), left is the hip line made
/// orthogonal to it; where those are parallel, the shoulder line, then a fixed axis.
pub fn root_frame(person: &Person) -> DMat3 {
    let p0 = person[joint::PELVIS];
    let up = [
        person[joint::SPINE] - p0,
        person[joint::THORAX] - p0,
        DVec3::Y,
    ]
    .into_iter()
    .find(|v| v.length() > 1e-9)
    .unwrap_or(DVec3::Y)
    .normalize();
    let lateral = [
        person[joint::L_HIP] - person[joint::R_HIP],
        person[joint::L_SHOULDER] - person[joint::R_SHOULDER],
        DVec3::X,
        DVec3::Z,
    ];
    let left = lateral
        .into_iter()
        .map(|v| v - up * v.dot(up))
        .find(|v| v.length() > 1e-9)
        .unwrap_or(DVec3::Z)
        .normalize();
    let fwd = left.cross(up);
    DMat3::from_cols(left, up, fwd)
}

/// Inverse kinematics of one person: 17 positions to 54 parameters (exact for FK).
pub fn ik_person(person: &Person, out: &mut [f64]) {
    let rot = DQuat::from_mat3(&root_frame(person)).normalize();
    let rv = rot.to_scaled_axis();
    out[..3].copy_from_slice(&rv.to_array());
    out[3..6].copy_from_slice(&person[0].to_array());
    let mut frame = [DQuat::IDENTITY; NJ];
    // Use the frame FK will rebuild from these numbers, so children stay exact.
    frame[0] = DQuat::from_scaled_axis(rv);
    for c in 1..NJ {
        let par = parent(c);
        let v = frame[par].inverse() * (person[c] - person[par]);
        let len = v.length();
        let (a, b) = if len > 0.0 {
            swing_angles(c, v / len)
        } else {
            (0.0, 0.0)
        };
        let o = bone_offset(c);
        out[o] = a;
        out[o + 1] = b;
        out[o + 2] = len;
        frame[c] = frame[par] * swing(c, a, b);
    }
}

/// Forward kinematics of a pair.
pub fn fk(theta: &Params) -> PosePair {
    PosePair::from_persons(&fk_person(theta.person(0)), &fk_person(theta.person(1)))
}

/// Inverse kinematics of a pair.
pub fn ik(pair: &PosePair) -> Params {
    let mut out = [0.0; NP2];
    ik_person(&pair.person(0), &mut out[..NP]);
    ik_person(&pair.person(1), &mut out[NP..]);
    Params(out)
}

/// Bone directions of one person in their parents' frames, by child joint (index 0 unused).
pub fn local_directions(p: &[f64]) -> [DVec3; NJ] {
    let mut d = [DVec3::ZERO; NJ];
    for (c, dc) in d.iter_mut().enumerate().skip(1) {
        let o = bone_offset(c);
        *dc = swing(c, p[o], p[o + 1]) * REST_DIR[c];
    }
    d
}

/// Bone lengths of a person from positions, by child joint (index 0 is 0).
pub fn bone_lengths(person: &Person) -> [f64; NJ] {
    let mut l = [0.0; NJ];
    for (c, lc) in l.iter_mut().enumerate().skip(1) {
        *lc = (person[c] - person[parent(c)]).length();
    }
    l
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::standing;
    use proptest::prelude::*;

    fn round_trip_error(person: &Person) -> f64 {
        let mut q = [0.0; NP];
        ik_person(person, &mut q);
        let back = fk_person(&q);
        person
            .iter()
            .zip(&back)
            .map(|(a, b)| (*a - *b).length())
            .fold(0.0, f64::max)
    }

    #[test]
    fn standing_round_trips() {
        assert!(round_trip_error(&standing()) < 1e-12);
    }

    #[test]
    fn rest_parameters_give_t_pose_directions() {
        let mut q = [0.0; NP];
        for c in 1..NJ {
            q[bone_offset(c) + 2] = 1.0;
        }
        let p = fk_person(&q);
        assert!((p[joint::L_ELBOW] - p[joint::L_SHOULDER] - DVec3::X).length() < 1e-15);
        assert!((p[joint::R_KNEE] - p[joint::R_HIP] - DVec3::NEG_Y).length() < 1e-15);
    }

    #[test]
    fn antiparallel_bone_round_trips() {
        // A forearm folded straight back onto its upper arm: swing of exactly pi.
        let mut p = standing();
        p[joint::L_WRIST] = p[joint::L_ELBOW] + (p[joint::L_SHOULDER] - p[joint::L_ELBOW]) * 0.8;
        assert!(round_trip_error(&p) < 1e-9);
    }

    #[test]
    fn coincident_joints_round_trip() {
        let mut p = standing();
        p[joint::SPINE] = p[joint::PELVIS];
        p[joint::R_WRIST] = p[joint::R_ELBOW];
        assert!(round_trip_error(&p) < 1e-9);
    }

    proptest! {
        #[test]
        fn positions_params_positions_is_exact(
            coords in proptest::collection::vec(-2.0f64..2.0, NJ * 3)
        ) {
            let mut p = [DVec3::ZERO; NJ];
            for (j, pj) in p.iter_mut().enumerate() {
                *pj = DVec3::new(coords[3 * j], coords[3 * j + 1], coords[3 * j + 2]);
            }
            prop_assert!(round_trip_error(&p) < 1e-9);
        }

        #[test]
        fn perturbed_standing_round_trips(
            noise in proptest::collection::vec(-0.3f64..0.3, NJ * 3),
            angle in -3.0f64..3.0,
        ) {
            let rot = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, -0.2).normalize(), angle);
            let mut p = standing();
            for (j, pj) in p.iter_mut().enumerate() {
                *pj = rot * (*pj + DVec3::new(noise[3 * j], noise[3 * j + 1], noise[3 * j + 2]));
            }
            prop_assert!(round_trip_error(&p) < 1e-9);
        }
    }
}
