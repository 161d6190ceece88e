//! Views and projection (SPEC 4, eq. 4), view estimation from 2D data alone, and the view KDE
//! (eq. 5).

use crate::frame::{DEGENERATE, LocalFrame};
use crate::skeleton::{NJ, NJ2, joint};
use glam::{DVec2, DVec3};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// A view (psi, phi) in radians, in the pair's local frame (SPEC 4).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct View {
    /// Azimuth about j, radians: `atan2(c, a)` of the direction.
    pub psi: f64,
    /// Polar angle from j, radians: `arccos(b)` of the direction.
    pub phi: f64,
}

impl View {
    /// A view from its angles.
    pub const fn new(psi: f64, phi: f64) -> Self {
        View { psi, phi }
    }

    /// The unit view direction (a, b, c) in local coordinates.
    pub fn local_direction(&self) -> DVec3 {
        let (sp, cp) = self.phi.sin_cos();
        let (ss, cs) = self.psi.sin_cos();
        DVec3::new(sp * cs, cp, sp * ss)
    }

    /// The view of a local direction (a, b, c); any non-zero length.
    pub fn from_local_direction(d: DVec3) -> Self {
        let d = d.normalize();
        View {
            psi: d.z.atan2(d.x),
            phi: d.y.clamp(-1.0, 1.0).acos(),
        }
    }

    /// Angle in radians between the directions of two views.
    pub fn angle_to(&self, other: &View) -> f64 {
        let a = self.local_direction();
        let b = other.local_direction();
        a.cross(b).length().atan2(a.dot(b))
    }
}

/// An orthographic camera in world coordinates: it sits along +d and looks along -d.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Unit direction to the camera (it looks along -d).
    pub d: DVec3,
    /// Image right: `up x d`.
    pub right: DVec3,
    /// Image up: j made orthogonal to `d` (i where that is degenerate).
    pub up: DVec3,
}

impl Camera {
    /// The camera of view `v` in the local frame `f` (image up = j made orthogonal to d, else i).
    pub fn new(f: &LocalFrame, v: View) -> Self {
        let d = f.to_world(v.local_direction());
        let mut up = f.j - d * f.j.dot(d);
        if up.length() < DEGENERATE {
            up = f.i - d * f.i.dot(d);
        }
        let up = up.normalize();
        Camera {
            d,
            right: up.cross(d),
            up,
        }
    }

    /// The image of a world point, y up.
    #[inline]
    pub fn project(&self, p: DVec3) -> DVec2 {
        DVec2::new(p.dot(self.right), p.dot(self.up))
    }

    /// Projects all 34 joints of a pair.
    pub fn project_pair(&self, joints: &[DVec3; NJ2], out: &mut [DVec2; NJ2]) {
        for (o, p) in out.iter_mut().zip(joints) {
            *o = self.project(*p);
        }
    }
}

/// Reference bone lengths used by view estimation and lifting, metres, by child joint.
///
/// Fractions of a stature H = 1.70 m from Winter, "Biomechanics and Motor Control of Human
/// Movement" (segment lengths after Drillis & Contini): thigh 0.245 H, shank 0.246 H, upper arm
/// 0.186 H, forearm 0.146 H, shoulder width 0.259 H, hip-to-shoulder height 0.288 H (split evenly
/// between the two spine bones). Set by this project (no such figure): hip joint centres 0.11 H
/// apart, shoulder joint centres 0.17 H apart (inside the outer shoulder width), thorax -> skull base 0.052 H, skull base -> eyes 0.066 H.
pub const TEMPLATE_BONE_LENGTHS: [f64; NJ] = {
    const H: f64 = 1.70;
    [
        0.0,
        0.055 * H,
        0.245 * H,
        0.246 * H,
        0.055 * H,
        0.245 * H,
        0.246 * H,
        0.144 * H,
        0.144 * H,
        0.052 * H,
        0.066 * H,
        0.085 * H,
        0.186 * H,
        0.146 * H,
        0.085 * H,
        0.186 * H,
        0.146 * H,
    ]
};

/// The largest pelvis-pelvis distance the view estimate assumes, metres (close interaction).
pub const MAX_PELVIS_DISTANCE: f64 = 1.2;

fn seg_len(pts: &[DVec2], a: usize, b: usize) -> f64 {
    (pts[a] - pts[b]).length()
}

