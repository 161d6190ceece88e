//! Retrieval over samples (issue 6): the (sample, view) whose projection is nearest in d_I to a
//! 2D pose-pair, among millions of (sample, view) projections, in milliseconds.
//!
//! The database is every sample projected under a fixed set of V views ([`ViewSetSpec`], a
//! Fibonacci lattice over a zone of the view sphere). Each projection is normalised (SPEC 5),
//! rotated in the image plane onto a reference shape (the normalised mean of the database's
//! projections), so that the descriptor is invariant to translation, scale and image rotation as
//! d_I is, then reduced to [`DIM`] principal components. A coarse quantiser (k-means lists) finds
//! a shortlist of candidates nearest in that space, and exact d_I re-ranks them.
//!
//! Why a hand-written coarse quantiser and not a kd-tree crate: at 16 dimensions a kd-tree visits
//! most of its leaves for an exact answer, and the re-ranking by exact d_I makes an approximate
//! shortlist enough; the lists are also plain arrays that serialise as they are.

use crate::frame::LocalFrame;
use crate::interaction::{self, Ic};
use crate::skeleton::{NJ2, PosePair};
use crate::view::{Camera, View};
use glam::{DVec2, DVec3};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use std::f64::consts::PI;

/// One sample as stored in a run folder: 34 joints, metres, float32.
pub type Sample = crate::skeleton::StoredPair;
/// Dimensions of the descriptor (principal components kept).
pub const DIM: usize = 16;
/// Coordinates of a normalised 2D pose-pair.
const FULL: usize = 2 * NJ2;
/// Projections used to fit the reference shape and the principal components.
const TRAIN: usize = 50_000;
/// Lloyd iterations of the coarse quantiser.
const KMEANS_ITERS: usize = 10;

/// The database's fixed views: `count` points of a Fibonacci lattice, uniform in area over the
/// zone `phi_min <= phi <= phi_max` of the view sphere (SPEC 4), psi all round.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewSetSpec {
    pub count: usize,
    pub phi_min: f64,
    pub phi_max: f64,
}

impl Default for ViewSetSpec {
    /// 64 views from 60 degrees above the pair's horizon to 15 degrees below it.
    fn default() -> Self {
        ViewSetSpec {
            count: 64,
            phi_min: PI / 6.0,
            phi_max: 7.0 * PI / 12.0,
        }
    }
}

impl ViewSetSpec {
    /// The views, in lattice order (deterministic).
    pub fn views(&self) -> Vec<View> {
        let golden = PI * (3.0 - 5f64.sqrt());
        let (b0, b1) = (self.phi_min.cos(), self.phi_max.cos());
        (0..self.count)
            .map(|k| {
                let b = b0 + (b1 - b0) * (k as f64 + 0.5) / self.count as f64;
                let psi = (k as f64 * golden).rem_euclid(2.0 * PI) - PI;
                View::new(psi, b.clamp(-1.0, 1.0).acos())
            })
            .collect()
    }
}

/// The cameras of a pose-pair under each view, or `None` where its local frame is undefined.
fn cameras(pair: &PosePair, views: &[View], out: &mut Vec<Camera>) -> Option<()> {
    let f = LocalFrame::of(pair).ok()?;
    out.clear();
    out.extend(views.iter().map(|v| Camera::new(&f, *v)));
    Some(())
}

/// Whether sample `s` repeats the one before it (a rejected Metropolis-Hastings step): such a
/// sample gets no entry, it would only crowd shortlists with copies.
fn repeats(samples: &[Sample], s: usize) -> bool {
    s > 0 && samples[s - 1] == samples[s]
}

/// The normalised projection of a pair by a camera, `None` if degenerate (SPEC 5).
fn projection(pair: &PosePair, cam: &Camera) -> Option<[DVec2; NJ2]> {
    let mut pts = [DVec2::ZERO; NJ2];
    cam.project_pair(&pair.0, &mut pts);
    interaction::normalize(&pts)
}

/// The prepared projection (IC) of `sample` under `view`, `None` if it has no frame or is degenerate.
pub fn project(sample: &Sample, view: View) -> Option<Ic> {
    let pair = PosePair::from_stored(sample);
    let f = LocalFrame::of(&pair).ok()?;
    projection(&pair, &Camera::new(&f, view)).map(Ic::new)
}

