//! Data-driven jumps: an independence proposal from a mixture about a pool of pose-pairs lifted
//! from annotations (and the seed), each with the view it was seen under. The pool is built
//! once before sampling from the 2D annotations and the seed alone, so the proposal is fixed.
//!
//! With pool entries (mu_k, w_k), the move takes the state's dominant view j (the first of the
//! highest l_i), draws k uniformly, theta' ~ N(mu_k, S^2) on the free parameters and
//! v_j' ~ N(w_k, s_v^2) (psi on the circle), keeps the other views, and accepts with
//!
//! pi(theta', V') q(theta, v_j) / (pi(theta, V) q(theta', v_j')),
//! q(theta, v) = (1/K) sum_k N(theta; mu_k, S^2) N(v; w_k, s_v^2),
//!
//! where the proposal is refused outright unless j is still the dominant view at (theta', V')
//! (else the reverse move, which changes the dominant view, could not return).

use super::kernel::{Kernel, Model, MoveCount, Phase, State, log_q_diag};
use crate::pose::{NP2, Params};
use crate::view::{View, wrap};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Settings of the jump move.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JumpSettings {
    /// Apply the move every this many steps (0, the default: never; on salsa no lifted
    /// annotation fell inside the truncation window, docs/sampler.md).
    pub every: u64,
    /// Annotations lifted for the pool (spread evenly over the knowledge base).
    pub pool: usize,
    /// Widths S of the mixture's Gaussians, as a fraction of the Gaussian proposal's.
    pub width_scale: f64,
    /// The view Gaussian's width s_v, radians.
    pub view_width: f64,
    /// Start each seed's chains at entries spread evenly over its pool
    /// ([`super::run::lifted_entry`]; entry 0 is the seed, where chain 0 starts as before), with
    /// the view that entry was seen under.
    #[serde(default)]
    pub lifted_starts: bool,
}

impl JumpSettings {
    /// The move switched off (runs of format 1 had none).
    pub fn off() -> Self {
        JumpSettings {
            every: 0,
            ..JumpSettings::default()
        }
    }
}

impl Default for JumpSettings {
    fn default() -> Self {
        JumpSettings {
            every: 0,
            pool: 200,
            width_scale: 0.5,
            view_width: 0.01,
            lifted_starts: false,
        }
    }
}

/// One pool entry: parameters in the chain's coordinates and the view that sees it best.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoolEntry {
    /// Parameters in the chain's chart.
    pub theta: Params,
    /// The view that sees the entry best.
    pub view: View,
}

/// A model whose states have a dominant view.
pub trait DominantView: Model {
    /// The index of the view with the highest l_i (the first of them); `None` without views.
    fn dominant_view(&self, e: &Self::Eval) -> Option<usize>;
}

/// The jump move over a fixed pool.
pub struct JumpMove {
    pool: Vec<PoolEntry>,
    sigma: [f64; NP2],
    view_width: f64,
    hastings: bool,
}

impl JumpMove {
    /// The move over `pool` with mixture widths `sigma` (0: parameter fixed) and view width
    /// `view_width` radians.
    pub fn new(pool: Vec<PoolEntry>, sigma: [f64; NP2], view_width: f64) -> Self {
        JumpMove {
            pool,
            sigma,
            view_width,
            hastings: true,
        }
    }

    /// The pool's size.
    pub fn len(&self) -> usize {
        self.pool.len()
    }

    /// Whether the pool is empty (the move then never proposes).
    pub fn is_empty(&self) -> bool {
        self.pool.is_empty()
    }

    /// log q(theta, v) up to a constant shared by all states.
    fn log_q(&self, theta: &Params, v: View) -> f64 {
        let sv2 = self.view_width * self.view_width;
        let terms = self.pool.iter().map(|p| {
            let s = log_q_diag(theta, &p.theta, &self.sigma);
            let dp = wrap(v.psi - p.view.psi);
            let df = v.phi - p.view.phi;
            s - (dp * dp + df * df) / (2.0 * sv2)
        });
        crate::math::logsumexp(terms)
    }
}

