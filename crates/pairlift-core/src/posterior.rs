//! The posterior of eq. 1 and its truncation (eq. 11, SPEC 7), in log space.

/// Relative slack of a decision settled by a bound ([`PairPosterior::evaluate_view_above`]): a
/// bound must lie this far below the threshold, far above the rounding of the log target's
/// sums, so that the bound never refuses what the exact value would accept.
pub const DECISION_SLACK: f64 = 1e-9;

/// The paper's truncation constant c.
pub const C: f64 = 100.0;

/// The truncation window of eq. 11 about the seed's log density.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Truncation {
    /// log f0, the seed's log posterior.
    pub log_f0: f64,
    /// log c.
    pub log_c: f64,
}

impl Truncation {
    /// The window for a seed of log density `log_f0` and constant `c` (> 1).
    pub fn new(log_f0: f64, c: f64) -> Self {
        Truncation {
            log_f0,
            log_c: c.ln(),
        }
    }

    /// log f-bar: -infinity below log f0 - log c, clamped to log f0 + log c above.
    pub fn apply(&self, log_post: f64) -> f64 {
        if log_post.is_nan() || log_post < self.log_f0 - self.log_c {
            f64::NEG_INFINITY
        } else {
            log_post.min(self.log_f0 + self.log_c)
        }
    }
}

/// log f(theta | D) up to a constant: log prior + log likelihood.
pub fn log_posterior(log_prior: f64, log_likelihood: f64) -> f64 {
    if log_prior == f64::NEG_INFINITY || log_likelihood == f64::NEG_INFINITY {
        f64::NEG_INFINITY
    } else {
        log_prior + log_likelihood
    }
}

use crate::frame::LocalFrame;
use crate::interaction;
use crate::likelihood::{Dissimilarity, Likelihood, Resolve, ViewMatch};
use crate::pose::{Chart, Params, Skeleton, fk, log_haar};
use crate::prior::{JointLimits, PhysicalPrior, PriorEval};
use crate::skeleton::PosePair;
use crate::view::{View, ViewKde};

/// Which joint target a chain samples (SPEC 6, 6b).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Target {
    /// SPEC 6: m view samples, each scored by its best annotation (the paper's max over the
    /// knowledge base; every evaluation reads every annotation). Run folders from before the
    /// setting read as this.
    #[default]
    Max,
    /// SPEC 6b: one view and one annotation `a` as auxiliary variables, scored by that
    /// annotation alone: a step costs the same whatever the size of the knowledge base, and
    /// moves on `a` carry the chain between annotations.
    Latent,
}

/// Everything one evaluation of the pair posterior at a chain state (theta, views) found.
#[derive(Clone, Debug)]
pub struct PairEval {
    /// The pair's joint positions.
    pub pair: PosePair,
    /// The prior's terms at the pair (eq. 2).
    pub prior: PriorEval,
    /// log L-hat_V = logsumexp_i(l_i) - log m over the state's views; -infinity where the pair
    /// has no local frame.
    pub log_likelihood: f64,
    /// log prior + log L-hat_V, untruncated.
    pub log_posterior: f64,
    /// sum_i log p(v_i), the view density of the state's views (eq. 5), summed in view order
    /// from [`PairEval::view_log_density`].
    pub log_views: f64,
    /// Each view's log p(v_i), in view order: a view move replaces one term and sums them
    /// again, so that the state's log target is bit for bit what a fresh evaluation (a resumed
    /// chain's) gives; an update by difference drifts in the last bits, which the warm-up's
    /// adaptation then carries into every later step.
    pub view_log_density: Vec<f64>,
    /// The reference measure's log density: Haar on B's root rotation, and the bone box.
    pub log_reference: f64,
    /// The log density the chain targets (see [`PairPosterior`]).
    pub log_target: f64,
    /// Each view sample's best annotation; with [`Target::Latent`], the one view's match to
    /// the state's annotation `a` (`best` is a, exact).
    pub matches: Vec<ViewMatch>,
}

