//! The likelihood (eqs. 6, 7, 9; SPEC 6): each view sample's best-matching annotation under a
//! 2D dissimilarity, combined by logsumexp, in log space.

use crate::frame::{FrameError, LocalFrame};
use crate::interaction::{self, Ic};
use crate::knowledge::{Entry, KnowledgeBase};
use crate::math::logsumexp;
use crate::skeleton::{NJ2, PosePair};
use crate::view::{Camera, View};
use glam::DVec2;

/// The paper's likelihood bandwidth sigma_l.
pub const SIGMA_L: f64 = 0.01;

/// Which annotations compete for a view sample.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Candidates {
    /// Every annotation (SPEC 6 "exact").
    Exact,
    /// Annotations whose estimated view lies within `max_angle` radians of the view sample (the
    /// paper's speed-up); all of them where none does.
    SimilarView {
        /// The largest angle, radians, between an annotation's estimated view and the sample.
        max_angle: f64,
    },
}

impl Candidates {
    /// The default restricted set: within one KDE bandwidth (0.5 rad).
    pub const DEFAULT_RESTRICTED: Candidates = Candidates::SimilarView { max_angle: 0.5 };
}

mod cartesian;
pub mod groups;
mod shape_context;

pub use cartesian::Cartesian;
pub use shape_context::{ShapeContext2d, ShapeDescriptor};

/// The views of one block of lanes, as [`Dissimilarity::dissimilarity_within_lanes`] reads them:
/// their projections laid out lane by lane, one query each and its prepared data.
pub struct Lanes<'a, Q> {
    /// The block's projections, laid out for the lanes.
    pub block: &'a interaction::ViewBlock,
    /// One query a lane.
    pub queries: &'a [interaction::Query],
    /// One prepared query a lane ([`Dissimilarity::prepare_query`]).
    pub prepared: &'a [Q],
}

/// A 2D dissimilarity between a normalised annotation and a projection (d_I by default).
///
/// The search prepares each annotation once ([`Dissimilarity::Annotation`], kept by the
/// [`Likelihood`]) and each view sample's projection once an evaluation
/// ([`Dissimilarity::Query`]), then compares them many times.
///
/// # Example
///
/// The worst joint's distance after the similarity alignment of SPEC 5 (nothing to prepare),
/// used by a [`Likelihood`] over a rendered clip of the demo couple: a frame's own pose-pair,
/// seen under that frame's true view, matches its annotation.
///
/// ```
/// use pairlift_core::frame::LocalFrame;
/// use pairlift_core::interaction::{self, Ic};
/// use pairlift_core::knowledge::{Entry, KnowledgeBase, Sequence};
/// use pairlift_core::likelihood::{Candidates, Dissimilarity, Likelihood, SIGMA_L};
/// use pairlift_core::synth::{Pixels, render_clip};
/// use pairlift_core::{demo, view::View};
///
/// struct WorstJoint;
///
/// impl Dissimilarity for WorstJoint {
///     type Annotation = ();
///     type Query = ();
///     fn name(&self) -> &str {
///         "worst-joint"
///     }
///     fn prepare_annotation(&self, _: &Entry) {}
///     fn prepare_query(&self, _: &interaction::Query) {}
///     fn dissimilarity(&self, p: &Ic, q: &Ic) -> f64 {
///         let m = interaction::align(&p.pts, &q.pts); // (s cos, s sin) taking q onto p
///         let gaps = p.pts.iter().zip(&q.pts).map(|(a, b)| (*a - m.rotate(*b)).length());
///         gaps.fold(0.0, f64::max)
///     }
///     fn dissimilarity_within(
///         &self,
///         p: &Entry,
///         _: &(),
///         q: &interaction::Query,
///         _: &(),
///         bound: f64,
///     ) -> Option<f64> {
///         // No cheaper bound here: compute it, and skip only what is above `bound`.
///         let d = self.dissimilarity(&p.ic, &q.ic);
///         (d <= bound).then_some(d)
///     }
/// }
///
/// let pairs = demo::animation(1.0); // 30 frames
/// let clip = render_clip(&pairs, View::new(0.3, 1.4), Pixels::default(), 0).unwrap();
/// let kb = KnowledgeBase::new(&[Sequence { name: "demo".into(), frames: clip.frames }]).unwrap();
/// let lik = Likelihood::with(&kb, WorstJoint, SIGMA_L, Candidates::Exact);
///
/// let (k, view) = (10, clip.views[10]);
/// let frame = LocalFrame::of(&pairs[k]).unwrap();
/// let q = Likelihood::<WorstJoint>::project(&pairs[k], &frame, view);
/// let m = lik.best_match(&q, view);
/// assert_eq!((m.best, m.scored), (k, 30));
/// assert!(m.d < 1e-6, "d {}", m.d);
/// ```
pub trait Dissimilarity: Send + Sync {
    /// Per-annotation data prepared when the likelihood is built (`()` for d_I).
    type Annotation: Send + Sync;
    /// Per-projection data prepared once an evaluation (`()` for d_I).
    type Query: Send + Sync;
    /// A short name for run.json.
    fn name(&self) -> &str;
    /// Prepares one annotation of the knowledge base.
    fn prepare_annotation(&self, p: &Entry) -> Self::Annotation;
    /// Prepares one view sample's projection.
    fn prepare_query(&self, q: &interaction::Query) -> Self::Query;
    /// The dissimilarity of projection `q` to annotation `p` from their ICs alone (the
    /// reference the prepared search must equal bit for bit).
    fn dissimilarity(&self, p: &Ic, q: &Ic) -> f64;
    /// The same value as [`Dissimilarity::dissimilarity`], or `None` only where it is provably
    /// above `bound` (the search then skips the annotation).
    fn dissimilarity_within(
        &self,
        p: &Entry,
        pa: &Self::Annotation,
        q: &interaction::Query,
        qa: &Self::Query,
        bound: f64,
    ) -> Option<f64>;
    /// A lower bound of the dissimilarity of annotation `p` (hidden joints) to the projection
    /// whose points normalised over `p`'s seen set are `pts`, needing no triangulation: the
    /// search sets a gapped annotation aside with it before it builds the masked query.
    /// Default 0 (never sets one aside).
    fn masked_lower(&self, p: &Entry, pts: &[DVec2; NJ2]) -> f64 {
        let _ = (p, pts);
        0.0
    }
    /// Whether [`Dissimilarity::group_lower`] bounds anything: then the likelihood builds its
    /// exact index of groups ([`groups`]). Default no.
    fn bounds_groups(&self) -> bool {
        false
    }
    /// A lower bound of the dissimilarity of every member of a group of shape `g` to the
    /// projection whose normalised points are `pts` (`graph`: its Delaunay edges and their
    /// lengths, where built). Default 0 (sets nothing aside).
    fn group_lower(
        &self,
        g: &interaction::GroupShape,
        pts: &[DVec2; NJ2],
        graph: Option<(&interaction::Edges, &[f64])>,
    ) -> f64 {
        let _ = (g, pts, graph);
        0.0
    }
    /// [`Dissimilarity::dissimilarity_within`] of one annotation against the views of a block
    /// (`lanes`), for the lanes set in `active`. Default: one at a time.
    fn dissimilarity_within_lanes(
        &self,
        p: &Entry,
        pa: &Self::Annotation,
        lanes: &Lanes<'_, Self::Query>,
        bounds: &[f64; interaction::LANES],
        active: [bool; interaction::LANES],
        out: &mut [Option<f64>; interaction::LANES],
    ) {
        let Lanes {
            block,
            queries,
            prepared,
        } = *lanes;
        for l in 0..block.len() {
            if active[l] {
                out[l] = self.dissimilarity_within(p, pa, &queries[l], &prepared[l], bounds[l]);
            }
        }
    }
}

/// Which 2D dissimilarity a run's likelihood uses (the paper's Fig. 9 compares them).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum DissimilarityKind {
    /// d_I of eq. 8 (the paper's method).
    #[default]
    InteractionCoordinates,
    /// Mean joint distance after the same similarity alignment.
    Cartesian,
    /// 2D shape contexts (log-polar histograms), chi-squared cost.
    ShapeContext,
}

impl DissimilarityKind {
    /// Every kind, in the paper's order.
    pub const ALL: [DissimilarityKind; 3] = [
        DissimilarityKind::InteractionCoordinates,
        DissimilarityKind::Cartesian,
        DissimilarityKind::ShapeContext,
    ];
    /// The name used on the command line and in run.json (the one list of these names).
    pub const fn name(self) -> &'static str {
        match self {
            DissimilarityKind::InteractionCoordinates => "interaction-coordinates",
            DissimilarityKind::Cartesian => "cartesian",
            DissimilarityKind::ShapeContext => "shape-context",
        }
    }
    /// The kind of a command-line name.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// d_I of eq. 8: interaction coordinates.