/// The similarity-invariant descriptor: rotation onto a reference shape, then principal components.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoder {
    /// The normalised reference shape that fixes the image rotation.
    pub reference: [DVec2; NJ2],
    /// Mean of the canonical projections, x0 y0 x1 y1 ...
    pub mean: [f64; FULL],
    /// The principal axes, largest variance first.
    pub basis: [[f64; FULL]; DIM],
}

impl Encoder {
    /// Normalised points rotated (about their centroid) onto the reference; unrotated where the
    /// best rotation is undefined (a shape orthogonal to the reference).
    pub fn canonical(&self, p: &[DVec2; NJ2]) -> [DVec2; NJ2] {
        let m = interaction::align(&self.reference, p);
        let l = m.length();
        let r = if l > 1e-9 { m / l } else { DVec2::X };
        p.map(|x| r.rotate(x))
    }

    /// The descriptor of normalised points (see [`interaction::normalize`]).
    pub fn encode(&self, p: &[DVec2; NJ2]) -> [f32; DIM] {
        let c = self.canonical(p);
        let mut out = [0f32; DIM];
        for (o, axis) in out.iter_mut().zip(&self.basis) {
            let mut s = 0.0;
            for (k, q) in c.iter().enumerate() {
                s += axis[2 * k] * (q.x - self.mean[2 * k])
                    + axis[2 * k + 1] * (q.y - self.mean[2 * k + 1]);
            }
            *o = s as f32;
        }
        out
    }

    /// Fits the reference and the axes to normalised projections (at least one).
    ///
    /// The axes are those of largest variance under a metric fitted to d_I: a pair of joints
    /// (i, j) weighs c_ij, the mean over the training projections of its normalised weight
    /// `w_e / sum w` in d_I's first term where it is a Delaunay edge (0 where it is not), so that
    /// `sum c_ij |u_ij(p) - u_ij(q)|^2` (a graph Laplacian's quadratic form) stands in for d_I.
    /// The descriptor is that form's square root applied to the canonical points, then projected
    /// on its `DIM` principal axes (one 16 x 68 matrix).
    pub fn fit(train: &[[DVec2; NJ2]]) -> Option<Self> {
        let first = train.first()?;
        let mut sum = [DVec2::ZERO; NJ2];
        for p in train {
            for (s, x) in sum.iter_mut().zip(p) {
                *s += *x;
            }
        }
        let reference = interaction::normalize(&sum).unwrap_or(*first);
        let mut enc = Encoder {
            reference,
            mean: [0.0; FULL],
            basis: [[0.0; FULL]; DIM],
        };
        let sqrt_l = edge_metric_sqrt(train);
        let canon: Vec<[DVec2; NJ2]> = train.iter().map(|p| enc.canonical(p)).collect();
        for c in &canon {
            for (k, x) in c.iter().enumerate() {
                enc.mean[2 * k] += x.x / canon.len() as f64;
                enc.mean[2 * k + 1] += x.y / canon.len() as f64;
            }
        }
        // Covariance of y = S (x - mean), S = sqrt(L) on each coordinate.
        let mut cov = nalgebra::DMatrix::<f64>::zeros(FULL, FULL);
        let mut y = [0.0; FULL];
        for c in &canon {
            for (r, yr) in y.iter_mut().enumerate() {
                let (k, xy) = (r / 2, r % 2);
                *yr = (0..NJ2)
                    .map(|j| sqrt_l[(k, j)] * ([c[j].x, c[j].y][xy] - enc.mean[2 * j + xy]))
                    .sum();
            }
            for r in 0..FULL {
                for col in r..FULL {
                    cov[(r, col)] += y[r] * y[col];
                }
            }
        }
        for r in 0..FULL {
            for col in 0..r {
                cov[(r, col)] = cov[(col, r)];
            }
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..FULL).collect();
        order.sort_by(|a, b| {
            eig.eigenvalues[*b]
                .total_cmp(&eig.eigenvalues[*a])
                .then(a.cmp(b))
        });
        // basis = P S: axis d's weight on x coordinate (j, xy) is sum_k P[d][(k, xy)] S[k][j].
        for (axis, &e) in enc.basis.iter_mut().zip(&order) {
            for (r, a) in axis.iter_mut().enumerate() {
                let (j, xy) = (r / 2, r % 2);
                *a = (0..NJ2)
                    .map(|k| eig.eigenvectors[(2 * k + xy, e)] * sqrt_l[(k, j)])
                    .sum();
            }
        }
        Some(enc)
    }
}