/// The orthographic scale at which one person's backbone and lateral line (hips + shoulders),
/// with template lengths, are perpendicular in 3D: the smaller root u = 1/s^2 of
/// |b x l|^2 u^2 - (lb^2 |l|^2 + ll^2 |b|^2) u + lb^2 ll^2 = 0. `None` where it has none.
fn torso_scale(pts: &[DVec2]) -> Option<f64> {
    use joint::*;
    let t = &TEMPLATE_BONE_LENGTHS;
    let (lb, ll) = (
        t[SPINE] + t[THORAX],
        t[R_HIP] + t[L_HIP] + t[L_SHOULDER] + t[R_SHOULDER],
    );
    let b = pts[THORAX] - pts[PELVIS];
    let l = pts[R_HIP] - pts[L_HIP] + pts[R_SHOULDER] - pts[L_SHOULDER];
    let c = b.perp_dot(l).powi(2);
    let bq = lb * lb * l.length_squared() + ll * ll * b.length_squared();
    let aq = lb * lb * ll * ll;
    let disc = bq * bq - 4.0 * aq * c;
    if c.is_nan() || c <= 1e-18 * bq * bq || disc < 0.0 {
        return None;
    }
    // The smaller root, in the cancellation-free form 2A / (B + sqrt(disc)).
    let u = 2.0 * aq / (bq + disc.sqrt());
    (u > 0.0 && u.is_finite()).then(|| 1.0 / u.sqrt())
}

/// The orthographic scale (image units a template metre) of a 2D pose-pair: the geometric mean
/// of the two persons' torso-rigidity scales, else the largest bone-to-template ratio.
pub fn orthographic_scale(pts: &[DVec2; NJ2]) -> Option<f64> {
    let (a, b) = pts.split_at(NJ);
    match (torso_scale(a), torso_scale(b)) {
        (Some(x), Some(y)) => Some((x * y).sqrt()),
        (Some(x), None) | (None, Some(x)) => Some(x),
        (None, None) => taylor_scale(pts),
    }
}

/// The largest ratio of a bone's image length to its template length (Taylor 2000).
fn taylor_scale(pts: &[DVec2; NJ2]) -> Option<f64> {
    let mut s: f64 = 0.0;
    for person in pts.chunks_exact(NJ) {
        for (c, len) in TEMPLATE_BONE_LENGTHS.iter().enumerate().skip(1) {
            if c != joint::NECK && c != joint::HEAD {
                s = s.max(seg_len(person, c, crate::skeleton::parent(c)) / len);
            }
        }
    }
    (s > 1e-12).then_some(s)
}

/// Per-person torso estimate: backbone and lateral 2D vectors (scaled) and their depth magnitudes.
struct Torso {
    back: DVec3,
    lateral: DVec3,
}

impl Torso {
    /// The torso of one person with the depth signs that make backbone and lateral line
    /// most nearly perpendicular, and the facing direction's in-plane part pointing along `toward`.
    fn lift(pts: &[DVec2], s: f64, toward: DVec2) -> Torso {
        use joint::*;
        let l = &TEMPLATE_BONE_LENGTHS;
        let lb = l[SPINE] + l[THORAX];
        let ll = l[R_HIP] + l[L_HIP] + l[L_SHOULDER] + l[R_SHOULDER];
        let b2 = (pts[THORAX] - pts[PELVIS]) / s;
        let l2 = (pts[R_HIP] - pts[L_HIP] + pts[R_SHOULDER] - pts[L_SHOULDER]) / s;
        let bz = (lb * lb - b2.length_squared()).max(0.0).sqrt();
        let lz = (ll * ll - l2.length_squared()).max(0.0).sqrt();
        // The relative sign: b . l = b2 . l2 + bz lz sigma ~ 0.
        let sigma = if b2.dot(l2) > 0.0 { -1.0 } else { 1.0 };
        let mut back = b2.extend(bz);
        let mut lateral = l2.extend(sigma * lz);
        // Facing = back x lateral (lateral runs right -> left of the image for a person facing
        // the camera). Reflecting both depths flips the facing's in-plane part: pick the one
        // that faces the partner.
        let f = back.cross(lateral);
        if f.truncate().dot(toward) < 0.0 {
            back.z = -back.z;
            lateral.z = -lateral.z;
        }
        Torso { back, lateral }
    }

    fn facing(&self) -> DVec3 {
        self.back.cross(self.lateral).normalize_or_zero()
    }
}

/// Estimates the view of a 2D pose-pair (camera coordinates: x right, y up) from its points alone.
///
/// Method (documented in docs/views.md): a shared orthographic scale is the largest ratio of a
/// segment's image length to its template length (Taylor 2000); each person's backbone and
/// lateral line (hips + shoulders) get depths from their template lengths, with the sign pair
/// that makes them perpendicular, and the reflection that makes each person face the other;
/// i's depth follows the mean facing direction (A faces B), capped by `MAX_PELVIS_DISTANCE`.
/// `None` where the points are degenerate (all coincide, non-finite).
pub fn estimate_view(pts: &[DVec2; NJ2]) -> Option<View> {
    let (i, j) = estimate_axes(pts)?;
    let k = i.cross(j);
    // The camera direction is +z in camera coordinates: its local coordinates are the z parts.
    Some(View::from_local_direction(DVec3::new(i.z, j.z, k.z)))
}