#[derive(Clone, Copy, Debug, Default)]
pub struct InteractionCoordinates;

impl Dissimilarity for InteractionCoordinates {
    type Annotation = ();
    type Query = ();
    fn name(&self) -> &str {
        DissimilarityKind::InteractionCoordinates.name()
    }
    fn prepare_annotation(&self, _: &Entry) {}
    fn prepare_query(&self, _: &interaction::Query) {}
    fn dissimilarity(&self, p: &Ic, q: &Ic) -> f64 {
        interaction::d_i(p, q)
    }
    fn dissimilarity_within(
        &self,
        p: &Entry,
        _: &(),
        q: &interaction::Query,
        _: &(),
        bound: f64,
    ) -> Option<f64> {
        interaction::d_i_within(&p.ic, &p.weights, q, bound)
    }
    fn masked_lower(&self, p: &Entry, pts: &[DVec2; NJ2]) -> f64 {
        interaction::d_i_lower(&p.ic, pts)
    }
    fn bounds_groups(&self) -> bool {
        true
    }
    fn group_lower(
        &self,
        g: &interaction::GroupShape,
        pts: &[DVec2; NJ2],
        graph: Option<(&interaction::Edges, &[f64])>,
    ) -> f64 {
        interaction::d_i_group_lower(g, pts, graph)
    }
    fn dissimilarity_within_lanes(
        &self,
        p: &Entry,
        _: &(),
        lanes: &Lanes<'_, ()>,
        bounds: &[f64; interaction::LANES],
        active: [bool; interaction::LANES],
        out: &mut [Option<f64>; interaction::LANES],
    ) {
        interaction::d_i_within_lanes(
            &p.ic,
            &p.weights,
            lanes.block,
            lanes.queries,
            bounds,
            active,
            out,
        );
    }
}

/// The best annotation for one view sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewMatch {
    /// The view sample.
    pub view: View,
    /// Index of the best annotation in the knowledge base.
    pub best: usize,
    /// Its dissimilarity; for an annotation with hidden joints, d_I over what is seen times
    /// [`interaction::hidden_scale`] (docs/SPEC.md 5a).
    pub d: f64,
    /// l_i = -d / (2 sigma_l^2).
    pub l: f64,
    /// How many annotations competed (the candidate set).
    pub scored: usize,
    /// How many of them were evaluated to the end (the rest were pruned by a bound).
    pub evaluated: usize,
    /// How many of them a group bound set aside without reading their points ([`groups`]).
    pub grouped: usize,
    /// The search only proved this view's least dissimilarity above `d` ([`Resolve::Contributing`]):
    /// its term of L-hat is below f64 precision, `l` is an upper bound and `best` only the best
    /// annotation seen (a hint for the next search).
    pub bounded: bool,
}

/// How far, in nats, a view's l_i may lie below the best view's before its term of L-hat is
/// left out: e^-45 times 64 views is 1.8e-18, below half an ulp of 1 (1.1e-16), so leaving it
/// out changes logsumexp by nothing at f64 precision.
pub const NEGLIGIBLE_NATS: f64 = 45.0;

/// How much of each view's best match a search must pin down.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Resolve {
    /// Every view searched to its exact best annotation.
    #[default]
    Every,
    /// Only the views whose term of L-hat counts at f64 precision ([`contributes`]); each other
    /// view is only proved to lie more than [`NEGLIGIBLE_NATS`] below the best (a
    /// [`ViewMatch::bounded`] match). log L, and everything that reads only contributing
    /// views, is the same bits as with [`Resolve::Every`].
    Contributing,
}

/// The least d of the views searched to their best (+infinity if none).
pub fn least_exact(matches: &[ViewMatch]) -> f64 {
    matches
        .iter()
        .filter(|m| !m.bounded)
        .map(|m| m.d)
        .fold(f64::INFINITY, f64::min)
}

/// Whether a view's term counts in L-hat: searched to its best and within `margin` (d units,
/// [`Likelihood::negligible_margin`]) of the best view's d, `least` ([`least_exact`]). The
/// rule reads only exact values, so a search that bounds the other views finds the same set.
#[inline]
pub fn contributes(m: &ViewMatch, least: f64, margin: f64) -> bool {
    !m.bounded && m.d <= least + margin
}

/// The likelihood L(theta) of eq. 6 over a knowledge base.
pub struct Likelihood<'a, D: Dissimilarity = InteractionCoordinates> {
    kb: &'a KnowledgeBase,
    dissim: D,
    /// Each annotation prepared for `dissim`, in knowledge-base order.
    prepared: Vec<D::Annotation>,
    /// Each hidden-joint pattern's calibration factor ([`interaction::hidden_scale`]).
    mask_scale: Vec<f64>,
    sigma_l: f64,
    candidates: Candidates,
    /// The exact index ([`groups`]), where the dissimilarity bounds groups.
    groups: Option<groups::Groups>,
}

/// `dissimilarity_within` of a gapped annotation, calibrated by `scale`: pruned against the
/// bound divided by the scale (widened by 1e-12 so that rounding never prunes what the
/// multiplied value would keep), then multiplied.
fn scaled(scale: f64, bound: f64, within: impl FnOnce(f64) -> Option<f64>) -> Option<f64> {
    within(bound / scale * (1.0 + 1e-12)).map(|d| d * scale)
}

/// One evaluation's queries for the knowledge base's hidden-joint patterns, slot
/// `mask * views + view`, each built when first needed: the points normalised over the
/// pattern (cheap; enough for [`Dissimilarity::masked_lower`]), then the triangulated query
/// (a Delaunay triangulation: built only for annotations the bound did not set aside).
struct MaskedQueries<Q> {
    views: usize,
    pts: Vec<Option<[DVec2; NJ2]>>,
    full: Vec<Option<(interaction::Query, Q)>>,
}

impl<Q> MaskedQueries<Q> {
    fn new(masks: usize, views: usize) -> Self {
        MaskedQueries {
            views,
            pts: (0..masks * views).map(|_| None).collect(),
            full: (0..masks * views).map(|_| None).collect(),
        }
    }

    /// View `i`'s points normalised over pattern `m`'s seen set (built on first use).
    fn pts(
        &mut self,
        m: usize,
        i: usize,
        q: &interaction::Query,
        mask: &interaction::Seen,
    ) -> &[DVec2; NJ2] {
        self.pts[m * self.views + i].get_or_insert_with(|| {
            interaction::normalize_seen(&q.ic.pts, mask).unwrap_or([DVec2::ZERO; NJ2])
        })
    }
}

impl<'a> Likelihood<'a, InteractionCoordinates> {
    /// The paper's likelihood: d_I, sigma_l = 0.01.
    pub fn new(kb: &'a KnowledgeBase, candidates: Candidates) -> Self {
        Self::with(kb, InteractionCoordinates, SIGMA_L, candidates)
    }
}

/// One projection prepared for scoring annotations against it ([`Likelihood::scorer`]).
struct Scorer<'s, 'a, D: Dissimilarity> {
    lik: &'s Likelihood<'a, D>,
    q: &'s interaction::Query,
    qa: D::Query,
    masked: MaskedQueries<D::Query>,
}

impl<D: Dissimilarity> Scorer<'_, '_, D> {
    /// Annotation `a`'s dissimilarity, or `None` where it is provably above `bound`.
    fn within(&mut self, a: usize, bound: f64) -> Option<f64> {
        let l = self.lik;
        let e = &l.kb.entries()[a];
        match e.mask {
            Some(m) => l.masked_within(&mut self.masked, (a, m, 0), self.q, bound),
            None => l
                .dissim
                .dissimilarity_within(e, &l.prepared[a], self.q, &self.qa, bound),
        }
    }
}

/// The `k` least (dissimilarity, annotation) pairs offered so far, least first.
struct TopK {
    k: usize,
    best: Vec<(f64, usize)>,
}

impl TopK {
    fn new(k: usize) -> Self {
        TopK {
            k,
            best: Vec::with_capacity(k + 1),
        }
    }

    /// What an annotation must beat to enter: the k-th best so far (infinite until k).
    fn bound(&self) -> f64 {
        if self.best.len() < self.k {
            f64::INFINITY
        } else {
            self.best[self.k - 1].0
        }
    }

