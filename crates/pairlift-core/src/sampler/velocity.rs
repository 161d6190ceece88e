//! The velocity-biased proposal (eq. 12): per-parameter variances sigma_0^2 plus the mean square
//! of the annotated 2D motion, lifted to parameter space, of the annotations that best match the
//! current state's view samples (D*).
//!
//! Lifting: Delta theta = J^T (J J^T + lambda^2 I)^-1 Delta x, the damped pseudo-inverse of the
//! Jacobian J of the state's projection under the view (68 x 108, forward differences through
//! FK, the local frame and the camera). Damping keeps the directions a view cannot see (depth)
//! from blowing up; it is the standard choice for inverse kinematics (Wampler 1986, Nakamura &
//! Hanafusa 1986). Delta x is the annotation's motion to its next frame (its previous one at a
//! clip's end), mapped from the annotation's normalised frame back into the projection's metres
//! through the inverse of the similarity that aligns them.

use super::gaussian::{Widths, draw_diag, log_q_diag};
use super::{Proposal, Target};
use crate::frame::LocalFrame;
use crate::ic;
use crate::likelihood::Dissimilarity;
use crate::pose::{NP2, Params, fk};
use crate::posterior::PairPosterior;
use crate::prior::JointLimits;
use crate::skeleton::{NJ2, PosePair};
use crate::view::{Camera, View};
use glam::DVec2;
use nalgebra::{DMatrix, DVector};
use rand::Rng;

/// Settings of the velocity-biased proposal.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VelocitySettings {
    /// The small initial widths sigma_0.
    pub sigma0: Widths,
    /// Damping lambda of the pseudo-inverse, metres.
    pub damping: f64,
    /// A factor on the lifted motion (1 = eq. 12 as written).
    pub scale: f64,
}

impl Default for VelocitySettings {
    fn default() -> Self {
        VelocitySettings {
            sigma0: Widths::DEFAULT.scaled(0.5),
            damping: 0.03,
            scale: 0.1,
        }
    }
}

/// The proposal of eq. 12 over a pair posterior.
#[derive(Clone, Debug)]
pub struct VelocityBiased {
    settings: VelocitySettings,
    sigma0: [f64; NP2],
}

impl VelocityBiased {
    /// The proposal with these settings.
    pub fn new(settings: VelocitySettings) -> Self {
        VelocityBiased {
            settings,
            sigma0: settings.sigma0.vector(),
        }
    }
}

const H: f64 = 1e-6;

fn project(pair: &PosePair, view: View) -> Option<[DVec2; NJ2]> {
    let f = LocalFrame::of(pair).ok()?;
    let mut out = [DVec2::ZERO; NJ2];
    Camera::new(&f, view).project_pair(&pair.0, &mut out);
    Some(out)
}

/// The lifted motions Delta theta, one per view sample that has a best annotation with a
/// neighbouring frame.
pub fn lifted_motions<L: JointLimits, D: Dissimilarity>(
    target: &PairPosterior<'_, L, D>,
    theta: &Params,
    matches: &[crate::likelihood::ViewMatch],
    damping: f64,
) -> Vec<[f64; NP2]> {
    let kb = target.likelihood.knowledge();
    let base = fk(theta);
    // FK of each one-parameter perturbation, shared by all views.
    let perturbed: Vec<PosePair> = (0..NP2)
        .map(|k| {
            let mut t = *theta;
            t.0[k] += H;
            fk(&t)
        })
        .collect();
    let mut out = Vec::new();
    for m in matches {
        let e = &kb.entries()[m.best];
        let Some(nb) = e.next.or(e.prev).map(|n| &kb.entries()[n]) else {
            continue;
        };
        let Some(q) = project(&base, m.view) else {
            continue;
        };
        let Some(qn) = ic::normalize(&q) else {
            continue;
        };
        let c = q.iter().copied().sum::<DVec2>() / NJ2 as f64;
        let rms = (q.iter().map(|p| (*p - c).length_squared()).sum::<f64>() / NJ2 as f64).sqrt();
        let sim = ic::align(&e.ic.pts, &qn);
        let s2 = sim.length_squared();
        if s2 < 1e-18 {
            continue;
        }
        // Delta q = Delta p / (s e^{i a}) as complex numbers, then back to metres.
        let inv = DVec2::new(sim.x, -sim.y) / s2;
        let mut dx = DVector::<f64>::zeros(2 * NJ2);
        for k in 0..NJ2 {
            let d = inv.rotate(nb.ic.pts[k] - e.ic.pts[k]) * rms;
            dx[2 * k] = d.x;
            dx[2 * k + 1] = d.y;
        }
        let mut j = DMatrix::<f64>::zeros(2 * NJ2, NP2);
        let mut ok = true;
        for (k, p) in perturbed.iter().enumerate() {
            let Some(qk) = project(p, m.view) else {
                ok = false;
                break;
            };
            for r in 0..NJ2 {
                j[(2 * r, k)] = (qk[r].x - q[r].x) / H;
                j[(2 * r + 1, k)] = (qk[r].y - q[r].y) / H;
            }
        }
        if !ok {
            continue;
        }
        let mut a = &j * j.transpose();
        for d in 0..2 * NJ2 {
            a[(d, d)] += damping * damping;
        }
        let Some(chol) = a.cholesky() else { continue };
        let dtheta = j.transpose() * chol.solve(&dx);
        out.push(std::array::from_fn(|k| dtheta[k]));
    }
    out
}

impl<L: JointLimits, D: Dissimilarity> Proposal<PairPosterior<'_, L, D>> for VelocityBiased {
    type Aux = [f64; NP2];

    fn aux(
        &self,
        target: &PairPosterior<'_, L, D>,
        x: &Params,
        cache: &<PairPosterior<'_, L, D> as Target>::Cache,
    ) -> [f64; NP2] {
        let lifted = lifted_motions(target, x, &cache.matches, self.settings.damping);
        let mut var = self.sigma0.map(|s| s * s);
        if !lifted.is_empty() {
            let k = self.settings.scale * self.settings.scale / lifted.len() as f64;
            for d in &lifted {
                for (v, x) in var.iter_mut().zip(d) {
                    *v += k * x * x;
                }
            }
        }
        var.map(f64::sqrt)
    }

    fn draw<R: Rng + ?Sized>(&self, x: &Params, sigma: &[f64; NP2], rng: &mut R) -> Params {
        draw_diag(x, sigma, rng)
    }

    fn log_q(&self, to: &Params, from: &Params, sigma: &[f64; NP2]) -> f64 {
        log_q_diag(to, from, sigma)
    }
}
