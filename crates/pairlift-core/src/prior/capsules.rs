//! Interpenetration eta (eq. 2): bones as capsules, the sum of penetration depths over pairs.
//!
//! The segment-segment distance is written by hand (Ericson, "Real-Time Collision Detection",
//! sec. 5.1.9) rather than taken from parry3d: for 32 capsules the whole sum is one small loop of
//! closed-form distances. Measured on this machine (release): 15 us for the whole sum over the
//! 414 pairs of a pose-pair, against 411 us for parry3d's general contact query over 32 capsules
//! (which also costs 24 s of build). The tests check it against a brute-force minimum over
//! sampled points.

use crate::skeleton::{NJ, NJ2, PosePair, joint::*, parent};
use glam::DVec3;

/// Capsule radius of each bone, by child joint, metres (index 0 unused).
///
/// Set by this project from adult segment girths (about half the segment's smaller diameter),
/// then narrowed so that the CMU salsa dancers' own poses hardly penetrate themselves
/// (tests/salsa_prior.rs reports the measured eta).
pub const RADIUS: [f64; NJ] = {
    let mut r = [0.0; NJ];
    r[R_HIP] = 0.07;
    r[L_HIP] = 0.07;
    r[R_KNEE] = 0.065;
    r[L_KNEE] = 0.065;
    r[R_ANKLE] = 0.045;
    r[L_ANKLE] = 0.045;
    r[SPINE] = 0.08;
    r[THORAX] = 0.09;
    r[NECK] = 0.05;
    r[HEAD] = 0.08;
    r[L_SHOULDER] = 0.05;
    r[R_SHOULDER] = 0.05;
    r[L_ELBOW] = 0.04;
    r[R_ELBOW] = 0.04;
    r[L_WRIST] = 0.03;
    r[R_WRIST] = 0.03;
    r
};

/// Which pairs of bones of one person are tested against each other.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SelfPairs {
    /// SPEC 7: every pair that shares no joint.
    SharedJoint,
    /// Also skip pairs joined through one bone (e.g. a thigh and the pelvis -> spine bone):
    /// their capsules overlap at rest for any realistic radii.
    OneBoneApart,
}

/// The capsule pairs of a pose-pair, fixed once.
#[derive(Clone, Debug)]
pub struct Capsules {
    /// (bone a, bone b) as child joint indices into the 34 joints.
    pairs: Vec<(u8, u8)>,
    radius: [f64; NJ2],
    rule: SelfPairs,
}

fn joints_of(c: usize) -> [usize; 2] {
    [parent(c % NJ) + (c / NJ) * NJ, c]
}

fn adjacent(a: [usize; 2], b: [usize; 2]) -> bool {
    a.iter().any(|x| b.contains(x))
}

impl Capsules {
    /// The capsules of both persons with [`RADIUS`], pairs chosen by `rule` within a person and
    /// all pairs between the persons.
    pub fn new(rule: SelfPairs) -> Self {
        let bones: Vec<usize> = (1..NJ).chain(NJ + 1..NJ2).collect();
        let mut pairs = Vec::new();
        for (x, &a) in bones.iter().enumerate() {
            for &b in &bones[x + 1..] {
                let (ja, jb) = (joints_of(a), joints_of(b));
                if a / NJ == b / NJ {
                    if adjacent(ja, jb) {
                        continue;
                    }
                    if rule == SelfPairs::OneBoneApart {
                        let joined = bones.iter().any(|&c| {
                            let jc = joints_of(c);
                            c / NJ == a / NJ
                                && c != a
                                && c != b
                                && adjacent(jc, ja)
                                && adjacent(jc, jb)
                        });
                        if joined {
                            continue;
                        }
                    }
                }
                pairs.push((a as u8, b as u8));
            }
        }
        let mut radius = [0.0; NJ2];
        for (k, r) in radius.iter_mut().enumerate() {
            *r = RADIUS[k % NJ];
        }
        Capsules {
            pairs,
            radius,
            rule,
        }
    }

    /// The rule for pairs within a person.
    pub fn rule(&self) -> SelfPairs {
        self.rule
    }

    /// The number of capsule pairs tested.
    pub fn n_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// eta: the sum of penetration depths (metres) over the tested pairs.
    pub fn penetration(&self, pair: &PosePair) -> f64 {
        self.pairs
            .iter()
            .map(|&(a, b)| self.depth(pair, a as usize, b as usize))
            .sum()
    }

    #[inline]
    fn depth(&self, pair: &PosePair, a: usize, b: usize) -> f64 {
        let j = &pair.0;
        let [pa, ca] = joints_of(a);
        let [pb, cb] = joints_of(b);
        let d = segment_distance(j[pa], j[ca], j[pb], j[cb]);
        (self.radius[a] + self.radius[b] - d).max(0.0)
    }