    /// Keeps (d, a) where it is among the k least (`None`: proved above the bound).
    fn offer(&mut self, d: Option<f64>, a: usize) {
        let Some(d) = d else { return };
        let key = (d, a);
        if self.k > 0 && (self.best.len() < self.k || key < self.best[self.k - 1]) {
            let at = self.best.partition_point(|x| *x < key);
            self.best.insert(at, key);
            self.best.truncate(self.k);
        }
    }
}

impl<'a, D: Dissimilarity> Likelihood<'a, D> {
    /// A view's match from its best (dissimilarity, annotation): l_i of eq. 7 is
    /// -d / (2 sigma_l^2).
    fn view_match(
        &self,
        view: View,
        best: (f64, usize),
        [scored, evaluated, grouped]: [usize; 3],
    ) -> ViewMatch {
        ViewMatch {
            view,
            best: best.1,
            d: best.0,
            l: -best.0 / (2.0 * self.sigma_l * self.sigma_l),
            scored,
            evaluated,
            grouped,
            bounded: false,
        }
    }

    /// A view proved to have no annotation within `ceiling`: a [`ViewMatch::bounded`] match at
    /// d = `ceiling`, keeping the best annotation seen (`best`, if one was scored in full; else
    /// the search's `hint`) for the next search to start from.
    fn bounded_match(
        &self,
        view: View,
        ceiling: f64,
        best: (f64, usize),
        hint: Option<usize>,
        counts: [usize; 3],
    ) -> ViewMatch {
        let seen = if best.0.is_finite() {
            best.1
        } else {
            hint.unwrap_or(0)
        };
        ViewMatch {
            bounded: true,
            ..self.view_match(view, (ceiling, seen), counts)
        }
    }

    /// The margin in d above the best view's d past which a view's term of L-hat is negligible:
    /// [`NEGLIGIBLE_NATS`] times 2 sigma_l^2 (l = -d / (2 sigma_l^2)).
    pub fn negligible_margin(&self) -> f64 {
        NEGLIGIBLE_NATS * 2.0 * self.sigma_l * self.sigma_l
    }

    /// log L-hat over the views' matches: logsumexp of the contributing views' l - log m
    /// ([`contributes`]; the others add less than half an ulp).
    pub fn combine(&self, matches: &[ViewMatch]) -> f64 {
        combine(matches, self.negligible_margin())
    }

    /// Makes every bounded match of `matches` (views of `pair`) negligible against the best
    /// exact view again, after a view changed: a bounded view whose proof no longer reaches
    /// the least exact d plus the margin is searched again, up to that new ceiling.
    pub fn settle(&self, pair: &PosePair, matches: &mut [ViewMatch]) -> Result<(), FrameError> {
        let mut frame = None;
        self.settle_with(matches, |view| {
            let f = match frame {
                Some(f) => f,
                None => *frame.insert(LocalFrame::of(pair)?),
            };
            Ok(interaction::Query::new(Self::project(pair, &f, view)))
        })
    }

    /// The first bounded view whose proof no longer reaches the ceiling (the least exact d
    /// plus the margin), with that ceiling: what [`Likelihood::settle`] searches again.
    pub fn unsettled(&self, matches: &[ViewMatch]) -> Option<(usize, f64)> {
        let ceiling = least_exact(matches) + self.negligible_margin();
        matches
            .iter()
            .position(|m| m.bounded && m.d < ceiling)
            .map(|j| (j, ceiling))
    }

    /// [`Likelihood::settle`] with each view's query from `query_of`.
    pub fn settle_with<E>(
        &self,
        matches: &mut [ViewMatch],
        mut query_of: impl FnMut(View) -> Result<interaction::Query, E>,
    ) -> Result<(), E> {
        while let Some((j, ceiling)) = self.unsettled(matches) {
            let q = query_of(matches[j].view)?;
            matches[j] = self.best_match_below(&q, matches[j].view, Some(matches[j].best), ceiling);
        }
        Ok(())
    }

    /// A likelihood with another dissimilarity or bandwidth.
    pub fn with(kb: &'a KnowledgeBase, dissim: D, sigma_l: f64, candidates: Candidates) -> Self {
        let prepared = kb
            .entries()
            .iter()
            .map(|e| dissim.prepare_annotation(e))
            .collect();
        let mask_scale = kb
            .masks()
            .iter()
            .map(|m| interaction::hidden_scale(m.iter().filter(|s| !**s).count()))
            .collect();
        Likelihood {
            kb,
            dissim,
            prepared,
            mask_scale,
            sigma_l,
            candidates,
            groups: None,
        }
        // The index where it pays: most annotations in bounded groups (a dense knowledge base).
        .indexed(
            groups::GROUP_RADIUS,
            groups::GROUP_SIZE,
            groups::MIN_BOUNDED_SHARE,
        )
    }

    /// The likelihood with its index built at `radius` and `size`, kept where bounded groups
    /// hold `min_share` of the annotations (none for a dissimilarity that bounds no group).
    fn indexed(mut self, radius: f64, size: usize, min_share: f64) -> Self {
        self.groups = if self.dissim.bounds_groups() {
            groups::Groups::build(self.kb, radius, size.max(1), min_share)
        } else {
            None
        };
        self
    }

    /// The same likelihood without its exact index: every candidate is tried (with the
    /// per-candidate bound only), as before issue 17. For tests and benchmarks of the index.
    pub fn without_index(mut self) -> Self {
        self.groups = None;
        self
    }

    /// The same likelihood with its index rebuilt at another group radius and size, kept
    /// however few groups carry a bound (for tests and benchmarks); a dissimilarity that bounds
    /// no group keeps none.
    pub fn with_index(self, radius: f64, size: usize) -> Self {
        self.indexed(radius, size, 0.0)
    }

    /// The exact index's groups, where built.
    pub fn groups(&self) -> Option<&groups::Groups> {
        self.groups.as_ref()
    }

    /// The lower bound of group `g`'s dissimilarity to view `i`'s query `q` (`masked` holds the
    /// hidden-joint patterns' points): -infinity for a group of one.
    fn group_lower_of(
        &self,
        g: &groups::Group,
        masked: &mut MaskedQueries<D::Query>,
        i: usize,
        q: &interaction::Query,
    ) -> f64 {
        match (&g.shape, g.mask) {
            (None, _) => f64::NEG_INFINITY,
            (Some(sh), None) => {
                self.dissim
                    .group_lower(sh, &q.ic.pts, Some((&q.ic.edges, &q.ic.lens[..])))
            }
            (Some(sh), Some(m)) => {
                let pts = masked.pts(m, i, q, &self.kb.masks()[m]);
                self.mask_scale[m] * self.dissim.group_lower(sh, pts, None)
            }
        }
    }

    /// How many annotations of `range` compete for a view (`dir`, `cos`, `all` as for
    /// [`Likelihood::competes`]), `hint` left out (it is tried first, apart).
    fn competing(
        &self,
        range: std::ops::Range<usize>,
        (dir, cos, all): (glam::DVec3, f64, bool),
        hint: Option<usize>,
    ) -> usize {
        range
            .filter(|&k| Some(k) != hint && self.competes(k, dir, cos, all))
            .count()
    }

    /// The bandwidth sigma_l of l = -d / (2 sigma_l^2).
    pub fn sigma_l(&self) -> f64 {
        self.sigma_l
    }

    /// The knowledge base.
    pub fn knowledge(&self) -> &KnowledgeBase {
        self.kb
    }

    /// The projection of a pair under a view, prepared for matching.
    pub fn project(pair: &PosePair, frame: &LocalFrame, view: View) -> Ic {
        let mut pts = [DVec2::ZERO; NJ2];
        Camera::new(frame, view).project_pair(&pair.0, &mut pts);
        // A projection with every point on one spot is scored as the zero pose-pair (finite d).
        Ic::new(interaction::normalize(&pts).unwrap_or([DVec2::ZERO; NJ2]))
    }

    /// A projection prepared for the annotations of hidden-joint pattern `mask`: normalised and
    /// triangulated over the seen points alone (docs/SPEC.md 5a), from the full projection.
    pub fn masked_query(q: &interaction::Query, mask: &interaction::Seen) -> interaction::Query {
        interaction::Query::new(
            Ic::from_raw_seen(&q.ic.pts, mask).unwrap_or_else(|| Ic::new([DVec2::ZERO; NJ2])),
        )
    }