/// The square root of the Laplacian of d_I's mean normalised edge weights over `train` (see
/// [`Encoder::fit`]), 34 x 34.
fn edge_metric_sqrt(train: &[[DVec2; NJ2]]) -> nalgebra::DMatrix<f64> {
    let mut lap = nalgebra::DMatrix::<f64>::zeros(NJ2, NJ2);
    let step = (train.len() / 5_000).max(1);
    let used = train.iter().step_by(step);
    let n = train.len().div_ceil(step) as f64;
    for p in used {
        let ic = Ic::new(*p);
        let w = interaction::Weights::of(&ic);
        for ([a, b], we) in ic.edges.as_slice().iter().zip(&w.w) {
            let (a, b) = (*a as usize, *b as usize);
            let c = we / w.den / n;
            lap[(a, a)] += c;
            lap[(b, b)] += c;
            lap[(a, b)] -= c;
            lap[(b, a)] -= c;
        }
    }
    let eig = nalgebra::SymmetricEigen::new(lap);
    let mut root = nalgebra::DMatrix::<f64>::zeros(NJ2, NJ2);
    for (k, l) in eig.eigenvalues.iter().enumerate() {
        let v = eig.eigenvectors.column(k);
        root += v * v.transpose() * l.max(0.0).sqrt();
    }
    root
}

/// Why an index could not be built or read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RetrievalError {
    #[error("no sample has a defined local frame and a non-degenerate projection")]
    Empty,
    #[error("the view set is empty")]
    NoViews,
    #[error("{samples} samples x {views} views is more than 2^32 entries")]
    TooLarge { samples: usize, views: usize },
    #[error("inconsistent index: {0}")]
    Inconsistent(String),
}

/// How to build an index.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuildSettings {
    pub views: ViewSetSpec,
    /// Coarse lists; `None` chooses sqrt(entries / 100), between 1 and 1024.
    pub lists: Option<usize>,
    /// Seed of the quantiser's initial centres.
    pub seed: u64,
}

impl Default for BuildSettings {
    fn default() -> Self {
        BuildSettings {
            views: ViewSetSpec::default(),
            lists: None,
            seed: 1,
        }
    }
}

/// An index's content, every field as stored (see [`Index::from_parts`] for the checks).
#[derive(Clone, Debug, PartialEq)]
pub struct IndexParts {
    /// Samples the index was built over (entries name samples below this).
    pub n_samples: usize,
    pub views: ViewSetSpec,
    pub encoder: Encoder,
    /// Centres of the coarse lists, `DIM` floats each.
    pub centroids: Vec<[f32; DIM]>,
    /// List `l` is entries `offsets[l]..offsets[l + 1]`.
    pub offsets: Vec<u32>,
    /// Entry ids, `sample * views + view`, in list order.
    pub ids: Vec<u32>,
    /// Descriptors, in list order.
    pub codes: Vec<[f32; DIM]>,
}

/// A retrieval index over (sample, view) projections.
#[derive(Clone, Debug, PartialEq)]
pub struct Index {
    parts: IndexParts,
    views: Vec<View>,
}

/// How to search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SearchSettings {
    /// Coarse lists scanned, nearest centre first.
    pub probe: usize,
    /// Candidates taken by descriptor distance, then bounded and re-ranked by exact d_I.
    pub shortlist: usize,
    /// Hits wanted: the best `exact` of the shortlist by exact d_I.
    pub exact: usize,
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings {
            probe: 8,
            shortlist: 1024,
            exact: 1,
        }
    }
}

/// One retrieved explanation: a sample, a view of the index's set, and its exact d_I.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub sample: usize,
    pub view: usize,
    pub d_i: f64,
}

/// Buffers of a search, kept between queries.
#[derive(Default, Debug)]
pub struct Scratch {
    lists: Vec<(f32, u32)>,
    bounds: Vec<(f64, u32)>,
    heap: std::collections::BinaryHeap<(u32, u32)>,
}

