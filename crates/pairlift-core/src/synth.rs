//! Synthetic 2D "video" from 3D pose-pairs: clips seen by a fixed orthographic camera, in pixels
//! (the salsa experiment's knowledge base, paper sec. 6, and the demo).

use crate::frame::{FrameError, LocalFrame};
use crate::knowledge::Frame;
use crate::skeleton::{NJ, PosePair};
use crate::view::{Camera, View};
use glam::{DVec2, DVec3};
use rand::{Rng, RngExt};
use std::f64::consts::{FRAC_PI_2, PI};

/// The documented view distribution of synthetic clips: azimuth psi uniform all round, the camera
/// at about eye height looking slightly down (elevation 0 to 0.35 rad above the pair's horizon).
pub fn realistic_view<R: Rng + ?Sized>(rng: &mut R) -> View {
    View::new(
        rng.random_range(-PI..PI),
        FRAC_PI_2 - rng.random_range(0.0..0.35),
    )
}

/// Pixels a metre and the image centre of a synthetic camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pixels {
    /// Pixels a metre.
    pub per_metre: f64,
    /// Where the camera's optical axis meets the image, pixels (x right, y down).
    pub centre: DVec2,
}

impl Default for Pixels {
    /// A 1920 x 1080 frame, 400 pixels a metre.
    fn default() -> Self {
        Pixels {
            per_metre: 400.0,
            centre: DVec2::new(960.0, 540.0),
        }
    }
}

/// A clip rendered by one world-fixed camera.
#[derive(Clone, Debug)]
pub struct Clip {
    /// The annotated frames, pixels (x right, y down), numbered from 0.
    pub frames: Vec<Frame>,
    /// The true view of each frame in that frame's own local frame (the pair turns, the camera does not).
    pub views: Vec<View>,
}

/// Renders consecutive pose-pairs as a clip: the camera is set by `view` in the first pair's
/// local frame and then stays fixed in the world; the first frame's pelvis midpoint is centred.
pub fn render_clip(
    pairs: &[PosePair],
    view: View,
    px: Pixels,
    first_frame: i64,
) -> Result<Clip, FrameError> {
    let Some(first) = pairs.first() else {
        return Ok(Clip {
            frames: vec![],
            views: vec![],
        });
    };
    let cam = Camera::new(&LocalFrame::of(first)?, view);
    let mid = (first.0[0] + first.0[NJ]) * 0.5;
    let to_px = |p: DVec3| {
        let q = cam.project(p - mid);
        DVec2::new(
            px.centre.x + px.per_metre * q.x,
            px.centre.y - px.per_metre * q.y,
        )
    };
    let mut frames = Vec::with_capacity(pairs.len());
    let mut views = Vec::with_capacity(pairs.len());
    for (k, pair) in pairs.iter().enumerate() {
        let f = LocalFrame::of(pair)?;
        views.push(View::from_local_direction(f.to_local(cam.d)));
        frames.push(Frame::new(
            first_frame + k as i64,
            [
                std::array::from_fn(|j| to_px(pair.0[j])),
                std::array::from_fn(|j| to_px(pair.0[NJ + j])),
            ],
        ));
    }
    Ok(Clip { frames, views })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interaction::{Ic, d_i};
    use crate::knowledge::pixels_to_camera;
    use crate::likelihood::Likelihood;
    use crate::testutil::facing_pair;

    #[test]
    fn a_rendered_frame_is_the_projection_at_its_true_view() {
        let pair = facing_pair();
        let mut turned = pair;
        let r = glam::DQuat::from_rotation_y(0.4);
        for p in turned.0.iter_mut() {
            *p = r * *p;
        }
        let clip =
            render_clip(&[pair, turned], View::new(0.9, 1.4), Pixels::default(), 10).unwrap();
        assert_eq!(clip.frames[1].frame, 11);
        for (k, p) in [pair, turned].iter().enumerate() {
            let proj = Likelihood::<crate::likelihood::InteractionCoordinates>::project(
                p,
                &LocalFrame::of(p).unwrap(),
                clip.views[k],
            );
            let ann = Ic::from_raw(&pixels_to_camera(&clip.frames[k].persons)).unwrap();
            assert!(d_i(&ann, &proj) < 1e-9, "frame {k}");
        }
        // The turn about the vertical j shows as a change of psi alone.
        let (a, b) = (clip.views[0], clip.views[1]);
        assert!(
            ((a.psi - b.psi).abs() - 0.4).abs() < 1e-9 && (a.phi - b.phi).abs() < 1e-9,
            "{a:?} {b:?}"
        );
    }
}
