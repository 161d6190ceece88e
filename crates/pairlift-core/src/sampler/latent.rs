//! Sampler v3's moves on the latent-annotation target (SPEC 6b): the state is (theta, v, a), one
//! view and the annotation it explains, so a step reads one annotation whatever the size of the
//! knowledge base. Besides the theta and view moves of [`super::kernel`] (which keep a):
//!
//! - [`AnnotationWalk`]: a' a uniform neighbour of a in a symmetric [`NeighbourGraph`] (the
//!   clip's neighbouring frames and near annotations), Hastings ln deg(a) - ln deg(a');
//! - [`Reflections`]: depth reflections of a bone or a limb chain in the plane orthogonal to the
//!   view ([`crate::reflection`]), drawn uniformly from the eligible set E(x), Hastings the
//!   swing Jacobian plus ln|E(x)| - ln|E(x')| (and the view's re-expression where the thorax
//!   moves);
//! - [`DepthSlide`]: B's root moved along the view direction, the view re-expressed in the
//!   pair's new frame.
//!
//! Each is exact Metropolis-Hastings; the tests below check each on a target with a known
//! answer, and that it fails when its Hastings term is dropped.

use super::kernel::{Kernel, Model, MoveCount, Phase, State};
use crate::align::{FAR_M, d_c};
use crate::frame::LocalFrame;
use crate::knowledge::KnowledgeBase;
use crate::likelihood::Dissimilarity;
use crate::pose::{NP, Params, fk, fk_person};
use crate::posterior::{PairEval, PairPosterior};
use crate::prior::JointLimits;
use crate::reflection::{self, KIND_NAMES, Reflection};
use crate::retrieval::{DIM, Encoder, kmeans};
use crate::skeleton::{NJ, Person, PosePair};
use crate::view::{View, wrap};
use glam::{DVec2, DVec3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use std::f64::consts::PI;
use std::sync::Arc;

/// What the moves on a need of a target with a latent annotation (SPEC 6b).
pub trait LatentModel: Model {
    /// The annotation the state evaluated as `e` explains.
    fn annotation(&self, e: &Self::Eval) -> usize;
    /// The evaluation at (theta, views) explaining annotation `a`; `near` (the current state's)
    /// may lend what does not change, such as the view density where the view is the same.
    fn evaluate_at(
        &self,
        theta: &Params,
        views: &[View],
        a: usize,
        near: &Self::Eval,
    ) -> Self::Eval;
    /// The state evaluated as `e` (at theta) with annotation `a` instead: only the annotation's
    /// term is new (theta's pose and prior are reused).
    fn with_annotation(&self, theta: &Params, e: &Self::Eval, a: usize) -> Self::Eval;
    /// Plain parameters (for geometry) of the chain's coordinates; only person B's root
    /// rotation differs between the two.
    fn plain(&self, theta: &Params) -> Params;
    /// Which joints of a person break their limits (the reflections' eligibility).
    fn invalid_joints(&self, person: &Person) -> [bool; NJ];
    /// The `k` annotations that explain the state's pose under its view best (least
    /// dissimilarity, ties by index): among every annotation, or among the `pool` nearest to
    /// its projection by descriptor in `index`; a function of (theta, v) alone, never of a.
    fn top_annotations(
        &self,
        theta: &Params,
        e: &Self::Eval,
        k: usize,
        index: Option<(&DescriptorIndex, usize)>,
    ) -> Vec<usize>;
}

impl<L: JointLimits, D: Dissimilarity> LatentModel for PairPosterior<'_, L, D> {
    fn annotation(&self, e: &PairEval) -> usize {
        e.annotation()
    }
    fn evaluate_at(&self, theta: &Params, views: &[View], a: usize, near: &PairEval) -> PairEval {
        self.evaluate_latent_near(theta, views, Some(a), Some(near))
    }
    fn with_annotation(&self, theta: &Params, e: &PairEval, a: usize) -> PairEval {
        let v = e.matches.first().map_or(View::new(0.0, 1.5), |m| m.view);
        self.latent_view(theta, e.pair, e.prior, v, a, Some(e))
    }
    fn plain(&self, theta: &Params) -> Params {
        self.chart.to_params(theta)
    }
    fn invalid_joints(&self, person: &Person) -> [bool; NJ] {
        self.prior.limits.invalid_joints(person)
    }
    fn top_annotations(
        &self,
        _theta: &Params,
        e: &PairEval,
        k: usize,
        index: Option<(&DescriptorIndex, usize)>,
    ) -> Vec<usize> {
        let Some(v) = e.matches.first().map(|m| m.view) else {
            return Vec::new();
        };
        let Ok(frame) = LocalFrame::of(&e.pair) else {
            return Vec::new();
        };
        let q = crate::interaction::Query::new(crate::likelihood::Likelihood::<D>::project(
            &e.pair, &frame, v,
        ));
        let lik = &self.likelihood;
        match index {
            None => lik
                .top_annotations(&q, k)
                .into_iter()
                .map(|(_, a)| a)
                .collect(),
            Some((index, pool)) => {
                let pool = index.nearest(&index.encode(&q.ic.pts), pool.max(k));
                lik.top_annotations_among(&q, k, pool)
                    .into_iter()
                    .map(|(_, a)| a)
                    .collect()
            }
        }
    }
}

