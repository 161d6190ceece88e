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

use super::gaussian::Widths;
use super::kernel::Widths as ProposalWidths;
use crate::frame::LocalFrame;
use crate::interaction;
use crate::likelihood::Dissimilarity;
use crate::pose::{NP, NP2, Params, fk, fk_person};
use crate::posterior::{PairEval, PairPosterior};
use crate::prior::JointLimits;
use crate::skeleton::{NJ, NJ2, Person, PosePair};
use crate::view::{Camera, View};
use glam::DVec2;
use nalgebra::{DMatrix, DVector};

/// Settings of the velocity-biased proposal.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VelocitySettings {
    /// The small initial widths sigma_0.
    pub sigma0: Widths,
    /// Damping lambda of the pseudo-inverse, metres.
    pub damping: f64,
    /// A factor on the lifted motion (1 = eq. 12 as written).
    pub scale: f64,
    /// Which views' best annotations make D*. Absent in run.json files written before it
    /// existed: those runs used every view, and resume so.
    #[serde(default = "DStar::every_view")]
    pub d_star: DStar,
}

/// The views whose best annotations make the set D* of eq. 12.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum DStar {
    /// Every view sample's, as eq. 12 is written: every view must then be searched to its
    /// best at every step.
    EveryView,
    /// Those of the views whose term of L-hat counts at f64 precision
    /// ([`crate::likelihood::contributes`]): a view e^-45 below the best adds nothing to L and
    /// no motion here, so the chain need not find its best annotation (issue 17).
    Contributing,
}

impl DStar {
    fn every_view() -> Self {
        DStar::EveryView
    }
}

impl Default for VelocitySettings {
    fn default() -> Self {
        VelocitySettings {
            sigma0: Widths::DEFAULT.scaled(0.5),
            damping: 0.03,
            scale: 0.1,
            d_star: DStar::Contributing,
        }
    }
}

/// The proposal of eq. 12 over a pair posterior, on the free parameters.
#[derive(Clone, Debug)]
pub struct VelocityBiased {
    settings: VelocitySettings,
    sigma0: [f64; NP2],
    free: [bool; NP2],
}