    /// The calibrated dissimilarity of gapped annotation `k` (pattern `m`) to view `i`'s full
    /// query `q`, or `None` where it is provably above `bound`: first the bound on the pattern's
    /// normalised points, then, only if that leaves it in, the triangulated masked query.
    fn masked_within(
        &self,
        cache: &mut MaskedQueries<D::Query>,
        (k, m, i): (usize, usize, usize),
        q: &interaction::Query,
        bound: f64,
    ) -> Option<f64> {
        let (entry, scale, mask) = (
            &self.kb.entries()[k],
            self.mask_scale[m],
            &self.kb.masks()[m],
        );
        let slot = m * cache.views + i;
        let pts = cache.pts(m, i, q, mask);
        if self.dissim.masked_lower(entry, pts) > bound / scale * (1.0 + 1e-12) {
            return None;
        }
        let (mq, ma) = cache.full[slot].get_or_insert_with(|| {
            let mq = Self::masked_query(q, mask);
            let ma = self.dissim.prepare_query(&mq);
            (mq, ma)
        });
        scaled(scale, bound, |b| {
            self.dissim
                .dissimilarity_within(entry, &self.prepared[k], mq, ma, b)
        })
    }

    /// The best candidate annotation for a prepared projection seen under `view`.
    pub fn best_match(&self, q: &Ic, view: View) -> ViewMatch {
        self.best_match_from(&interaction::Query::new(q.clone()), view, None)
    }

    /// The candidate set of a view sample as [`Likelihood::competes`] reads it: the view's
    /// direction, the cosine of the restricted angle, and whether every annotation competes.
    fn candidate_set(&self, view: View) -> (glam::DVec3, f64, bool) {
        match self.candidates {
            Candidates::Exact => (glam::DVec3::ZERO, 0.0, true),
            Candidates::SimilarView { max_angle } => {
                let dir = view.local_direction();
                let cos = max_angle.cos();
                let any = self.kb.entries().iter().any(|e| e.view_dir.dot(dir) >= cos);
                (dir, cos, !any)
            }
        }
    }

    /// Whether annotation `k` competes for a view sample of direction `dir` (`cos` the cosine
    /// of the restricted set's angle; `all` where none of the knowledge base is that close).
    fn competes(&self, k: usize, dir: glam::DVec3, cos: f64, all: bool) -> bool {
        all || self.kb.entries()[k].view_dir.dot(dir) >= cos
    }

    /// As [`Likelihood::best_match`], trying annotation `hint` first (the best of a nearby
    /// state). The result does not depend on the hint: the winner is the lowest-indexed
    /// annotation of least dissimilarity, exactly as scoring every candidate finds it; the hint
    /// only gives the pruning bound a good start.
    pub fn best_match_from(
        &self,
        q: &interaction::Query,
        view: View,
        hint: Option<usize>,
    ) -> ViewMatch {
        self.best_match_below(q, view, hint, f64::INFINITY)
    }

    /// As [`Likelihood::best_match_from`], but only the annotations within `ceiling` matter:
    /// candidates are pruned at the lesser of the best so far and `ceiling`. Where the best
    /// lies within `ceiling` it is found exactly (the same match); else the match is
    /// [`ViewMatch::bounded`] at `ceiling`, every candidate proved above it.
    pub fn best_match_below(
        &self,
        q: &interaction::Query,
        view: View,
        hint: Option<usize>,
        ceiling: f64,
    ) -> ViewMatch {
        let entries = self.kb.entries();
        let n = entries.len();
        let set = self.candidate_set(view);
        let (dir, cos, all) = set;
        let mut best = (f64::INFINITY, 0usize);
        // Candidates scored, evaluated to the end, set aside by a group bound.
        let mut counts = [0usize; 3];
        let qa = self.dissim.prepare_query(q);
        // The hidden-joint patterns' queries, built as needed (docs/SPEC.md 5a).
        let mut masked = MaskedQueries::new(self.kb.masks().len(), 1);
        let (mut lower, mut order) = (Vec::new(), Vec::new());
        if let Some(g) = &self.groups {
            lower.extend(
                g.list
                    .iter()
                    .map(|grp| self.group_lower_of(grp, &mut masked, 0, q)),
            );
            groups::visiting_order(&lower, &mut order);
        }
        let mut visit = |k: usize, best: &mut (f64, usize), counts: &mut [usize; 3]| {
            counts[0] += 1;
            let bound = best.0.min(ceiling);
            let d = match entries[k].mask {
                Some(m) => self.masked_within(&mut masked, (k, m, 0), q, bound),
                None => {
                    self.dissim
                        .dissimilarity_within(&entries[k], &self.prepared[k], q, &qa, bound)
                }
            };
            if let Some(d) = d {
                counts[1] += 1;
                if d < best.0 || (d == best.0 && k < best.1) {
                    *best = (d, k);
                }
            }
        };
        let hint = hint.filter(|&h| h < n && self.competes(h, dir, cos, all));
        if let Some(h) = hint {
            visit(h, &mut best, &mut counts);
        }
        match &self.groups {
            None => {
                for k in 0..n {
                    if Some(k) != hint && self.competes(k, dir, cos, all) {
                        visit(k, &mut best, &mut counts);
                    }
                }
            }
            Some(g) => {
                // Groups by increasing bound: once one is set aside, so is every later one.
                for (pos, &gi) in order.iter().enumerate() {
                    if interaction::group_pruned(lower[gi as usize], best.0.min(ceiling)) {
                        for &gj in &order[pos..] {
                            let grp = &g.list[gj as usize];
                            let c = self.competing(grp.start..grp.end, set, hint);
                            counts[0] += c;
                            counts[2] += c;
                        }
                        break;
                    }
                    let grp = &g.list[gi as usize];
                    for k in grp.start..grp.end {
                        if Some(k) != hint && self.competes(k, dir, cos, all) {
                            visit(k, &mut best, &mut counts);
                        }
                    }
                }
            }
        }
        if best.0 > ceiling {
            return self.bounded_match(view, ceiling, best, hint, counts);
        }
        self.view_match(view, best, counts)
    }

    /// The reference search: every candidate scored in full, in index order, the first of
    /// least dissimilarity kept. Slow; for tests and benchmarks of [`Likelihood::best_match`].
    pub fn best_match_brute_force(&self, q: &Ic, view: View) -> ViewMatch {
        let entries = self.kb.entries();
        let mut best = (f64::INFINITY, 0usize);
        let mut scored = 0;
        let full = interaction::Query::new(q.clone());
        let mut score = |k: usize| {
            let d = self.dissimilarity_to(k, &full);
            scored += 1;
            if d < best.0 {
                best = (d, k);
            }
        };
        match self.candidates {
            Candidates::Exact => (0..entries.len()).for_each(&mut score),
            Candidates::SimilarView { max_angle } => {
                let dir = view.local_direction();
                let cos = max_angle.cos();
                let mut any = false;
                for (k, e) in entries.iter().enumerate() {
                    if e.view_dir.dot(dir) >= cos {
                        any = true;
                        score(k);
                    }
                }
                if !any {
                    (0..entries.len()).for_each(&mut score);
                }
            }
        }
        self.view_match(view, best, [scored, scored, 0])
    }

    /// The `k` annotations of least dissimilarity to projection `q` (ties by index), best
    /// first, every annotation a candidate: the set scoring each in full gives
    /// ([`Likelihood::top_annotations_brute_force`]), found with the search's exact pruning
    /// (an annotation or a group is skipped only where provably above the k-th best so far).
    pub fn top_annotations(&self, q: &interaction::Query, k: usize) -> Vec<(f64, usize)> {
        let Some(g) = &self.groups else {
            return self.top_annotations_among(q, k, 0..self.kb.len());
        };
        let mut top = TopK::new(k);
        let mut scorer = self.scorer(q);
        let mut gm = MaskedQueries::new(self.kb.masks().len(), 1);
        let lower: Vec<f64> = g
            .list
            .iter()
            .map(|grp| self.group_lower_of(grp, &mut gm, 0, q))
            .collect();
        let mut order = Vec::new();
        groups::visiting_order(&lower, &mut order);
        for &gi in &order {
            if k == 0 || interaction::group_pruned(lower[gi as usize], top.bound()) {
                break;
            }
            let grp = &g.list[gi as usize];
            for a in grp.start..grp.end {
                top.offer(scorer.within(a, top.bound()), a);
            }
        }
        top.best
    }

    /// [`Likelihood::top_annotations`] among the annotations `candidates` only (each once):
    /// the `k` of them of least dissimilarity, ties by index, best first, with the same exact
    /// pruning.
    pub fn top_annotations_among(
        &self,
        q: &interaction::Query,
        k: usize,
        candidates: impl IntoIterator<Item = usize>,
    ) -> Vec<(f64, usize)> {
        let mut top = TopK::new(k);
        let mut scorer = self.scorer(q);
        for a in candidates.into_iter().take_while(|_| k > 0) {
            top.offer(scorer.within(a, top.bound()), a);
        }
        top.best
    }

