//! Transition kernels over a chain state (theta, views): a [`Model`] says what the target is,
//! a [`Kernel`] moves a [`State`] leaving it invariant, and kernels compose ([`Cycle`]). Each
//! move is Metropolis-Hastings with its Hastings term computed from both ends.

use crate::pose::{NP2, Params};
use crate::view::{View, ViewKde, wrap};
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// What the kernels need of a target over (theta, views).
///
/// # Example
///
/// A 1-D standard normal on theta's first coordinate, with no view samples, drawn with the
/// crate's Gaussian random walk ([`DiagonalMove`] over [`crate::sampler::gaussian::Gaussian`]):
///
/// ```
/// use pairlift_core::pose::{NP2, Params};
/// use pairlift_core::sampler::gaussian::{Gaussian, Widths as GaussianWidths};
/// use pairlift_core::sampler::pair::chain_rng;
/// use pairlift_core::sampler::{DiagonalMove, Kernel, Model, MoveCount, Phase, State};
/// use pairlift_core::view::{View, ViewKde};
///
/// /// N(x; 0, 1) with x = theta[0]; an evaluation is x itself.
/// struct Normal {
///     kde: ViewKde,
/// }
///
/// impl Model for Normal {
///     type Eval = f64;
///     fn evaluate(&self, theta: &Params, _views: &[View], _near: Option<&f64>) -> f64 {
///         theta.0[0]
///     }
///     fn evaluate_view(&self, _theta: &Params, e: &f64, _i: usize, _v: View) -> f64 {
///         *e // the target does not depend on views
///     }
///     fn log_target(&self, x: &f64) -> f64 {
///         -0.5 * x * x
///     }
///     fn kde(&self) -> &ViewKde {
///         &self.kde // unused without view samples, but every model has one
///     }
/// }
///
/// let model = Normal { kde: ViewKde::new(vec![View::new(0.0, 1.5)], 0.5).unwrap() };
/// // Only parameter 0 (a root-rotation component of person A) moves, with width 1.
/// let mut free = [false; NP2];
/// free[0] = true;
/// let widths = GaussianWidths { root_rotation: 1.0, ..GaussianWidths::DEFAULT };
/// let kernel = DiagonalMove::new(Gaussian::new(widths, &free));
///
/// let mut state = State::new(&model, Params([0.0; NP2]), vec![]);
/// let mut counts = vec![MoveCount::default(); 1]; // one counter a move type: "gaussian"
/// let mut rng = chain_rng(7, 0);
/// let n = 20_000;
/// let mut sum = 0.0;
/// for step in 1..=n {
///     kernel.apply(&model, &mut state, &mut rng, step, Phase::Sampling, &mut counts);
///     sum += state.theta.0[0];
/// }
/// let mean = sum / n as f64;
/// assert!(mean.abs() < 0.1, "mean {mean}");
/// assert!(counts[0].acceptance() > 0.5, "{:?}", counts[0]);
/// ```
pub trait Model: Sync {
    /// One evaluation (the target and whatever was found on the way).
    type Eval: Clone + Send + Sync;
    /// Evaluates (theta, views); `near` is a nearby state's evaluation to start searches from
    /// (a speed-up only: the result must not depend on it), except for a target with a latent
    /// annotation (SPEC 6b), where `near` is the state the proposal leaves and carries its
    /// annotation (`None`: a chain's start, which takes the best).
    fn evaluate(&self, theta: &Params, views: &[View], near: Option<&Self::Eval>) -> Self::Eval;
    /// The evaluation after view `i` of the state evaluated as `e` is replaced by `v`.
    fn evaluate_view(&self, theta: &Params, e: &Self::Eval, i: usize, v: View) -> Self::Eval;
    /// The log target density of an evaluation (-infinity: density zero).
    fn log_target(&self, e: &Self::Eval) -> f64;
    /// The view density p(v) of the auxiliary views.
    fn kde(&self) -> &ViewKde;
    /// Searches ahead for a sweep of view moves: `proposals[i]` is to replace view i of the
    /// state evaluated as `e`, each in turn after the previous decision. What it finds goes to
    /// [`Model::evaluate_view_above`] (a speed-up only); the default finds nothing.
    fn look_ahead(
        &self,
        _theta: &Params,
        _e: &Self::Eval,
        _proposals: &[View],
    ) -> Vec<crate::likelihood::ViewMatch> {
        Vec::new()
    }
    /// [`Model::evaluate_view`] for a decision that needs only to know whether the log target
    /// clears `floor`, given the sweep's look-ahead for this proposal (`None`: none): `None`
    /// where the model proves it below (the move is refused, as the full evaluation would
    /// have it refused), else the evaluation. Default: evaluates in full.
    fn evaluate_view_above(
        &self,
        theta: &Params,
        e: &Self::Eval,
        i: usize,
        v: View,
        _ahead: Option<&crate::likelihood::ViewMatch>,
        _floor: f64,
    ) -> Option<Self::Eval> {
        Some(self.evaluate_view(theta, e, i, v))
    }
}

