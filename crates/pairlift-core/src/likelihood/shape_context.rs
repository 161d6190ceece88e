//! The 2D shape-context dissimilarity of the paper's Fig. 9 (Belongie et al. 2002, [45]).
//!
//! Each of the 34 joints gets a log-polar histogram of where the other 33 joints lie: 5 radial
//! bins, log-spaced from 1/8 to 2 of the pose-pair's mean pairwise joint distance (nearer and
//! farther joints go to the first and last bin), times 12 angular bins in image axes (the
//! annotations and the projections are both upright, so no rotation is factored out). The
//! cost is the chi-squared distance of corresponding joints' histograms, normalised to [0, 1]
//! and averaged over the joints. Written by hand: no crate computes shape contexts.

use super::Dissimilarity;
use crate::interaction::{self, Ic};
use crate::knowledge::Entry;
use crate::skeleton::NJ2;
use glam::DVec2;
use std::f64::consts::PI;

/// Radial bins.
pub const RADIAL: usize = 5;
/// Angular bins.
pub const ANGULAR: usize = 12;
/// Bins a histogram.
pub const BINS: usize = RADIAL * ANGULAR;
/// Innermost and outermost radial edges, in mean pairwise distances.
pub const R_INNER: f64 = 0.125;
pub const R_OUTER: f64 = 2.0;
/// Joints each histogram counts.
const OTHERS: usize = NJ2 - 1;

/// `T[h][g] = h g / (h + g)`: with it, chi^2 = 1/2 sum (h - g)^2 / (h + g) over the bins of
/// one histogram pair equals `OTHERS - 2 sum T[h][g]`, and only bins both histograms occupy
/// contribute to the sum.
const T: [[f64; OTHERS + 1]; OTHERS + 1] = {
    let mut t = [[0.0; OTHERS + 1]; OTHERS + 1];
    let mut h = 1;
    while h <= OTHERS {
        let mut g = 1;
        while g <= OTHERS {
            t[h][g] = (h * g) as f64 / (h + g) as f64;
            g += 1;
        }
        h += 1;
    }
    t
};

/// The 34 histograms of a 2D pose-pair, with a bit mask of each one's occupied bins.
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeDescriptor {
    masks: [u64; NJ2],
    counts: [[u8; BINS]; NJ2],
}

impl ShapeDescriptor {
    /// The shape context of 34 points (any position and scale; rotation matters).
    pub fn of(pts: &[DVec2; NJ2]) -> Self {
        let mut mean = 0.0;
        for i in 0..NJ2 {
            for j in i + 1..NJ2 {
                mean += (pts[j] - pts[i]).length();
            }
        }
        mean /= (NJ2 * OTHERS / 2) as f64;
        // Squared interior radial edges; all points coincident: everything in the first bin.
        let ratio = R_OUTER / R_INNER;
        let edges2: [f64; RADIAL - 1] = std::array::from_fn(|k| {
            let e = mean * R_INNER * ratio.powf((k + 1) as f64 / (RADIAL - 1) as f64);
            e * e
        });
        let mut d = ShapeDescriptor {
            masks: [0; NJ2],
            counts: [[0; BINS]; NJ2],
        };
        let sector = 2.0 * PI / ANGULAR as f64;
        for i in 0..NJ2 {
            for j in i + 1..NJ2 {
                let v = pts[j] - pts[i];
                let r2 = v.length_squared();
                let ring = edges2.iter().filter(|e| r2 >= **e).count();
                let a = ((v.y.atan2(v.x) + PI) / sector).floor();
                let a = if a.is_finite() {
                    (a as usize).min(ANGULAR - 1)
                } else {
                    0
                };
                // Seen from j, i lies in the opposite sector of the same ring.
                let (bij, bji) = (
                    ring * ANGULAR + a,
                    ring * ANGULAR + (a + ANGULAR / 2) % ANGULAR,
                );
                d.counts[i][bij] += 1;
                d.counts[j][bji] += 1;
                d.masks[i] |= 1 << bij;
                d.masks[j] |= 1 << bji;
            }
        }
        d
    }

    /// The histogram of joint `j` (33 counts in [`BINS`] bins, ring-major).
    pub fn histogram(&self, j: usize) -> &[u8; BINS] {
        &self.counts[j]
    }
}

/// The cost of two descriptors, or `None` once a partial sum proves it above `bound` (every
/// joint's term is non-negative and rounded addition is monotone).
pub fn cost_within(a: &ShapeDescriptor, b: &ShapeDescriptor, bound: f64) -> Option<f64> {
    let norm = (OTHERS * NJ2) as f64;
    let limit = (bound + bound.abs() * 1e-12 + 1e-200) * norm * (1.0 + 1e-12);
    let mut sum = 0.0;
    for i in 0..NJ2 {
        let (ca, cb) = (&a.counts[i], &b.counts[i]);
        let mut m = a.masks[i] & b.masks[i];
        let mut s = 0.0;
        while m != 0 {
            let k = m.trailing_zeros() as usize;
            s += T[ca[k] as usize][cb[k] as usize];
            m &= m - 1;
        }
        sum += (OTHERS as f64 - 2.0 * s).max(0.0);
        if sum > limit {
            return None;
        }
    }
    Some(sum / norm)
}

