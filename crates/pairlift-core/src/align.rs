//! Rigid alignment of pose-pairs (Kabsch) and SPEC 8's D_C on plain pose-pairs: what the
//! sampler needs to say how far a move or a chain travelled; the evaluation builds on it.

use crate::skeleton::{NJ2, PosePair};
use glam::{DMat3, DVec3};
use nalgebra::{Matrix3, Vector3};

/// The rigid (rotation + translation, no scale, no reflection) least-squares map of `s` onto
/// `g` (Kabsch), as a rotation applied to s's centred points.
pub fn kabsch(g_centred: &[DVec3; NJ2], s_centred: &[DVec3; NJ2]) -> DMat3 {
    let mut h = Matrix3::<f64>::zeros();
    for (a, b) in s_centred.iter().zip(g_centred) {
        h += Vector3::new(a.x, a.y, a.z) * Vector3::new(b.x, b.y, b.z).transpose();
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return DMat3::IDENTITY;
    };
    let v = vt.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v
        * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, if d == 0.0 { 1.0 } else { d }))
        * u.transpose();
    DMat3::from_cols_array(&[
        r[(0, 0)],
        r[(1, 0)],
        r[(2, 0)],
        r[(0, 1)],
        r[(1, 1)],
        r[(2, 1)],
        r[(0, 2)],
        r[(1, 2)],
        r[(2, 2)],
    ])
}

/// A pose-pair's joints minus their centroid.
pub fn centred(p: &PosePair) -> [DVec3; NJ2] {
    let c = p.0.iter().copied().sum::<DVec3>() / NJ2 as f64;
    p.0.map(|x| x - c)
}

/// D_C (SPEC 8): mean joint distance after the rigid alignment of `s` onto `g`, metres.
pub fn d_c(g: &PosePair, s: &PosePair) -> f64 {
    let (a, b) = (centred(g), centred(s));
    let r = kabsch(&a, &b);
    a.iter()
        .zip(&b)
        .map(|(x, y)| (*x - r * *y).length())
        .sum::<f64>()
        / NJ2 as f64
}

/// The D_C distance at or above which a move counts as having moved the pose (issue 29: the
/// runs' travel counts).
pub const FAR_M: f64 = 0.05;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pair(seed: u64) -> PosePair {
        let mut x = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut r = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        PosePair(std::array::from_fn(|_| DVec3::new(r(), r(), r())))
    }

    proptest! {
        /// D_C ignores a rigid motion of either pose, and is zero for a pose and itself moved.
        #[test]
        fn rigid_motions_cost_nothing(seed in 0u64..1000, ax in -3.0f64..3.0, ay in -3.0f64..3.0,
                                      t in -5.0f64..5.0) {
            let g = pair(seed);
            let rot = DMat3::from_euler(glam::EulerRot::XYZ, ax, ay, 0.3);
            let s = PosePair(g.0.map(|p| rot * p + DVec3::splat(t)));
            prop_assert!(d_c(&g, &s) < 1e-9);
            let h = pair(seed + 1);
            let moved = PosePair(h.0.map(|p| rot * p + DVec3::splat(t)));
            prop_assert!((d_c(&g, &h) - d_c(&g, &moved)).abs() < 1e-9);
        }
    }

    /// A mirror image is not a rigid motion: D_C stays above zero.
    #[test]
    fn a_reflection_is_not_aligned_away() {
        let g = pair(7);
        let s = PosePair(g.0.map(|p| DVec3::new(-p.x, p.y, p.z)));
        assert!(d_c(&g, &s) > 0.05);
    }
}