/// A chain's state: the parameters, the view samples and their evaluation.
#[derive(Clone, Debug)]
pub struct State<E> {
    /// The parameters (108, in the chain's coordinates).
    pub theta: Params,
    /// The auxiliary view samples v_1..v_m (SPEC 6).
    pub views: Vec<View>,
    /// The model's evaluation at (theta, views).
    pub eval: E,
    /// `model.log_target(&eval)`, kept so that a move need not recompute it.
    pub log_target: f64,
    /// A state-dependent proposal's widths at this state, kept until the state changes.
    pub widths: Option<Box<[f64; NP2]>>,
}

impl<E: Clone> State<E> {
    /// The state at (theta, views), evaluated.
    pub fn new<M: Model<Eval = E>>(model: &M, theta: Params, views: Vec<View>) -> Self {
        let eval = model.evaluate(&theta, &views, None);
        State::from_eval(model, theta, views, eval)
    }
}

impl<E> State<E> {
    /// The state at (theta, views) with its evaluation made already (a resumed chain's, whose
    /// evaluation carries what theta and the views do not: the latent target's annotation).
    pub fn from_eval<M: Model<Eval = E>>(
        model: &M,
        theta: Params,
        views: Vec<View>,
        eval: E,
    ) -> Self {
        let log_target = model.log_target(&eval);
        State {
            theta,
            views,
            eval,
            log_target,
            widths: None,
        }
    }

    /// Moves the state to an accepted proposal (theta, its evaluation and log target), with
    /// the state-dependent `widths` there where the move computed them.
    pub fn accept(&mut self, theta: Params, eval: E, log_target: f64, widths: Option<[f64; NP2]>) {
        self.theta = theta;
        self.eval = eval;
        self.log_target = log_target;
        self.widths = widths.map(Box::new);
    }
}

/// Proposals and acceptances of one move type, and its adapted log step scale.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MoveCount {
    /// The move type's name, as [`Kernel::moves`] gives it.
    pub name: String,
    /// Proposals made.
    pub proposed: u64,
    /// Proposals accepted.
    pub accepted: u64,
    /// log of the factor on the move's widths, adapted during warm-up and then frozen.
    #[serde(default)]
    pub log_scale: f64,
    /// Proposals refused on a bound of their log target, before a full evaluation (issue 17:
    /// the decision was certain without it).
    #[serde(default)]
    pub settled_by_bound: u64,
    /// Accepted proposals that moved the pose by at least [`crate::align::FAR_M`] (D_C);
    /// counted by the moves made to travel (depth reflections, jumps between annotations).
    #[serde(default)]
    pub moved_far: u64,
}

/// Whether a step belongs to the warm-up (adaptation on, samples discarded) or the sampling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// Warm-up step `t` (1-based): moves that adapt their scale do so with gain
    /// 2 / (t + 10)^0.6.
    Warmup(u64),
    /// Sampling: every kernel is fixed, so the chain is exact Metropolis-Hastings.
    Sampling,
}

/// The acceptance rate the adaptation aims at (Roberts, Gelman and Gilks 1997: 0.234 for
/// random-walk proposals in many dimensions).
pub const TARGET_ACCEPTANCE: f64 = 0.234;

impl Phase {
    /// The Robbins-Monro step for an acceptance probability `alpha`, or `None` when sampling.
    pub fn adaptation(&self, alpha: f64) -> Option<f64> {
        match self {
            Phase::Warmup(t) => {
                Some(2.0 * (alpha - TARGET_ACCEPTANCE) / (*t as f64 + 10.0).powf(0.6))
            }
            Phase::Sampling => None,
        }
    }
}

