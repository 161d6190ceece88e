//! A move that follows an annotated clip: from the annotation the state matches best, propose
//! the pose that explains the clip's next (or previous) frame, by lifting that annotated 2D
//! motion to parameters, plus a small Gaussian. The reverse move's density is computed at the
//! proposed state from its own best match, so the move is exact Metropolis-Hastings.
//!
//! With D(theta, +1) the lifted motion to the next frame of theta's best match (under the
//! view that matches best) and D(theta, -1) to the previous one, the proposal is the mixture
//!
//! q(theta' | theta) = sum_{d = +-1, D(theta, d) defined} 1/2 N(theta'; theta + D(theta, d), k^2 sigma^2)
//!
//! and the move is accepted with pi(theta') q(theta | theta') / (pi(theta) q(theta' | theta)).
//! Where the chosen direction has no frame (a clip's end), the chain stays (the other half of
//! the mixture is all that can reach another state).

use super::kernel::{Kernel, Model, MoveCount, Phase, State, log_q_diag};
use super::velocity::{Perturbed, lift_motion};
use crate::likelihood::Dissimilarity;
use crate::pose::{NP2, Params};
use crate::posterior::{PairEval, PairPosterior};
use crate::prior::JointLimits;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Settings of the clip-following move.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClipSettings {
    /// Apply the move every this many steps (0, the default: never; on salsa it accepted
    /// under 1 % of its proposals, docs/sampler.md).
    pub every: u64,
    /// The Gaussian's widths.
    pub sigma: super::gaussian::Widths,
    /// Damping lambda of the pseudo-inverse, metres.
    pub damping: f64,
}

/// The clip move's default widths: 0.15 of the Gaussian proposal's. The lifted motions to the
/// next frame and back from it differ by about 0.001 rad a parameter on the demo, so the
/// Gaussian must be about that wide for the reverse move to be likely; much wider and the
/// proposal leaves the truncation window (docs/sampler.md). Not adapted: a rejection because
/// the Gaussian is too narrow to reach back would shrink it further.
pub const CLIP_WIDTH_SCALE: f64 = 0.15;

impl ClipSettings {
    /// The move switched off (runs of format 1 had none).
    pub fn off() -> Self {
        ClipSettings {
            every: 0,
            ..ClipSettings::default()
        }
    }
}

impl Default for ClipSettings {
    fn default() -> Self {
        ClipSettings {
            every: 0,
            sigma: super::gaussian::Widths::DEFAULT.scaled(CLIP_WIDTH_SCALE),
            damping: 0.03,
        }
    }
}

/// Two state-dependent displacements of theta (forward, backward), either of which may be
/// absent at a state.
///
/// # Example
///
/// A pull towards the mode of a 1-D standard normal (theta's first coordinate): the forward
/// drift is -x / 2, the backward one absent, so half the proposals stay put. [`DriftMove`]
/// adds the Hastings term from the reverse drift at the proposed state, and the chain keeps
/// the target's moments.
///
/// ```
/// use pairlift_core::pose::{NP2, Params};
/// use pairlift_core::sampler::clip::{Drift, DriftMove};
/// use pairlift_core::sampler::pair::chain_rng;
/// use pairlift_core::sampler::{Kernel, Model, MoveCount, Phase, State};
/// use pairlift_core::view::{View, ViewKde};
///
/// # struct Normal { kde: ViewKde }
/// # impl Model for Normal {
/// #     type Eval = f64;
/// #     fn evaluate(&self, theta: &Params, _: &[View], _: Option<&f64>) -> f64 { theta.0[0] }
/// #     fn evaluate_view(&self, _: &Params, e: &f64, _: usize, _: View) -> f64 { *e }
/// #     fn log_target(&self, x: &f64) -> f64 { -0.5 * x * x }
/// #     fn kde(&self) -> &ViewKde { &self.kde }
/// # }
/// // `Normal`: N(x; 0, 1) on theta[0], as in the example of `sampler::Model`.
/// let model = Normal { kde: ViewKde::new(vec![View::new(0.0, 1.5)], 0.5).unwrap() };
///
/// struct TowardsZero;
///
/// impl<M: Model> Drift<M> for TowardsZero {
///     fn name(&self) -> &'static str {
///         "towards-zero"
///     }
///     fn drifts(&self, _model: &M, theta: &Params, _e: &M::Eval) -> [Option<[f64; NP2]>; 2] {
///         let mut d = [0.0; NP2];
///         d[0] = -0.5 * theta.0[0];
///         [Some(d), None]
///     }
/// }
///
/// let mut sigma = [0.0; NP2]; // 0: the parameter stays fixed
/// sigma[0] = 0.8;
/// let kernel = DriftMove::new(TowardsZero, sigma);
/// let mut state = State::new(&model, Params([0.0; NP2]), vec![]);
/// let mut counts = vec![MoveCount::default(); 1];
/// let mut rng = chain_rng(7, 0);
/// let xs: Vec<f64> = (1..=20_000)
///     .map(|step| {
///         kernel.apply(&model, &mut state, &mut rng, step, Phase::Sampling, &mut counts);
///         state.theta.0[0]
///     })
///     .collect();
/// let mean = xs.iter().sum::<f64>() / xs.len() as f64;
/// let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
/// assert!(mean.abs() < 0.1 && (var - 1.0).abs() < 0.15, "mean {mean}, var {var}");
/// // Only the forward half of the mixture proposes anything.
/// assert!(counts[0].proposed > 9_000 && counts[0].proposed < 11_000);
/// ```
pub trait Drift<M: Model>: Sync {
    /// The move's name in the statistics.
    fn name(&self) -> &'static str;
    /// The displacements at a state.
    fn drifts(&self, model: &M, theta: &Params, e: &M::Eval) -> [Option<[f64; NP2]>; 2];
}