/// The settings of sampler v3's moves (with the latent target).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LatentSettings {
    /// Nearest annotations (by descriptor) each annotation is linked to in the graph, besides
    /// its clip's neighbouring frames.
    pub neighbours: usize,
    /// Steps between annotation moves (0: none).
    pub annotation_every: u64,
    /// Steps between depth reflections (0: none).
    pub reflect_every: u64,
    /// Steps between depth slides (0: none).
    pub slide_every: u64,
    /// The depth slide's standard deviation, metres.
    pub slide_width: f64,
    /// Steps between re-anchorings of a among the annotations that explain the state best
    /// (0: none).
    #[serde(default)]
    pub reanchor_every: u64,
    /// How many best annotations a re-anchoring chooses among.
    #[serde(default = "default_reanchor_candidates")]
    pub reanchor_candidates: usize,
    /// How many annotations nearest the state's projection by descriptor a re-anchoring scores
    /// by d_I for its candidates (0: every annotation, as runs written before it did).
    #[serde(default)]
    pub reanchor_pool: usize,
    /// Steps between jumps to another annotation's lift (0: none).
    #[serde(default)]
    pub jump_every: u64,
    /// Annotations lifted for the jumps, spread evenly over the knowledge base.
    #[serde(default = "default_jump_lifts")]
    pub jump_lifts: usize,
}

fn default_reanchor_candidates() -> usize {
    8
}

fn default_jump_lifts() -> usize {
    1500
}

impl Default for LatentSettings {
    fn default() -> Self {
        LatentSettings {
            neighbours: 8,
            annotation_every: 1,
            reflect_every: 5,
            // Off: on salsa the slides let person B drift along the view (pelvises 5 m apart
            // at the 95th percentile against the truth's 0.9 m) and closed less of the gap
            // (docs/sampler.md, sampler v3).
            slide_every: 0,
            slide_width: 0.05,
            reanchor_every: 20,
            reanchor_candidates: default_reanchor_candidates(),
            // Scoring 64 of them keeps a re-anchoring's cost flat in the knowledge base's size
            // (docs/sampler.md).
            reanchor_pool: 64,
            // Off: on salsa no jump between lifts was accepted (docs/sampler.md, sampler v3),
            // and their lifts cost a minute of start-up at 1,500 annotations.
            jump_every: 0,
            jump_lifts: default_jump_lifts(),
        }
    }
}

/// A symmetric graph over the annotations (compressed rows): any symmetric graph makes the
/// annotation walk exact; its links are chosen so that neighbours explain similar poses.
#[derive(Clone, Debug, PartialEq)]
pub struct NeighbourGraph {
    offsets: Vec<u32>,
    targets: Vec<u32>,
    /// Connected components before they were linked (1: the graph was connected).
    pub components: usize,
}

/// What run.json says of a run's annotation graph.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GraphStats {
    /// Annotations (nodes).
    pub annotations: usize,
    /// Links, each direction counted once.
    pub links: usize,
    /// Connected components before they were linked into one (1: it was connected).
    pub components: usize,
}

/// Above this many annotations the nearest neighbours are searched in k-means lists (approximate)
/// rather than among all.
pub const EXACT_NEIGHBOURS_UP_TO: usize = 20_000;