impl<M: DominantView> Kernel<M> for JumpMove {
    fn moves(&self) -> Vec<&'static str> {
        vec!["jump"]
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
        if self.pool.is_empty() {
            return false;
        }
        // Every draw is made whatever the outcome, so the stream does not depend on it.
        let k = rng.random_range(0..self.pool.len());
        let z: [f64; NP2] = std::array::from_fn(|_| rng.sample(StandardNormal));
        let (zp, zf): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
        let u: f64 = rng.random();
        let Some(j) = model.dominant_view(&s.eval) else {
            return false;
        };
        counts[0].proposed += 1;
        let p = &self.pool[k];
        let mut y = s.theta;
        for (((v, m), zi), w) in y.0.iter_mut().zip(&p.theta.0).zip(&z).zip(&self.sigma) {
            if *w > 0.0 {
                *v = m + w * zi;
            }
        }
        let w = View::new(
            wrap(p.view.psi + self.view_width * zp),
            p.view.phi + self.view_width * zf,
        );
        let mut views = s.views.clone();
        views[j] = w;
        let e = model.evaluate(&y, &views, Some(&s.eval));
        let lt = model.log_target(&e);
        if lt == f64::NEG_INFINITY || lt.is_nan() || model.dominant_view(&e) != Some(j) {
            return false;
        }
        let mut log_alpha = lt - s.log_target;
        if self.hastings {
            log_alpha += self.log_q(&s.theta, s.views[j]) - self.log_q(&y, w);
        }
        if u.ln() < log_alpha {
            s.accept(y, e, lt, None);
            s.views = views;
            counts[0].accepted += 1;
            true
        } else {
            false
        }
    }
}

/// The reprojection noise of the pool's lifts, template metres.
pub const POOL_SIGMA_R: f64 = 0.005;

/// The seed a jump pool is built around: its skeleton, its chart, its parameters in that chart
/// and the view it is seen under.
pub struct PoolSeed<'a> {
    /// The bone lengths every pooled lift is refit to.
    pub skeleton: &'a crate::pose::Skeleton,
    /// The chart (B's root rotation centred on the seed) pooled states are put in.
    pub chart: &'a crate::pose::Chart,
    /// The seed's parameters in `chart` (pool entry 0).
    pub theta: Params,
    /// The seed's view (pool entry 0's).
    pub view: View,
}

/// How large a pool to build and what it keeps.
pub struct PoolSize {
    /// Annotations to lift, spread evenly over the knowledge base.
    pub lifts: usize,
    /// The run's number of view samples m.
    pub views: usize,
    /// The least log prior + l - log m a pooled state may have (log f0 - log c).
    pub floor: f64,
}

/// log prior + l of chain coordinates `theta` seen under `view`, l against annotation `k`
/// alone (-infinity outside the prior's support or without a local frame).
fn annotation_level<L: crate::prior::JointLimits, D: crate::likelihood::Dissimilarity>(
    prior: &crate::prior::PhysicalPrior<L>,
    likelihood: &crate::likelihood::Likelihood<'_, D>,
    k: usize,
    chart: &crate::pose::Chart,
    theta: &Params,
    view: View,
) -> f64 {
    let plain = chart.to_params(theta);
    let pair = crate::pose::fk(&plain);
    let lp = prior.evaluate(&pair, &plain).log_prior;
    if !lp.is_finite()
        || !crate::pose::log_haar(glam::DVec3::from_slice(
            &theta.0[crate::pose::NP..crate::pose::NP + 3],
        ))
        .is_finite()
    {
        return f64::NEG_INFINITY;
    }
    let Ok(frame) = crate::frame::LocalFrame::of(&pair) else {
        return f64::NEG_INFINITY;
    };
    let q = crate::interaction::Query::new(crate::likelihood::Likelihood::<D>::project(
        &pair, &frame, view,
    ));
    let s2 = 2.0 * likelihood.sigma_l() * likelihood.sigma_l();
    lp - likelihood.dissimilarity_to(k, &q) / s2
}