impl MoveCount {
    /// The acceptance rate (0 before any proposal).
    pub fn acceptance(&self) -> f64 {
        if self.proposed == 0 {
            0.0
        } else {
            self.accepted as f64 / self.proposed as f64
        }
    }
}

/// A transition kernel that leaves the model's target invariant.
///
/// # Example
///
/// An independence sampler on theta's first coordinate: x' ~ N(0, 2^2) whatever the state,
/// accepted with pi(x') q(x) / (pi(x) q(x')); then composed with the Gaussian random walk in a
/// [`Cycle`]. `Normal` is the 1-D standard normal of [`Model`]'s example.
///
/// ```
/// # use pairlift_core::sampler::gaussian::{Gaussian, Widths as GaussianWidths};
/// # use pairlift_core::sampler::pair::chain_rng;
/// # use pairlift_core::sampler::{Cycle, DiagonalMove};
/// # use pairlift_core::pose::{NP2, Params};
/// # use pairlift_core::sampler::Model;
/// # use pairlift_core::view::{View, ViewKde};
/// # struct Normal { kde: ViewKde }
/// # impl Model for Normal {
/// #     type Eval = f64;
/// #     fn evaluate(&self, theta: &Params, _: &[View], _: Option<&f64>) -> f64 { theta.0[0] }
/// #     fn evaluate_view(&self, _: &Params, e: &f64, _: usize, _: View) -> f64 { *e }
/// #     fn log_target(&self, x: &f64) -> f64 { -0.5 * x * x }
/// #     fn kde(&self) -> &ViewKde { &self.kde }
/// # }
/// # let model = Normal { kde: ViewKde::new(vec![View::new(0.0, 1.5)], 0.5).unwrap() };
/// use pairlift_core::sampler::{Kernel, MoveCount, Phase, State};
/// use rand::RngExt;
/// use rand_chacha::ChaCha8Rng;
/// use rand_distr::StandardNormal;
///
/// struct Independence;
///
/// impl<M: Model> Kernel<M> for Independence {
///     fn moves(&self) -> Vec<&'static str> {
///         vec!["independence"]
///     }
///     fn apply(
///         &self,
///         model: &M,
///         s: &mut State<M::Eval>,
///         rng: &mut ChaCha8Rng,
///         _step: u64,
///         _phase: Phase,
///         counts: &mut [MoveCount],
///     ) -> bool {
///         let log_q = |x: f64| -x * x / 8.0; // N(x; 0, 2^2) without its constant
///         let mut y = s.theta;
///         y.0[0] = 2.0 * rng.sample::<f64, _>(StandardNormal);
///         let u: f64 = rng.random();
///         counts[0].proposed += 1;
///         let e = model.evaluate(&y, &s.views, Some(&s.eval));
///         let lt = model.log_target(&e);
///         if u.ln() < lt - s.log_target + log_q(s.theta.0[0]) - log_q(y.0[0]) {
///             s.accept(y, e, lt, None);
///             counts[0].accepted += 1;
///             true
///         } else {
///             false
///         }
///     }
/// }
///
/// let mut free = [false; NP2];
/// free[0] = true;
/// let walk = GaussianWidths { root_rotation: 1.0, ..GaussianWidths::DEFAULT };
/// let cycle = Cycle::new()
///     .with(Independence, 1)
///     .with(DiagonalMove::new(Gaussian::new(walk, &free)), 2); // every other step
/// let mut counts = cycle.counters();
/// assert_eq!(cycle.moves(), ["independence", "gaussian"]);
///
/// let mut state = State::new(&model, Params([0.0; NP2]), vec![]);
/// let mut rng = chain_rng(7, 0);
/// let n = 10_000;
/// let mut sum = 0.0;
/// for step in 1..=n {
///     cycle.apply(&model, &mut state, &mut rng, step, Phase::Sampling, &mut counts);
///     sum += state.theta.0[0];
/// }
/// assert!((sum / n as f64).abs() < 0.1);
/// assert_eq!((counts[0].proposed, counts[1].proposed), (n, n / 2));
/// ```
pub trait Kernel<M: Model>: Sync {
    /// The move types it counts, in the order of its counters.
    fn moves(&self) -> Vec<&'static str>;
    /// Applies the kernel once at chain step `step` (1-based) in `phase`; `counts` has one
    /// counter a move type. Returns whether the state changed.
    fn apply(
        &self,
        model: &M,
        s: &mut State<M::Eval>,
        rng: &mut ChaCha8Rng,
        step: u64,
        phase: Phase,
        counts: &mut [MoveCount],
    ) -> bool;
}