/// What the view estimate lifts from a 2D pose-pair, in camera coordinates (x right, y up, z
/// towards the camera), lengths in template metres (image units divided by `scale`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorsoEstimate {
    /// Image units a template metre.
    pub scale: f64,
    /// The local axis i (A's pelvis towards B's), unit.
    pub i: DVec3,
    /// The local axis j (the mean backbone, orthogonal to i), unit.
    pub j: DVec3,
    /// Each person's backbone (pelvis -> thorax), unit.
    pub back: [DVec3; 2],
    /// Each person's facing direction, unit.
    pub facing: [DVec3; 2],
    /// B's pelvis relative to A's, template metres.
    pub delta: DVec3,
}

/// The local axes i and j estimated from a 2D pose-pair, in camera coordinates (x right, y up,
/// z towards the camera); see [`estimate_view`].
pub fn estimate_axes(pts: &[DVec2; NJ2]) -> Option<(DVec3, DVec3)> {
    estimate_torsos(pts).map(|t| (t.i, t.j))
}

/// The torsos, the frame and the relative placement lifted from a 2D pose-pair.
pub fn estimate_torsos(pts: &[DVec2; NJ2]) -> Option<TorsoEstimate> {
    if !pts.iter().all(|p| p.is_finite()) {
        return None;
    }
    let (a, b) = pts.split_at(NJ);
    let s = orthographic_scale(pts)?;
    let delta = (b[joint::PELVIS] - a[joint::PELVIS]) / s;
    let ta = Torso::lift(a, s, delta);
    let tb = Torso::lift(b, s, -delta);
    let face = ta.facing() - tb.facing();
    let dl = delta.length();
    let i = if dl > 1e-9 {
        let fxy = face.truncate().length();
        let cap = (MAX_PELVIS_DISTANCE.powi(2) - dl * dl).max(0.0).sqrt();
        let dz = if fxy > 1e-9 {
            (dl * face.z / fxy).clamp(-cap, cap)
        } else {
            cap.copysign(face.z)
        };
        delta.extend(dz).normalize()
    } else if face.length() > 1e-9 {
        face.normalize()
    } else {
        DVec3::Z
    };
    let u = ta.back.normalize_or_zero() + tb.back.normalize_or_zero();
    let mut j = u - i * u.dot(i);
    if j.length() < 1e-9 {
        j = DVec3::Y - i * i.y;
        if j.length() < 1e-9 {
            j = DVec3::X - i * i.x;
        }
    }
    let j = j.normalize();
    let delta = if dl > 1e-9 {
        i * (dl / i.truncate().length().max(1e-9))
    } else {
        DVec3::ZERO
    };
    Some(TorsoEstimate {
        scale: s,
        i,
        j,
        back: [ta.back.normalize_or_zero(), tb.back.normalize_or_zero()],
        facing: [ta.facing(), tb.facing()],
        delta,
    })
}

/// The kernel density estimate of views (eq. 5): Gaussians of width sigma_v about each
/// annotation's estimated view, psi differences taken on the circle.
#[derive(Clone, Debug)]
pub struct ViewKde {
    centres: Vec<View>,
    sigma: f64,
}

/// The paper's KDE bandwidth, radians.
pub const SIGMA_V: f64 = 0.5;

/// An angle wrapped onto [-pi, pi) (psi lives on the circle).
pub fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

impl ViewKde {
    /// A KDE over the given views; `None` when there are none or sigma is not positive.
    pub fn new(centres: Vec<View>, sigma: f64) -> Option<Self> {
        (!centres.is_empty() && sigma > 0.0).then_some(ViewKde { centres, sigma })
    }

    /// The kernel centres.
    pub fn centres(&self) -> &[View] {
        &self.centres
    }

    /// The bandwidth.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// log f(v), in log space (logsumexp over kernels), over psi in [-pi, pi) and phi unfolded.
    pub fn log_density(&self, v: View) -> f64 {
        let s2 = 2.0 * self.sigma * self.sigma;
        let norm = -(PI * s2).ln() - (self.centres.len() as f64).ln();
        // psi is on the circle: each kernel is a wrapped normal in psi, of which the nearest
        // two images count (the next is over 3 pi away: below e^-170 at sigma_v = 0.5).
        let terms = self.centres.iter().flat_map(|c| {
            let dp = wrap(v.psi - c.psi);
            let df = v.phi - c.phi;
            let dq = dp - 2.0 * PI * dp.signum();
            [-(dp * dp + df * df) / s2, -(dq * dq + df * df) / s2]
        });
        crate::math::logsumexp(terms) + norm
    }