impl NeighbourGraph {
    /// The graph of a knowledge base: each annotation linked to its clip's previous and next
    /// frames and to its `k` nearest annotations by the retrieval descriptor (the normalised
    /// points, turned onto a reference and reduced to [`DIM`] principal axes: a cheap stand-in
    /// for d_I); made symmetric, then its components linked in a chain so that it is connected.
    /// Deterministic: the same graph for the same knowledge base.
    pub fn build(kb: &KnowledgeBase, k: usize) -> NeighbourGraph {
        Self::build_with(kb, k, &DescriptorIndex::build(kb))
    }

    /// [`NeighbourGraph::build`] with the knowledge base's descriptor index made already.
    pub fn build_with(kb: &KnowledgeBase, k: usize, index: &DescriptorIndex) -> NeighbourGraph {
        let n = kb.len();
        let mut edges: Vec<(u32, u32)> = Vec::new();
        for (i, e) in kb.entries().iter().enumerate() {
            for j in [e.prev, e.next].into_iter().flatten() {
                edges.push((i as u32, j as u32));
            }
        }
        if k > 0 && n > 1 {
            for (i, nb) in index.neighbours(k).into_iter().enumerate() {
                for j in nb {
                    edges.push((i as u32, j));
                }
            }
        }
        Self::from_edges(n, edges)
    }

    /// The symmetric, connected graph over `n` nodes with these links (either direction).
    pub fn from_edges(n: usize, mut edges: Vec<(u32, u32)>) -> NeighbourGraph {
        let back: Vec<(u32, u32)> = edges.iter().map(|&(a, b)| (b, a)).collect();
        edges.extend(back);
        edges.retain(|&(a, b)| a != b);
        // Link the components in a chain: their least members, in order.
        let mut uf: Vec<usize> = (0..n).collect();
        fn find(uf: &mut [usize], mut x: usize) -> usize {
            while uf[x] != x {
                uf[x] = uf[uf[x]];
                x = uf[x];
            }
            x
        }
        for &(a, b) in &edges {
            let (ra, rb) = (find(&mut uf, a as usize), find(&mut uf, b as usize));
            if ra != rb {
                uf[ra.max(rb)] = ra.min(rb);
            }
        }
        let mut reps: Vec<usize> = (0..n).filter(|&x| find(&mut uf, x) == x).collect();
        reps.sort_unstable();
        let components = reps.len();
        for w in reps.windows(2) {
            edges.push((w[0] as u32, w[1] as u32));
            edges.push((w[1] as u32, w[0] as u32));
        }
        edges.sort_unstable();
        edges.dedup();
        let mut offsets = vec![0u32; n + 1];
        for &(a, _) in &edges {
            offsets[a as usize + 1] += 1;
        }
        for i in 0..n {
            offsets[i + 1] += offsets[i];
        }
        NeighbourGraph {
            offsets,
            targets: edges.into_iter().map(|(_, b)| b).collect(),
            components,
        }
    }

    /// The neighbours of annotation `a`, in increasing order.
    pub fn neighbours(&self, a: usize) -> &[u32] {
        &self.targets[self.offsets[a] as usize..self.offsets[a + 1] as usize]
    }

    /// Nodes.
    pub fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Whether the graph has no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Links (each direction counted once).
    pub fn links(&self) -> usize {
        self.targets.len() / 2
    }

    /// Its size and components, for run.json.
    pub fn stats(&self) -> GraphStats {
        GraphStats {
            annotations: self.len(),
            links: self.links(),
            components: self.components,
        }
    }
}

/// The knowledge base's annotations by retrieval descriptor (the normalised points turned onto
/// a reference and reduced to [`DIM`] principal axes: a cheap stand-in for d_I), for nearest
/// searches: scanned whole up to [`EXACT_NEIGHBOURS_UP_TO`] annotations, else through k-means
/// lists (the four nearest a query probed). Deterministic: built from the knowledge base alone.
#[derive(Clone, Debug)]
pub struct DescriptorIndex {
    enc: Option<Encoder>,
    desc: Vec<[f32; DIM]>,
    centroids: Vec<[f32; DIM]>,
    members: Vec<Vec<u32>>,
}

/// The k-means lists a query of a large [`DescriptorIndex`] probes.
const PROBES: usize = 4;