/// Refines a lift of annotation `k` (chain coordinates and view) on the density itself: compass
/// search on log prior + l_k (l against annotation `k` alone, which bounds the view's l from
/// below) over the chain's free parameters and the view, steps halved from 0.05 (radians, or
/// metres for B's root) while a sweep finds no gain, at most `evals` evaluations.
/// Deterministic. Returns the coordinates, the view and the level reached.
pub fn refine_on_annotation<L: crate::prior::JointLimits, D: crate::likelihood::Dissimilarity>(
    prior: &crate::prior::PhysicalPrior<L>,
    likelihood: &crate::likelihood::Likelihood<'_, D>,
    k: usize,
    chart: &crate::pose::Chart,
    (theta, view): (Params, View),
    evals: usize,
) -> (Params, View, f64) {
    let free = crate::pose::free_mask(false);
    let level = |t: &Params, v: View| annotation_level(prior, likelihood, k, chart, t, v);
    let (mut t, mut v) = (theta, view);
    let mut best = level(&t, v);
    let mut used = 1;
    if !best.is_finite() {
        return (t, v, best);
    }
    // Coordinates: the free parameters, then the view's psi and phi (NP2, NP2 + 1).
    let coords: Vec<usize> = (0..NP2)
        .filter(|&i| free[i])
        .chain([NP2, NP2 + 1])
        .collect();
    let mut step = 0.05;
    while step >= 1e-4 && used < evals {
        let mut gained = false;
        for &i in &coords {
            for sgn in [1.0, -1.0] {
                let (mut tt, mut vv) = (t, v);
                if i < NP2 {
                    tt.0[i] += sgn * step;
                } else if i == NP2 {
                    vv = View::new(wrap(v.psi + sgn * step), v.phi);
                } else {
                    vv = View::new(v.psi, v.phi + sgn * step);
                }
                let f = level(&tt, vv);
                used += 1;
                if f > best {
                    (t, v, best, gained) = (tt, vv, f, true);
                    break;
                }
            }
            if used >= evals {
                break;
            }
        }
        if !gained {
            step *= 0.5;
        }
    }
    (t, v, best)
}

/// A seed refined on the density: its best view over all directions and the annotation that
/// view matches best, then [`refine_on_annotation`] for `evals` evaluations from `start` (the
/// seed in `chart`'s coordinates). Returns the refined coordinates and the level log prior + l
/// reached; `None` where the seed has no local frame or no finite level. Bone lengths are kept
/// (only free parameters move). Deterministic.
pub fn refined_seed<L: crate::prior::JointLimits, D: crate::likelihood::Dissimilarity>(
    prior: &crate::prior::PhysicalPrior<L>,
    likelihood: &crate::likelihood::Likelihood<'_, D>,
    chart: &crate::pose::Chart,
    start: &Params,
    evals: usize,
) -> Option<(Params, f64)> {
    let pair = crate::pose::fk(&chart.to_params(start));
    let (v, _) = crate::posterior::best_view(
        likelihood,
        &pair,
        crate::posterior::BEST_VIEW_GRID,
        crate::posterior::BEST_VIEW_TOLERANCE,
    )?;
    let frame = crate::frame::LocalFrame::of(&pair).ok()?;
    let q = crate::interaction::Query::new(crate::likelihood::Likelihood::<D>::project(
        &pair, &frame, v,
    ));
    let k = likelihood.best_match_from(&q, v, None).best;
    let (x, _, level) = refine_on_annotation(prior, likelihood, k, chart, (*start, v), evals);
    level.is_finite().then_some((x, level))
}