/// Metropolis-Hastings over the drift mixture of the module's doc, the views kept. Its widths
/// are fixed (no adaptation).
pub struct DriftMove<F> {
    /// The displacements the proposal is centred on.
    pub drift: F,
    sigma: [f64; NP2],
    hastings: bool,
}

impl<F> DriftMove<F> {
    /// The move over `drift` with Gaussian widths `sigma` (0: parameter fixed).
    pub fn new(drift: F, sigma: [f64; NP2]) -> Self {
        DriftMove {
            drift,
            sigma,
            hastings: true,
        }
    }

    /// log q(to | from) up to the constant shared by all states, given `from`'s drifts: each
    /// present drift a component of weight 1/2.
    fn log_q(&self, to: &Params, from: &Params, drifts: &[Option<[f64; NP2]>; 2]) -> f64 {
        let terms = drifts.iter().flatten().map(|d| {
            let mean = Params(std::array::from_fn(|i| from.0[i] + d[i]));
            0.5f64.ln() + log_q_diag(to, &mean, &self.sigma)
        });
        crate::math::logsumexp(terms)
    }
}

impl<M: Model, F: Drift<M>> Kernel<M> for DriftMove<F> {
    fn moves(&self) -> Vec<&'static str> {
        vec![self.drift.name()]
    }

    fn apply(
        &self,
        model: &M,
        s: &mut State<M::Eval>,
        rng: &mut ChaCha8Rng,
        _step: u64,
        _phase: Phase,
        counts: &mut [MoveCount],
    ) -> bool {
        // Every draw is made whatever the outcome, so the stream does not depend on it.
        let dir = usize::from(rng.random::<f64>() < 0.5);
        let z: [f64; NP2] = std::array::from_fn(|_| rng.sample(StandardNormal));
        let u: f64 = rng.random();
        let fwd = self.drift.drifts(model, &s.theta, &s.eval);
        let Some(d) = fwd[dir] else {
            return false;
        };
        counts[0].proposed += 1;
        let mut y = s.theta;
        for (((v, di), zi), w) in y.0.iter_mut().zip(&d).zip(&z).zip(&self.sigma) {
            if *w > 0.0 {
                *v += di + w * zi;
            }
        }
        let e = model.evaluate(&y, &s.views, Some(&s.eval));
        let lt = model.log_target(&e);
        if lt == f64::NEG_INFINITY || lt.is_nan() {
            return false;
        }
        let mut log_alpha = lt - s.log_target;
        if self.hastings {
            let back = self.drift.drifts(model, &y, &e);
            log_alpha += self.log_q(&s.theta, &y, &back) - self.log_q(&y, &s.theta, &fwd);
        }
        if log_alpha.is_nan() {
            log_alpha = f64::NEG_INFINITY;
        }
        if u.ln() < log_alpha {
            s.accept(y, e, lt, None);
            counts[0].accepted += 1;
            true
        } else {
            false
        }
    }
}