/// Kernels applied in turn, each on the steps that are a multiple of its period. Every part
/// leaves the target invariant, so the cycle does.
pub struct Cycle<'k, M: Model> {
    parts: Vec<(Box<dyn Kernel<M> + 'k>, u64)>,
}

impl<'k, M: Model> Cycle<'k, M> {
    /// An empty cycle.
    pub fn new() -> Self {
        Cycle { parts: Vec::new() }
    }
    /// Adds a kernel applied every `every` steps (1: every step).
    pub fn with(mut self, k: impl Kernel<M> + 'k, every: u64) -> Self {
        self.parts.push((Box::new(k), every.max(1)));
        self
    }
    /// Fresh counters for every move type of every part.
    pub fn counters(&self) -> Vec<MoveCount> {
        self.parts
            .iter()
            .flat_map(|(k, _)| k.moves())
            .map(|n| MoveCount {
                name: n.to_string(),
                ..MoveCount::default()
            })
            .collect()
    }
}

impl<M: Model> Default for Cycle<'_, M> {
    fn default() -> Self {
        Self::new()
    }
}

impl<M: Model> Kernel<M> for Cycle<'_, M> {
    fn moves(&self) -> Vec<&'static str> {
        self.parts.iter().flat_map(|(k, _)| k.moves()).collect()
    }
    fn apply(
        &self,
        model: &M,
        s: &mut State<M::Eval>,
        rng: &mut ChaCha8Rng,
        step: u64,
        phase: Phase,
        counts: &mut [MoveCount],
    ) -> bool {
        let mut changed = false;
        let mut at = 0;
        for (k, every) in &self.parts {
            let n = k.moves().len();
            if step.is_multiple_of(*every) {
                changed |= k.apply(model, s, rng, step, phase, &mut counts[at..at + n]);
            }
            at += n;
        }
        changed
    }
}

/// Per-parameter widths of a diagonal Gaussian proposal on theta, possibly state-dependent.
/// A width of 0 holds that parameter fixed (the gauge, fixed bone lengths).
///
/// # Example
///
/// Widths that grow away from the mode, 0.3 + 0.8 |x| on theta's first coordinate: state
/// dependent, so [`DiagonalMove`] computes them at both ends for its Hastings term, and the
/// chain still has the target's moments. `Normal` is the 1-D standard normal of [`Model`]'s
/// example.
///
/// ```
/// # use pairlift_core::sampler::pair::chain_rng;
/// # use pairlift_core::pose::{NP2, Params};
/// # use pairlift_core::sampler::Model;
/// # use pairlift_core::view::{View, ViewKde};
/// # struct Normal { kde: ViewKde }
/// # impl Model for Normal {
/// #     type Eval = f64;
/// #     fn evaluate(&self, theta: &Params, _: &[View], _: Option<&f64>) -> f64 { theta.0[0] }
/// #     fn evaluate_view(&self, _: &Params, e: &f64, _: usize, _: View) -> f64 { *e }
/// #     fn log_target(&self, x: &f64) -> f64 { -0.5 * x * x }
/// #     fn kde(&self) -> &ViewKde { &self.kde }
/// # }
/// # let model = Normal { kde: ViewKde::new(vec![View::new(0.0, 1.5)], 0.5).unwrap() };
/// use pairlift_core::sampler::{DiagonalMove, Kernel, MoveCount, Phase, State, Widths};
///
/// struct Widening;
///
/// impl<M: Model> Widths<M> for Widening {
///     fn name(&self) -> &'static str {
///         "widening"
///     }
///     fn state_dependent(&self) -> bool {
///         true
///     }
///     fn widths(&self, _model: &M, theta: &Params, _e: &M::Eval) -> [f64; NP2] {
///         let mut w = [0.0; NP2]; // 0: every other parameter stays fixed
///         w[0] = 0.3 + 0.8 * theta.0[0].abs();
///         w
///     }
/// }
///
/// let kernel = DiagonalMove::new(Widening);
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
/// ```
pub trait Widths<M: Model>: Sync {
    /// The move's name in the statistics.
    fn name(&self) -> &'static str;
    /// Whether the widths depend on the state (then they are computed at both ends).
    fn state_dependent(&self) -> bool;
    /// The widths at a state.
    fn widths(&self, model: &M, theta: &Params, e: &M::Eval) -> [f64; NP2];
}

