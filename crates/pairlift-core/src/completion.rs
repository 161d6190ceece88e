//! Occluded-joint completion (paper sec. 7, Fig. 12): the median pose-pair of the samples
//! nearest to an incomplete observation, deformed onto it by Gaussian-weighted linear blending.
//!
//! Finding the nearest samples is the caller's (retrieval in d_I over what is seen for 2D, D_I3
//! over what is seen for 3D); this module holds the consensus and the deformation, the same for
//! both.

use crate::interaction::{self, Seen};
use crate::skeleton::{NJ2, PosePair};
use glam::{DVec2, DVec3};

/// Nearest samples the consensus is taken over (the paper's default).
pub const NEAREST: usize = 100;
/// Default width of the blending Gaussian, metres (see [`deform`]).
pub const BLEND_SIGMA: f64 = 0.2;

/// The coordinate-wise median of pose-pairs given in one frame (each joint's x, y and z apart;
/// the lower middle for an even count), `None` for no pairs.
pub fn median_pair(pairs: &[PosePair]) -> Option<PosePair> {
    if pairs.is_empty() {
        return None;
    }
    let mut col = vec![0.0; pairs.len()];
    let mut out = PosePair([DVec3::ZERO; NJ2]);
    for (j, o) in out.0.iter_mut().enumerate() {
        for axis in 0..3 {
            for (c, p) in col.iter_mut().zip(pairs) {
                *c = p.0[j][axis];
            }
            let mid = (col.len() - 1) / 2;
            let (_, m, _) = col.select_nth_unstable_by(mid, f64::total_cmp);
            o[axis] = *m;
        }
    }
    Some(out)
}

/// `median` deformed onto `targets` at the seen joints: each seen joint moves to its target,
/// each hidden joint by the Gaussian-weighted mean of the seen joints' displacements, weight
/// exp(-|m_h - m_j|^2 / (2 sigma^2)) by distance in the median (computed relative to the nearest
/// seen joint, so that a far hidden joint still follows its nearest seen ones). Targets of
/// hidden joints are not read. Needs at least one seen joint.
pub fn deform(median: &PosePair, targets: &[DVec3; NJ2], seen: &Seen, sigma: f64) -> PosePair {
    let m = &median.0;
    let disp: [DVec3; NJ2] = std::array::from_fn(|j| targets[j] - m[j]);
    let inv = 1.0 / (2.0 * sigma * sigma);
    PosePair(std::array::from_fn(|h| {
        if seen[h] {
            return targets[h];
        }
        let d2 = |j: usize| (m[h] - m[j]).length_squared();
        let near = (0..NJ2)
            .filter(|j| seen[*j])
            .map(d2)
            .fold(f64::INFINITY, f64::min);
        let (mut sum, mut wsum) = (DVec3::ZERO, 0.0);
        for j in (0..NJ2).filter(|j| seen[*j]) {
            // The nearest seen joints weigh 1 exactly, so that a tiny sigma (inv infinite)
            // leaves them alone instead of 0 x infinity.
            let e = d2(j) - near;
            let w = if e <= 0.0 { 1.0 } else { (-e * inv).exp() };
            sum += w * disp[j];
            wsum += w;
        }
        m[h] + sum / wsum
    }))
}

/// The similarity of the image plane taking `from`'s seen points onto `to`'s (least squares,
/// no reflection): `x -> c_to + m (x - c_from)`, m a complex number as (s cos, s sin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Similarity2 {
    c_from: DVec2,
    c_to: DVec2,
    m: DVec2,
}

impl Similarity2 {
    /// The fit over the seen points; `None` where `from`'s seen points coincide.
    pub fn fit(from: &[DVec2; NJ2], to: &[DVec2; NJ2], seen: &Seen) -> Option<Self> {
        let n = seen.iter().filter(|s| **s).count() as f64;
        let centroid = |x: &[DVec2; NJ2]| {
            x.iter()
                .zip(seen)
                .filter(|(_, s)| **s)
                .map(|(p, _)| *p)
                .sum::<DVec2>()
                / n
        };
        let (c_from, c_to) = (centroid(from), centroid(to));
        let on = |x: &[DVec2; NJ2], c: DVec2| -> [DVec2; NJ2] {
            std::array::from_fn(|k| if seen[k] { x[k] - c } else { DVec2::ZERO })
        };
        let m = interaction::align(&on(to, c_to), &on(from, c_from));
        (m.length() > 0.0 && m.is_finite()).then_some(Similarity2 { c_from, c_to, m })
    }

    /// The image of `x`.
    pub fn apply(&self, x: DVec2) -> DVec2 {
        self.c_to + self.m.rotate(x - self.c_from)
    }

    /// The preimage of `y`.
    pub fn invert(&self, y: DVec2) -> DVec2 {
        let inv = DVec2::new(self.m.x, -self.m.y) / self.m.length_squared();
        self.c_from + inv.rotate(y - self.c_to)
    }

    /// The scale factor (target units per source unit).
    pub fn scale(&self) -> f64 {
        self.m.length()
    }
}

/// A 2D observation completed: the 3D consensus deformed so that its orthographic image
/// (x, y of the camera axes) meets the seen points, and its image mapped back into the
/// observation's units.
#[derive(Clone, Debug, PartialEq)]
pub struct Completed2d {
    /// The completed pose-pair, in the consensus' camera axes and metres.
    pub pair: PosePair,
    /// The completed 2D points, in the observation's units; seen points are the observation's.
    pub points: [DVec2; NJ2],
}