/// The clip-following drift: the annotated motion from the state's best match (under the view
/// that matches best) to its clip's next and previous frames, lifted to the free parameters.
pub struct ClipDrift {
    free: [bool; NP2],
    damping: f64,
}

/// The clip-following move of a run.
pub fn clip_move(settings: &ClipSettings, free: &[bool; NP2]) -> DriftMove<ClipDrift> {
    DriftMove::new(
        ClipDrift {
            free: *free,
            damping: settings.damping,
        },
        settings.sigma.vector(free),
    )
}

impl<L: JointLimits, D: Dissimilarity> Drift<PairPosterior<'_, L, D>> for ClipDrift {
    fn name(&self) -> &'static str {
        "clip"
    }

    fn drifts(
        &self,
        model: &PairPosterior<'_, L, D>,
        theta: &Params,
        e: &PairEval,
    ) -> [Option<[f64; NP2]>; 2] {
        // The view that matches best (the first of the highest l).
        let mut best: Option<&crate::likelihood::ViewMatch> = None;
        for m in &e.matches {
            if best.is_none_or(|b| m.l > b.l) {
                best = Some(m);
            }
        }
        let Some(m) = best else {
            return [None, None];
        };
        let kb = model.likelihood.knowledge();
        let entry = &kb.entries()[m.best];
        if entry.next.is_none() && entry.prev.is_none() {
            return [None, None];
        }
        let at = Perturbed::at(&model.chart, theta, &self.free);
        [entry.next, entry.prev]
            .map(|to| to.and_then(|to| lift_motion(kb, &at, m.view, m.best, to, self.damping)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::pair::chain_rng;
    use crate::view::{View, ViewKde};

    /// x = coordinate 6 of theta, target N(0, 1), no views.
    struct Normal(ViewKde);
    impl Model for Normal {
        type Eval = f64;
        fn evaluate(&self, theta: &Params, _: &[View], _: Option<&f64>) -> f64 {
            theta.0[6]
        }
        fn evaluate_view(&self, _: &Params, e: &f64, _: usize, _: View) -> f64 {
            *e
        }
        fn log_target(&self, x: &f64) -> f64 {
            -0.5 * x * x
        }
        fn kde(&self) -> &ViewKde {
            &self.0
        }
    }

    /// Asymmetric, state-dependent drifts: forward +0.6, backward -0.4 - 0.3 x, and no
    /// backward drift above x = 1.5 (a clip's end).
    struct Skewed;
    impl Drift<Normal> for Skewed {
        fn name(&self) -> &'static str {
            "skewed"
        }
        fn drifts(&self, _: &Normal, theta: &Params, _: &f64) -> [Option<[f64; NP2]>; 2] {
            let x = theta.0[6];
            let mut f = [0.0; NP2];
            f[6] = 0.6;
            let mut b = [0.0; NP2];
            b[6] = -0.4 - 0.3 * x;
            [Some(f), (x <= 1.5).then_some(b)]
        }
    }

    fn moments(hastings: bool) -> (f64, f64) {
        let model = Normal(ViewKde::new(vec![View::new(0.0, 1.5)], 0.5).unwrap());
        let mut sigma = [0.0; NP2];
        sigma[6] = 0.4;
        let mut k = DriftMove::new(Skewed, sigma);
        k.hastings = hastings;
        let mut s = State::new(&model, Params([0.0; NP2]), vec![]);
        let mut counts = vec![MoveCount::default()];
        let mut rng = chain_rng(3, 0);
        let n = 400_000;
        let (mut m1, mut m2) = (0.0, 0.0);
        for t in 1..=n {
            k.apply(&model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
            m1 += s.theta.0[6];
            m2 += s.theta.0[6].powi(2);
        }
        let m = m1 / n as f64;
        assert!(counts[0].acceptance() > 0.1, "{:?}", counts[0]);
        (m, m2 / n as f64 - m * m)
    }

    #[test]
    fn the_drift_move_recovers_its_target() {
        let (m, v) = moments(true);
        assert!(
            m.abs() < 0.05 && (v - 1.0).abs() < 0.06,
            "mean {m}, var {v}"
        );
    }

    #[test]
    fn dropping_the_drift_moves_hastings_term_is_wrong() {
        let (m, v) = moments(false);
        assert!(
            m.abs() > 0.15 || (v - 1.0).abs() > 0.2,
            "mean {m}, var {v} should be off"
        );
    }
}