impl DescriptorIndex {
    /// The index of a knowledge base.
    pub fn build(kb: &KnowledgeBase) -> DescriptorIndex {
        let pts: Vec<[DVec2; crate::skeleton::NJ2]> =
            kb.entries().iter().map(|e| e.ic.pts).collect();
        let stride = pts.len().div_ceil(EXACT_NEIGHBOURS_UP_TO).max(1);
        let train: Vec<[DVec2; crate::skeleton::NJ2]> =
            pts.iter().step_by(stride).copied().collect();
        let enc = Encoder::fit(&train);
        let desc: Vec<[f32; DIM]> = match &enc {
            Some(enc) => kb
                .entries()
                .par_iter()
                .map(|e| enc.encode_seen(&e.ic.pts, &e.seen))
                .collect(),
            None => Vec::new(),
        };
        let n = desc.len();
        let (mut centroids, mut members) = (Vec::new(), Vec::new());
        if n > EXACT_NEIGHBOURS_UP_TO {
            let lists = ((n as f64).sqrt() as usize).max(1);
            let train_desc: Vec<[f32; DIM]> = desc.iter().step_by(stride).copied().collect();
            centroids = kmeans::kmeans(&train_desc, lists, 0x6e65_6967);
            let assign: Vec<usize> = desc
                .par_iter()
                .map(|x| kmeans::nearest(&centroids, x))
                .collect();
            members = vec![Vec::new(); centroids.len()];
            for (i, &c) in assign.iter().enumerate() {
                members[c].push(i as u32);
            }
        }
        DescriptorIndex {
            enc,
            desc,
            centroids,
            members,
        }
    }

    /// The descriptor of normalised points (all seen); zeros where the index has no encoder.
    pub fn encode(&self, pts: &[DVec2; crate::skeleton::NJ2]) -> [f32; DIM] {
        self.enc.as_ref().map_or([0.0; DIM], |e| e.encode(pts))
    }

    /// The `k` annotations nearest descriptor `x` (ties by index), nearest first, `skip` left
    /// out; among the members of the [`PROBES`] nearest lists where the index has lists.
    pub fn nearest_except(&self, x: &[f32; DIM], k: usize, skip: Option<usize>) -> Vec<usize> {
        let mut best: Vec<(f32, u32)> = Vec::with_capacity(k + 1);
        let mut visit = |j: u32| {
            if Some(j as usize) == skip || k == 0 {
                return;
            }
            let key = (kmeans::dist2(x, &self.desc[j as usize]), j);
            // Strictly nearer than the k-th to enter (the graph of runs before this index).
            if best.len() < k || key.0 < best[best.len() - 1].0 {
                let at = best.partition_point(|b| *b < key);
                best.insert(at, key);
                best.truncate(k);
            }
        };
        if self.centroids.is_empty() {
            (0..self.desc.len() as u32).for_each(&mut visit);
        } else {
            let mut by: Vec<(f32, usize)> = self
                .centroids
                .iter()
                .enumerate()
                .map(|(c, y)| (kmeans::dist2(x, y), c))
                .collect();
            by.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for &(_, c) in by.iter().take(PROBES) {
                self.members[c].iter().copied().for_each(&mut visit);
            }
        }
        best.into_iter().map(|(_, j)| j as usize).collect()
    }

    /// [`DescriptorIndex::nearest_except`] leaving none out.
    pub fn nearest(&self, x: &[f32; DIM], k: usize) -> Vec<usize> {
        self.nearest_except(x, k, None)
    }

    /// Each annotation's `k` nearest others.
    fn neighbours(&self, k: usize) -> Vec<Vec<u32>> {
        (0..self.desc.len())
            .into_par_iter()
            .map(|i| {
                self.nearest_except(&self.desc[i], k, Some(i))
                    .into_iter()
                    .map(|j| j as u32)
                    .collect()
            })
            .collect()
    }
}

/// The Metropolis-Hastings decision of a proposal evaluated as `e` at (`theta`, `views`) with
/// log Hastings term `log_h` and uniform `u`: accepts it into `s` (counting it) or not.
fn decide<M: Model>(
    model: &M,
    s: &mut State<M::Eval>,
    (theta, views, e): (Params, Option<Vec<View>>, M::Eval),
    log_h: f64,
    u: f64,
    count: &mut MoveCount,
) -> bool {
    let lt = model.log_target(&e);
    if lt == f64::NEG_INFINITY || lt.is_nan() || u.ln() >= lt - s.log_target + log_h {
        return false;
    }
    if let Some(v) = views {
        s.views = v;
    }
    s.accept(theta, e, lt, None);
    count.accepted += 1;
    true
}