/// Completes a 2D observation (`obs`, camera plane, y up; `seen` its seen points) from the
/// consensus `median` of the nearest samples, placed in the observation's camera (x right,
/// y up, z towards the camera, as [`crate::retrieval::place_seen`] gives them): the similarity
/// from the observation to the median's image on the seen points sets each seen joint's target
/// (its mapped point, the median's depth), [`deform`] moves the rest. `None` where the seen
/// points coincide.
pub fn complete_2d(
    median: &PosePair,
    obs: &[DVec2; NJ2],
    seen: &Seen,
    sigma: f64,
) -> Option<Completed2d> {
    let image: [DVec2; NJ2] = median.0.map(|p| p.truncate());
    let t = Similarity2::fit(obs, &image, seen)?;
    let targets: [DVec3; NJ2] = std::array::from_fn(|j| {
        if seen[j] {
            t.apply(obs[j]).extend(median.0[j].z)
        } else {
            median.0[j]
        }
    });
    let pair = deform(median, &targets, seen, sigma);
    let points = std::array::from_fn(|j| {
        if seen[j] {
            obs[j]
        } else {
            t.invert(pair.0[j].truncate())
        }
    });
    Some(Completed2d { pair, points })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interaction::ALL_SEEN;
    use proptest::prelude::*;

    fn pair_from(f: impl Fn(usize) -> DVec3) -> PosePair {
        PosePair(std::array::from_fn(f))
    }

    #[test]
    fn median_is_coordinatewise() {
        let pairs: Vec<PosePair> = [3.0, -1.0, 7.0, 2.0]
            .iter()
            .map(|x| pair_from(|j| DVec3::new(*x, j as f64 * x, -x)))
            .collect();
        let m = median_pair(&pairs).unwrap();
        // Sorted x: -1, 2, 3, 7 -> lower middle 2; -x sorted: -7, -3, -2, 1 -> -3.
        assert_eq!(m.0[0], DVec3::new(2.0, 0.0, -3.0));
        assert_eq!(m.0[5].y, 10.0);
        assert!(median_pair(&[]).is_none());
    }

    #[test]
    fn deform_moves_seen_to_targets_and_hidden_with_neighbours() {
        let m = pair_from(|j| DVec3::new(j as f64 * 0.1, 0.0, 0.0));
        let mut seen = ALL_SEEN;
        seen[10] = false;
        // A uniform shift of the seen joints moves the hidden one by as much.
        let shift = DVec3::new(0.3, -0.2, 0.1);
        let targets = m.0.map(|p| p + shift);
        let d = deform(&m, &targets, &seen, BLEND_SIGMA);
        assert!((d.0[10] - (m.0[10] + shift)).length() < 1e-12);
        // Only joint 11 (0.1 m away) moves: the hidden joint follows it more than joint 30's
        // far-away move would pull it.
        let mut t = m.0;
        t[11].y += 1.0;
        let d = deform(&m, &t, &seen, 0.1);
        assert!(d.0[10].y > 0.2 && d.0[10].y < 1.0, "{}", d.0[10].y);
        let mut t = m.0;
        t[30].y += 1.0;
        let d = deform(&m, &t, &seen, 0.1);
        assert!(d.0[10].y.abs() < 1e-6);
        // A hidden joint far from every seen one still gets a finite position.
        let mut far = m;
        far.0[10] = DVec3::splat(1e3);
        let d = deform(&far, &targets, &seen, 0.05);
        assert!(d.0[10].is_finite());
    }

    proptest! {
        #[test]
        fn similarity_round_trips_and_complete_keeps_seen(
            s in 0.1f64..10.0, a in -3.0f64..3.0, tx in -50.0f64..50.0, ty in -50.0f64..50.0,
            hide in proptest::collection::vec(0usize..NJ2, 0..12),
        ) {
            let m = pair_from(|j| DVec3::new((j % 7) as f64 * 0.13, (j / 7) as f64 * 0.21, (j % 3) as f64 * 0.05));
            let r = DVec2::from_angle(a) * s;
            // The observation is the median's image under a similarity: completion gives it back
            // exactly, hidden points included.
            let obs: [DVec2; NJ2] = m.0.map(|p| r.rotate(p.truncate()) + DVec2::new(tx, ty));
            let mut seen = ALL_SEEN;
            for h in hide {
                seen[h] = false;
            }
            prop_assume!(seen.iter().filter(|x| **x).count() >= 3);
            let t = Similarity2::fit(&obs, &m.0.map(|p| p.truncate()), &seen).unwrap();
            prop_assert!((t.scale() - 1.0 / s).abs() < 1e-9 / s);
            let c = complete_2d(&m, &obs, &seen, BLEND_SIGMA).unwrap();
            for (j, o) in obs.iter().enumerate() {
                prop_assert!((c.points[j] - *o).length() < 1e-7 * (1.0 + s), "joint {}", j);
                prop_assert!((c.pair.0[j] - m.0[j]).length() < 1e-7, "joint {}", j);
                prop_assert!((t.invert(t.apply(*o)) - *o).length() < 1e-9 * (1.0 + s + tx.abs() + ty.abs()));
            }
        }
    }
}