/// The joint target of a chain over theta and its m view samples (SPEC 6, 7):
///
/// log pi(theta, V) = trunc(log prior(theta) + log((1/m) sum_i exp l_i(theta, v_i)))
///                    + sum_i log p(v_i) + log h(r_B)
///
/// The truncation of eq. 11 applies to the non-view factor only. The theta-marginal is
/// E_V[trunc(prior x L-hat_V)], V drawn from the view KDE: without truncation it is exactly the
/// paper's view-marginalised posterior prior x L. With the views frozen (`views_move` off) it is
/// v1's target, prior x L-hat under those views. h is the Haar density of B's root rotation
/// in the chain's [`Chart`] (person A's root is the gauge and never moves), see
/// [`crate::pose::log_haar`].
pub struct PairPosterior<'a, L: JointLimits, D: Dissimilarity> {
    /// The prior f(theta) of eq. 2.
    pub prior: &'a PhysicalPrior<L>,
    /// The likelihood L(theta) of eq. 6.
    pub likelihood: &'a Likelihood<'a, D>,
    /// The view density p(v) of eq. 5, for the view samples' factor.
    pub kde: &'a ViewKde,
    /// `false`: no likelihood term (prior only, as in the paper's Fig. 6a).
    pub use_likelihood: bool,
    /// The window of eq. 11 about the seed (`None`: untruncated).
    pub truncation: Option<Truncation>,
    /// Bone lengths may move within this box about `skeleton` (metres); `None`: the moves
    /// never change them.
    pub bones: Option<(Skeleton, f64)>,
    /// The chain's coordinates of B's root rotation (theta here is in chain coordinates).
    pub chart: Chart,
    /// How far each view's search goes: [`Resolve::Contributing`] where nothing the chain
    /// reads needs a negligible view's best annotation (the log density is the same bits).
    pub resolve: Resolve,
    /// The max target of SPEC 6 or the latent-annotation target of SPEC 6b.
    pub target: Target,
}

impl PairEval {
    /// The annotation a latent-target state explains (SPEC 6b): its one view's match.
    pub fn annotation(&self) -> usize {
        self.matches.first().map_or(0, |m| m.best)
    }
}

