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

/// Each person's bone lengths, metres, by child joint (index 0 unused): fixed for a whole run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Skeleton {
    /// `lengths[p][c]`: person `p`'s bone ending at joint `c`, metres (`lengths[p][0]` unused).
    pub lengths: [[f64; NJ]; 2],
}

impl Skeleton {
    /// The bone lengths that parameters `theta` carry.
    pub fn of(theta: &Params) -> Self {
        let mut lengths = [[0.0; NJ]; 2];
        for (p, l) in lengths.iter_mut().enumerate() {
            for (c, lc) in l.iter_mut().enumerate().skip(1) {
                *lc = theta.0[p * NP + bone_offset(c) + 2];
            }
        }
        Skeleton { lengths }
    }

    /// The largest |length - this skeleton's| over the bones of `theta`, metres.
    pub fn max_deviation(&self, theta: &Params) -> f64 {
        let other = Skeleton::of(theta);
        (0..2)
            .flat_map(|p| (1..NJ).map(move |c| (p, c)))
            .map(|(p, c)| (other.lengths[p][c] - self.lengths[p][c]).abs())
            .fold(0.0, f64::max)
    }

    /// `theta` with this skeleton's bone lengths (bone directions and roots kept).
    pub fn refit(&self, theta: &Params) -> Params {
        let mut t = *theta;
        for p in 0..2 {
            for c in 1..NJ {
                t.0[p * NP + bone_offset(c) + 2] = self.lengths[p][c];
            }
        }
        t
    }

    /// Whether every length is finite and positive.
    pub fn is_valid(&self) -> bool {
        self.lengths
            .iter()
            .all(|l| l[1..].iter().all(|x| x.is_finite() && *x > 0.0))
    }
}

/// The pair moved rigidly so that person A's root frame is the world frame: A's pelvis at the
/// origin, A's left/up/forward along +x/+y/+z. The target is invariant under a common rigid
/// motion, so this fixes the gauge for the chain's state, for what is written and for the
/// diagnostics.
pub fn gauge_fix(pair: &PosePair) -> PosePair {
    let rot = DQuat::from_mat3(&root_frame(&pair.person(0)))
        .normalize()
        .inverse();
    let origin = pair.0[joint::PELVIS];
    PosePair(pair.0.map(|p| rot * (p - origin)))
}

/// The parameters of a pair in the gauge of [`gauge_fix`], person A's root exactly zero.
pub fn gauge_params(pair: &PosePair) -> Params {
    let mut t = ik(&gauge_fix(pair));
    t.0[..6].fill(0.0);
    t
}

/// Which of the 108 parameters the chain moves: not person A's root (the gauge), and bone
/// lengths only where `bones` is set.
pub fn free_mask(bones: bool) -> [bool; NP2] {
    let mut m = [true; NP2];
    m[..6].fill(false);
    for p in 0..2 {
        for c in 1..NJ {
            m[p * NP + bone_offset(c) + 2] = bones;
        }
    }
    m
}

/// The chain's coordinates for person B's root rotation: R_B = Q exp(r), with Q the seed's B
/// root rotation, so that the seed sits at r = 0, far from the rotation-vector chart's edge
/// at |r| = pi (a pair facing each other has B turned by pi relative to A: in plain rotation
/// vectors it would sit on that edge). Every other parameter is as [`Params`] has it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Chart {
    /// B's root rotation at the seed: the chart's centre, where the chain's r_B is 0.
    pub q_b: DQuat,
}

impl Chart {
    /// The chart centred on parameters `seed` (in the gauge of [`gauge_params`]).
    pub fn centred_on(seed: &Params) -> Self {
        Chart {
            q_b: DQuat::from_scaled_axis(DVec3::from_slice(&seed.0[NP..NP + 3])).normalize(),
        }
    }

    /// The chart centred on `seed` and the seed in its coordinates (B's root rotation exactly 0).
    pub fn start(seed: &Params) -> (Chart, Params) {
        let c = Chart::centred_on(seed);
        let mut x = c.from_params(seed);
        x.0[NP..NP + 3].fill(0.0);
        (c, x)
    }

    /// The identity chart: chain coordinates are plain parameters.
    pub const IDENTITY: Chart = Chart {
        q_b: DQuat::IDENTITY,
    };

    /// Plain parameters (for FK and the prior) from chain coordinates.
    pub fn to_params(&self, x: &Params) -> Params {
        let mut t = *x;
        let r = DVec3::from_slice(&x.0[NP..NP + 3]);
        let rb = (self.q_b * DQuat::from_scaled_axis(r)).normalize();
        let rb = if rb.w < 0.0 { -rb } else { rb };
        t.0[NP..NP + 3].copy_from_slice(&rb.to_scaled_axis().to_array());
        t
    }