#[inline]
fn dist2(a: &[f32; DIM], b: &[f32; DIM]) -> f32 {
    let mut s = 0.0;
    for k in 0..DIM {
        let d = a[k] - b[k];
        s += d * d;
    }
    s
}

fn nearest(centroids: &[[f32; DIM]], x: &[f32; DIM]) -> usize {
    let mut best = (f32::INFINITY, 0);
    for (c, y) in centroids.iter().enumerate() {
        let d = dist2(x, y);
        if d < best.0 {
            best = (d, c);
        }
    }
    best.1
}

/// Lloyd's k-means from `k` distinct random training points (an emptied list keeps its centre).
fn kmeans(train: &[[f32; DIM]], k: usize, seed: u64) -> Vec<[f32; DIM]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut idx: Vec<usize> = (0..train.len()).collect();
    for i in 0..k.min(idx.len()) {
        let j = rng.random_range(i..idx.len());
        idx.swap(i, j);
    }
    let mut cent: Vec<[f32; DIM]> = idx[..k.min(train.len())]
        .iter()
        .map(|&i| train[i])
        .collect();
    let mut assign = vec![0usize; train.len()];
    for _ in 0..KMEANS_ITERS {
        assign
            .par_iter_mut()
            .zip(train)
            .for_each(|(a, x)| *a = nearest(&cent, x));
        let mut sum = vec![[0f64; DIM]; cent.len()];
        let mut n = vec![0usize; cent.len()];
        for (a, x) in assign.iter().zip(train) {
            n[*a] += 1;
            for d in 0..DIM {
                sum[*a][d] += x[d] as f64;
            }
        }
        for ((c, s), n) in cent.iter_mut().zip(&sum).zip(&n) {
            if *n > 0 {
                *c = s.map(|v| (v / *n as f64) as f32);
            }
        }
    }
    cent
}

impl Index {
    /// Builds the index of `samples` under the views of `settings` (samples without a local
    /// frame, repeats of the sample before, and degenerate projections get no entry).
    pub fn build(samples: &[Sample], settings: &BuildSettings) -> Result<Index, RetrievalError> {
        let views = settings.views.views();
        let nv = views.len();
        if nv == 0 {
            return Err(RetrievalError::NoViews);
        }
        let total = samples
            .len()
            .checked_mul(nv)
            .filter(|t| *t <= u32::MAX as usize);
        let total = total.ok_or(RetrievalError::TooLarge {
            samples: samples.len(),
            views: nv,
        })?;
        // Fit the encoder on evenly spread entries.
        let t = total.min(TRAIN);
        let train: Vec<[DVec2; NJ2]> = (0..t)
            .into_par_iter()
            .filter_map(|k| {
                let e = k * total / t;
                let pair = PosePair::from_stored(&samples[e / nv]);
                let f = LocalFrame::of(&pair).ok()?;
                projection(&pair, &Camera::new(&f, views[e % nv]))
            })
            .collect();
        let encoder = Encoder::fit(&train).ok_or(RetrievalError::Empty)?;
        drop(train);
        // Encode every entry.
        let entries: Vec<(u32, [f32; DIM])> = samples
            .par_iter()
            .enumerate()
            .fold(
                || (Vec::new(), Vec::with_capacity(nv)),
                |(mut out, mut cams): (Vec<(u32, [f32; DIM])>, Vec<Camera>), (s, sample)| {
                    let pair = PosePair::from_stored(sample);
                    if !repeats(samples, s) && cameras(&pair, &views, &mut cams).is_some() {
                        for (v, cam) in cams.iter().enumerate() {
                            if let Some(p) = projection(&pair, cam) {
                                out.push(((s * nv + v) as u32, encoder.encode(&p)));
                            }
                        }
                    }
                    (out, cams)
                },
            )
            .map(|(out, _)| out)
            .reduce(Vec::new, |mut a, mut b| {
                a.append(&mut b);
                a
            });
        if entries.is_empty() {
            return Err(RetrievalError::Empty);
        }
        let n = entries.len();
        let k = settings
            .lists
            .unwrap_or(((n as f64 / 100.0).sqrt().round() as usize).clamp(1, 1024))
            .clamp(1, n);
        let t = n.min(64 * k).max(k);
        let train: Vec<[f32; DIM]> = (0..t).map(|i| entries[i * n / t].1).collect();
        let centroids = kmeans(&train, k, settings.seed);
        let assign: Vec<u32> = entries
            .par_iter()
            .map(|(_, c)| nearest(&centroids, c) as u32)
            .collect();
        let mut offsets = vec![0u32; centroids.len() + 1];
        for a in &assign {
            offsets[*a as usize + 1] += 1;
        }
        for l in 0..centroids.len() {
            offsets[l + 1] += offsets[l];
        }
        let mut fill: Vec<u32> = offsets[..centroids.len()].to_vec();
        let mut ids = vec![0u32; n];
        let mut codes = vec![[0f32; DIM]; n];
        for ((id, code), a) in entries.into_iter().zip(&assign) {
            let slot = &mut fill[*a as usize];
            ids[*slot as usize] = id;
            codes[*slot as usize] = code;
            *slot += 1;
        }
        Index::from_parts(IndexParts {
            n_samples: samples.len(),
            views: settings.views,
            encoder,
            centroids,
            offsets,
            ids,
            codes,
        })
    }