impl<L: JointLimits, D: Dissimilarity> PairPosterior<'_, L, D> {
    /// Evaluates the target at (theta, views).
    pub fn evaluate(&self, theta: &Params, views: &[View]) -> PairEval {
        self.evaluate_near(theta, views, None)
    }

    /// As [`PairPosterior::evaluate`], each view's search starting from the best annotation of
    /// a nearby state (`near`, e.g. the chain's current state): faster, the same result.
    pub fn evaluate_near(
        &self,
        theta: &Params,
        views: &[View],
        near: Option<&PairEval>,
    ) -> PairEval {
        if self.latent() {
            return self.evaluate_latent_near(theta, views, near.map(PairEval::annotation), near);
        }
        let plain = self.chart.to_params(theta);
        let pair = fk(&plain);
        let prior = self.prior.evaluate(&pair, &plain);
        let mut matches = Vec::with_capacity(views.len());
        let near_matches = near.map_or(&[][..], |e| &e.matches[..]);
        let log_likelihood = if !self.use_likelihood {
            0.0
        } else if prior.log_prior == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            let mut hints = [0usize; 64];
            let nh = near_matches.len().min(hints.len());
            for (h, m) in hints.iter_mut().zip(&near_matches[..nh]) {
                *h = m.best;
            }
            self.likelihood
                .log_likelihood_resolved(&pair, views, &hints[..nh], self.resolve, &mut matches)
                .unwrap_or(f64::NEG_INFINITY)
        };
        let same_views = near.is_some_and(|e| {
            e.matches.len() == views.len() && e.matches.iter().zip(views).all(|(m, v)| m.view == *v)
        });
        let view_log_density = match near {
            Some(e) if same_views => e.view_log_density.clone(),
            _ if self.use_likelihood => views.iter().map(|v| self.kde.log_density(*v)).collect(),
            _ => Vec::new(),
        };
        self.finish(
            theta,
            pair,
            prior,
            log_likelihood,
            view_log_density,
            matches,
        )
    }

    /// The evaluation after view `i` of the state evaluated as `e` is replaced by `v`: only
    /// that view's match is searched again (its old best annotation first).
    pub fn evaluate_view(&self, theta: &Params, e: &PairEval, i: usize, v: View) -> PairEval {
        self.evaluate_view_above(theta, e, i, v, None, f64::NEG_INFINITY)
            .expect("nothing lies below -infinity")
    }

    /// The searches of a sweep of view moves in one pass (`proposals[i]` to replace view i of
    /// the state evaluated as `e`), each capped as [`PairPosterior::evaluate_view`] would cap
    /// it at `e`; empty where the state has no likelihood or every view is searched in full.
    pub fn look_ahead(&self, e: &PairEval, proposals: &[View]) -> Vec<ViewMatch> {
        if self.resolve == Resolve::Every
            || self.latent()
            || !self.use_likelihood
            || e.prior.log_prior == f64::NEG_INFINITY
            || proposals.len() != e.matches.len()
        {
            return Vec::new();
        }
        let Ok(frame) = LocalFrame::of(&e.pair) else {
            return Vec::new();
        };
        let queries: Vec<interaction::Query> = proposals
            .iter()
            .map(|v| interaction::Query::new(Likelihood::<D>::project(&e.pair, &frame, *v)))
            .collect();
        let ceilings: Vec<f64> = (0..proposals.len())
            .map(|i| self.view_ceiling(&e.matches, i))
            .collect();
        let hints: Vec<usize> = e.matches.iter().map(|m| m.best).collect();
        let mut out = Vec::with_capacity(proposals.len());
        self.likelihood
            .best_matches_below(&queries, proposals, &hints, &ceilings, &mut out);
        out
    }

    /// How far a new view i must be searched: to its best ([`Resolve::Every`]), else up to the
    /// least exact d of the other views plus the negligible margin.
    fn view_ceiling(&self, matches: &[ViewMatch], i: usize) -> f64 {
        match self.resolve {
            Resolve::Every => f64::INFINITY,
            Resolve::Contributing => {
                let others = crate::likelihood::least_exact(&matches[..i])
                    .min(crate::likelihood::least_exact(&matches[i + 1..]));
                others + self.likelihood.negligible_margin()
            }
        }
    }

    /// [`PairPosterior::evaluate_view`] for a decision that only asks whether the log target
    /// clears `floor`: `None` where an upper bound proves it below `floor` (by more than
    /// [`DECISION_SLACK`]). View i's new match may come searched already (`ahead`, from
    /// [`PairPosterior::look_ahead`] at this or an earlier state of the same theta): an exact
    /// match is the view's best whatever the state, a bounded one is used where its proof
    /// still reaches the ceiling and searched again where not ([`Likelihood::settle`]). The
    /// bound is taken before bounded views are searched again: their upper l stand in for
    /// their terms, so a move to a worse best view is usually refused without those searches.
    pub fn evaluate_view_above(
        &self,
        theta: &Params,
        e: &PairEval,
        i: usize,
        v: View,
        ahead: Option<ViewMatch>,
        floor: f64,
    ) -> Option<PairEval> {
        if self.latent() {
            return Some(self.latent_view(theta, e.pair, e.prior, v, e.annotation(), Some(e)));
        }
        let mut matches = e.matches.clone();
        let old = matches[i];
        let mut view_log_density = e.view_log_density.clone();
        if let Some(d) = view_log_density.get_mut(i) {
            *d = self.kde.log_density(v);
        }
        let log_likelihood = match LocalFrame::of(&e.pair) {
            Ok(frame) if e.prior.log_prior > f64::NEG_INFINITY => {
                // Contributing: the new view matters only within the margin of the best other
                // exact view; bounded views whose proof the change voids are searched again.
                matches[i] = match ahead.filter(|a| a.view == v) {
                    Some(a) => a,
                    None => {
                        let q =
                            interaction::Query::new(Likelihood::<D>::project(&e.pair, &frame, v));
                        let ceiling = self.view_ceiling(&matches, i);
                        self.likelihood
                            .best_match_below(&q, v, Some(old.best), ceiling)
                    }
                };
                if floor > f64::NEG_INFINITY && self.likelihood.unsettled(&matches).is_some() {
                    // Every l here is exact or an upper bound: so is their log L-hat, and the
                    // log target is non-decreasing in it.
                    let upper = crate::math::logsumexp(matches.iter().map(|m| m.l))
                        - (matches.len() as f64).ln();
                    let log_views: f64 = view_log_density.iter().sum();
                    let post = log_posterior(e.prior.log_prior, upper);
                    let trunc = self.truncation.map_or(post, |t| t.apply(post));
                    let bound = trunc + log_views + e.log_reference;
                    if trunc == f64::NEG_INFINITY
                        || e.log_reference == f64::NEG_INFINITY
                        || bound + DECISION_SLACK * (1.0 + bound.abs()) < floor
                    {
                        return None;
                    }
                }
                match self.likelihood.settle(&e.pair, &mut matches) {
                    Ok(()) => self.likelihood.combine(&matches),
                    Err(_) => f64::NEG_INFINITY,
                }
            }
            _ => f64::NEG_INFINITY,
        };
        Some(self.finish(
            theta,
            e.pair,
            e.prior,
            log_likelihood,
            view_log_density,
            matches,
        ))
    }

    /// Whether the chain samples the latent-annotation target (SPEC 6b) with a likelihood.
    pub fn latent(&self) -> bool {
        self.target == Target::Latent && self.use_likelihood
    }

    /// The latent-annotation target (SPEC 6b) at (theta, [v], a): the one view scored by
    /// annotation `a` alone. With `a` `None` (a chain's start), a is the view's best annotation
    /// over the whole knowledge base (the one search of the run that reads every annotation).
    pub fn evaluate_latent(&self, theta: &Params, views: &[View], a: Option<usize>) -> PairEval {
        self.evaluate_latent_near(theta, views, a, None)
    }

    /// [`PairPosterior::evaluate_latent`], reusing `near`'s view density where its view is v
    /// (the same number: log p(v) reads every annotation's view, so most moves skip it).
    pub fn evaluate_latent_near(
        &self,
        theta: &Params,
        views: &[View],
        a: Option<usize>,
        near: Option<&PairEval>,
    ) -> PairEval {
        assert_eq!(views.len(), 1, "the latent target has one view sample");
        let plain = self.chart.to_params(theta);
        let pair = fk(&plain);
        let prior = self.prior.evaluate(&pair, &plain);
        match a {
            Some(a) => self.latent_view(theta, pair, prior, views[0], a, near),
            None => {
                let best = LocalFrame::of(&pair).ok().map(|frame| {
                    let q =
                        interaction::Query::new(Likelihood::<D>::project(&pair, &frame, views[0]));
                    self.likelihood.best_match_from(&q, views[0], None).best
                });
                self.latent_view(theta, pair, prior, views[0], best.unwrap_or(0), near)
            }
        }
    }

    /// The latent target at (theta, [v], a) with theta's pair and prior already evaluated;
    /// log p(v) is taken from `near` where that evaluation's view is v.
    pub fn latent_view(
        &self,
        theta: &Params,
        pair: PosePair,
        prior: PriorEval,
        v: View,
        a: usize,
        near: Option<&PairEval>,
    ) -> PairEval {
        let s2 = 2.0 * self.likelihood.sigma_l() * self.likelihood.sigma_l();
        let d = match LocalFrame::of(&pair) {
            Ok(frame) if prior.log_prior > f64::NEG_INFINITY => {
                let q = interaction::Query::new(Likelihood::<D>::project(&pair, &frame, v));
                self.likelihood.dissimilarity_to(a, &q)
            }
            _ => f64::INFINITY,
        };
        let l = if d.is_finite() {
            -d / s2
        } else {
            f64::NEG_INFINITY
        };
        let m = ViewMatch {
            view: v,
            best: a,
            d,
            l,
            scored: 1,
            evaluated: 1,
            grouped: 0,
            bounded: false,
        };
        self.finish(
            theta,
            pair,
            prior,
            l,
            vec![self.view_log_density_near(v, near)],
            vec![m],
        )
    }

    /// log p(v), the KDE's, or `near`'s where it was evaluated at this very view (one view).
    fn view_log_density_near(&self, v: View, near: Option<&PairEval>) -> f64 {
        match near {
            Some(e)
                if e.view_log_density.len() == 1
                    && e.matches.len() == 1
                    && e.matches[0].view.psi.to_bits() == v.psi.to_bits()
                    && e.matches[0].view.phi.to_bits() == v.phi.to_bits() =>
            {
                e.view_log_density[0]
            }
            _ => self.kde.log_density(v),
        }
    }

    fn finish(
        &self,
        theta: &Params,
        pair: PosePair,
        prior: PriorEval,
        log_likelihood: f64,
        view_log_density: Vec<f64>,
        matches: Vec<ViewMatch>,
    ) -> PairEval {
        let log_views: f64 = view_log_density.iter().sum();
        let log_posterior = log_posterior(prior.log_prior, log_likelihood);
        let mut log_reference = log_haar(glam::DVec3::from_slice(
            &theta.0[crate::pose::NP..crate::pose::NP + 3],
        ));
        if let Some((sk, tol)) = &self.bones
            && sk.max_deviation(theta) > *tol
        {
            log_reference = f64::NEG_INFINITY;
        }
        let trunc = match self.truncation {
            Some(t) => t.apply(log_posterior),
            None => log_posterior,
        };
        let log_target = if trunc == f64::NEG_INFINITY || log_reference == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            trunc + log_views + log_reference
        };
        PairEval {
            pair,
            prior,
            log_likelihood,
            log_posterior,
            log_views,
            view_log_density,
            log_reference,
            log_target,
            matches,
        }
    }
}