/// Metropolis-Hastings with theta' = theta + k sigma(theta) * z, the views kept: the paper's
/// unbiased Gaussian and velocity-biased (eq. 12) proposals. Hastings term
/// log N(theta; theta', k sigma(theta')) - log N(theta'; theta, k sigma(theta)). The factor k
/// (the counter's `log_scale`) adapts during warm-up towards [`TARGET_ACCEPTANCE`] and is
/// fixed while sampling.
pub struct DiagonalMove<W> {
    /// The proposal's per-parameter widths sigma(theta).
    pub widths: W,
    hastings: bool,
}

impl<W> DiagonalMove<W> {
    /// The move over these widths.
    pub fn new(widths: W) -> Self {
        DiagonalMove {
            widths,
            hastings: true,
        }
    }
}

/// log N(to; from, diag sigma^2) over the parameters of positive width, without the constant.
pub fn log_q_diag(to: &Params, from: &Params, sigma: &[f64; NP2]) -> f64 {
    to.0.iter()
        .zip(&from.0)
        .zip(sigma)
        .filter(|(_, s)| **s > 0.0)
        .map(|((a, b), s)| -(a - b).powi(2) / (2.0 * s * s) - s.ln())
        .sum()
}

/// Draws theta + sigma * z (a parameter of width 0 is kept exactly).
pub fn draw_diag<R: Rng + ?Sized>(x: &Params, sigma: &[f64; NP2], rng: &mut R) -> Params {
    let mut y = *x;
    for (v, s) in y.0.iter_mut().zip(sigma) {
        let z: f64 = rng.sample(StandardNormal);
        if *s > 0.0 {
            *v += s * z;
        }
    }
    y
}

impl<M: Model, W: Widths<M>> Kernel<M> for DiagonalMove<W> {
    fn moves(&self) -> Vec<&'static str> {
        vec![self.widths.name()]
    }
    fn apply(
        &self,
        model: &M,
        s: &mut State<M::Eval>,
        rng: &mut ChaCha8Rng,
        _step: u64,
        phase: Phase,
        counts: &mut [MoveCount],
    ) -> bool {
        counts[0].proposed += 1;
        let k = counts[0].log_scale.exp();
        let scaled = |w: [f64; NP2]| w.map(|x| x * k);
        let sx = match &s.widths {
            Some(w) => **w,
            None => {
                let w = self.widths.widths(model, &s.theta, &s.eval);
                if self.widths.state_dependent() {
                    s.widths = Some(Box::new(w));
                }
                w
            }
        };
        let y = draw_diag(&s.theta, &scaled(sx), rng);
        // The uniform is drawn every step, so the random stream does not depend on the outcome.
        let u: f64 = rng.random();
        let e = model.evaluate(&y, &s.views, Some(&s.eval));
        let lt = model.log_target(&e);
        if lt == f64::NEG_INFINITY || lt.is_nan() {
            if let Some(d) = phase.adaptation(0.0) {
                counts[0].log_scale += d;
            }
            return false;
        }
        let sy = if self.widths.state_dependent() {
            self.widths.widths(model, &y, &e)
        } else {
            sx
        };
        let mut log_alpha = lt - s.log_target;
        if self.hastings {
            log_alpha +=
                log_q_diag(&s.theta, &y, &scaled(sy)) - log_q_diag(&y, &s.theta, &scaled(sx));
        }
        if let Some(d) = phase.adaptation(log_alpha.min(0.0).exp()) {
            counts[0].log_scale += d;
        }
        if u.ln() < log_alpha {
            s.accept(y, e, lt, self.widths.state_dependent().then_some(sy));
            counts[0].accepted += 1;
            true
        } else {
            false
        }
    }
}

/// Moves on the view samples, each view in turn: with probability `independence` a fresh draw
/// from the view KDE (Hastings term log p(v) - log p(v'), which cancels the target's view
/// factor: the ratio of the non-view factors decides), else a Gaussian step in the KDE's own
/// coordinates (psi on the circle, phi unfolded) of a width drawn from `scales` (a symmetric
/// mixture: Hastings term 0).
#[derive(Clone, Debug)]
pub struct ViewMoves {
    /// The probability of a fresh draw from the KDE rather than a local step.
    pub independence: f64,
    /// The local steps' widths in radians, one drawn uniformly a proposal.
    pub scales: Vec<f64>,
    hastings: bool,
}