/// Annotation `k` lifted ([`crate::lift::lift`]), moved into the gauge, refit to `skeleton` and
/// put in `chart`'s coordinates, with the view it was annotated under (refined by compass
/// search on l), and its level log prior + l there; `None` where the lift fails or leaves the
/// chart. Deterministic: a function of the annotation, the knowledge base and the settings.
pub fn lift_annotation<L: crate::prior::JointLimits, D: crate::likelihood::Dissimilarity>(
    prior: &crate::prior::PhysicalPrior<L>,
    likelihood: &crate::likelihood::Likelihood<'_, D>,
    k: usize,
    skeleton: &crate::pose::Skeleton,
    chart: &crate::pose::Chart,
) -> Option<(PoolEntry, f64)> {
    use crate::pose::{fk, gauge_params, log_haar};
    // A tighter fit to the 2D points than `pairlift seed`'s, with the run's own bone lengths: on
    // salsa, 2 cm of reprojection noise leaves log prior + l at -335 to -927, 5 mm at -67 to
    // -426 (2 of 5 lifts then fail the prior), 2 mm fails 4 of 5 (docs/sampler.md).
    let settings = crate::lift::LiftSettings {
        sigma_r: POOL_SIGMA_R,
        iterations: 100,
        ..crate::lift::LiftSettings::default()
    };
    // Hidden joints (docs/SPEC.md 5a) are placed by the prior.
    let e = &likelihood.knowledge().entries()[k];
    let lifted =
        crate::lift::lift_seen(&e.ic.pts, &e.seen, prior, &settings, Some(skeleton)).ok()?;
    // The lift is in the camera's axes: the camera looks along -z from +z.
    let frame = crate::frame::LocalFrame::of(&lifted.pair).ok()?;
    let seen = View::from_local_direction(frame.to_local(glam::DVec3::Z));
    let plain = skeleton.refit(&gauge_params(&lifted.pair));
    let theta = chart.from_params(&plain);
    if !log_haar(glam::DVec3::from_slice(
        &theta.0[crate::pose::NP..crate::pose::NP + 3],
    ))
    .is_finite()
    {
        return None;
    }
    let pair = fk(&plain);
    let lp = prior.evaluate(&pair, &plain).log_prior;
    let (view, l) = crate::posterior::refine_view(likelihood, &pair, seen, 1e-3)?;
    Some((PoolEntry { theta, view }, lp + l))
}

