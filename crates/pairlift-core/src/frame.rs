//! The pair's local frame (eq. 3, made orthonormal as SPEC 3 pins it).

use crate::skeleton::{NJ, PosePair, joint};
use glam::DVec3;

/// Vectors shorter than this make the local frame undefined (SPEC 3).
pub const DEGENERATE: f64 = 1e-9;

/// The orthonormal frame (i, j, k) of a pose-pair: i from A's root to B's, j the mean backbone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalFrame {
    /// Unit vector from A's pelvis to B's pelvis (world coordinates).
    pub i: DVec3,
    /// Unit mean backbone made orthogonal to `i` (Gram-Schmidt, SPEC 3).
    pub j: DVec3,
    /// `i x j`, completing the right-handed frame.
    pub k: DVec3,
}

/// Why a pose-pair has no local frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// `r_B - r_A` is shorter than 1e-9 m, so `i` is undefined.
    #[error("the two pelvises coincide (closer than 1e-9 m)")]
    PelvisesCoincide,
    /// One person's pelvis -> thorax vector is shorter than 1e-9 m.
    #[error("a backbone (pelvis -> thorax) has zero length")]
    ZeroBackbone,
    /// `u - (u.i) i` is shorter than 1e-9: the backbones lie along `i`, so `j` is undefined.
    #[error("the mean backbone is parallel to the pelvis-pelvis line")]
    BackboneAlongPelvisLine,
}

fn normalized(v: DVec3, e: FrameError) -> Result<DVec3, FrameError> {
    let l = v.length();
    if l < DEGENERATE || !l.is_finite() {
        Err(e)
    } else {
        Ok(v / l)
    }
}

impl LocalFrame {
    /// The frame of eq. 3 with Gram-Schmidt on j; `Err` where SPEC 3 calls it undefined.
    pub fn of(pair: &PosePair) -> Result<Self, FrameError> {
        let p = &pair.0;
        let ra = p[joint::PELVIS];
        let rb = p[NJ + joint::PELVIS];
        let i = normalized(rb - ra, FrameError::PelvisesCoincide)?;
        let ba = normalized(p[joint::THORAX] - ra, FrameError::ZeroBackbone)?;
        let bb = normalized(p[NJ + joint::THORAX] - rb, FrameError::ZeroBackbone)?;
        let u = ba + bb;
        let j = normalized(u - i * u.dot(i), FrameError::BackboneAlongPelvisLine)?;
        Ok(LocalFrame {
            i,
            j,
            k: i.cross(j),
        })
    }

    /// A world vector in local coordinates (a, b, c).
    pub fn to_local(&self, v: DVec3) -> DVec3 {
        DVec3::new(v.dot(self.i), v.dot(self.j), v.dot(self.k))
    }

    /// Local coordinates (a, b, c) as a world vector.
    pub fn to_world(&self, l: DVec3) -> DVec3 {
        self.i * l.x + self.j * l.y + self.k * l.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::facing_pair;

    #[test]
    fn frame_is_orthonormal_and_right_handed() {
        let f = LocalFrame::of(&facing_pair()).unwrap();
        for (a, b) in [(f.i, f.j), (f.j, f.k), (f.i, f.k)] {
            assert!(a.dot(b).abs() < 1e-12);
        }
        assert!((f.i.cross(f.j) - f.k).length() < 1e-12);
        assert!((f.j - DVec3::Y).length() < 1e-9, "upright pair: j is up");
    }

    #[test]
    fn degenerate_pairs_have_no_frame() {
        let mut p = facing_pair();
        p.0[NJ] = p.0[0];
        assert_eq!(LocalFrame::of(&p), Err(FrameError::PelvisesCoincide));
        let mut p = facing_pair();
        p.0[joint::THORAX] = p.0[joint::PELVIS];
        assert_eq!(LocalFrame::of(&p), Err(FrameError::ZeroBackbone));
        // Both backbones lying along the pelvis line.
        let mut p = facing_pair();
        let i = p.0[NJ] - p.0[0];
        p.0[joint::THORAX] = p.0[0] + i * 0.5;
        p.0[NJ + joint::THORAX] = p.0[NJ] + i * 0.5;
        assert_eq!(LocalFrame::of(&p), Err(FrameError::BackboneAlongPelvisLine));
    }
}