/// Counts an accepted move in `count.moved_far` where it moved the pose from `before` by at
/// least [`FAR_M`] (D_C).
fn count_far<M: LatentModel>(
    model: &M,
    before: &PosePair,
    s: &State<M::Eval>,
    count: &mut MoveCount,
) {
    if d_c(before, &fk(&model.plain(&s.theta))) >= FAR_M {
        count.moved_far += 1;
    }
}

/// Moves a: a' uniform among a's neighbours in the graph, accepted with
/// pi(theta, v, a') deg(a) / (pi(theta, v, a) deg(a')).
pub struct AnnotationWalk {
    /// The graph the walk follows.
    pub graph: Arc<NeighbourGraph>,
    hastings: bool,
}

impl AnnotationWalk {
    /// The walk over `graph`.
    pub fn new(graph: Arc<NeighbourGraph>) -> Self {
        AnnotationWalk {
            graph,
            hastings: true,
        }
    }
}

impl<M: LatentModel> Kernel<M> for AnnotationWalk {
    fn moves(&self) -> Vec<&'static str> {
        vec!["annotation-local"]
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
        let a = model.annotation(&s.eval);
        let pick: f64 = rng.random();
        let u: f64 = rng.random();
        let nb = self.graph.neighbours(a);
        if nb.is_empty() {
            return false;
        }
        let a2 = nb[((pick * nb.len() as f64) as usize).min(nb.len() - 1)] as usize;
        counts[0].proposed += 1;
        let e = model.with_annotation(&s.theta, &s.eval, a2);
        let log_h = if self.hastings {
            (nb.len() as f64).ln() - (self.graph.neighbours(a2).len() as f64).ln()
        } else {
            0.0
        };
        let theta = s.theta;
        decide(model, s, (theta, None, e), log_h, u, &mut counts[0])
    }
}

/// View `v` re-expressed in a new pair frame so that it names the same world direction `d`,
/// with phi on v's branch (phi in (k pi, (k + 1) pi) stays there, as the view moves unfold it),
/// and ln|sin phi| - ln|sin phi'|, the Jacobian of the change in (psi, phi). `None` on a
/// branch's edge (a direction along j).
pub fn reexpress(v: View, d: DVec3, frame: &LocalFrame) -> Option<(View, f64)> {
    let c = View::from_local_direction(frame.to_local(d));
    let branch = (v.phi / PI).floor();
    if !(c.phi > 0.0 && c.phi < PI && branch.is_finite()) {
        return None;
    }
    let w = if (branch as i64).rem_euclid(2) == 0 {
        View::new(wrap(c.psi), branch * PI + c.phi)
    } else {
        View::new(wrap(c.psi - PI), branch * PI + PI - c.phi)
    };
    let (s0, s1) = (v.phi.sin().abs(), w.phi.sin().abs());
    (s0 > 0.0 && s1 > 0.0).then(|| (w, s0.ln() - s1.ln()))
}

/// A reflection applied to a state, and what its decision needs.
struct Reflected {
    theta: Params,
    views: Vec<View>,
    log_jacobian: f64,
}

/// Depth reflections of bones and limb chains (see [`crate::reflection`]) in the plane
/// orthogonal to the state's view: one drawn uniformly from those eligible at x (E(x): the
/// reflection is defined and the joints it changes are within their limits both before and
/// after), accepted with pi(x') |J| |E(x)| / (pi(x) |E(x')|). Where the spine or thorax bone is
/// reflected the pair's frame changes, and the view is re-expressed so that it names the same
/// camera. One counter a kind of reflection ([`KIND_NAMES`]).
pub struct Reflections {
    moves: Vec<Reflection>,
    jacobian: bool,
    eligibility: bool,
}

impl Default for Reflections {
    fn default() -> Self {
        Self::new()
    }
}

impl Reflections {
    /// Every reflection of [`reflection::all`].
    pub fn new() -> Self {
        Reflections {
            moves: reflection::all(),
            jacobian: true,
            eligibility: true,
        }
    }

    /// Only these reflections (a subset of [`reflection::all`]).
    pub fn only(moves: Vec<Reflection>) -> Self {
        Reflections {
            moves,
            ..Self::new()
        }
    }