    /// Draws a view: a kernel uniformly at random, then its Gaussian.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> View {
        let c = self.centres[rng.random_range(0..self.centres.len())];
        let np: f64 = rng.sample(StandardNormal);
        let nf: f64 = rng.sample(StandardNormal);
        View::new(wrap(c.psi + self.sigma * np), c.phi + self.sigma * nf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::LocalFrame;
    use crate::testutil::facing_pair;
    use rand::SeedableRng;

    #[test]
    fn view_angles_round_trip() {
        for (psi, phi) in [(0.3, 1.2), (-2.0, 0.4), (3.0, 2.9)] {
            let v = View::new(psi, phi);
            let w = View::from_local_direction(v.local_direction());
            assert!((w.psi - psi).abs() < 1e-12 && (w.phi - phi).abs() < 1e-12);
        }
    }

    #[test]
    fn camera_conventions_on_a_hand_made_frame() {
        // Local frame = world axes: i = x, j = y, k = z.
        let f = LocalFrame {
            i: DVec3::X,
            j: DVec3::Y,
            k: DVec3::Z,
        };
        // psi = pi/2, phi = pi/2: d = k = +z. Up = j = +y; right = y x z = +x.
        let c = Camera::new(&f, View::new(PI / 2.0, PI / 2.0));
        assert!((c.d - DVec3::Z).length() < 1e-12);
        assert!((c.up - DVec3::Y).length() < 1e-12);
        assert!((c.right - DVec3::X).length() < 1e-12);
        assert!((c.project(DVec3::new(1.0, 2.0, 3.0)) - DVec2::new(1.0, 2.0)).length() < 1e-12);
        // psi = 0, phi = pi/2: camera along +i looking back; right = y x x = -z.
        let c = Camera::new(&f, View::new(0.0, PI / 2.0));
        assert!((c.d - DVec3::X).length() < 1e-12);
        assert!((c.right - DVec3::NEG_Z).length() < 1e-12);
        // phi = 0: camera above, along +j; up falls back to i, right = x x y = +z.
        let c = Camera::new(&f, View::new(0.3, 0.0));
        assert!((c.d - DVec3::Y).length() < 1e-12);
        assert!((c.up - DVec3::X).length() < 1e-12);
        assert!((c.right - DVec3::Z).length() < 1e-12);
    }

    fn camera_coords(pair: &crate::PosePair, cam: &Camera) -> [DVec2; NJ2] {
        let mut out = [DVec2::ZERO; NJ2];
        cam.project_pair(&pair.0, &mut out);
        out
    }

    #[test]
    fn estimated_view_of_an_upright_facing_pair() {
        let pair = facing_pair();
        let f = LocalFrame::of(&pair).unwrap();
        let mut worst: f64 = 0.0;
        for psi in [-2.5, -1.6, -0.8, 0.6, 1.5, 2.4] {
            for phi in [1.2, 1.57, 1.9] {
                let v = View::new(psi, phi);
                let est = estimate_view(&camera_coords(&pair, &Camera::new(&f, v))).unwrap();
                worst = worst.max(est.angle_to(&v));
            }
        }
        // Its proportions differ from the template (shoulders 0.36 m, template 0.29 m): a guard
        // against gross failure; tests/salsa_views.rs measures the real accuracy.
        assert!(worst < 0.4, "worst angular error {worst}");
    }

    #[test]
    fn kde_samples_follow_its_density() {
        let kde = ViewKde::new(vec![View::new(0.0, 1.5), View::new(2.0, 1.0)], SIGMA_V).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 20_000;
        let near_first = (0..n)
            .map(|_| kde.sample(&mut rng))
            .filter(|v| v.psi < 1.0)
            .count() as f64
            / n as f64;
        // Half the mass is about each kernel; P(psi < 1) = 0.5 (Phi(2) + Phi(-2)) = 0.5.
        assert!((near_first - 0.5).abs() < 0.02, "{near_first}");
        // The density integrates to one over a wide box.
        let h = 0.02;
        let mut total = 0.0;
        let mut psi = -PI;
        while psi < PI {
            let mut phi = -2.0;
            while phi < 4.5 {
                total += kde.log_density(View::new(psi, phi)).exp() * h * h;
                phi += h;
            }
            psi += h;
        }
        assert!((total - 1.0).abs() < 0.01, "{total}");
    }
}