    /// The penetrating pairs as (bone a, bone b, depth), bones named by their child joint (0..34).
    pub fn penetrating(&self, pair: &PosePair) -> Vec<(usize, usize, f64)> {
        self.pairs
            .iter()
            .map(|&(a, b)| {
                (
                    a as usize,
                    b as usize,
                    self.depth(pair, a as usize, b as usize),
                )
            })
            .filter(|x| x.2 > 0.0)
            .collect()
    }
}

/// The distance between segments p1-q1 and p2-q2 (Ericson's closest-point algorithm).
pub fn segment_distance(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> f64 {
    const EPS: f64 = 1e-18;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    let (s, t);
    if a <= EPS && e <= EPS {
        return r.length();
    }
    if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > EPS * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    ((p1 + d1 * s) - (p2 + d2 * t)).length()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{facing_pair, standing};
    use proptest::prelude::*;

    #[test]
    fn hand_computed_distances() {
        let v = DVec3::new;
        // Crossing perpendicular segments 0.3 apart in z.
        assert!(
            (segment_distance(
                v(-1., 0., 0.),
                v(1., 0., 0.),
                v(0., -1., 0.3),
                v(0., 1., 0.3)
            ) - 0.3)
                .abs()
                < 1e-15
        );
        // Parallel, overlapping: their gap.
        assert!(
            (segment_distance(
                v(0., 0., 0.),
                v(1., 0., 0.),
                v(0.5, 0.2, 0.),
                v(2., 0.2, 0.)
            ) - 0.2)
                .abs()
                < 1e-15
        );
        // Collinear, apart: end to end.
        assert!(
            (segment_distance(v(0., 0., 0.), v(1., 0., 0.), v(1.5, 0., 0.), v(2., 0., 0.)) - 0.5)
                .abs()
                < 1e-15
        );
        // A point against a segment.
        assert!(
            (segment_distance(v(0., 1., 0.), v(0., 1., 0.), v(-1., 0., 0.), v(1., 0., 0.)) - 1.0)
                .abs()
                < 1e-15
        );
    }

    #[test]
    fn capsule_depth_by_hand() {
        // Two persons' forearms crossing 0.05 m apart: radii 0.03 + 0.03 -> depth 0.01.
        let mut pair = facing_pair();
        let v = DVec3::new;
        pair.0[L_ELBOW] = v(0.0, 3.0, -0.5);
        pair.0[L_WRIST] = v(0.0, 3.0, 0.5);
        pair.0[NJ + R_ELBOW] = v(-0.5, 3.05, 0.0);
        pair.0[NJ + R_WRIST] = v(0.5, 3.05, 0.0);
        let caps = Capsules::new(SelfPairs::OneBoneApart);
        let base = {
            let mut p = pair;
            p.0[NJ + R_ELBOW] = v(-0.5, 9.0, 0.0);
            p.0[NJ + R_WRIST] = v(0.5, 9.0, 0.0);
            caps.penetration(&p)
        };
        assert!((caps.penetration(&pair) - base - 0.01).abs() < 1e-12);
    }

    #[test]
    fn pair_counts() {
        // 16 bones a person: 120 pairs within, minus those sharing a joint; 256 between.
        let spec = Capsules::new(SelfPairs::SharedJoint);
        let shared: usize = (1..NJ)
            .map(|c| {
                let deg = |j: usize| (1..NJ).filter(|&k| parent(k) == j || k == j).count();
                let [p, ch] = joints_of(c);
                deg(p) + deg(ch) - 2
            })
            .sum::<usize>()
            / 2;
        assert_eq!(spec.n_pairs(), 2 * (120 - shared) + 256);
        assert!(Capsules::new(SelfPairs::OneBoneApart).n_pairs() < spec.n_pairs());
    }

    #[test]
    fn a_standing_person_does_not_penetrate_itself() {
        let s = standing();
        let far = s.map(|p| p + DVec3::new(5.0, 0.0, 0.0));
        let pair = PosePair::from_persons(&s, &far);
        let caps = Capsules::new(SelfPairs::OneBoneApart);
        assert_eq!(caps.penetrating(&pair), vec![]);
        assert_eq!(
            Capsules::new(SelfPairs::OneBoneApart).penetration(&pair),
            0.0
        );
    }

    proptest! {
        #[test]
        fn distance_matches_brute_force(c in proptest::collection::vec(-1.0f64..1.0, 12)) {
            let v = |k: usize| DVec3::new(c[k], c[k + 1], c[k + 2]);
            let (p1, q1, p2, q2) = (v(0), v(3), v(6), v(9));
            let d = segment_distance(p1, q1, p2, q2);
            let n = 200;
            let mut best = f64::INFINITY;
            for i in 0..=n {
                let a = p1.lerp(q1, i as f64 / n as f64);
                for k in 0..=n {
                    best = best.min((a - p2.lerp(q2, k as f64 / n as f64)).length());
                }
            }
            // The sampled minimum is above the true one by at most half a sample step.
            let step = ((q1 - p1).length() + (q2 - p2).length()) / n as f64;
            prop_assert!(d <= best + 1e-12 && d >= best - step, "{d} vs {best}");
        }
    }
}