    /// An index from stored parts, checked for consistency (list bounds, entry ids, lengths).
    pub fn from_parts(parts: IndexParts) -> Result<Index, RetrievalError> {
        let bad = |s: String| Err(RetrievalError::Inconsistent(s));
        let views = parts.views.views();
        if views.is_empty() {
            return Err(RetrievalError::NoViews);
        }
        let n = parts.ids.len();
        if parts.codes.len() != n {
            return bad(format!("{} ids but {} descriptors", n, parts.codes.len()));
        }
        if parts.offsets.len() != parts.centroids.len() + 1
            || parts.offsets.first() != Some(&0)
            || parts.offsets.last().map(|x| *x as usize) != Some(n)
            || parts.offsets.windows(2).any(|w| w[0] > w[1])
        {
            return bad("list offsets do not partition the entries".into());
        }
        let limit = parts.n_samples as u64 * views.len() as u64;
        if let Some(id) = parts.ids.iter().find(|id| **id as u64 >= limit) {
            return bad(format!(
                "entry {id} beyond {} samples x {} views",
                parts.n_samples,
                views.len()
            ));
        }
        let finite = |x: &[f32; DIM]| x.iter().all(|v| v.is_finite());
        if !parts.codes.iter().all(finite) || !parts.centroids.iter().all(finite) {
            return bad("a descriptor or centre is not finite".into());
        }
        Ok(Index { parts, views })
    }

    /// The stored parts (for writing).
    pub fn parts(&self) -> &IndexParts {
        &self.parts
    }

    /// The index's views; a hit's `view` indexes this.
    pub fn views(&self) -> &[View] {
        &self.views
    }

    /// Entries (sample, view projections).
    pub fn len(&self) -> usize {
        self.parts.ids.len()
    }

    /// Whether the index has no entry.
    pub fn is_empty(&self) -> bool {
        self.parts.ids.is_empty()
    }

    /// Bytes the index holds in memory (descriptors, ids, centres, offsets).
    pub fn memory_bytes(&self) -> usize {
        self.parts.codes.len() * 4 * DIM
            + self.parts.ids.len() * 4
            + self.parts.centroids.len() * 4 * DIM
            + self.parts.offsets.len() * 4
    }