/// Directions spread evenly over the sphere (a Fibonacci lattice), as views.
pub fn sphere_views(n: usize) -> Vec<View> {
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    (0..n)
        .map(|k| {
            let b = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
            let r = (1.0 - b * b).sqrt();
            let t = golden * k as f64;
            View::from_local_direction(glam::DVec3::new(r * t.cos(), b, r * t.sin()))
        })
        .collect()
}

/// The best view of a pair and its l: max over directions of l(theta, v), found on a lattice of
/// `grid` directions and refined by compass search (steps 0.05 rad halved down to below
/// `tolerance` rad) from the best four. `None` where the pair has no local frame.
pub fn best_view<D: Dissimilarity>(
    likelihood: &Likelihood<'_, D>,
    pair: &PosePair,
    grid: usize,
    tolerance: f64,
) -> Option<(View, f64)> {
    let score = views_score(likelihood, pair)?;
    let lattice = sphere_views(grid);
    let mut scored: Vec<(View, Scored)> =
        lattice.iter().copied().zip(score(&lattice, None)).collect();
    scored.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    let mut best: Option<(View, f64)> = None;
    for &(v0, l0) in scored.iter().take(4) {
        let cur = compass(&score, (v0, l0), tolerance);
        if best.is_none_or(|b| cur.1 > b.1) {
            best = Some(cur);
        }
    }
    best.map(|(v, l)| (View::from_local_direction(v.local_direction()), l))
}

