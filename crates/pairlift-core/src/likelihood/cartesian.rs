//! The Cartesian 2D dissimilarity of the paper's Fig. 9: the mean joint distance between an
//! annotation and a projection after the same similarity alignment d_I uses.

use super::Dissimilarity;
use crate::interaction::{self, Ic};
use crate::knowledge::Entry;
use crate::skeleton::NJ2;
use glam::DVec2;

/// Mean distance of the 34 joints, the projection aligned onto the annotation (Umeyama, as
/// d_I), in normalised units (both sides have unit RMS radius).
#[derive(Clone, Copy, Debug, Default)]
pub struct Cartesian;

/// The alignment `m` of [`interaction::align`] from the prepared denominator `qq` (same bits).
fn align_with(p: &[DVec2; NJ2], q: &[DVec2; NJ2], qq: f64) -> DVec2 {
    let (mut a, mut b) = (0.0, 0.0);
    for (pi, qi) in p.iter().zip(q) {
        a += qi.dot(*pi);
        b += qi.perp_dot(*pi);
    }
    if qq <= 0.0 {
        DVec2::ZERO
    } else {
        DVec2::new(a, b) / qq
    }
}

/// The summed joint distance, or `None` once a partial sum exceeds `limit` (the terms are
/// non-negative and rounded addition is monotone, so a partial sum bounds the total).
fn joint_sum(p: &[DVec2; NJ2], q: &[DVec2; NJ2], m: DVec2, limit: f64) -> Option<f64> {
    let mut sum = 0.0;
    for (pi, qi) in p.iter().zip(q) {
        sum += (*pi - m.rotate(*qi)).length();
        if sum > limit {
            return None;
        }
    }
    Some(sum)
}

impl Dissimilarity for Cartesian {
    type Annotation = ();
    type Query = ();
    fn name(&self) -> &str {
        super::DissimilarityKind::Cartesian.name()
    }
    fn prepare_annotation(&self, _: &Entry) {}
    fn prepare_query(&self, _: &interaction::Query) {}
    fn dissimilarity(&self, p: &Ic, q: &Ic) -> f64 {
        let m = interaction::align(&p.pts, &q.pts);
        joint_sum(&p.pts, &q.pts, m, f64::INFINITY).unwrap_or(f64::INFINITY) / NJ2 as f64
    }
    fn dissimilarity_within(
        &self,
        p: &Entry,
        _: &(),
        q: &interaction::Query,
        _: &(),
        bound: f64,
    ) -> Option<f64> {
        let m = align_with(&p.ic.pts, &q.ic.pts, q.qq);
        // Slack far above the rounding of the limit and of the division (as d_I's pruning).
        let limit = (bound + bound.abs() * 1e-12 + 1e-200) * NJ2 as f64 * (1.0 + 1e-12);
        joint_sum(&p.ic.pts, &q.ic.pts, m, limit).map(|s| s / NJ2 as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knowledge::{KnowledgeBase, pixels_to_camera};
    use crate::testutil::facing_pair;

    fn ic_of(pts: &[DVec2; NJ2]) -> Ic {
        Ic::from_raw(pts).unwrap()
    }

    fn flat(pair: &crate::skeleton::PosePair) -> [DVec2; NJ2] {
        pair.0.map(|p| DVec2::new(p.x, p.y))
    }

    #[test]
    fn zero_under_similarity_and_hand_checked_otherwise() {
        let p = flat(&facing_pair());
        let rot = DVec2::from_angle(0.7) * 3.0;
        let q = p.map(|x| rot.rotate(x) + DVec2::new(5.0, -2.0));
        assert!(Cartesian.dissimilarity(&ic_of(&p), &ic_of(&q)) < 1e-12);
        // Moving one joint of a unit-RMS pose by t moves it by about t / 34 on average; check
        // the value against a direct evaluation after the alignment.
        let (pn, mut qn) = (ic_of(&p), ic_of(&p));
        qn.pts[3] += DVec2::new(0.3, 0.0);
        let m = interaction::align(&pn.pts, &qn.pts);
        let direct: f64 = (0..NJ2)
            .map(|j| (pn.pts[j] - m.rotate(qn.pts[j])).length())
            .sum::<f64>()
            / NJ2 as f64;
        let d = Cartesian.dissimilarity(&pn, &qn);
        assert_eq!(d, direct);
        assert!(
            d > 0.3 / NJ2 as f64 * 0.5 && d < 0.3 * 2.0 / NJ2 as f64 * 2.0,
            "{d}"
        );
    }

    #[test]
    fn pruned_value_equals_reference_and_prunes_only_above_bound() {
        let pair = facing_pair();
        let seqs = vec![crate::knowledge::Sequence {
            name: "s".into(),
            frames: (0..6)
                .map(|k| {
                    let mut persons = [[DVec2::ZERO; crate::skeleton::NJ]; 2];
                    for (i, p) in pair.0.iter().enumerate() {
                        persons[i / crate::skeleton::NJ][i % crate::skeleton::NJ] =
                            DVec2::new(p.x + 0.02 * k as f64 * (i as f64).sin(), -p.y) * 100.0;
                    }
                    crate::knowledge::Frame::new(k, persons)
                })
                .collect(),
        }];
        let kb = KnowledgeBase::new(&seqs).unwrap();
        let q = interaction::Query::new(ic_of(&pixels_to_camera(&seqs[0].frames[2].persons)));
        for e in kb.entries() {
            let d = Cartesian.dissimilarity(&e.ic, &q.ic);
            assert_eq!(Cartesian.dissimilarity_within(e, &(), &q, &(), d), Some(d));
            assert_eq!(
                Cartesian.dissimilarity_within(e, &(), &q, &(), f64::INFINITY),
                Some(d)
            );
            if d > 1e-9 {
                assert_eq!(
                    Cartesian.dissimilarity_within(e, &(), &q, &(), d * 0.5),
                    None
                );
            }
        }
    }
}