impl ViewMoves {
    /// The moves with these settings.
    pub fn new(independence: f64, scales: Vec<f64>) -> Self {
        ViewMoves {
            independence,
            scales,
            hastings: true,
        }
    }
}

impl<M: Model> Kernel<M> for ViewMoves {
    fn moves(&self) -> Vec<&'static str> {
        vec!["view-kde", "view-local"]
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
        let mut changed = false;
        let kde = model.kde();
        // Every proposal of the sweep is drawn first (the draws never read the state's
        // evaluation, and view i's own step only its own view), so that their searches can
        // share one pass over the knowledge base; the decisions still come one at a time.
        let sweep: Vec<((View, f64), usize, f64)> = s
            .views
            .iter()
            .map(|&v| {
                let fresh = rng.random::<f64>() < self.independence;
                let (w, kind) = if fresh {
                    let w = kde.sample(rng);
                    let h = if self.hastings {
                        kde.log_density(v) - kde.log_density(w)
                    } else {
                        0.0
                    };
                    ((w, h), 0)
                } else {
                    let k = rng.random_range(0..self.scales.len());
                    let sc = self.scales[k];
                    let (zp, zf): (f64, f64) =
                        (rng.sample(StandardNormal), rng.sample(StandardNormal));
                    ((View::new(wrap(v.psi + sc * zp), v.phi + sc * zf), 0.0), 1)
                };
                let u: f64 = rng.random();
                (w, kind, u)
            })
            .collect();
        let proposals: Vec<View> = sweep.iter().map(|(w, _, _)| w.0).collect();
        let ahead = model.look_ahead(&s.theta, &s.eval, &proposals);
        for (i, (w, kind, u)) in sweep.into_iter().enumerate() {
            counts[kind].proposed += 1;
            // Accepted iff ln u < lt - lt0 + h: a log target proved below lt0 + ln u - h is
            // refused without its full evaluation.
            let floor = s.log_target + u.ln() - w.1;
            let Some(e) = model.evaluate_view_above(&s.theta, &s.eval, i, w.0, ahead.get(i), floor)
            else {
                counts[kind].settled_by_bound += 1;
                continue;
            };
            let lt = model.log_target(&e);
            if lt == f64::NEG_INFINITY || lt.is_nan() {
                continue;
            }
            if u.ln() < lt - s.log_target + w.1 {
                s.accept(s.theta, e, lt, None);
                s.views[i] = w.0;
                counts[kind].accepted += 1;
                changed = true;
            }
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::pair::chain_rng;

    use crate::sampler::toy::Toy;

    /// A toy model with a known answer: theta's coordinate 6 is x, prior N(x; 0, 1); each view's
    /// l = -(x - phi)^2 / (2 s^2), s = 0.1; the KDE one Gaussian about (0, 1.5), sigma 0.5. The
    /// x-marginal of prior x (1/m) sum exp(l_i) x prod p(v_i) is N(0,1) x N(1.5, 0.25 + s^2);
    /// with no views, N(0, 1).
    fn toy() -> Toy {
        Toy {
            kde: ViewKde::new(vec![View::new(0.0, 1.5)], 0.5).unwrap(),
            log_prior: |x| -0.5 * x * x,
            l: |x, v| -(x - v.phi).powi(2) / (2.0 * 0.01),
        }
    }

    /// Widths 0.3 + 0.8 |x| on coordinate 6: state-dependent.
    struct Widening;
    impl<M: Model> Widths<M> for Widening {
        fn name(&self) -> &'static str {
            "widening"
        }
        fn state_dependent(&self) -> bool {
            true
        }
        fn widths(&self, _: &M, theta: &Params, _: &M::Eval) -> [f64; NP2] {
            let mut w = [0.0; NP2];
            w[6] = 0.3 + 0.8 * theta.0[6].abs();
            w
        }
    }

