//! Hand-made poses shared by the unit tests.

use crate::skeleton::{NJ, Person, PosePair, joint};
use glam::{DQuat, DVec3};

/// A plausible standing person facing +z, metres.
pub fn standing() -> Person {
    let mut p = [DVec3::ZERO; NJ];
    let v = DVec3::new;
    p[joint::PELVIS] = v(0.0, 1.0, 0.0);
    p[joint::R_HIP] = v(-0.12, 1.0, 0.0);
    p[joint::R_KNEE] = v(-0.13, 0.56, 0.02);
    p[joint::R_ANKLE] = v(-0.13, 0.12, 0.0);
    p[joint::L_HIP] = v(0.12, 1.0, 0.0);
    p[joint::L_KNEE] = v(0.13, 0.56, 0.02);
    p[joint::L_ANKLE] = v(0.13, 0.12, 0.0);
    p[joint::SPINE] = v(0.0, 1.24, 0.0);
    p[joint::THORAX] = v(0.0, 1.49, 0.0);
    p[joint::NECK] = v(0.0, 1.6, 0.02);
    p[joint::HEAD] = v(0.0, 1.72, 0.08);
    p[joint::L_SHOULDER] = v(0.18, 1.47, 0.0);
    p[joint::L_ELBOW] = v(0.22, 1.18, -0.02);
    p[joint::L_WRIST] = v(0.26, 0.93, 0.06);
    p[joint::R_SHOULDER] = v(-0.18, 1.47, 0.0);
    p[joint::R_ELBOW] = v(-0.22, 1.18, -0.02);
    p[joint::R_WRIST] = v(-0.26, 0.93, 0.06);
    p
}

/// Two standing persons 0.7 m apart facing each other along x (A at the origin, B at +x).
pub fn facing_pair() -> PosePair {
    let a_rot = DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2);
    let b_rot = DQuat::from_rotation_y(-std::f64::consts::FRAC_PI_2);
    let s = standing();
    let a = s.map(|p| a_rot * p);
    let b = s.map(|p| b_rot * p + DVec3::new(0.7, 0.0, 0.05));
    PosePair::from_persons(&a, &b)
}

/// The annotation of `pair` seen under `view`: its projection in pixels (x right, y down, 300
/// pixels a metre about (640, 700)), numbered `frame`.
pub fn annotation_of(
    pair: &PosePair,
    view: crate::view::View,
    frame: i64,
) -> crate::knowledge::Frame {
    let f = crate::frame::LocalFrame::of(pair).unwrap();
    let cam = crate::view::Camera::new(&f, view);
    let px = |k: usize| {
        let p = cam.project(pair.0[k]);
        glam::DVec2::new(640.0 + 300.0 * p.x, 700.0 - 300.0 * p.y)
    };
    crate::knowledge::Frame::new(
        frame,
        [std::array::from_fn(px), std::array::from_fn(|k| px(NJ + k))],
    )
}