/// A view's l and the index of its best annotation.
type Scored = (f64, usize);

/// l(pair, v) of several views at once, with each view's best annotation: the views' searches
/// share one pass over the knowledge base (the same values as one view at a time), `hint` tried
/// first in each. `None` where the pair has no local frame.
fn views_score<'a, D: Dissimilarity>(
    likelihood: &'a Likelihood<'_, D>,
    pair: &'a PosePair,
) -> Option<impl Fn(&[View], Option<usize>) -> Vec<Scored> + 'a> {
    let frame = LocalFrame::of(pair).ok()?;
    Some(move |views: &[View], hint: Option<usize>| {
        let queries: Vec<interaction::Query> = views
            .iter()
            .map(|v| interaction::Query::new(Likelihood::<D>::project(pair, &frame, *v)))
            .collect();
        let hints: Vec<usize> = hint.map_or(Vec::new(), |h| vec![h; views.len()]);
        let mut matches = Vec::with_capacity(views.len());
        likelihood.best_matches_from(&queries, views, &hints, &mut matches);
        matches.iter().map(|m| (m.l, m.best)).collect()
    })
}

/// Compass search for a higher l from `start` (its view, and its l with its best annotation):
/// steps of 0.05 rad on psi and phi, halved when no step improves, down to below `tolerance`
/// rad. The four trials of a step are scored together, from the current best annotation.
fn compass(
    score: &impl Fn(&[View], Option<usize>) -> Vec<Scored>,
    start: (View, Scored),
    tolerance: f64,
) -> (View, f64) {
    let mut cur = start;
    let mut step = 0.05;
    while step >= tolerance {
        let c = cur.0;
        let trials = [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)]
            .map(|(dp, dq)| View::new(c.psi + dp, c.phi + dq));
        let found = trials
            .iter()
            .copied()
            .zip(score(&trials, Some(cur.1.1)))
            .filter(|(_, l)| l.0 > cur.1.0)
            .max_by(|a, b| a.1.0.total_cmp(&b.1.0));
        match found {
            Some(b) => cur = b,
            None => step *= 0.5,
        }
    }
    (cur.0, cur.1.0)
}

/// The view near `start` where l(pair, v) is highest, by compass search to `tolerance` rad;
/// `None` where the pair has no local frame.
pub fn refine_view<D: Dissimilarity>(
    likelihood: &Likelihood<'_, D>,
    pair: &PosePair,
    start: View,
    tolerance: f64,
) -> Option<(View, f64)> {
    let score = views_score(likelihood, pair)?;
    let first = score(&[start], None)[0];
    let (v, l) = compass(&score, (start, first), tolerance);
    Some((View::from_local_direction(v.local_direction()), l))
}