impl VelocityBiased {
    /// The proposal with these settings, moving the parameters `free` marks.
    pub fn new(settings: VelocitySettings, free: &[bool; NP2]) -> Self {
        VelocityBiased {
            settings,
            sigma0: settings.sigma0.vector(free),
            free: *free,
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

/// FK of the pair at `theta` (chain coordinates) and of each one-parameter perturbation of
/// a free parameter (`None` for fixed ones): what [`lift_motion`] differentiates. A parameter
/// moves one person only (the chart touches B's root alone), so each perturbation keeps the
/// person it moves: the other's joints are the base's, bit for bit as a whole pair's FK.
pub struct Perturbed {
    base: PosePair,
    perturbed: Vec<Option<Person>>,
}

impl Perturbed {
    /// The forward differences' poses at `theta`.
    pub fn at(chart: &crate::pose::Chart, theta: &Params, free: &[bool; NP2]) -> Self {
        let perturbed = (0..NP2)
            .map(|k| {
                free[k].then(|| {
                    let mut t = *theta;
                    t.0[k] += H;
                    fk_person(chart.to_params(&t).person(k / NP))
                })
            })
            .collect();
        Perturbed {
            base: fk(&chart.to_params(theta)),
            perturbed,
        }
    }

    /// The pair of perturbation `k` (of a free parameter).
    fn pair(&self, k: usize, moved: &Person) -> PosePair {
        let mut p = self.base;
        let o = (k / NP) * NJ;
        p.0[o..o + NJ].copy_from_slice(moved);
        p
    }
}

/// The 2D motion from annotation `from` to annotation `to` (knowledge-base indices), seen
/// under `view`, lifted to parameters: Delta theta = J^T (J J^T + lambda^2 I)^-1 Delta x, only
/// the free parameters moving. `None` where the projection or its alignment degenerates.
pub fn lift_motion(
    kb: &crate::knowledge::KnowledgeBase,
    at: &Perturbed,
    view: View,
    from: usize,
    to: usize,
    damping: f64,
) -> Option<[f64; NP2]> {
    let (e, nb) = (&kb.entries()[from], &kb.entries()[to]);
    // Hidden joints (docs/SPEC.md 5a): the motion is read over the joints both frames see, so
    // two frames of different hidden patterns give none (the proposal then has no drift).
    if e.mask != nb.mask {
        return None;
    }
    let q = project(&at.base, view)?;
    // The RMS is the normalisation's own: normalised motion maps back to metres with it.
    let (qn, rms) = interaction::normalize_seen_scaled(&q, &e.seen)?;
    let sim = interaction::align(&e.ic.pts, &qn);
    let s2 = sim.length_squared();
    if s2 < 1e-18 {
        return None;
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
    for (k, p) in at.perturbed.iter().enumerate() {
        let Some(p) = p else { continue };
        let qk = project(&at.pair(k, p), view)?;
        // A hidden joint's row stays zero: its motion is not asked for.
        for r in (0..NJ2).filter(|&r| e.seen[r]) {
            j[(2 * r, k)] = (qk[r].x - q[r].x) / H;
            j[(2 * r + 1, k)] = (qk[r].y - q[r].y) / H;
        }
    }
    let mut a = &j * j.transpose();
    for d in 0..2 * NJ2 {
        a[(d, d)] += damping * damping;
    }
    let chol = a.cholesky()?;
    let dtheta = j.transpose() * chol.solve(&dx);
    Some(std::array::from_fn(|k| dtheta[k]))
}

/// The lifted motions Delta theta, one per view sample in D* (`in_d_star`) whose best annotation
/// has a neighbouring frame (its next, else its previous); only the parameters `free` marks move.
pub fn lifted_motions(
    kb: &crate::knowledge::KnowledgeBase,
    chart: &crate::pose::Chart,
    theta: &Params,
    matches: &[crate::likelihood::ViewMatch],
    damping: f64,
    free: &[bool; NP2],
    in_d_star: impl Fn(&crate::likelihood::ViewMatch) -> bool,
) -> Vec<[f64; NP2]> {
    let at = Perturbed::at(chart, theta, free);
    matches
        .iter()
        .filter(|m| in_d_star(m))
        .filter_map(|m| {
            let e = &kb.entries()[m.best];
            let nb = e.next.or(e.prev)?;
            lift_motion(kb, &at, m.view, m.best, nb, damping)
        })
        .collect()
}

impl<L: JointLimits, D: Dissimilarity> ProposalWidths<PairPosterior<'_, L, D>> for VelocityBiased {
    fn name(&self) -> &'static str {
        "velocity"
    }
    fn state_dependent(&self) -> bool {
        true
    }
    fn widths(&self, target: &PairPosterior<'_, L, D>, x: &Params, e: &PairEval) -> [f64; NP2] {
        let kb = target.likelihood.knowledge();
        let least = crate::likelihood::least_exact(&e.matches);
        let margin = target.likelihood.negligible_margin();
        let every = self.settings.d_star == DStar::EveryView;
        debug_assert!(
            !every || e.matches.iter().all(|m| !m.bounded),
            "D* of every view needs every view searched to its best"
        );
        let lifted = lifted_motions(
            kb,
            &target.chart,
            x,
            &e.matches,
            self.settings.damping,
            &self.free,
            |m| every || crate::likelihood::contributes(m, least, margin),
        );
        let mut var = self.sigma0.map(|s| s * s);
        if !lifted.is_empty() {
            let k = self.settings.scale * self.settings.scale / lifted.len() as f64;
            for d in &lifted {
                for ((v, x), f) in var.iter_mut().zip(d).zip(&self.free) {
                    if *f {
                        *v += k * x * x;
                    }
                }
            }
        }
        var.map(f64::sqrt)
    }
}
