//! Lifting one 2D annotation to a 3D pose-pair: the paper's "lifting + IK" baseline, and the
//! way `pairlift seed` makes a seed (the paper lifts an annotation and edits it by hand).
//!
//! 1. The view estimate lifts both torsos (scale, backbones, facing directions, the pelvis-to-
//!    pelvis vector): each person starts as a standing template, upright along its backbone and
//!    facing where its torso faces, at the lifted relative placement, bone lengths the template's.
//! 2. Levenberg-Marquardt on the 79 unknowns (each person's root rotation and translation and 32
//!    swing angles; an image scale and offset) minimises
//!    `|reprojection|^2 / sigma_r^2 + |theta - theta_bar|^2 / sigma_p^2 + alpha eta^2 / sigma_p^2`:
//!    the reprojection error of eq. 4's orthographic camera plus eq. 2's prior, with theta_bar
//!    (the nearest valid pose) held fixed within an iteration. The joint limits choose between a
//!    limb's two mirror depths.

use crate::pose::{NP, NP2, Params, REST_DIR, bone_offset, fk, ik, ik_person};
use crate::prior::{JointLimits, PhysicalPrior, PriorEval, param_dist2};
use crate::skeleton::{NJ, NJ2, PosePair, joint, parent};
use crate::view::{TEMPLATE_BONE_LENGTHS, estimate_torsos};
use glam::{DMat3, DVec2, DVec3};
use nalgebra::{DMatrix, DVector};

/// Settings of the lift.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LiftSettings {
    /// Levenberg-Marquardt iterations at most.
    pub iterations: usize,
    /// Reprojection noise, template metres (0.02 = 2 cm at the pair's scale).
    pub sigma_r: f64,
    /// The largest penetration (eta, metres) a valid seed may keep.
    pub max_penetration: f64,
}

impl Default for LiftSettings {
    fn default() -> Self {
        LiftSettings {
            iterations: 60,
            sigma_r: 0.02,
            max_penetration: 0.05,
        }
    }
}

/// A lifted pose-pair and how well it fits.
#[derive(Clone, Debug)]
pub struct Lifted {
    /// Joint positions, metres, in the camera's axes (x right, y up, z towards the camera).
    pub pair: PosePair,
    /// RMS reprojection error, in the annotation's own units (pixels for pixel input).
    pub reprojection_rms: f64,
    /// The prior at the result.
    pub prior: PriorEval,
    /// The energy minimised, at the start and at the end.
    pub energy: (f64, f64),
    /// Levenberg-Marquardt iterations run.
    pub iterations: usize,
}

/// Why an annotation could not be lifted to a valid seed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiftError {
    /// No torso or scale can be estimated from the 2D points.
    #[error("the 2D points are degenerate: no torso or scale can be estimated from them")]
    Degenerate,
    /// The lifted pair breaks the prior (too many invalid joints, or too much penetration).
    #[error("the lifted pair is not a valid seed: {0}")]
    Invalid(String),
}

/// A standing template person in its own frame (x left, y up, z forward), pelvis at the origin.
fn standing_template() -> [DVec3; NJ] {
    let mut d = REST_DIR;
    for c in [
        joint::L_ELBOW,
        joint::L_WRIST,
        joint::R_ELBOW,
        joint::R_WRIST,
    ] {
        d[c] = DVec3::new(0.25 * REST_DIR[c].x.signum(), -1.0, 0.1).normalize();
    }
    d[joint::HEAD] = DVec3::new(0.0, 0.8, 0.6).normalize();
    let mut p = [DVec3::ZERO; NJ];
    for c in 1..NJ {
        p[c] = p[parent(c)] + d[c] * TEMPLATE_BONE_LENGTHS[c];
    }
    p
}

/// Indices of the optimised parameters (all but the 32 bone lengths).
fn free_params() -> Vec<usize> {
    let mut v = Vec::with_capacity(76);
    for p in 0..2 {
        let o = p * NP;
        v.extend(o..o + 6);
        for c in 1..NJ {
            v.push(o + bone_offset(c));
            v.push(o + bone_offset(c) + 1);
        }
    }
    v
}

/// Lifts a 2D pose-pair given in camera coordinates (x right, y up; pixels are fine).
pub fn lift<L: JointLimits>(
    pts: &[DVec2; NJ2],
    prior: &PhysicalPrior<L>,
    settings: &LiftSettings,
) -> Result<Lifted, LiftError> {
    lift_with(pts, prior, settings, None)
}