    /// Chain coordinates from plain parameters (the inverse of [`Chart::to_params`] on the
    /// chart's ball).
    pub fn from_params(&self, t: &Params) -> Params {
        let mut x = *t;
        let rb = DQuat::from_scaled_axis(DVec3::from_slice(&t.0[NP..NP + 3]));
        let r = (self.q_b.inverse() * rb).normalize();
        let r = if r.w < 0.0 { -r } else { r };
        x.0[NP..NP + 3].copy_from_slice(&r.to_scaled_axis().to_array());
        x
    }
}

/// log of the Haar (uniform rotation) measure's density in rotation-vector coordinates,
/// 2 (1 - cos |r|) / |r|^2, on the principal ball |r| <= pi (-infinity outside it). Person B's
/// root rotation relative to A is sampled against this reference (in the coordinates of a
/// [`Chart`]; left multiplication keeps Haar measure), so that no orientation of one person
/// relative to the other is favoured by the coordinates.
pub fn log_haar(r: DVec3) -> f64 {
    let a = r.length();
    if a > std::f64::consts::PI || !a.is_finite() {
        return f64::NEG_INFINITY;
    }
    if a < 1e-8 {
        return -a * a / 12.0;
    }
    let h = (0.5 * a).sin() / (0.5 * a);
    2.0 * h.ln()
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
    fn gauge_fix_keeps_the_shape_and_zeroes_a_root() {
        let pair = crate::testutil::facing_pair();
        let t = gauge_params(&pair);
        assert!(t.0[..6].iter().all(|x| *x == 0.0));
        let back = fk(&t);
        // Distances between all joints are those of the input: a rigid motion.
        let mut worst: f64 = 0.0;
        for a in 0..34 {
            for b in 0..34 {
                let d0 = (pair.0[a] - pair.0[b]).length();
                let d1 = (back.0[a] - back.0[b]).length();
                worst = worst.max((d0 - d1).abs());
            }
        }
        assert!(worst < 1e-12, "{worst}");
        assert!(back.0[joint::PELVIS].length() < 1e-15);
    }

    #[test]
    fn refit_sets_every_bone_and_keeps_directions() {
        let pair = crate::testutil::facing_pair();
        let t = gauge_params(&pair);
        let mut sk = Skeleton::of(&t);
        sk.lengths[1][joint::L_ELBOW] = 0.5;
        let r = sk.refit(&t);
        assert_eq!(sk.max_deviation(&r), 0.0);
        let lens = bone_lengths(&fk(&r).person(1));
        assert!((lens[joint::L_ELBOW] - 0.5).abs() < 1e-12);
        let mask = free_mask(false);
        assert_eq!(mask.iter().filter(|m| **m).count(), 108 - 6 - 32);
    }

    #[test]
    fn the_chart_centres_the_seed_and_round_trips() {
        let t = gauge_params(&crate::testutil::facing_pair());
        // A facing pair: B is turned by pi relative to A, on the plain chart's edge.
        assert!((DVec3::from_slice(&t.0[NP..NP + 3]).length() - std::f64::consts::PI).abs() < 1e-9);
        let c = Chart::centred_on(&t);
        let x = c.from_params(&t);
        assert!(DVec3::from_slice(&x.0[NP..NP + 3]).length() < 1e-12);
        let mut y = x;
        y.0[NP] += 0.3;
        y.0[NP + 2] -= 0.2;
        let back = c.from_params(&c.to_params(&y));
        assert!((0..NP2).all(|k| (back.0[k] - y.0[k]).abs() < 1e-12));
        // The same pose either way.
        let p1 = fk(&c.to_params(&x));
        let p0 = fk(&t);
        assert!((0..34).all(|k| (p1.0[k] - p0.0[k]).length() < 1e-12));
    }

    #[test]
    fn haar_density_matches_its_closed_form() {
        assert_eq!(log_haar(DVec3::ZERO), 0.0);
        let r = DVec3::new(0.3, -1.0, 0.5);
        let a: f64 = r.length();
        let h = 2.0 * (1.0 - a.cos()) / (a * a);
        assert!((log_haar(r) - h.ln()).abs() < 1e-12);
        assert_eq!(log_haar(DVec3::new(3.2, 0.0, 0.0)), f64::NEG_INFINITY);
        // Near zero the series agrees with the closed form.
        let s = DVec3::new(1e-9, 0.0, 0.0);
        assert!(log_haar(s).abs() < 1e-16);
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