    /// The shortlist's entry ids, nearest descriptor first (no d_I yet).
    fn shortlist(&self, query: &Ic, s: &SearchSettings, scratch: &mut Scratch) {
        let code = self.parts.encoder.encode(&query.pts);
        let p = &self.parts;
        scratch.lists.clear();
        scratch.lists.extend(
            p.centroids
                .iter()
                .enumerate()
                .map(|(l, c)| (dist2(&code, c), l as u32)),
        );
        let probe = s.probe.clamp(1, scratch.lists.len());
        scratch
            .lists
            .select_nth_unstable_by(probe - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        scratch.heap.clear();
        let cap = s.shortlist.max(1);
        for &(_, l) in &scratch.lists[..probe] {
            let (a, b) = (
                p.offsets[l as usize] as usize,
                p.offsets[l as usize + 1] as usize,
            );
            for (id, c) in p.ids[a..b].iter().zip(&p.codes[a..b]) {
                // Non-negative floats order as their bits.
                let key = (dist2(&code, c).to_bits(), *id);
                if scratch.heap.len() < cap {
                    scratch.heap.push(key);
                } else if key < *scratch.heap.peek().expect("full") {
                    scratch.heap.pop();
                    scratch.heap.push(key);
                }
            }
        }
    }

    /// The `s.exact` best of the shortlist by exact d_I, best first, into `out` (cleared
    /// first): the same hits as scoring every candidate exactly, but candidates are scored in
    /// the order of d_I's first-term lower bound ([`interaction::d_i_lower`], no triangulation) and
    /// scoring stops once that bound passes the `exact`-th best. `query` is a normalised
    /// annotation; `samples` are the ones the index was built over.
    pub fn search(
        &self,
        samples: &[Sample],
        query: &Ic,
        s: &SearchSettings,
        scratch: &mut Scratch,
        out: &mut Vec<Hit>,
    ) {
        self.shortlist(query, s, scratch);
        out.clear();
        let nv = self.views.len();
        scratch.bounds.clear();
        for &(_, id) in scratch.heap.iter() {
            let (sample, view) = (id as usize / nv, id as usize % nv);
            if let Some(p) = samples
                .get(sample)
                .and_then(|x| normalised(x, self.views[view]))
            {
                scratch.bounds.push((interaction::d_i_lower(query, &p), id));
            }
        }
        scratch
            .bounds
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let need = s.exact.max(1);
        for &(lb, id) in &scratch.bounds {
            if out.len() >= need && lb > out[need - 1].d_i * (1.0 + 1e-12) {
                break;
            }
            let (sample, view) = (id as usize / nv, id as usize % nv);
            let Some(q) = project(&samples[sample], self.views[view]) else {
                continue;
            };
            let h = Hit {
                sample,
                view,
                d_i: interaction::d_i(query, &q),
            };
            let at = out.partition_point(|x| hit_order(x, &h).is_lt());
            out.insert(at, h);
        }
        out.truncate(need);
    }
}

/// Hits by d_I, then sample and view (a total order, for determinism).
fn hit_order(a: &Hit, b: &Hit) -> std::cmp::Ordering {
    a.d_i
        .total_cmp(&b.d_i)
        .then((a.sample, a.view).cmp(&(b.sample, b.view)))
}

/// The normalised projection of a stored sample under a view, without triangulation.
fn normalised(sample: &Sample, view: View) -> Option<[DVec2; NJ2]> {
    let pair = PosePair::from_stored(sample);
    let f = LocalFrame::of(&pair).ok()?;
    projection(&pair, &Camera::new(&f, view))
}

/// The view near `view` that lowers d_I of `sample`'s projection to `query` most: a compass
/// search on (psi, phi) from steps of 0.1 rad down to 0.003 rad (at most 6 x 8 trials a step).
/// Returns the view and its d_I (the start's if nothing is better).
pub fn refine_view(sample: &Sample, view: View, query: &Ic) -> (View, f64) {
    let score = |v: View| project(sample, v).map_or(f64::INFINITY, |q| interaction::d_i(query, &q));
    let mut best = (view, score(view));
    let mut step = 0.1;
    while step > 0.003 {
        let mut moved = false;
        for _ in 0..8 {
            let c = best.0;
            let trials = [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)];
            let found = trials
                .iter()
                .map(|(dp, dq)| View::new(c.psi + dp, (c.phi + dq).clamp(1e-3, PI - 1e-3)))
                .map(|v| (v, score(v)))
                .filter(|(_, d)| *d < best.1)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match found {
                Some(b) => {
                    best = b;
                    moved = true;
                }
                None => break,
            }
        }
        if !moved {
            step *= 0.5;
        }
    }
    let psi = (best.0.psi + PI).rem_euclid(2.0 * PI) - PI;
    (View::new(psi, best.0.phi), best.1)
}