/// The jump pool of a seed: `size.lifts` annotations spread evenly over the knowledge base,
/// each lifted ([`crate::lift::lift`]), moved into the gauge, refit to the seed's skeleton and
/// put in its chart's coordinates, with the view it was annotated under (refined by compass
/// search on l), kept where a state holding it on its dominant view is inside the truncation
/// window (log prior + l - log m >= `size.floor`); the seed itself is entry 0.
/// Deterministic, and built from the annotations and the seed alone.
pub fn lifted_pool<L: crate::prior::JointLimits, D: crate::likelihood::Dissimilarity>(
    prior: &crate::prior::PhysicalPrior<L>,
    likelihood: &crate::likelihood::Likelihood<'_, D>,
    seed: &PoolSeed<'_>,
    size: &PoolSize,
) -> Vec<PoolEntry> {
    let &PoolSeed {
        skeleton,
        chart,
        theta,
        view,
    } = seed;
    let &PoolSize {
        lifts: n,
        views: m,
        floor,
    } = size;
    let kb = likelihood.knowledge();
    let mut pool = vec![PoolEntry { theta, view }];
    let total = kb.len();
    let picks: Vec<usize> = (0..n.min(total))
        .map(|i| i * total / n.min(total))
        .collect();
    let found: Vec<Option<PoolEntry>> = {
        use rayon::prelude::*;
        picks
            .par_iter()
            .map(|&k| {
                let (entry, level) = lift_annotation(prior, likelihood, k, skeleton, chart)?;
                (level - (m.max(1) as f64).ln() >= floor).then_some(entry)
            })
            .collect()
    };
    pool.extend(found.into_iter().flatten());
    pool
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::kernel::{Cycle, DiagonalMove, ViewMoves, Widths};
    use crate::sampler::pair::chain_rng;
    use crate::view::ViewKde;

    use crate::sampler::toy::{Toy, at};

    /// Two modes in x (coordinate 6): prior a mixture at -2 and +2 (sd 0.3); each view's
    /// l = -(x - phi)^2 / (2 0.1^2) ties a view to x; KDE one Gaussian about (0, 0), sd 3 in
    /// both angles (wide, so both modes have views). Local moves alone cannot cross between
    /// the modes; the jumps can. The x-marginal: prior(x) x N(x; 0, 9 + 0.01), whose modes
    /// have equal weight by symmetry.
    fn two_modes() -> Toy {
        Toy {
            kde: ViewKde::new(vec![View::new(0.0, 0.0)], 3.0).unwrap(),
            log_prior: |x| {
                crate::math::logsumexp([
                    -(x - 2.0).powi(2) / (2.0 * 0.09),
                    -(x + 2.0).powi(2) / (2.0 * 0.09),
                ])
            },
            l: |x, v| -(x - v.phi).powi(2) / (2.0 * 0.01),
        }
    }

    struct Fixed;
    impl<M: Model> Widths<M> for Fixed {
        fn name(&self) -> &'static str {
            "gaussian"
        }
        fn state_dependent(&self) -> bool {
            false
        }
        fn widths(&self, _: &M, _: &Params, _: &M::Eval) -> [f64; NP2] {
            let mut w = [0.0; NP2];
            w[6] = 0.1;
            w
        }
    }

    /// The share of time at x > 0 and the mean of |x|.
    fn run(hastings: bool) -> (f64, f64, u64) {
        let model = two_modes();
        // An uneven pool: three entries near +2, one near -2 (the weights must not follow it).
        let pool = [2.1, 1.8, 2.3, -2.0]
            .map(|x| PoolEntry {
                theta: at(x),
                view: View::new(0.0, x),
            })
            .to_vec();
        let mut sigma = [0.0; NP2];
        sigma[6] = 0.3;
        let mut jump = JumpMove::new(pool, sigma, 0.1);
        jump.hastings = hastings;
        let cycle = Cycle::new()
            .with(DiagonalMove::new(Fixed), 1)
            .with(ViewMoves::new(0.3, vec![0.05, 0.3]), 1)
            .with(jump, 1);
        let mut s = State::new(
            &model,
            at(2.0),
            vec![View::new(0.0, 2.0), View::new(0.5, 1.0)],
        );
        let mut counts = cycle.counters();
        let mut rng = chain_rng(11, 0);
        let n = 200_000;
        let (mut pos, mut abs) = (0u64, 0.0);
        for t in 1..=n {
            cycle.apply(&model, &mut s, &mut rng, t, Phase::Sampling, &mut counts);
            pos += u64::from(s.theta.0[6] > 0.0);
            abs += s.theta.0[6].abs();
        }
        (pos as f64 / n as f64, abs / n as f64, counts[2].accepted)
    }

    #[test]
    fn jumps_between_modes_give_them_their_weights() {
        let (share, mean_abs, jumps) = run(true);
        assert!(jumps > 1000, "{jumps} jumps");
        assert!((share - 0.5).abs() < 0.04, "share at x > 0: {share}");
        assert!((mean_abs - 2.0).abs() < 0.1, "mean |x| {mean_abs}");
    }

    #[test]
    fn dropping_the_jumps_hastings_term_is_wrong() {
        // Without q(theta, v_j) / q(theta', v_j') the pool's three entries near +2 pull the chain
        // there: the share is off.
        let (share, _, _) = run(false);
        assert!((share - 0.5).abs() > 0.08, "share at x > 0: {share}");
    }
}