    fn run<K: Kernel<Toy>>(model: &Toy, k: &K, m: usize, n: u64) -> (Vec<f64>, Vec<f64>) {
        let mut rng = chain_rng(42, 0);
        let views = vec![View::new(0.0, 1.5); m];
        let mut s = State::new(model, Params([0.0; NP2]), views);
        let mut counts = vec![MoveCount::default(); k.moves().len()];
        let (mut xs, mut phis) = (Vec::new(), Vec::new());
        for t in 1..=n {
            k.apply(model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
            xs.push(s.theta.0[6]);
            if let Some(v) = s.views.first() {
                phis.push(v.phi);
            }
        }
        assert!(counts.iter().all(|c| c.proposed == 0 || c.accepted > 0));
        (xs, phis)
    }

    fn moments(x: &[f64]) -> (f64, f64) {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        (m, x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n)
    }

    #[test]
    fn a_state_dependent_diagonal_move_recovers_a_normal() {
        let model = toy();
        let (xs, _) = run(&model, &DiagonalMove::new(Widening), 0, 200_000);
        let (m, v) = moments(&xs);
        assert!(
            m.abs() < 0.05 && (v - 1.0).abs() < 0.05,
            "mean {m}, var {v}"
        );
    }

    #[test]
    fn dropping_the_diagonal_hastings_term_is_wrong() {
        let model = toy();
        let mut k = DiagonalMove::new(Widening);
        k.hastings = false;
        let (xs, _) = run(&model, &k, 0, 200_000);
        let (_, v) = moments(&xs);
        assert!((v - 1.0).abs() > 0.2, "variance {v} should be off");
    }

    /// The answer for the toy with views: x ~ N(0,1) x N(1.5, 0.26); view phi given x is
    /// N(1.5, 0.25) x N(x, 0.01) for the one view of m = 1.
    fn expected_x() -> (f64, f64) {
        let (p1, p2) = (1.0, 1.0 / 0.26);
        let var = 1.0 / (p1 + p2);
        (var * (1.5 * p2), var)
    }

    fn with_views(k_views: ViewMoves, m: usize, n: u64) -> (f64, f64, f64, f64) {
        let model = toy();
        let cycle = Cycle::new()
            .with(DiagonalMove::new(Widening), 1)
            .with(k_views, 1);
        let (xs, phis) = run(&model, &cycle, m, n);
        let (mx, vx) = moments(&xs);
        let (mp, vp) = moments(&phis);
        (mx, vx, mp, vp)
    }

    #[test]
    fn views_as_auxiliary_variables_give_the_view_marginalised_posterior() {
        let (em, ev) = expected_x();
        for m in [1, 3] {
            let (mx, vx, _, _) = with_views(ViewMoves::new(0.5, vec![0.01, 0.1, 0.5]), m, 200_000);
            assert!(
                (mx - em).abs() < 0.03 && (vx - ev).abs() < 0.03,
                "m {m}: x mean {mx} var {vx}, expected {em} {ev}"
            );
        }
    }

    #[test]
    fn kde_draws_alone_and_local_steps_alone_both_recover_it() {
        let (em, ev) = expected_x();
        // Local steps alone mix slowly along the x = phi ridge: a longer chain.
        for (vm, n) in [
            (ViewMoves::new(1.0, vec![0.1]), 200_000),
            (ViewMoves::new(0.0, vec![0.02, 0.3]), 1_000_000),
        ] {
            let (mx, vx, _, _) = with_views(vm.clone(), 1, n);
            assert!(
                (mx - em).abs() < 0.04 && (vx - ev).abs() < 0.04,
                "{vm:?}: x mean {mx} var {vx}, expected {em} {ev}"
            );
        }
    }

    #[test]
    fn dropping_the_kde_draws_hastings_term_is_wrong() {
        // Without log p(v) - log p(v') the view density counts twice: phi (and so x) is pulled
        // towards the KDE's centre 1.5 and narrowed.
        let mut vm = ViewMoves::new(1.0, vec![0.1]);
        vm.hastings = false;
        let (em, _) = expected_x();
        let (mx, _, _, vp) = with_views(vm, 1, 200_000);
        let (_, _, _, vp_right) = with_views(ViewMoves::new(1.0, vec![0.1]), 1, 200_000);
        assert!(
            (mx - em).abs() > 0.05 || (vp - vp_right).abs() > 0.01,
            "x mean {mx} (expected {em}), phi var {vp} against {vp_right}"
        );
        assert!(
            (mx - em).abs() > 0.05,
            "x mean {mx} should be off (expected {em})"
        );
    }
}