/// The exact nearest (sample, view) in d_I over every sample and view: the first term of d_I
/// (no triangulation) bounds every entry from below, and entries are scored exactly in the
/// order of that bound until it passes the best d_I found.
pub fn brute_force(samples: &[Sample], views: &[View], query: &Ic) -> Option<Hit> {
    let nv = views.len();
    let mut lower: Vec<(f64, u32)> = samples
        .par_iter()
        .enumerate()
        .fold(
            || (Vec::new(), Vec::with_capacity(nv)),
            |(mut out, mut cams): (Vec<(f64, u32)>, Vec<Camera>), (s, sample)| {
                let pair = PosePair::from_stored(sample);
                if !repeats(samples, s) && cameras(&pair, views, &mut cams).is_some() {
                    for (v, cam) in cams.iter().enumerate() {
                        if let Some(p) = projection(&pair, cam) {
                            out.push((interaction::d_i_lower(query, &p), (s * nv + v) as u32));
                        }
                    }
                }
                (out, cams)
            },
        )
        .map(|(out, _)| out)
        .reduce(Vec::new, |mut a, mut b| {
            a.append(&mut b);
            a
        });
    lower.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut best: Option<Hit> = None;
    for (lb, id) in lower {
        if best.is_some_and(|b| lb > b.d_i * (1.0 + 1e-12)) {
            break;
        }
        let (sample, view) = (id as usize / nv, id as usize % nv);
        let Some(q) = project(&samples[sample], views[view]) else {
            continue;
        };
        let d = interaction::d_i(query, &q);
        let better = best.is_none_or(|b| (d, sample, view) < (b.d_i, b.sample, b.view));
        if better {
            best = Some(Hit {
                sample,
                view,
                d_i: d,
            });
        }
    }
    best
}