    /// Scores annotations against one prepared projection, each up to a bound.
    fn scorer<'s>(&'s self, q: &'s interaction::Query) -> Scorer<'s, 'a, D> {
        Scorer {
            lik: self,
            q,
            qa: self.dissim.prepare_query(q),
            masked: MaskedQueries::new(self.kb.masks().len(), 1),
        }
    }

    /// [`Likelihood::top_annotations`] by scoring every annotation in full: the reference.
    pub fn top_annotations_brute_force(
        &self,
        q: &interaction::Query,
        k: usize,
    ) -> Vec<(f64, usize)> {
        let mut all: Vec<(f64, usize)> = (0..self.kb.len())
            .map(|a| (self.dissimilarity_to(a, q), a))
            .collect();
        all.sort_by(|x, y| x.partial_cmp(y).expect("finite dissimilarities"));
        all.truncate(k);
        all
    }

    /// The dissimilarity of projection `q` to annotation `k` alone, scored in full (calibrated
    /// over the seen points where `k` has hidden joints): the term of eq. 7 that a view's best
    /// match minimises, so its l bounds that view's l from below.
    pub fn dissimilarity_to(&self, k: usize, q: &interaction::Query) -> f64 {
        let e = &self.kb.entries()[k];
        match e.mask {
            Some(mi) => {
                self.mask_scale[mi]
                    * self
                        .dissim
                        .dissimilarity(&e.ic, &Self::masked_query(q, &self.kb.masks()[mi]).ic)
            }
            None => self.dissim.dissimilarity(&e.ic, &q.ic),
        }
    }

    /// log L(theta) over the view samples, filling `matches` (one per view); the pair's frame
    /// error where it has none (density zero).
    pub fn log_likelihood(
        &self,
        pair: &PosePair,
        views: &[View],
        matches: &mut Vec<ViewMatch>,
    ) -> Result<f64, FrameError> {
        self.log_likelihood_from(pair, views, &[], matches)
    }

    /// As [`Likelihood::log_likelihood`], view `i`'s search starting from annotation
    /// `hints[i]` where given (see [`Likelihood::best_match_from`]; the result is the same).
    pub fn log_likelihood_from(
        &self,
        pair: &PosePair,
        views: &[View],
        hints: &[usize],
        matches: &mut Vec<ViewMatch>,
    ) -> Result<f64, FrameError> {
        self.log_likelihood_resolved(pair, views, hints, Resolve::Every, matches)
    }

    /// As [`Likelihood::log_likelihood_from`], resolving the views as `resolve` says: with
    /// [`Resolve::Contributing`] the same log L, the contributing views' matches the same, the
    /// others [`ViewMatch::bounded`].
    pub fn log_likelihood_resolved(
        &self,
        pair: &PosePair,
        views: &[View],
        hints: &[usize],
        resolve: Resolve,
        matches: &mut Vec<ViewMatch>,
    ) -> Result<f64, FrameError> {
        matches.clear();
        let frame = LocalFrame::of(pair)?;
        let queries: Vec<interaction::Query> = views
            .iter()
            .map(|v| interaction::Query::new(Self::project(pair, &frame, *v)))
            .collect();
        self.best_matches_resolved(&queries, views, hints, resolve, matches);
        Ok(self.combine(matches))
    }

    /// [`Likelihood::best_match_from`] for several views at once, filling `matches` (one a
    /// view). Each annotation is tried against every view while it is in cache (the knowledge
    /// base is read once, not once a view); each view's result is the same as its own search.
    pub fn best_matches_from(
        &self,
        queries: &[interaction::Query],
        views: &[View],
        hints: &[usize],
        matches: &mut Vec<ViewMatch>,
    ) {
        self.best_matches_resolved(queries, views, hints, Resolve::Every, matches)
    }

    /// As [`Likelihood::best_matches_from`], resolving the views as `resolve` says. With
    /// [`Resolve::Contributing`] the view whose hint matches best (the first) is searched to
    /// its best, and every other view only up to that view's best so far plus
    /// [`Likelihood::negligible_margin`]: a view with an annotation within it is found exactly
    /// (every candidate it prunes lies above its best), one without is bounded at the final
    /// ceiling (every candidate was pruned at a ceiling at least as high).
    pub fn best_matches_resolved(
        &self,
        queries: &[interaction::Query],
        views: &[View],
        hints: &[usize],
        resolve: Resolve,
        matches: &mut Vec<ViewMatch>,
    ) {
        let lead = resolve == Resolve::Contributing;
        self.search_views(queries, views, hints, lead, None, matches)
    }

    /// [`Likelihood::best_match_below`] for several views at once (view i capped at
    /// `ceilings[i]`), sharing the pass over the knowledge base as
    /// [`Likelihood::best_matches_from`] does: each view's result is its own capped search's.
    pub fn best_matches_below(
        &self,
        queries: &[interaction::Query],
        views: &[View],
        hints: &[usize],
        ceilings: &[f64],
        matches: &mut Vec<ViewMatch>,
    ) {
        assert_eq!(ceilings.len(), views.len(), "one ceiling a view");
        self.search_views(queries, views, hints, false, Some(ceilings), matches)
    }

    /// The shared search of [`Likelihood::best_matches_resolved`] and
    /// [`Likelihood::best_matches_below`]: with `lead`, every view but the one whose hint
    /// matches best is capped at that view's best so far plus the margin; with `caps`, view i
    /// at `caps[i]` too. A view whose best lies above its final ceiling is bounded there.
    fn search_views(
        &self,
        queries: &[interaction::Query],
        views: &[View],
        hints: &[usize],
        lead: bool,
        caps: Option<&[f64]>,
        matches: &mut Vec<ViewMatch>,
    ) {
        struct Search {
            set: (glam::DVec3, f64, bool),
            hint: Option<usize>,
            best: (f64, usize),
            /// Scored, evaluated to the end, set aside by a group bound.
            counts: [usize; 3],
        }
        matches.clear();
        let m = views.len();
        if m == 0 {
            return;
        }
        let entries = self.kb.entries();
        let n = entries.len();
        let mut searches: Vec<Search> = views
            .iter()
            .enumerate()
            .map(|(i, view)| {
                let set = self.candidate_set(*view);
                let hint = hints
                    .get(i)
                    .copied()
                    .filter(|&h| h < n && self.competes(h, set.0, set.1, set.2));
                Search {
                    set,
                    hint,
                    best: (f64::INFINITY, 0),
                    counts: [0; 3],
                }
            })
            .collect();
        let take = |s: &mut Search, k: usize, d: Option<f64>| {
            s.counts[0] += 1;
            if let Some(d) = d {
                s.counts[1] += 1;
                if d < s.best.0 || (d == s.best.0 && k < s.best.1) {
                    s.best = (d, k);
                }
            }
        };
        let prepared: Vec<D::Query> = queries
            .iter()
            .map(|q| self.dissim.prepare_query(q))
            .collect();
        // Each view's query for each hidden-joint pattern, built as needed (docs/SPEC.md 5a).
        let mut masked = MaskedQueries::new(self.kb.masks().len(), queries.len());
        // Each group's bound for each view (group-major), and the groups by their least bound.
        let (mut lower, mut order) = (Vec::new(), Vec::new());
        if let Some(g) = &self.groups {
            lower.reserve(g.len() * m);
            for grp in &g.list {
                for (i, q) in queries.iter().enumerate() {
                    lower.push(self.group_lower_of(grp, &mut masked, i, q));
                }
            }
            let least: Vec<f64> = lower
                .chunks(m)
                .map(|c| c.iter().copied().fold(f64::INFINITY, f64::min))
                .collect();
            groups::visiting_order(&least, &mut order);
        }
        let mut within = |k: usize, i: usize, bound: f64| match entries[k].mask {
            Some(mi) => self.masked_within(&mut masked, (k, mi, i), &queries[i], bound),
            None => self.dissim.dissimilarity_within(
                &entries[k],
                &self.prepared[k],
                &queries[i],
                &prepared[i],
                bound,
            ),
        };
        for (i, s) in searches.iter_mut().enumerate() {
            if let Some(h) = s.hint {
                let d = within(h, i, s.best.0);
                take(s, h, d);
            }
        }
        // The view searched to its best while the others are capped (Resolve::Contributing).
        let margin = self.negligible_margin();
        let lead = lead.then(|| {
            let mut lead = 0;
            for (i, s) in searches.iter().enumerate() {
                if s.best.0 < searches[lead].best.0 {
                    lead = i;
                }
            }
            lead
        });
        // View i's ceiling (+infinity: none): the lead's best so far plus the margin, and its cap.
        let ceiling_of = |searches: &[Search], i: usize| {
            let c = match lead {
                Some(d) if d != i => searches[d].best.0 + margin,
                _ => f64::INFINITY,
            };
            caps.map_or(c, |caps| c.min(caps[i]))
        };
        // View i's pruning bound: its best so far, or its ceiling where lower.
        let bound_of =
            |searches: &[Search], i: usize| searches[i].best.0.min(ceiling_of(searches, i));
        // The views in blocks of interaction::LANES, each annotation against a whole block at once.
        let blocks: Vec<interaction::ViewBlock> = queries
            .chunks(interaction::LANES)
            .map(interaction::ViewBlock::new)
            .collect();
        // Which views a span of annotations is tried against (a group bound sets views aside).
        let mut allowed = vec![true; m];
        if self.groups.is_none() {
            order.push(0); // one span: the whole knowledge base
        }
        for &gi in &order {
            let range = match &self.groups {
                None => 0..n,
                Some(g) => {
                    let gi = gi as usize;
                    let grp = &g.list[gi];
                    for i in 0..m {
                        let bound = bound_of(&searches, i);
                        let s = &mut searches[i];
                        allowed[i] = !interaction::group_pruned(lower[gi * m + i], bound);
                        if !allowed[i] {
                            let c = self.competing(grp.start..grp.end, s.set, s.hint);
                            s.counts[0] += c;
                            s.counts[2] += c;
                        }
                    }
                    grp.start..grp.end
                }
            };
            if !allowed.iter().any(|a| *a) {
                continue;
            }
            for k in range {
                let (entry, pa) = (&entries[k], &self.prepared[k]);
                let tries = |s: &Search, i: usize| {
                    allowed[i] && Some(k) != s.hint && self.competes(k, s.set.0, s.set.1, s.set.2)
                };
                if entry.mask.is_some() {
                    // Hidden joints: one view at a time against the pattern's own queries.
                    for i in 0..m {
                        if tries(&searches[i], i) {
                            let d = within(k, i, bound_of(&searches, i));
                            take(&mut searches[i], k, d);
                        }
                    }
                    continue;
                }
                for (bi, (block, (qs, qas))) in blocks
                    .iter()
                    .zip(
                        queries
                            .chunks(interaction::LANES)
                            .zip(prepared.chunks(interaction::LANES)),
                    )
                    .enumerate()
                {
                    let base = bi * interaction::LANES;
                    let mut active = [false; interaction::LANES];
                    let mut bounds = [f64::INFINITY; interaction::LANES];
                    for l in 0..qs.len() {
                        active[l] = tries(&searches[base + l], base + l);
                        bounds[l] = bound_of(&searches, base + l);
                    }
                    let ss = &mut searches[base..base + qs.len()];
                    if !active.iter().any(|a| *a) {
                        continue;
                    }
                    let mut out = [None; interaction::LANES];
                    let lanes = Lanes {
                        block,
                        queries: qs,
                        prepared: qas,
                    };
                    self.dissim
                        .dissimilarity_within_lanes(entry, pa, &lanes, &bounds, active, &mut out);
                    for (l, s) in ss.iter_mut().enumerate() {
                        if active[l] {
                            take(s, k, out[l]);
                        }
                    }
                }
            }
        }
        matches.extend(
            searches
                .iter()
                .zip(views)
                .enumerate()
                .map(|(i, (s, view))| {
                    let c = ceiling_of(&searches, i);
                    if s.best.0 > c {
                        self.bounded_match(*view, c, s.best, s.hint, s.counts)
                    } else {
                        self.view_match(*view, s.best, s.counts)
                    }
                }),
        );
    }
}