/// The 2D shape-context dissimilarity (see the module docs), in [0, 1].
#[derive(Clone, Copy, Debug, Default)]
pub struct ShapeContext2d;

impl Dissimilarity for ShapeContext2d {
    type Annotation = ShapeDescriptor;
    type Query = ShapeDescriptor;
    fn name(&self) -> &str {
        super::DissimilarityKind::ShapeContext.name()
    }
    fn prepare_annotation(&self, p: &Entry) -> ShapeDescriptor {
        ShapeDescriptor::of(&p.ic.pts)
    }
    fn prepare_query(&self, q: &interaction::Query) -> ShapeDescriptor {
        ShapeDescriptor::of(&q.ic.pts)
    }
    fn dissimilarity(&self, p: &Ic, q: &Ic) -> f64 {
        let (a, b) = (ShapeDescriptor::of(&p.pts), ShapeDescriptor::of(&q.pts));
        cost_within(&a, &b, f64::INFINITY).unwrap_or(f64::INFINITY)
    }
    fn dissimilarity_within(
        &self,
        _: &Entry,
        pa: &ShapeDescriptor,
        _: &interaction::Query,
        qa: &ShapeDescriptor,
        bound: f64,
    ) -> Option<f64> {
        cost_within(pa, qa, bound)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::facing_pair;
    use rand::{RngExt, SeedableRng};

    /// chi^2 straight from its definition, over every bin (the oracle for the mask trick).
    fn naive(a: &ShapeDescriptor, b: &ShapeDescriptor) -> f64 {
        let mut total = 0.0;
        for j in 0..NJ2 {
            let (h, g) = (a.histogram(j), b.histogram(j));
            let mut c = 0.0;
            for k in 0..BINS {
                let (x, y) = (h[k] as f64, g[k] as f64);
                if x + y > 0.0 {
                    c += 0.5 * (x - y) * (x - y) / (x + y);
                }
            }
            total += c / OTHERS as f64;
        }
        total / NJ2 as f64
    }

    fn flat(seed: u64) -> [DVec2; NJ2] {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let base = facing_pair();
        std::array::from_fn(|k| {
            DVec2::new(base.0[k].x, base.0[k].y)
                + DVec2::new(rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1))
        })
    }

    #[test]
    fn each_histogram_counts_the_other_33_joints() {
        let d = ShapeDescriptor::of(&flat(1));
        for j in 0..NJ2 {
            assert_eq!(
                d.histogram(j).iter().map(|c| *c as usize).sum::<usize>(),
                33
            );
        }
    }

    #[test]
    fn hand_checked_bins() {
        // Joint 0 at the origin, the 33 others together up-left, far beyond twice the mean
        // pairwise distance (33 x 70.7 / 561 = 4.2): from the origin at 135 degrees, sector
        // floor((135 + 180) / 30) = 10 of the outer ring.
        let mut pts = [DVec2::new(-50.0, 50.0); NJ2];
        pts[0] = DVec2::ZERO;
        let d = ShapeDescriptor::of(&pts);
        assert_eq!(d.histogram(0)[4 * ANGULAR + 10], 33);
        // Seen from a far joint, the origin lies at -45 degrees: sector floor(135 / 30) = 4.
        assert_eq!(d.histogram(5)[4 * ANGULAR + 4], 1);
        // The coincident far joints see each other in the first ring.
        assert_eq!(d.histogram(5)[..ANGULAR].iter().sum::<u8>(), 32);
    }

    #[test]
    fn cost_matches_the_definition_and_is_zero_for_the_same_shape() {
        for seed in 0..20 {
            let (a, b) = (
                ShapeDescriptor::of(&flat(seed)),
                ShapeDescriptor::of(&flat(seed + 100)),
            );
            let c = cost_within(&a, &b, f64::INFINITY).unwrap();
            assert!((c - naive(&a, &b)).abs() < 1e-12, "{c} {}", naive(&a, &b));
            assert!(c > 0.0 && c <= 1.0);
            assert_eq!(cost_within(&a, &a, f64::INFINITY), Some(0.0));
            assert_eq!(cost_within(&a, &b, c), Some(c));
            assert_eq!(cost_within(&a, &b, c * 0.9), None);
        }
    }

    #[test]
    fn disjoint_histograms_cost_one() {
        // Two shapes whose every joint sees the others in different bins: left vs right line.
        let a: [DVec2; NJ2] = std::array::from_fn(|k| DVec2::new(k as f64, 0.0));
        let b: [DVec2; NJ2] = std::array::from_fn(|k| DVec2::new(0.0, k as f64));
        let (da, db) = (ShapeDescriptor::of(&a), ShapeDescriptor::of(&b));
        assert_eq!(cost_within(&da, &db, f64::INFINITY), Some(1.0));
    }

    #[test]
    fn invariant_to_translation_and_scale() {
        let p = flat(7);
        let q = p.map(|x| x * 2.0 + DVec2::new(3.0, -1.5));
        let (a, b) = (ShapeDescriptor::of(&p), ShapeDescriptor::of(&q));
        assert!(cost_within(&a, &b, f64::INFINITY).unwrap() < 0.01);
        let ic_p = Ic::from_raw(&p).unwrap();
        let ic_q = Ic::from_raw(&q).unwrap();
        assert!(ShapeContext2d.dissimilarity(&ic_p, &ic_q) < 0.01);
    }
}