/// A sample placed in the annotation's camera: x right, y up, z towards the camera (metres, the
/// sample's own scale), turned in the image plane as d_I's alignment turns its projection onto
/// `query`, its 34-joint centroid at the origin. `None` where its local frame is undefined.
pub fn place(sample: &Sample, view: View, query: &Ic) -> Option<PosePair> {
    let pair = PosePair::from_stored(sample);
    let f = LocalFrame::of(&pair).ok()?;
    let cam = Camera::new(&f, view);
    let q = projection(&pair, &cam).unwrap_or([DVec2::ZERO; NJ2]);
    let m = interaction::align(&query.pts, &q);
    let r = if m.length() > 1e-12 {
        m / m.length()
    } else {
        DVec2::X
    };
    let c = pair.0.iter().copied().sum::<DVec3>() / NJ2 as f64;
    Some(PosePair(pair.0.map(|p| {
        let d = p - c;
        let xy = r.rotate(DVec2::new(d.dot(cam.right), d.dot(cam.up)));
        DVec3::new(xy.x, xy.y, d.dot(cam.d))
    })))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo;
    use proptest::prelude::*;

    /// Frames of the demo animation as samples.
    fn demo_samples(n: usize) -> Vec<Sample> {
        let frames = demo::animation(8.0);
        (0..n)
            .map(|k| frames[k * frames.len() / n].to_stored())
            .collect()
    }

    fn query_of(s: &Sample, v: View) -> Ic {
        project(s, v).expect("demo pairs project")
    }

    #[test]
    fn view_set_is_in_its_zone_and_spread() {
        let spec = ViewSetSpec::default();
        let v = spec.views();
        assert_eq!(v.len(), 64);
        assert!(
            v.iter()
                .all(|x| x.phi >= spec.phi_min - 1e-12 && x.phi <= spec.phi_max + 1e-12)
        );
        let min_sep = (0..v.len())
            .flat_map(|a| (0..a).map(move |b| (a, b)))
            .map(|(a, b)| v[a].angle_to(&v[b]))
            .fold(f64::INFINITY, f64::min);
        assert!(min_sep > 0.15, "views too close: {min_sep}");
    }

    #[test]
    fn full_shortlist_matches_brute_force() {
        let samples = demo_samples(60);
        let settings = BuildSettings {
            views: ViewSetSpec {
                count: 8,
                ..ViewSetSpec::default()
            },
            lists: Some(4),
            seed: 3,
        };
        let index = Index::build(&samples, &settings).unwrap();
        assert_eq!(index.len(), 60 * 8);
        let all = SearchSettings {
            probe: 4,
            shortlist: index.len(),
            exact: index.len(),
        };
        let three = SearchSettings { exact: 3, ..all };
        let mut top3 = Vec::new();
        let (mut scratch, mut hits) = (Scratch::default(), Vec::new());
        let test = demo_samples(7);
        for (k, s) in test.iter().enumerate() {
            let q = query_of(s, View::new(0.3 * k as f64 - 1.0, 1.3));
            index.search(&samples, &q, &all, &mut scratch, &mut hits);
            let bf = brute_force(&samples, index.views(), &q).unwrap();
            assert_eq!(hits.len(), index.len());
            assert_eq!((hits[0].sample, hits[0].view), (bf.sample, bf.view));
            assert_eq!(hits[0].d_i.to_bits(), bf.d_i.to_bits());
            assert!(hits.windows(2).all(|w| w[0].d_i <= w[1].d_i));
            index.search(&samples, &q, &three, &mut scratch, &mut top3);
            assert_eq!(
                top3[..],
                hits[..3],
                "pruned re-ranking keeps the best three"
            );
            let (v, d) = refine_view(&samples[hits[0].sample], index.views()[hits[0].view], &q);
            assert!(d <= hits[0].d_i && v.phi > 0.0 && v.phi < PI);
        }
    }

    #[test]
    fn exact_entry_is_found_with_zero_d_i() {
        let samples = demo_samples(200);
        let index = Index::build(&samples, &BuildSettings::default()).unwrap();
        let (mut scratch, mut hits) = (Scratch::default(), Vec::new());
        for (s, v) in [(5, 3), (77, 40), (150, 63)] {
            let q = query_of(&samples[s], index.views()[v]);
            index.search(
                &samples,
                &q,
                &SearchSettings::default(),
                &mut scratch,
                &mut hits,
            );
            assert!(hits[0].d_i < 1e-9, "{:?}", hits[0]);
            let placed = place(&samples[hits[0].sample], index.views()[hits[0].view], &q).unwrap();
            assert!(placed.is_finite());
        }
    }

    #[test]
    fn from_parts_refuses_inconsistent() {
        let samples = demo_samples(20);
        let index = Index::build(&samples, &BuildSettings::default()).unwrap();
        let mut p = index.parts().clone();
        p.n_samples = 10;
        assert!(matches!(
            Index::from_parts(p),
            Err(RetrievalError::Inconsistent(_))
        ));
        let mut p = index.parts().clone();
        p.offsets.pop();
        assert!(Index::from_parts(p).is_err());
        let mut p = index.parts().clone();
        p.codes[0][0] = f32::NAN;
        assert!(Index::from_parts(p).is_err());
        assert_eq!(Index::from_parts(index.parts().clone()).unwrap(), index);
    }

    #[test]
    fn degenerate_samples_get_no_entry() {
        let mut samples = demo_samples(10);
        samples[3] = [[0.0; 3]; NJ2];
        let index = Index::build(&samples, &BuildSettings::default()).unwrap();
        assert_eq!(index.len(), 9 * 64);
        samples[5] = samples[4];
        let index = Index::build(&samples, &BuildSettings::default()).unwrap();
        assert_eq!(index.len(), 8 * 64, "a repeated sample gets no entry");
        assert_eq!(
            Index::build(&[[[0.0; 3]; NJ2]], &BuildSettings::default()),
            Err(RetrievalError::Empty)
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// The descriptor ignores translation, scale and rotation in the image plane, as d_I does.
        #[test]
        fn descriptor_is_similarity_invariant(angle in -PI..PI, scale in 0.01f64..100.0,
                tx in -1e3f64..1e3, ty in -1e3f64..1e3, k in 0usize..40, v in 0usize..64) {
            let samples = demo_samples(40);
            let enc = {
                let views = ViewSetSpec::default().views();
                let train: Vec<_> = samples.iter().flat_map(|s| views.iter().map(|v| project(s, *v).unwrap().pts)).collect();
                Encoder::fit(&train).unwrap()
            };
            let p = project(&samples[k], ViewSetSpec::default().views()[v]).unwrap().pts;
            let r = DVec2::from_angle(angle);
            let moved = p.map(|x| r.rotate(x) * scale + DVec2::new(tx, ty));
            let a = enc.encode(&p);
            let b = enc.encode(&interaction::normalize(&moved).unwrap());
            for (x, y) in a.iter().zip(&b) {
                prop_assert!((x - y).abs() < 1e-4, "{a:?} vs {b:?}");
            }
        }
    }
}