/// log L = logsumexp(l_i) - log m over the views that [`contributes`] (the others, each more
/// than `margin` in d below the best, add less than half an ulp).
pub fn combine(matches: &[ViewMatch], margin: f64) -> f64 {
    if matches.is_empty() {
        return f64::NEG_INFINITY;
    }
    let least = least_exact(matches);
    logsumexp(
        matches
            .iter()
            .filter(|m| contributes(m, least, margin))
            .map(|m| m.l),
    ) - (matches.len() as f64).ln()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::knowledge::{Frame, Sequence};
    use crate::skeleton::NJ;
    use crate::testutil::{annotation_of, facing_pair};

    /// What a search's result must not depend on (the visiting order changes only its counts
    /// of evaluated and set-aside candidates).
    fn same(m: &ViewMatch) -> (View, usize, u64, u64, usize) {
        (m.view, m.best, m.d.to_bits(), m.l.to_bits(), m.scored)
    }

    /// Checks [`Resolve::Contributing`] against [`Resolve::Every`] on these views (and on them
    /// twice over, so that views tie for the lead): every view that counts is found exactly,
    /// every bounded one is proved above its bound and counts for nothing, log L is the same
    /// bits, and it is the full logsumexp at f64 precision. Also replaces each view in turn by
    /// the next one's view, as a view move does, and settles. Returns the bounded views seen.
    fn contributing_agrees<D: Dissimilarity>(
        lik: &Likelihood<'_, D>,
        qs: &[interaction::Query],
        views: &[View],
        hints: &[usize],
    ) -> usize {
        let mut bounded = 0;
        let twice: (Vec<interaction::Query>, Vec<View>) = (
            qs.iter().chain(qs).cloned().collect(),
            views.iter().chain(views).copied().collect(),
        );
        for (qs, views) in [(qs.to_vec(), views.to_vec()), twice] {
            let (mut every, mut lazy) = (Vec::new(), Vec::new());
            lik.best_matches_resolved(&qs, &views, hints, Resolve::Every, &mut every);
            lik.best_matches_resolved(&qs, &views, hints, Resolve::Contributing, &mut lazy);
            bounded += agree(lik, &every, &lazy);
            // A view move: view i takes view i+1's sample, searched up to the others' ceiling,
            // then the bounded views are settled against the new best.
            for i in 0..views.len() {
                let j = (i + 1) % views.len();
                let mut moved = lazy.clone();
                let others = least_exact(&moved[..i]).min(least_exact(&moved[i + 1..]));
                let c = others + lik.negligible_margin();
                moved[i] = lik.best_match_below(&qs[j], views[j], Some(lazy[i].best), c);
                let mut qm = qs.clone();
                qm[i] = qs[j].clone();
                let mut vm = views.clone();
                vm[i] = views[j];
                let query_of = |v: View| {
                    let k = vm.iter().position(|w| *w == v).unwrap();
                    Ok::<_, ()>(qm[k].clone())
                };
                lik.settle_with(&mut moved, query_of).unwrap();
                let mut want = Vec::new();
                lik.best_matches_resolved(&qm, &vm, &[], Resolve::Every, &mut want);
                bounded += agree(lik, &want, &moved);
            }
        }
        bounded
    }

    /// The checks of [`contributing_agrees`] for one set of views; returns how many are bounded.
    fn agree<D: Dissimilarity>(
        lik: &Likelihood<'_, D>,
        every: &[ViewMatch],
        lazy: &[ViewMatch],
    ) -> usize {
        let margin = lik.negligible_margin();
        let least = least_exact(every);
        assert_eq!(least.to_bits(), least_exact(lazy).to_bits());
        for (i, (e, z)) in every.iter().zip(lazy).enumerate() {
            assert!(!e.bounded);
            if contributes(e, least, margin) || !z.bounded {
                assert!(
                    !z.bounded,
                    "view {i} counts ({} within {margin} of {least})",
                    e.d
                );
                assert_eq!((z.best, z.d.to_bits()), (e.best, e.d.to_bits()), "view {i}");
            } else {
                assert!(
                    e.d > z.d,
                    "view {i}: bounded at {} but its best is {}",
                    z.d,
                    e.d
                );
                assert!(
                    z.d >= least + margin,
                    "view {i}: bound {} below the ceiling",
                    z.d
                );
            }
            assert_eq!(contributes(e, least, margin), contributes(z, least, margin));
        }
        assert_eq!(lik.combine(every).to_bits(), lik.combine(lazy).to_bits());
        let full = logsumexp(every.iter().map(|m| m.l)) - (every.len() as f64).ln();
        let got = lik.combine(lazy);
        assert!(
            (got - full).abs() <= 4.0 * f64::EPSILON * full.abs().max(1.0),
            "{got} against the full logsumexp {full}"
        );
        lazy.iter().filter(|m| m.bounded).count()
    }

    /// The pair projected under `view`, drawn as a pixel annotation (y down, scaled, moved).
    #[test]
    fn a_pair_matches_its_own_projection_exactly() {
        let pair = facing_pair();
        let views = [
            View::new(0.8, 1.4),
            View::new(-2.0, 1.7),
            View::new(2.9, 1.1),
        ];
        let frames = views
            .iter()
            .enumerate()
            .map(|(n, v)| annotation_of(&pair, *v, n as i64))
            .collect();
        let kb = KnowledgeBase::new(&[Sequence {
            name: "clip".into(),
            frames,
        }])
        .unwrap();
        let lik = Likelihood::new(&kb, Candidates::Exact);
        let mut m = Vec::new();
        for (n, v) in views.iter().enumerate() {
            lik.log_likelihood(&pair, &[*v], &mut m).unwrap();
            assert!(m[0].d < 1e-9, "view {n}: d_I {}", m[0].d);
            assert_eq!(m[0].best, n);
        }
        let ll = lik.log_likelihood(&pair, &views, &mut m).unwrap();
        assert!(ll.is_finite() && ll <= 0.0);
        assert!((ll - lik.combine(&m)).abs() < 1e-12);
    }

    #[test]
    fn pruned_search_equals_brute_force_with_ties_and_any_hint() {
        pruned_equals_brute_force(InteractionCoordinates);
        pruned_equals_brute_force(Cartesian);
        pruned_equals_brute_force(ShapeContext2d);
    }

    fn pruned_equals_brute_force<D: Dissimilarity + Copy>(dissim: D) {
        // A ring of views with small pose noise, each annotation twice (exact ties), against
        // projections of noisy pairs: winner and d bits must equal scoring every candidate.
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let base = facing_pair();
        let noisy = |rng: &mut rand_chacha::ChaCha8Rng, s: f64| {
            let mut p = base;
            for j in &mut p.0 {
                *j += glam::DVec3::new(
                    rng.random_range(-s..s),
                    rng.random_range(-s..s),
                    rng.random_range(-s..s),
                );
            }
            p
        };
        let mut frames = Vec::new();
        for n in 0..60 {
            let p = noisy(&mut rng, 0.05);
            let v = View::new(-3.0 + 0.1 * n as f64, 1.2 + 0.01 * n as f64);
            frames.push(annotation_of(&p, v, 2 * n));
            frames.push(annotation_of(&p, v, 2 * n + 1));
        }
        let kb = KnowledgeBase::new(&[Sequence {
            name: "dup".into(),
            frames,
        }])
        .unwrap();
        for cands in [Candidates::Exact, Candidates::DEFAULT_RESTRICTED] {
            let lik = Likelihood::with(&kb, dissim, SIGMA_L, cands);
            for t in 0..40 {
                let pair = if t % 4 == 0 {
                    base
                } else {
                    noisy(&mut rng, 0.04)
                };
                let f = LocalFrame::of(&pair).unwrap();
                let v = View::new(rng.random_range(-3.1..3.1), rng.random_range(0.9..2.2));
                let q = Likelihood::<InteractionCoordinates>::project(&pair, &f, v);
                let brute = lik.best_match_brute_force(&q, v);
                let qy = interaction::Query::new(q);
                for hint in [None, Some(0), Some(brute.best + 1), Some(119), Some(500)] {
                    let got = lik.best_match_from(&qy, v, hint);
                    assert_eq!(
                        got.best,
                        brute.best,
                        "{}, {cands:?}, hint {hint:?}",
                        dissim.name()
                    );
                    assert_eq!(got.d.to_bits(), brute.d.to_bits());
                    assert_eq!(got.scored, brute.scored);
                    assert!(got.evaluated <= got.scored);
                    // Capped: the same match within the ceiling, else proved above it.
                    for c in [brute.d - 1e-3, brute.d, brute.d + 1e-3, 0.0] {
                        let below = lik.best_match_below(&qy, v, hint, c);
                        if brute.d <= c {
                            assert!(!below.bounded);
                            assert_eq!(
                                (below.best, below.d.to_bits()),
                                (brute.best, brute.d.to_bits())
                            );
                        } else {
                            assert!(below.bounded && below.d == c && brute.d > c);
                        }
                    }
                }
                assert_eq!(brute.best % 2, 0, "of two equal annotations the first wins");
            }
        }
    }

    /// `n` annotations of `pair` seen from psi = -3 + step k all round, at elevation `phi`.
    #[test]
    fn hidden_joints_search_equals_brute_force() {
        // Annotations with hidden limb and head joints (several patterns, each annotation twice
        // for exact ties) among full ones: the pruned, the all-views and the brute-force
        // searches agree bit for bit, and a hidden annotation's d is d_I over what is seen.
        use crate::knowledge::TORSO;
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        let base = facing_pair();
        let mut frames = Vec::new();
        for n in 0..40 {
            let v = View::new(-3.0 + 0.15 * n as f64, 1.2 + 0.01 * n as f64);
            let mut f = annotation_of(&base, v, 2 * n);
            if n % 3 != 0 {
                for _ in 0..(n % 5 + 1) {
                    let (p, j) = (rng.random_range(0..2), rng.random_range(0..NJ));
                    if !TORSO.contains(&j) {
                        f.seen[p][j] = false;
                        f.persons[p][j] = DVec2::splat(1e6 * (n as f64 + 1.0));
                    }
                }
            }
            let mut twin = f.clone();
            twin.frame = 2 * n + 1;
            frames.push(f);
            frames.push(twin);
        }
        let kb = KnowledgeBase::new(&[Sequence {
            name: "hidden".into(),
            frames: frames.clone(),
        }])
        .unwrap();
        assert!(kb.masks().len() > 3 && kb.hidden_count() > 20);
        let lik = Likelihood::new(&kb, Candidates::Exact);
        let views: Vec<View> = (0..11)
            .map(|k| View::new(-2.9 + 0.5 * k as f64, 1.5))
            .collect();
        let f = LocalFrame::of(&base).unwrap();
        let qs: Vec<interaction::Query> = views
            .iter()
            .map(|v| {
                interaction::Query::new(Likelihood::<InteractionCoordinates>::project(
                    &base, &f, *v,
                ))
            })
            .collect();
        for hints in [vec![], vec![3, 79, 0, 7, 100, 12, 5, 1, 2, 3, 4]] {
            let mut all = Vec::new();
            lik.best_matches_from(&qs, &views, &hints, &mut all);
            for (i, (q, v)) in qs.iter().zip(&views).enumerate() {
                let one = lik.best_match_from(q, *v, hints.get(i).copied());
                assert_eq!(same(&all[i]), same(&one), "view {i}");
                let brute = lik.best_match_brute_force(&q.ic, *v);
                assert_eq!((one.best, one.d.to_bits()), (brute.best, brute.d.to_bits()));
                assert_eq!(brute.best % 2, 0, "of two equal annotations the first wins");
            }
            assert!(contributing_agrees(&lik, &qs, &views, &hints) > 0);
        }
        // d of a hidden annotation is d_I over its seen points, from the raw points.
        let mut raw = [DVec2::ZERO; NJ2];
        Camera::new(&f, views[4]).project_pair(&base.0, &mut raw);
        for (k, e) in kb
            .entries()
            .iter()
            .enumerate()
            .filter(|(_, e)| e.mask.is_some())
        {
            let fr = &frames[k];
            let cam = crate::knowledge::pixels_to_camera(&fr.persons);
            let want = interaction::d_i_seen(&cam, &raw, &e.seen).unwrap();
            let got = lik.dissim.dissimilarity(
                &e.ic,
                &Likelihood::<InteractionCoordinates>::masked_query(&qs[4], &e.seen).ic,
            );
            assert!((got - want).abs() < 1e-9, "entry {k}: {got} vs {want}");
            // Alone in a knowledge base, its d competes calibrated by its hidden count.
            let one = KnowledgeBase::new(&[Sequence {
                name: "one".into(),
                frames: vec![fr.clone()],
            }])
            .unwrap();
            let m = Likelihood::new(&one, Candidates::Exact).best_match(&qs[4].ic, views[4]);
            let scale = interaction::hidden_scale(fr.hidden());
            assert!(scale > 1.0);
            assert!(
                (m.d - scale * want).abs() < 1e-9,
                "entry {k}: {} vs {scale} x {want}",
                m.d
            );
        }
    }

    fn ring(pair: &PosePair, n: i64, step: f64, phi: f64) -> KnowledgeBase {
        let frames = (0..n)
            .map(|k| annotation_of(pair, View::new(-3.0 + step * k as f64, phi), k))
            .collect();
        KnowledgeBase::new(&[Sequence {
            name: "ring".into(),
            frames,
        }])
        .unwrap()
    }

    #[test]
    fn all_views_at_once_equal_one_view_at_a_time() {
        all_views_equal_one_at_a_time(InteractionCoordinates);
        all_views_equal_one_at_a_time(Cartesian);
        all_views_equal_one_at_a_time(ShapeContext2d);
    }

    fn all_views_equal_one_at_a_time<D: Dissimilarity + Copy>(dissim: D) {
        let pair = facing_pair();
        let kb = ring(&pair, 30, 0.2, 1.3);
        let f = LocalFrame::of(&pair).unwrap();
        // Eleven views: full blocks of lanes and a partial one.
        let views: Vec<View> = (0..11)
            .map(|k| View::new(-2.9 + 0.5 * k as f64, 1.5))
            .collect();
        let (mut grouped, mut bounded) = (0, 0);
        for (cands, index) in [Candidates::Exact, Candidates::DEFAULT_RESTRICTED]
            .into_iter()
            .flat_map(|c| [(c, false), (c, true)])
        {
            // Without the index, and with one forced (groups of up to 6 within 0.3).
            let lik = Likelihood::with(&kb, dissim, SIGMA_L, cands).without_index();
            let lik = if index { lik.with_index(0.3, 6) } else { lik };
            let qs: Vec<interaction::Query> = views
                .iter()
                .map(|v| {
                    interaction::Query::new(Likelihood::<InteractionCoordinates>::project(
                        &pair, &f, *v,
                    ))
                })
                .collect();
            for hints in [vec![], vec![3, 29, 0, 7, 100, 12, 5, 1, 2, 3, 4]] {
                let mut all = Vec::new();
                lik.best_matches_from(&qs, &views, &hints, &mut all);
                for (i, (q, v)) in qs.iter().zip(&views).enumerate() {
                    let one = lik.best_match_from(q, *v, hints.get(i).copied());
                    assert_eq!(same(&all[i]), same(&one), "{cands:?}, view {i}");
                    let brute = lik.best_match_brute_force(&q.ic, *v);
                    assert_eq!(
                        (all[i].best, all[i].d.to_bits()),
                        (brute.best, brute.d.to_bits())
                    );
                    grouped += all[i].grouped + one.grouped;
                }
                bounded += contributing_agrees(&lik, &qs, &views, &hints);
            }
        }
        assert!(bounded > 0, "{}: no view was left bounded", dissim.name());
        // d_I bounds groups, and here they set candidates aside; the others bound none.
        assert_eq!(grouped > 0, dissim.bounds_groups(), "{}", dissim.name());
    }

    #[test]
    fn the_index_over_hidden_joints_equals_brute_force() {
        // One hidden-joint pattern over a ring of views: the groups' bounds use the masked
        // points (first term alone, calibrated); every search still equals brute force.
        let pair = facing_pair();
        let mut frames: Vec<Frame> = (0..40)
            .map(|k| annotation_of(&pair, View::new(-3.0 + 0.15 * k as f64, 1.3), k))
            .collect();
        for f in &mut frames {
            for (p, j) in [(0, 3), (1, 6), (1, 13)] {
                f.seen[p][j] = false;
                f.persons[p][j] = DVec2::splat(-7.0);
            }
        }
        let kb = KnowledgeBase::new(&[Sequence {
            name: "hidden ring".into(),
            frames,
        }])
        .unwrap();
        assert_eq!(kb.masks().len(), 1);
        let lik = Likelihood::new(&kb, Candidates::Exact).with_index(0.3, 8);
        assert!(lik.groups().unwrap().list.iter().any(|g| g.shape.is_some()));
        let f = LocalFrame::of(&pair).unwrap();
        let views: Vec<View> = (0..11)
            .map(|k| View::new(-2.9 + 0.5 * k as f64, 1.4))
            .collect();
        let qs: Vec<interaction::Query> = views
            .iter()
            .map(|v| {
                interaction::Query::new(Likelihood::<InteractionCoordinates>::project(
                    &pair, &f, *v,
                ))
            })
            .collect();
        let mut grouped = 0;
        for hints in [vec![], vec![39, 0, 7, 100, 12, 5, 1, 2, 3, 4, 20]] {
            let mut all = Vec::new();
            lik.best_matches_from(&qs, &views, &hints, &mut all);
            for (i, (q, v)) in qs.iter().zip(&views).enumerate() {
                let one = lik.best_match_from(q, *v, hints.get(i).copied());
                let brute = lik.best_match_brute_force(&q.ic, *v);
                assert_eq!(same(&all[i]), same(&one), "view {i}");
                assert_eq!((one.best, one.d.to_bits()), (brute.best, brute.d.to_bits()));
                grouped += all[i].grouped + one.grouped;
            }
            assert!(contributing_agrees(&lik, &qs, &views, &hints) > 0);
        }
        assert!(
            grouped > 0,
            "the masked groups' bounds set candidates aside"
        );
    }

    #[test]
    fn top_annotations_equal_brute_force_with_ties_masks_and_the_index() {
        // A ring of views, each frame twice (exact ties), with and without a hidden-joint
        // pattern on half of them, with and without the index: the pruned top k is the
        // brute-force top k, bit for bit, ties broken by index.
        let pair = facing_pair();
        let f = LocalFrame::of(&pair).unwrap();
        for hidden in [false, true] {
            let mut frames: Vec<Frame> = (0..60)
                .map(|k| annotation_of(&pair, View::new(-3.0 + 0.1 * (k / 2) as f64, 1.3), k))
                .collect();
            if hidden {
                for fr in frames.iter_mut().skip(30) {
                    for (p, j) in [(0, 3), (1, 13)] {
                        fr.seen[p][j] = false;
                        fr.persons[p][j] = DVec2::splat(-7.0);
                    }
                }
            }
            let kb = KnowledgeBase::new(&[Sequence {
                name: "doubled ring".into(),
                frames,
            }])
            .unwrap();
            for lik in [
                Likelihood::new(&kb, Candidates::Exact).without_index(),
                Likelihood::new(&kb, Candidates::Exact).with_index(0.3, 8),
            ] {
                for k in 0..9 {
                    let v = View::new(-2.95 + 0.37 * k as f64, 1.2 + 0.05 * k as f64);
                    let q = interaction::Query::new(Likelihood::<InteractionCoordinates>::project(
                        &pair, &f, v,
                    ));
                    let brute_all = lik.top_annotations_brute_force(&q, 60);
                    for n in [1, 2, 3, 8, 61, 100] {
                        let fast = lik.top_annotations(&q, n);
                        let brute = lik.top_annotations_brute_force(&q, n);
                        let bits = |v: &[(f64, usize)]| -> Vec<(u64, usize)> {
                            v.iter().map(|(d, a)| (d.to_bits(), *a)).collect()
                        };
                        assert_eq!(
                            bits(&fast),
                            bits(&brute),
                            "hidden {hidden}, view {k}, k {n}"
                        );
                        assert_eq!(fast.len(), n.min(60));
                        // Among a subset: the subset's own brute-force top n.
                        let some: Vec<usize> = (0..60).filter(|a| a % 3 != 1).collect();
                        let among = lik.top_annotations_among(&q, n, some.iter().copied());
                        let mut want: Vec<(f64, usize)> = brute_all
                            .iter()
                            .copied()
                            .filter(|(_, a)| a % 3 != 1)
                            .collect();
                        want.truncate(n);
                        assert_eq!(bits(&among), bits(&want), "subset, view {k}, k {n}");
                    }
                }
            }
        }
    }

    #[test]
    fn restricted_candidates_score_fewer() {
        let pair = facing_pair();
        let kb = ring(&pair, 24, 0.25, 1.5);
        let exact = Likelihood::new(&kb, Candidates::Exact);
        let fast = Likelihood::new(&kb, Candidates::DEFAULT_RESTRICTED);
        let mut m = Vec::new();
        let v = [View::new(0.5, 1.5)];
        let le = exact.log_likelihood(&pair, &v, &mut m).unwrap();
        assert_eq!(m[0].scored, 24);
        let lf = fast.log_likelihood(&pair, &v, &mut m).unwrap();
        assert!(m[0].scored < 24);
        assert!(lf <= le + 1e-12, "a subset never beats the exact maximum");
    }
}