    /// The reflections eligible at plain parameters `plain` under view direction `d`: their
    /// indices into the move list and the reflected person's parameters and log Jacobian.
    fn eligible<M: LatentModel>(
        &self,
        model: &M,
        plain: &Params,
        d: DVec3,
    ) -> Vec<(usize, [f64; NP], f64)> {
        self.eligible_of(model, plain, d, [true, true])
    }

    /// [`Reflections::eligible`] over the moves of the persons `which` marks only: a person's
    /// eligible moves depend on its own parameters and d alone, so a reflection of one person
    /// leaves the other's as they were.
    fn eligible_of<M: LatentModel>(
        &self,
        model: &M,
        plain: &Params,
        d: DVec3,
        which: [bool; 2],
    ) -> Vec<(usize, [f64; NP], f64)> {
        let masks: [[bool; NJ]; 2] = std::array::from_fn(|p| {
            if which[p] {
                model.invalid_joints(&fk_person(plain.person(p)))
            } else {
                [false; NJ]
            }
        });
        self.moves
            .iter()
            .enumerate()
            .filter(|(_, r)| which[r.person])
            .filter_map(|(k, r)| {
                let (q, lj) = reflection::reflect(plain.person(r.person), r.bone, r.chain, d)?;
                let sub = reflection::subtree(r.bone);
                let after = model.invalid_joints(&fk_person(&q));
                let clean = (0..NJ).all(|j| !sub[j] || !(masks[r.person][j] || after[j]));
                clean.then_some((k, q, lj))
            })
            .collect()
    }

    /// Applies reflection `k` (its person's new parameters `q`) to the state: theta with the
    /// person's bone angles replaced (the chart only touches B's root, which no reflection
    /// changes), the view re-expressed where the pair's frame changes.
    fn apply_one<M: LatentModel>(
        &self,
        model: &M,
        s: &State<M::Eval>,
        k: usize,
        q: &[f64; NP],
        d: DVec3,
    ) -> Option<Reflected> {
        let r = self.moves[k];
        let mut theta = s.theta;
        let o = r.person * NP;
        theta.0[o + 6..o + NP].copy_from_slice(&q[6..]);
        let mut views = s.views.clone();
        let mut log_jacobian = 0.0;
        if reflection::moves_thorax(r.bone) && !views.is_empty() {
            let frame = LocalFrame::of(&fk(&model.plain(&theta))).ok()?;
            let (w, lj) = reexpress(views[0], d, &frame)?;
            views[0] = w;
            log_jacobian += lj;
        }
        Some(Reflected {
            theta,
            views,
            log_jacobian,
        })
    }
}

impl<M: LatentModel> Kernel<M> for Reflections {
    fn moves(&self) -> Vec<&'static str> {
        KIND_NAMES.to_vec()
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
        let pick: f64 = rng.random();
        let u: f64 = rng.random();
        let Some(&v) = s.views.first() else {
            return false;
        };
        let plain = model.plain(&s.theta);
        let before = fk(&plain);
        let Ok(frame) = LocalFrame::of(&before) else {
            return false;
        };
        let d = frame.to_world(v.local_direction()).normalize();
        let here = self.eligible(model, &plain, d);
        if here.is_empty() {
            return false;
        }
        let (k, q, lj) = here[((pick * here.len() as f64) as usize).min(here.len() - 1)];
        let kind = reflection::kind(&self.moves[k]);
        counts[kind].proposed += 1;
        let Some(y) = self.apply_one(model, s, k, &q, d) else {
            return false;
        };
        let e = model.evaluate_at(&y.theta, &y.views, model.annotation(&s.eval), &s.eval);
        if model.log_target(&e) == f64::NEG_INFINITY {
            return false;
        }
        // The reverse move must be eligible there (it is, by the symmetric rule, up to rounding).
        // Only the reflected person's moves can have changed (d is the same by construction).
        let p = self.moves[k].person;
        let mut which = [false; 2];
        which[p] = true;
        let mine = self.eligible_of(model, &model.plain(&y.theta), d, which);
        if !mine.iter().any(|t| t.0 == k) {
            return false;
        }
        let others = here.iter().filter(|t| self.moves[t.0].person != p).count();
        let there_len = others + mine.len();
        let mut log_h = 0.0;
        if self.jacobian {
            log_h += lj + y.log_jacobian;
        }
        if self.eligibility {
            log_h += (here.len() as f64).ln() - (there_len as f64).ln();
        }
        let proposal = (y.theta, Some(y.views), e);
        let accepted = decide(model, s, proposal, log_h, u, &mut counts[kind]);
        if accepted {
            count_far(model, &before, s, &mut counts[kind]);
        }
        accepted
    }
}