/// The reference level log f0 of eq. 11 for a seed, deterministic and the same for every chain:
///
/// log f0 = log prior(seed) - (d* + margin) / (2 sigma_l^2) - log m
///
/// d* the seed's best dissimilarity over all views ([`best_view`]): the level of a state one of
/// whose views matches an annotation `margin` worse than the seed's best view does (a chain at
/// stationarity holds about one view on its pose's best match, so its level is about
/// log prior + l_best - log m). Returns the level and the best view (where there is a
/// likelihood).
pub fn reference_level<L: JointLimits, D: Dissimilarity>(
    prior: &PhysicalPrior<L>,
    likelihood: Option<&Likelihood<'_, D>>,
    seed: &Params,
    m: usize,
    margin: f64,
) -> Option<(f64, Option<View>)> {
    let pair = fk(seed);
    let lp = prior.evaluate(&pair, seed).log_prior;
    if !lp.is_finite() {
        return None;
    }
    match likelihood {
        None => Some((lp, None)),
        Some(lik) => {
            let (v, l) = best_view(lik, &pair, BEST_VIEW_GRID, BEST_VIEW_TOLERANCE)?;
            let s2 = 2.0 * lik.sigma_l() * lik.sigma_l();
            Some((lp + l - margin / s2 - (m.max(1) as f64).ln(), Some(v)))
        }
    }
}

/// Directions on the lattice of [`best_view`]'s first search (about 7 degrees apart).
pub const BEST_VIEW_GRID: usize = 800;
/// The compass search's last step, radians.
pub const BEST_VIEW_TOLERANCE: f64 = 2e-4;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latent_evaluation_lends_the_view_density_only_at_the_same_view() {
        use crate::knowledge::{Frame, KnowledgeBase, Sequence};
        use crate::prior::anatomical::Anatomical;
        use crate::prior::capsules::{Capsules, SelfPairs};
        use crate::view::SIGMA_V;
        let pair = crate::testutil::facing_pair();
        let frames: Vec<Frame> = (0..12)
            .map(|k| {
                crate::testutil::annotation_of(&pair, View::new(-3.0 + 0.5 * k as f64, 1.3), k)
            })
            .collect();
        let kb = KnowledgeBase::new(&[Sequence {
            name: "ring".into(),
            frames,
        }])
        .unwrap();
        let prior = PhysicalPrior::new(
            Anatomical::built_in(),
            Capsules::new(SelfPairs::OneBoneApart),
        );
        let lik = Likelihood::new(&kb, crate::likelihood::Candidates::Exact);
        let kde = ViewKde::new(kb.views(), SIGMA_V).unwrap();
        let theta = crate::pose::gauge_params(&pair);
        let (chart, x) = Chart::start(&theta);
        let post = PairPosterior {
            prior: &prior,
            likelihood: &lik,
            kde: &kde,
            use_likelihood: true,
            truncation: None,
            bones: None,
            chart,
            resolve: crate::likelihood::Resolve::Every,
            target: Target::Latent,
        };
        let (v, w) = (View::new(0.4, 1.2), View::new(0.9, 1.0));
        let near = post.evaluate_latent(&x, &[v], Some(3));
        let mut y = x;
        y.0[10] += 0.01;
        for (view, a) in [(v, 3), (v, 5), (w, 3)] {
            let lent = post.evaluate_latent_near(&y, &[view], Some(a), Some(&near));
            let fresh = post.evaluate_latent(&y, &[view], Some(a));
            assert_eq!(
                lent.view_log_density[0].to_bits(),
                fresh.view_log_density[0].to_bits()
            );
            assert_eq!(lent.log_target.to_bits(), fresh.log_target.to_bits());
            assert_eq!(
                lent.view_log_density[0].to_bits(),
                kde.log_density(view).to_bits()
            );
        }
    }

    #[test]
    fn truncation_clamps_and_cuts() {
        let t = Truncation::new(-500.0, C);
        let w = C.ln();
        assert_eq!(t.apply(-500.0 - w - 1e-9), f64::NEG_INFINITY);
        assert_eq!(t.apply(-500.0 - w), -500.0 - w);
        assert_eq!(t.apply(-480.0), -500.0 + w);
        assert_eq!(t.apply(-501.0), -501.0);
        assert_eq!(t.apply(f64::NAN), f64::NEG_INFINITY);
        assert_eq!(log_posterior(f64::NEG_INFINITY, 3.0), f64::NEG_INFINITY);
    }
}