/// As [`lift`], with both persons' bone lengths those of `skeleton` instead of the template's
/// (a run's skeleton, so that the lift needs no refit that would move its projection).
pub fn lift_with<L: JointLimits>(
    pts: &[DVec2; NJ2],
    prior: &PhysicalPrior<L>,
    settings: &LiftSettings,
    skeleton: Option<&crate::pose::Skeleton>,
) -> Result<Lifted, LiftError> {
    lift_seen(
        pts,
        &crate::interaction::ALL_SEEN,
        prior,
        settings,
        skeleton,
    )
}

/// As [`lift_with`], fitting the seen points alone (docs/SPEC.md 5a): a hidden joint adds no
/// reprojection term (its point is not read), so the prior places it. The torso must be seen
/// (it places the templates).
pub fn lift_seen<L: JointLimits>(
    pts: &[DVec2; NJ2],
    seen: &crate::interaction::Seen,
    prior: &PhysicalPrior<L>,
    settings: &LiftSettings,
    skeleton: Option<&crate::pose::Skeleton>,
) -> Result<Lifted, LiftError> {
    let filled = crate::knowledge::with_hidden_filled(pts, seen);
    let pts = &filled;
    let n_seen = seen.iter().filter(|s| **s).count();
    let est = estimate_torsos(pts).ok_or(LiftError::Degenerate)?;
    let s0 = est.scale;
    let target: Vec<DVec2> = pts.iter().map(|p| *p / s0).collect();
    // Initial pair: templates placed by the torso estimate.
    let tmpl = standing_template();
    let mut init = [DVec3::ZERO; NJ2];
    for p in 0..2 {
        let up = est.back[p];
        let mut fwd = est.facing[p] - up * est.facing[p].dot(up);
        if fwd.length() < 1e-9 {
            fwd = up.any_orthonormal_vector();
        }
        let fwd = fwd.normalize();
        let left = up.cross(fwd);
        let rot = DMat3::from_cols(left, up, fwd);
        let pelvis = target[p * NJ].extend(if p == 0 { 0.0 } else { est.delta.z });
        for k in 0..NJ {
            init[p * NJ + k] = pelvis + rot * tmpl[k];
        }
    }
    let mut theta = ik(&PosePair(init));
    if let Some(sk) = skeleton {
        theta = sk.refit(&theta);
    }
    // Unknowns: free parameters, then log image scale and a 2D offset.
    let free = free_params();
    let nv = free.len() + 3;
    let mut x = DVector::<f64>::zeros(nv);
    for (k, &i) in free.iter().enumerate() {
        x[k] = theta.0[i];
    }
    let unpack = |x: &DVector<f64>, base: &Params| -> (Params, f64, DVec2) {
        let mut t = *base;
        for (k, &i) in free.iter().enumerate() {
            t.0[i] = x[k];
        }
        (t, x[nv - 3].exp(), DVec2::new(x[nv - 2], x[nv - 1]))
    };
    let sp = prior.settings.sigma_p;
    let alpha = prior.settings.alpha;
    // Residuals: 68 reprojection, then penetration; the prior's theta - theta_bar is added in
    // closed form (identity Jacobian on the free parameters) below.
    let residuals = |t: &Params, k: f64, off: DVec2| -> (DVector<f64>, PosePair) {
        let pair = fk(t);
        let mut r = DVector::<f64>::zeros(2 * NJ2 + 1);
        for j in (0..NJ2).filter(|&j| seen[j]) {
            let q = pair.0[j].truncate() * k + off;
            let d = (q - target[j]) / settings.sigma_r;
            r[2 * j] = d.x;
            r[2 * j + 1] = d.y;
        }
        r[2 * NJ2] = alpha.sqrt() * prior.capsules.penetration(&pair) / sp;
        (r, pair)
    };
    let bar_of = |pair: &PosePair| -> Params {
        let mut bar = [0.0; NP2];
        for p in 0..2 {
            let fixed = prior.limits.nearest_valid(&pair.person(p));
            ik_person(&fixed, &mut bar[p * NP..(p + 1) * NP]);
        }
        Params(bar)
    };
    let energy = |r: &DVector<f64>, t: &Params, bar: &Params| {
        r.norm_squared() + param_dist2(t, bar) / (sp * sp)
    };
    let (t0, k0, o0) = unpack(&x, &theta);
    let (mut r, mut pair) = residuals(&t0, k0, o0);
    let mut bar = bar_of(&pair);
    let mut e = energy(&r, &t0, &bar);
    let e_start = e;
    let mut lambda = 1e-2;
    let mut iters = 0;
    for it in 0..settings.iterations {
        iters = it + 1;
        let (tc, _, _) = unpack(&x, &theta);
        // Numerical Jacobian of the residuals.
        let h = 1e-6;
        let mut jac = DMatrix::<f64>::zeros(r.len(), nv);
        for v in 0..nv {
            let mut xv = x.clone();
            xv[v] += h;
            let (tv, kv, ov) = unpack(&xv, &theta);
            let (rv, _) = residuals(&tv, kv, ov);
            jac.set_column(v, &((rv - &r) / h));
        }
        // The prior term: (theta - theta_bar) / sigma_p on the free parameters.
        let mut g = jac.transpose() * &r;
        let mut a = jac.transpose() * &jac;
        for (k, &i) in free.iter().enumerate() {
            g[k] += (tc.0[i] - bar.0[i]) / (sp * sp);
            a[(k, k)] += 1.0 / (sp * sp);
        }
        let mut improved = false;
        for _ in 0..8 {
            let mut m = a.clone();
            for d in 0..nv {
                m[(d, d)] += lambda * (1.0 + a[(d, d)]);
            }
            let Some(chol) = m.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let step = chol.solve(&(-&g));
            let xn = &x + &step;
            let (tn, kn, on) = unpack(&xn, &theta);
            let (rn, pn) = residuals(&tn, kn, on);
            let bn = bar_of(&pn);
            let en = energy(&rn, &tn, &bn);
            if en < e {
                x = xn;
                r = rn;
                pair = pn;
                bar = bn;
                e = en;
                lambda = (lambda * 0.3).max(1e-9);
                improved = true;
                break;
            }
            lambda *= 10.0;
        }
        if !improved || lambda > 1e8 {
            break;
        }
    }
    let (tf, _, _) = unpack(&x, &theta);
    theta = tf;
    let pr = prior.evaluate(&pair, &theta);
    let rms = (0..NJ2)
        .filter(|&j| seen[j])
        .map(|j| r[2 * j].powi(2) + r[2 * j + 1].powi(2))
        .sum::<f64>()
        / n_seen as f64;
    let lifted = Lifted {
        pair,
        reprojection_rms: rms.sqrt() * settings.sigma_r * s0,
        prior: pr,
        energy: (e_start, e),
        iterations: iters,
    };
    if pr.log_prior == f64::NEG_INFINITY {
        return Err(LiftError::Invalid(format!(
            "{} joints break their limits (more than {})",
            pr.n_invalid, prior.settings.max_invalid
        )));
    }
    if pr.penetration > settings.max_penetration {
        return Err(LiftError::Invalid(format!(
            "the bodies interpenetrate by {:.3} m (more than {:.3} m)",
            pr.penetration, settings.max_penetration
        )));
    }
    Ok(lifted)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::LocalFrame;
    use crate::prior::{Anatomical, Capsules, SelfPairs};
    use crate::view::{Camera, View};

    #[test]
    fn a_projected_pair_lifts_to_a_valid_close_fit() {
        let prior = PhysicalPrior::new(
            Anatomical::built_in(),
            Capsules::new(SelfPairs::OneBoneApart),
        );
        let truth = crate::demo::couple(3.0);
        let f = LocalFrame::of(&truth).unwrap();
        let mut pts = [DVec2::ZERO; NJ2];
        Camera::new(&f, View::new(0.9, 1.45)).project_pair(&truth.0, &mut pts);
        let px = pts.map(|p| p * 400.0 + DVec2::new(900.0, 500.0));
        let l = lift(&px, &prior, &LiftSettings::default()).unwrap();
        assert!(l.energy.1 < l.energy.0);
        assert!(
            l.reprojection_rms < 10.0,
            "reprojection {} px",
            l.reprojection_rms
        );
        assert!(
            l.prior.log_prior.is_finite() && l.prior.penetration <= 0.05,
            "{:?}",
            l.prior
        );
    }

    #[test]
    fn degenerate_points_are_refused() {
        let prior = PhysicalPrior::new(
            Anatomical::built_in(),
            Capsules::new(SelfPairs::OneBoneApart),
        );
        assert_eq!(
            lift(&[DVec2::ONE; NJ2], &prior, &LiftSettings::default()).unwrap_err(),
            LiftError::Degenerate
        );
    }
}