/// Re-anchors a (the "re-anchor" move): C(theta, v), the annotations that explain the state's
/// pose under its view best, depends on (theta, v) alone; where a is in C, a' is drawn from
/// the target restricted to C (a Gibbs update of a given (theta, v) and a in C, accepted
/// always); where a is not in C the move does nothing, which is what keeps it exact.
pub struct ReAnchor {
    /// |C|, the candidates' number.
    pub candidates: usize,
    require_member: bool,
    /// Where C is sought: the descriptor index and how many of its nearest are scored (`None`:
    /// every annotation).
    index: Option<(Arc<DescriptorIndex>, usize)>,
}

impl ReAnchor {
    /// Re-anchoring among the best `candidates` annotations of all.
    pub fn new(candidates: usize) -> Self {
        ReAnchor {
            candidates,
            require_member: true,
            index: None,
        }
    }

    /// Re-anchoring among the best `candidates` of the `pool` annotations nearest the state's
    /// projection in `index` (still a function of (theta, v) alone).
    pub fn among(candidates: usize, index: Arc<DescriptorIndex>, pool: usize) -> Self {
        ReAnchor {
            index: Some((index, pool)),
            ..Self::new(candidates)
        }
    }
}

impl<M: LatentModel> Kernel<M> for ReAnchor {
    fn moves(&self) -> Vec<&'static str> {
        vec!["annotation-reanchor"]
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
        let u: f64 = rng.random();
        let a = model.annotation(&s.eval);
        let index = self.index.as_ref().map(|(i, p)| (&**i, *p));
        let cands = model.top_annotations(&s.theta, &s.eval, self.candidates, index);
        if cands.is_empty() || (self.require_member && !cands.contains(&a)) {
            return false;
        }
        counts[0].proposed += 1;
        let evals: Vec<(M::Eval, f64)> = cands
            .iter()
            .map(|&c| {
                let e = model.with_annotation(&s.theta, &s.eval, c);
                let lt = model.log_target(&e);
                (e, lt)
            })
            .collect();
        let top = evals.iter().map(|x| x.1).fold(f64::NEG_INFINITY, f64::max);
        if !top.is_finite() {
            return false;
        }
        let w: Vec<f64> = evals.iter().map(|x| (x.1 - top).exp()).collect();
        let mut r = u * w.iter().sum::<f64>();
        let mut pick = w.len() - 1;
        for (i, wi) in w.iter().enumerate() {
            if r < *wi {
                pick = i;
                break;
            }
            r -= wi;
        }
        if cands[pick] == a {
            return false;
        }
        let (e, lt) = evals.into_iter().nth(pick).expect("a candidate");
        s.accept(s.theta, e, lt, None);
        counts[0].accepted += 1;
        true
    }
}

/// The lifts the annotation jumps go between: each lifted annotation's parameters (in the
/// run's chart, refit to its skeleton) and view, sorted by annotation.
#[derive(Clone, Debug, Default)]
pub struct Lifts {
    entries: Vec<(usize, super::jump::PoolEntry)>,
}

impl Lifts {
    /// The table of these (annotation, lift) pairs.
    pub fn new(mut entries: Vec<(usize, super::jump::PoolEntry)>) -> Self {
        entries.sort_by_key(|e| e.0);
        entries.dedup_by_key(|e| e.0);
        Lifts { entries }
    }

    /// Every (annotation, lift), by annotation.
    pub fn entries(&self) -> &[(usize, super::jump::PoolEntry)] {
        &self.entries
    }

    /// Annotation `a`'s lift, where it has one.
    pub fn get(&self, a: usize) -> Option<&super::jump::PoolEntry> {
        self.entries
            .binary_search_by_key(&a, |e| e.0)
            .ok()
            .map(|i| &self.entries[i].1)
    }

    /// Lifted annotations.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no annotation is lifted.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

/// A jump to another annotation's explanation (a mode jump in the manner of JAMS, Pompe, Holmes
/// & Latuszynski 2020): a' drawn uniformly from the lifted annotations, refused where it is a,
/// a graph neighbour of a (the walk's business), or where a has no lift; the state carried by
/// the shift between the two lifts, theta' = theta + (mu_a' - mu_a) on the free parameters and
/// v' = v + (v_a' - v_a), a translation (Jacobian 1) whose reverse is the jump back. The
/// proposal is symmetric (a is as likely a pick from a' as a' from a), so the target ratio
/// decides.
pub struct AnnotationJump {
    lifts: Arc<Lifts>,
    graph: Arc<NeighbourGraph>,
    free: [bool; crate::pose::NP2],
}

impl AnnotationJump {
    /// Jumps between `lifts`, keeping clear of `graph`'s neighbours, on the `free` parameters.
    pub fn new(
        lifts: Arc<Lifts>,
        graph: Arc<NeighbourGraph>,
        free: &[bool; crate::pose::NP2],
    ) -> Self {
        AnnotationJump {
            lifts,
            graph,
            free: *free,
        }
    }
}

impl<M: LatentModel> Kernel<M> for AnnotationJump {
    fn moves(&self) -> Vec<&'static str> {
        vec!["annotation-jump"]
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
        let pick: f64 = rng.random();
        let u: f64 = rng.random();
        let n = self.lifts.len();
        let (Some(&v), false) = (s.views.first(), n == 0) else {
            return false;
        };
        let (a2, to) = &self.lifts.entries[((pick * n as f64) as usize).min(n - 1)];
        let a = model.annotation(&s.eval);
        let Some(from) = self.lifts.get(a) else {
            return false;
        };
        if *a2 == a
            || self
                .graph
                .neighbours(a)
                .binary_search(&(*a2 as u32))
                .is_ok()
        {
            return false;
        }
        counts[0].proposed += 1;
        let mut theta = s.theta;
        for k in 0..crate::pose::NP2 {
            if self.free[k] {
                theta.0[k] += to.theta.0[k] - from.theta.0[k];
            }
        }
        let w = View::new(
            wrap(v.psi + (to.view.psi - from.view.psi)),
            v.phi + (to.view.phi - from.view.phi),
        );
        let e = model.evaluate_at(&theta, &[w], *a2, &s.eval);
        let from_theta = s.theta;
        let accepted = decide(model, s, (theta, Some(vec![w]), e), 0.0, u, &mut counts[0]);
        if accepted {
            count_far(model, &fk(&model.plain(&from_theta)), s, &mut counts[0]);
        }
        accepted
    }
}

/// Index of B's root translation in theta.
const B_ROOT: usize = NP + 3;

/// Person B's root moved along the view direction d by t ~ N(0, width^2) (symmetric in t), the
/// view re-expressed in the pair's new frame (which depends on both pelvises, so the same (psi,
/// phi) would name another camera), Hastings ln|sin phi| - ln|sin phi'|. Nothing in the prior
/// holds the pair together along d: the likelihood does, through the frame's i axis.
pub struct DepthSlide {
    /// The slide's standard deviation, metres.
    pub width: f64,
    hastings: bool,
}

impl DepthSlide {
    /// The slide of this width.
    pub fn new(width: f64) -> Self {
        DepthSlide {
            width,
            hastings: true,
        }
    }
}

impl<M: LatentModel> Kernel<M> for DepthSlide {
    fn moves(&self) -> Vec<&'static str> {
        vec!["depth-slide"]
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
        let z: f64 = rng.sample(StandardNormal);
        let u: f64 = rng.random();
        let Some(&v) = s.views.first() else {
            return false;
        };
        counts[0].proposed += 1;
        let Ok(frame) = LocalFrame::of(&fk(&model.plain(&s.theta))) else {
            return false;
        };
        let d = frame.to_world(v.local_direction()).normalize();
        let mut theta = s.theta;
        for (x, dk) in theta.0[B_ROOT..B_ROOT + 3].iter_mut().zip(d.to_array()) {
            *x += self.width * z * dk;
        }
        let Ok(frame2) = LocalFrame::of(&fk(&model.plain(&theta))) else {
            return false;
        };
        let Some((w, lj)) = reexpress(v, d, &frame2) else {
            return false;
        };
        let mut views = s.views.clone();
        views[0] = w;
        let e = model.evaluate_at(&theta, &views, model.annotation(&s.eval), &s.eval);
        let log_h = if self.hastings { lj } else { 0.0 };
        decide(model, s, (theta, Some(views), e), log_h, u, &mut counts[0])
    }
}

#[cfg(test)]
mod tests;
