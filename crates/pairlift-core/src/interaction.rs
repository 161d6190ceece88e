//! Interaction coordinates and d_I (eq. 8, SPEC 5): normalisation, similarity alignment
//! (Umeyama), Delaunay edges and the dissimilarity.

use crate::skeleton::NJ2;
use glam::DVec2;

mod group;
pub use group::{GroupShape, d_i_group_lower, group_pruned};

/// The weight floor beta of eq. 8, in normalised units.
pub const BETA: f64 = 0.05;
/// The most edges a 34-point planar graph built here can have (3n - 6).
pub const MAX_EDGES: usize = 3 * NJ2 - 6;

/// Centres a 2D pose-pair on its centroid and scales it to unit RMS distance.
///
/// `None` when the points are not finite or all coincide (RMS below 1e-12 of their extent).
pub fn normalize(pts: &[DVec2; NJ2]) -> Option<[DVec2; NJ2]> {
    normalize_among(pts, &ALL_SEEN).map(|(n, _)| n)
}

/// An undirected edge set over the 34 points, stored inline (no allocation).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Edges {
    len: usize,
    ij: [[u8; 2]; MAX_EDGES],
}

impl Edges {
    /// An empty set.
    pub const fn new() -> Self {
        Edges {
            len: 0,
            ij: [[0; 2]; MAX_EDGES],
        }
    }

    /// The edges, each `(i, j)` with `i < j`.
    pub fn as_slice(&self) -> &[[u8; 2]] {
        &self.ij[..self.len]
    }

    /// The number of edges.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// [`Edges`] being built, with an adjacency bit set so that a duplicate costs O(1) (the plain
/// `contains` scan was half the cost of [`Ic::new`]); insertion order is kept.
struct EdgeBuilder {
    edges: Edges,
    adj: [u64; NJ2],
}

impl EdgeBuilder {
    fn new() -> Self {
        EdgeBuilder {
            edges: Edges::new(),
            adj: [0; NJ2],
        }
    }

    #[inline]
    fn insert(&mut self, a: usize, b: usize) {
        if a == b || a >= NJ2 || b >= NJ2 {
            return;
        }
        let (lo, hi) = (a.min(b), a.max(b));
        if self.adj[lo] & (1 << hi) == 0 && self.edges.len < MAX_EDGES {
            self.adj[lo] |= 1 << hi;
            self.edges.ij[self.edges.len] = [lo as u8, hi as u8];
            self.edges.len += 1;
        }
    }
}

impl Default for Edges {
    fn default() -> Self {
        Self::new()
    }
}

/// The undirected edges of the 2D Delaunay triangulation of the points (delaunator).
///
/// Fallbacks (never a panic, always a connected graph): all collinear, the path through the
/// points in their order along the line; a point the triangulation skipped (it coincides with
/// another), an edge to the nearest point that is in the graph; all coincident, the path in
/// index order.
pub fn delaunay_edges(pts: &[DVec2; NJ2]) -> Edges {
    let all: [usize; NJ2] = std::array::from_fn(|i| i);
    edges_among(pts, &all)
}

/// [`delaunay_edges`] of the points `idx` alone (indices into `pts`, increasing): the graph
/// over what is seen when joints are hidden (docs/SPEC.md 5a). With every index it is
/// [`delaunay_edges`] itself.
pub fn delaunay_edges_seen(pts: &[DVec2; NJ2], seen: &Seen) -> Edges {
    let mut idx = [0usize; NJ2];
    let mut n = 0;
    for (i, s) in seen.iter().enumerate() {
        if *s {
            idx[n] = i;
            n += 1;
        }
    }
    edges_among(pts, &idx[..n])
}

fn edges_among(pts: &[DVec2; NJ2], idx: &[usize]) -> Edges {
    let points: [delaunator::Point; NJ2] = std::array::from_fn(|k| {
        let p = idx.get(k).map_or(DVec2::ZERO, |&i| pts[i]);
        delaunator::Point { x: p.x, y: p.y }
    });
    let t = delaunator::triangulate(&points[..idx.len()]);
    let mut e = EdgeBuilder::new();
    for tri in t.triangles.chunks_exact(3) {
        e.insert(idx[tri[0]], idx[tri[1]]);
        e.insert(idx[tri[1]], idx[tri[2]]);
        e.insert(idx[tri[2]], idx[tri[0]]);
    }
    if t.triangles.is_empty() {
        for w in t.hull.windows(2) {
            e.insert(idx[w[0]], idx[w[1]]);
        }
    }
    let mut covered = [false; NJ2];
    for [a, b] in e.edges.as_slice() {
        covered[*a as usize] = true;
        covered[*b as usize] = true;
    }
    if !covered.iter().any(|c| *c) {
        for w in idx.windows(2) {
            e.insert(w[0], w[1]);
        }
        return e.edges;
    }
    for &i in idx {
        if covered[i] {
            continue;
        }
        let nearest = idx
            .iter()
            .copied()
            .filter(|&k| covered[k])
            .min_by(|&a, &b| {
                let da = (pts[a] - pts[i]).length_squared();
                let db = (pts[b] - pts[i]).length_squared();
                da.total_cmp(&db)
            })
            .unwrap_or(idx[0]);
        e.insert(i, nearest);
    }
    e.edges
}

/// Which of a pose-pair's 34 points are seen (A's 17 joints, then B's); a hidden joint is
/// `false`.
pub type Seen = [bool; NJ2];

/// Every point seen.
pub const ALL_SEEN: Seen = [true; NJ2];

/// The hidden points of `seen` as `[person, joint]` (H36M joint order), the way output files
/// name them.
pub fn hidden_joints(seen: &Seen) -> Vec<[usize; 2]> {
    (0..NJ2)
        .filter(|k| !seen[*k])
        .map(|k| [k / crate::NJ, k % crate::NJ])
        .collect()
}

/// The least number of seen points d_I is defined over (a triangle).
pub const MIN_SEEN: usize = 3;

/// The factor d_I over what is seen is multiplied by where annotations with different hidden
/// sets compete for a projection (the likelihood's max, docs/SPEC.md 5a), `hidden` points
/// hidden: 1 + 0.011 k + 0.0017 k^2, fitted on salsa so that an annotation with k hidden is
/// the best as often as a complete one (docs/results/hidden.md); 1 where nothing is hidden.
pub fn hidden_scale(hidden: usize) -> f64 {
    let k = hidden as f64;
    1.0 + 0.011 * k + 0.0017 * k * k
}

/// [`normalize`] over the seen points alone (their centroid and RMS distance); hidden points
/// are set to 0, the centroid, so that they add nothing to the alignment. With every point
/// seen it is [`normalize`] itself. `None` where fewer than [`MIN_SEEN`] are seen, or the seen
/// points are not finite or all coincide; hidden points may hold anything (NaN included).
pub fn normalize_seen(pts: &[DVec2; NJ2], seen: &Seen) -> Option<[DVec2; NJ2]> {
    normalize_among(pts, seen).map(|(n, _)| n)
}

/// [`normalize_seen`] with the RMS distance it divided by (the normalised unit in the input's
/// units), for callers that map normalised motion back.
pub fn normalize_seen_scaled(pts: &[DVec2; NJ2], seen: &Seen) -> Option<([DVec2; NJ2], f64)> {
    normalize_among(pts, seen)
}

/// Both normalisations: with every point seen, the sums run over all 34 points in index order,
/// exactly as SPEC 5 reads.
fn normalize_among(pts: &[DVec2; NJ2], seen: &Seen) -> Option<([DVec2; NJ2], f64)> {
    let n = seen.iter().filter(|s| **s).count();
    if n < MIN_SEEN {
        return None;
    }
    let on = || pts.iter().zip(seen).filter(|(_, s)| **s).map(|(p, _)| *p);
    if !on().all(|p| p.is_finite()) {
        return None;
    }
    let c = on().sum::<DVec2>() / n as f64;
    let ms = on().map(|p| (p - c).length_squared()).sum::<f64>() / n as f64;
    let scale = on()
        .map(|p| p.abs().max_element())
        .fold(0.0, f64::max)
        .max(1.0);
    let rms = ms.sqrt();
    if rms.is_nan() || rms <= 1e-12 * scale {
        return None;
    }
    let out = std::array::from_fn(|i| {
        if seen[i] {
            (pts[i] - c) / rms
        } else {
            DVec2::ZERO
        }
    });
    Some((out, rms))
}

/// A normalised 2D pose-pair with its Delaunay edges and their lengths: what d_I reads.
#[derive(Clone, Debug, PartialEq)]
pub struct Ic {
    /// The 34 normalised points (centroid 0, RMS distance 1; SPEC 5).
    pub pts: [DVec2; NJ2],
    /// The undirected Delaunay edges T(x) of `pts`.
    pub edges: Edges,
    /// Edge lengths |u_e|, in edge order.
    pub lens: [f64; MAX_EDGES],
}

impl Ic {
    /// Builds the IC of normalised points (see [`normalize`]).
    pub fn new(pts: [DVec2; NJ2]) -> Self {
        let edges = delaunay_edges(&pts);
        let mut lens = [0.0; MAX_EDGES];
        for (l, [a, b]) in lens.iter_mut().zip(edges.as_slice()) {
            *l = (pts[*a as usize] - pts[*b as usize]).length();
        }
        Ic { pts, edges, lens }
    }

    /// Normalises raw points and builds their IC; `None` if degenerate (see [`normalize`]).
    pub fn from_raw(pts: &[DVec2; NJ2]) -> Option<Self> {
        normalize(pts).map(Ic::new)
    }

    /// The IC of the seen points alone (docs/SPEC.md 5a): normalised over them
    /// ([`normalize_seen`]), hidden points at 0, edges the Delaunay graph of the seen points.
    /// [`d_i`] between two ICs built with the same `seen` is d_I over what is seen; with every
    /// point seen this is [`Ic::from_raw`].
    pub fn from_raw_seen(pts: &[DVec2; NJ2], seen: &Seen) -> Option<Self> {
        if seen == &ALL_SEEN {
            return Ic::from_raw(pts);
        }
        let pts = normalize_seen(pts, seen)?;
        let edges = delaunay_edges_seen(&pts, seen);
        let mut lens = [0.0; MAX_EDGES];
        for (l, [a, b]) in lens.iter_mut().zip(edges.as_slice()) {
            *l = (pts[*a as usize] - pts[*b as usize]).length();
        }
        Some(Ic { pts, edges, lens })
    }
}

/// The least-squares similarity (scale s > 0, rotation, no reflection) taking centred `q` onto
/// centred `p` (Umeyama 1991, closed form in 2D): returns (s cos, s sin).
#[inline]
pub fn align(p: &[DVec2; NJ2], q: &[DVec2; NJ2]) -> DVec2 {
    let (mut a, mut b, mut qq) = (0.0, 0.0, 0.0);
    for (pi, qi) in p.iter().zip(q) {
        a += qi.dot(*pi);
        b += qi.perp_dot(*pi);
        qq += qi.length_squared();
    }
    if qq <= 0.0 {
        return DVec2::ZERO;
    }
    DVec2::new(a, b) / qq
}

/// The first term of d_I (the annotation's edges) with `qa` already aligned onto `p`.
#[inline]
fn first_term(p: &Ic, qa: &[DVec2; NJ2]) -> f64 {
    let mut num = 0.0;
    let mut den = 0.0;
    for ([a, b], l) in p.edges.as_slice().iter().zip(&p.lens) {
        let (a, b) = (*a as usize, *b as usize);
        let w = 1.0 / l.max(BETA);
        num += w * ((p.pts[a] - p.pts[b]) - (qa[a] - qa[b])).length();
        den += w;
    }
    num / den
}

/// A lower bound of `d_i(p, q)` that needs no triangulation of `q` (normalised points): its
/// first term, the same bits as [`d_i`]'s (the second term is non-negative).
pub fn d_i_lower(p: &Ic, q: &[DVec2; NJ2]) -> f64 {
    let m = align(&p.pts, q);
    first_term(p, &q.map(|x| m.rotate(x)))
}

/// d_I of eq. 8 between a normalised annotation `p` and a projection `q`, q aligned onto p first.
pub fn d_i(p: &Ic, q: &Ic) -> f64 {
    let m = align(&p.pts, &q.pts);
    let s = m.length();
    let qa = q.pts.map(|x| m.rotate(x));
    let diff = |a: u8, b: u8| {
        let (a, b) = (a as usize, b as usize);
        ((p.pts[a] - p.pts[b]) - (qa[a] - qa[b])).length()
    };
    let first = first_term(p, &qa);
    let (mut num, mut den) = (0.0, 0.0);
    for ([a, b], l) in q.edges.as_slice().iter().zip(&q.lens) {
        let w = 1.0 / (s * l).max(BETA);
        num += w * diff(*a, *b);
        den += w;
    }
    first + num / den
}

/// d_I over what is seen (docs/SPEC.md 5a) between raw annotation points `p` and a raw
/// projection `q`: both normalised over the seen points, the edges of each over its seen
/// points. `None` where either is degenerate there (see [`normalize_seen`]).
pub fn d_i_seen(p: &[DVec2; NJ2], q: &[DVec2; NJ2], seen: &Seen) -> Option<f64> {
    Some(d_i(
        &Ic::from_raw_seen(p, seen)?,
        &Ic::from_raw_seen(q, seen)?,
    ))
}

/// The annotation side of d_I prepared once: the first term's weights `1 / max(beta, |u_e|)` and
/// their sum, computed by the same operations in the same order as [`d_i`] (776 bytes an
/// annotation; recomputing them in the search cost 15 % more time: the division shares the
/// divider with the square root).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// The sum of the weights, the first term's denominator.
    pub den: f64,
    /// `1 / max(beta, |u_e|)` for each edge, in edge order (unused slots 0).
    pub w: [f64; MAX_EDGES],
}

impl Weights {
    /// The weights of an annotation's IC.
    pub fn of(p: &Ic) -> Self {
        let mut den = 0.0;
        let mut w = [0.0; MAX_EDGES];
        for (wi, l) in w.iter_mut().zip(&p.lens[..p.edges.len()]) {
            *wi = 1.0 / l.max(BETA);
            den += *wi;
        }
        Weights { den, w }
    }
}

/// A projection prepared for many d_I evaluations: its IC and its sum of squares (the
/// alignment's denominator, the same for every annotation).
#[derive(Clone, Debug, PartialEq)]
pub struct Query {
    /// The projection's IC.
    pub ic: Ic,
    /// The sum of squared lengths of `ic.pts`, the alignment's denominator.
    pub qq: f64,
}

impl Query {
    /// Prepares an IC for matching.
    pub fn new(ic: Ic) -> Self {
        let mut qq = 0.0;
        for qi in &ic.pts {
            qq += qi.length_squared();
        }
        Query { ic, qq }
    }
}

/// `x.max(BETA)` (the same value for every x, NaN included) in one comparison.
#[inline(always)]
fn max_beta(x: f64) -> f64 {
    if x > BETA { x } else { BETA }
}

/// Relative and absolute slack of the pruning test, far above the rounding it must cover.
const SLACK: f64 = 1e-12;

/// The partial numerator above which `gap + num / den` provably exceeds `bound` after rounding.
#[inline]
fn exit_threshold(gap: f64, bound: f64, den: f64) -> f64 {
    (gap + bound.abs() * SLACK + 1e-200) * den * (1.0 + SLACK)
}

/// d_I(p, q) exactly as [`d_i`] computes it (same operations, same order, so the same bits),
/// or `None` where its partial sums already prove it above `bound` (then it cannot be the best).
///
/// Soundness: both weighted sums add non-negative terms, and rounded addition and division are
/// monotone, so a partial numerator bounds the final one from below. The test
/// `num > exit_threshold(..)` carries a relative slack of 1e-12 (and an absolute 1e-200), far
/// above the few ulps that rounding of the threshold and of the last additions can move.
pub fn d_i_within(p: &Ic, pw: &Weights, q: &Query, bound: f64) -> Option<f64> {
    let (mut a, mut b) = (0.0, 0.0);
    for (pi, qi) in p.pts.iter().zip(&q.ic.pts) {
        a += qi.dot(*pi);
        b += qi.perp_dot(*pi);
    }
    let m = if q.qq <= 0.0 {
        DVec2::ZERO
    } else {
        DVec2::new(a, b) / q.qq
    };
    let s = m.length();
    // Points and rotated projection in arrays of 64, so that masked edge indices need no
    // bounds check; the arithmetic is d_i's.
    let (mut pp, mut qa) = ([DVec2::ZERO; 64], [DVec2::ZERO; 64]);
    pp[..NJ2].copy_from_slice(&p.pts);
    for (o, x) in qa.iter_mut().zip(&q.ic.pts) {
        *o = m.rotate(*x);
    }
    let diff = |a: u8, b: u8| {
        let (a, b) = (a as usize & 63, b as usize & 63);
        ((pp[a] - pp[b]) - (qa[a] - qa[b])).length()
    };
    let thr = exit_threshold(bound, bound, pw.den);
    let mut num = 0.0;
    // Four edges at a time: their square roots and divisions are independent (the compiler
    // pairs them into packed instructions); the sum still runs edge by edge, as d_i's does.
    let ne = p.edges.len();
    let edges = p.edges.as_slice();
    let mut e = 0;
    while e + 4 <= ne {
        let mut t = [0.0; 4];
        for (k, tk) in t.iter_mut().enumerate() {
            let [a, b] = edges[e + k];
            *tk = pw.w[e + k] * diff(a, b);
        }
        for tk in t {
            num += tk;
        }
        if num > thr {
            return None;
        }
        e += 4;
    }
    for ([a, b], w) in edges[e..].iter().zip(&pw.w[e..ne]) {
        num += w * diff(*a, *b);
    }
    if num > thr {
        return None;
    }
    let first = num / pw.den;
    if first > bound {
        return None;
    }
    second_term(first, s, &pp, &qa, q, bound)
}

/// The rest of [`d_i_within`] once its first term is known: the projection's edges weighted at
/// scale `s`, with the same pruning test; `pp` and `qa` are the points and the aligned
/// projection in arrays of 64.
#[inline]
fn second_term(
    first: f64,
    s: f64,
    pp: &[DVec2; 64],
    qa: &[DVec2; 64],
    q: &Query,
    bound: f64,
) -> Option<f64> {
    let diff = |a: u8, b: u8| {
        let (a, b) = (a as usize & 63, b as usize & 63);
        ((pp[a] - pp[b]) - (qa[a] - qa[b])).length()
    };
    let ne = q.ic.edges.len();
    let mut w2 = [0.0; MAX_EDGES];
    for (w, l) in w2[..ne].iter_mut().zip(&q.ic.lens[..ne]) {
        *w = 1.0 / max_beta(s * l);
    }
    let mut den = 0.0;
    for w in &w2[..ne] {
        den += w;
    }
    let thr = exit_threshold(bound - first, bound, den);
    let mut num = 0.0;
    for ([a, b], w) in q.ic.edges.as_slice().iter().zip(&w2) {
        num += w * diff(*a, *b);
        if num > thr {
            return None;
        }
    }
    Some(first + num / den)
}

/// Views a [`ViewBlock`] holds: the lanes of [`d_i_within_lanes`]. Four: at m = 4 (the
/// sampler's default) a step took 0.6 of the time it took with eight lanes, half of them
/// idle, and at m = 16 no more (docs/performance.md).
pub const LANES: usize = 4;

/// Up to [`LANES`] prepared projections, each point's x and y laid out across the views, for
/// [`d_i_within_lanes`] (lanes past `len` are padding).
#[derive(Clone, Debug)]
pub struct ViewBlock {
    len: usize,
    qx: [[f64; LANES]; NJ2],
    qy: [[f64; LANES]; NJ2],
    qq: [f64; LANES],
}

impl ViewBlock {
    /// The block of `queries` (at most [`LANES`] of them).
    pub fn new(queries: &[Query]) -> Self {
        assert!(queries.len() <= LANES, "at most {LANES} views a block");
        let mut b = ViewBlock {
            len: queries.len(),
            qx: [[0.0; LANES]; NJ2],
            qy: [[0.0; LANES]; NJ2],
            qq: [0.0; LANES],
        };
        for (l, q) in queries.iter().enumerate() {
            for k in 0..NJ2 {
                b.qx[k][l] = q.ic.pts[k].x;
                b.qy[k][l] = q.ic.pts[k].y;
            }
            b.qq[l] = q.qq;
        }
        b
    }

    /// The number of views in it.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

/// [`d_i_within`] of one annotation against every view of a block at once: `out[l]` is
/// `d_i_within(p, pw, &queries[l], bounds[l])` for each lane `l` set in `active` (others are
/// left alone). Each lane runs the same operations in the same order as [`d_i_within`], so
/// the results are the same bits; the lanes share the annotation's points, edges and weights,
/// so the views' arithmetic goes in vectors without gathers.
pub fn d_i_within_lanes(
    p: &Ic,
    pw: &Weights,
    block: &ViewBlock,
    queries: &[Query],
    bounds: &[f64; LANES],
    active: [bool; LANES],
    out: &mut [Option<f64>; LANES],
) {
    let (mut a, mut b) = ([0.0; LANES], [0.0; LANES]);
    for (k, pk) in p.pts.iter().enumerate() {
        let (qx, qy) = (&block.qx[k], &block.qy[k]);
        for l in 0..LANES {
            a[l] += (qx[l] * pk.x) + (qy[l] * pk.y);
            b[l] += (qx[l] * pk.y) - (qy[l] * pk.x);
        }
    }
    let (mut mx, mut my) = ([0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        // As d_i_within: zero only where qq <= 0 (a NaN divides).
        if block.qq[l] > 0.0 || block.qq[l].is_nan() {
            mx[l] = a[l] / block.qq[l];
            my[l] = b[l] / block.qq[l];
        }
    }
    let (mut qax, mut qay) = ([[0.0; LANES]; 64], [[0.0; LANES]; 64]);
    for k in 0..NJ2 {
        let (qx, qy) = (&block.qx[k], &block.qy[k]);
        for l in 0..LANES {
            qax[k][l] = mx[l] * qx[l] - my[l] * qy[l];
            qay[k][l] = my[l] * qx[l] + mx[l] * qy[l];
        }
    }
    let mut pp = [DVec2::ZERO; 64];
    pp[..NJ2].copy_from_slice(&p.pts);
    let mut thr = [-1.0; LANES];
    let mut live = [false; LANES];
    for l in 0..block.len.min(LANES) {
        if active[l] {
            thr[l] = exit_threshold(bounds[l], bounds[l], pw.den);
            live[l] = true;
        }
    }
    let mut num = [0.0; LANES];
    let term = |e: [u8; 2], w: f64, t: &mut [f64; LANES]| {
        let (i, j) = (e[0] as usize & 63, e[1] as usize & 63);
        let u = pp[i] - pp[j];
        let (xi, xj, yi, yj) = (&qax[i], &qax[j], &qay[i], &qay[j]);
        for l in 0..LANES {
            let dx = u.x - (xi[l] - xj[l]);
            let dy = u.y - (yi[l] - yj[l]);
            t[l] = w * ((dx * dx) + (dy * dy)).sqrt();
        }
    };
    let ne = p.edges.len();
    let edges = p.edges.as_slice();
    let mut e = 0;
    let exit = |num: &[f64; LANES], live: &mut [bool; LANES], out: &mut [Option<f64>; LANES]| {
        for l in 0..LANES {
            if live[l] && num[l] > thr[l] {
                live[l] = false;
                out[l] = None;
            }
        }
        live.iter().any(|x| *x)
    };
    while e + 4 <= ne {
        let mut t = [[0.0; LANES]; 4];
        for (k, tk) in t.iter_mut().enumerate() {
            term(edges[e + k], pw.w[e + k], tk);
        }
        for tk in &t {
            for l in 0..LANES {
                num[l] += tk[l];
            }
        }
        if !exit(&num, &mut live, out) {
            return;
        }
        e += 4;
    }
    for (edge, w) in edges[e..].iter().zip(&pw.w[e..ne]) {
        let mut t = [0.0; LANES];
        term(*edge, *w, &mut t);
        for l in 0..LANES {
            num[l] += t[l];
        }
    }
    if !exit(&num, &mut live, out) {
        return;
    }
    for l in 0..LANES {
        if !live[l] {
            continue;
        }
        let first = num[l] / pw.den;
        if first > bounds[l] {
            out[l] = None;
            continue;
        }
        let m = DVec2::new(mx[l], my[l]);
        let mut qa = [DVec2::ZERO; 64];
        for k in 0..NJ2 {
            qa[k] = DVec2::new(qax[k][l], qay[k][l]);
        }
        out[l] = second_term(first, m.length(), &pp, &qa, &queries[l], bounds[l]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::facing_pair;
    use crate::view::{Camera, View};
    use proptest::prelude::*;

    fn projected(view: View) -> [DVec2; NJ2] {
        let pair = facing_pair();
        let f = crate::frame::LocalFrame::of(&pair).unwrap();
        let mut out = [DVec2::ZERO; NJ2];
        Camera::new(&f, view).project_pair(&pair.0, &mut out);
        out
    }

    #[test]
    fn identical_pairs_are_zero_apart() {
        let p = Ic::from_raw(&projected(View::new(1.0, 1.4))).unwrap();
        assert!(d_i(&p, &p).abs() < 1e-12);
    }

    #[test]
    fn degenerate_points_give_finite_d_i() {
        let p = Ic::from_raw(&projected(View::new(1.0, 1.4))).unwrap();
        let coincide = Ic::new([DVec2::ZERO; NJ2]);
        let line = Ic::new(std::array::from_fn(|k| {
            DVec2::new(k as f64 * 0.1 - 1.7, 0.0)
        }));
        let mut dup = projected(View::new(0.2, 1.0));
        dup[5] = dup[4];
        dup[20] = dup[4];
        let dup = Ic::from_raw(&dup).unwrap();
        for q in [&coincide, &line, &dup] {
            assert!(d_i(&p, q).is_finite() && d_i(q, &p).is_finite());
        }
        assert_eq!(line.edges.len(), NJ2 - 1, "collinear: a path");
        assert_eq!(coincide.edges.len(), NJ2 - 1, "coincident: a path");
        assert!(normalize(&[DVec2::ONE; NJ2]).is_none());
        let mut nan = projected(View::new(0.2, 1.0));
        nan[3].x = f64::NAN;
        assert!(normalize(&nan).is_none());
    }

    #[test]
    fn delaunay_edges_are_delaunay() {
        // Every triangle's circumcircle is empty of the other points: the definition as oracle.
        let pts = normalize(&projected(View::new(0.7, 1.3))).unwrap();
        let ps: Vec<_> = pts
            .iter()
            .map(|p| delaunator::Point { x: p.x, y: p.y })
            .collect();
        let t = delaunator::triangulate(&ps);
        for tri in t.triangles.chunks_exact(3) {
            let [a, b, c] = [pts[tri[0]], pts[tri[1]], pts[tri[2]]];
            let d = 2.0 * (a.x * (b.y - c.y) + b.x * (c.y - a.y) + c.x * (a.y - b.y));
            let sq = |p: DVec2| p.length_squared();
            let ux = (sq(a) * (b.y - c.y) + sq(b) * (c.y - a.y) + sq(c) * (a.y - b.y)) / d;
            let uy = (sq(a) * (c.x - b.x) + sq(b) * (a.x - c.x) + sq(c) * (b.x - a.x)) / d;
            let centre = DVec2::new(ux, uy);
            let r = (a - centre).length();
            for (k, p) in pts.iter().enumerate() {
                if !tri.contains(&k) {
                    assert!((*p - centre).length() > r - 1e-9);
                }
            }
        }
        // Euler: a triangulation of n points with h on the hull has 3n - 3 - h edges.
        let e = delaunay_edges(&pts);
        assert_eq!(e.len(), 3 * NJ2 - 3 - t.hull.len());
    }

    #[test]
    fn bounded_d_i_is_bit_identical_or_provably_above() {
        let ps: Vec<Ic> = [(0.4, 1.5), (1.0, 1.4), (-2.0, 1.7), (2.9, 1.1), (0.2, 1.0)]
            .iter()
            .map(|&(a, b)| Ic::from_raw(&projected(View::new(a, b))).unwrap())
            .collect();
        for p in &ps {
            let w = Weights::of(p);
            for q in &ps {
                let qy = Query::new(q.clone());
                let d = d_i(p, q);
                assert_eq!(d_i_within(p, &w, &qy, f64::INFINITY), Some(d));
                assert_eq!(d_i_within(p, &w, &qy, d), Some(d), "a tie is never pruned");
                if d > 0.0 {
                    let below = d * (1.0 - 1e-9);
                    assert_eq!(d_i_within(p, &w, &qy, below), None);
                }
            }
        }
    }

    /// A seen mask from bits (at least [`MIN_SEEN`] set by construction of the strategies).
    fn mask(bits: u64) -> Seen {
        std::array::from_fn(|i| bits & (1 << i) != 0)
    }

    fn pts_of(c: &[f64]) -> [DVec2; NJ2] {
        std::array::from_fn(|i| DVec2::new(c[2 * i], c[2 * i + 1]))
    }

    proptest! {
        /// With every point seen, the general code is the plain one, bit for bit.
        #[test]
        fn all_seen_is_spec_d_i(c in proptest::collection::vec(-2.0f64..2.0, NJ2 * 4)) {
            let (p, q) = (pts_of(&c[..2 * NJ2]), pts_of(&c[2 * NJ2..]));
            prop_assert_eq!(normalize_among(&p, &ALL_SEEN).map(|(n, _)| n), normalize(&p));
            prop_assert_eq!(delaunay_edges_seen(&p, &ALL_SEEN), delaunay_edges(&p));
            let full = d_i(&Ic::from_raw(&p).unwrap(), &Ic::from_raw(&q).unwrap());
            prop_assert_eq!(d_i_seen(&p, &q, &ALL_SEEN), Some(full));
        }

        /// Hiding joints never makes d_I undefined (three or more seen, generic points); what a
        /// hidden point holds, NaN included, changes nothing; a pose is at 0 from itself; and
        /// d_I over what is seen is invariant to a similarity of the projection.
        #[test]
        fn hiding_keeps_d_i_defined(
            c in proptest::collection::vec(-2.0f64..2.0, NJ2 * 4),
            bits in 0u64..(1 << NJ2),
            junk in -5.0f64..5.0,
            (scale, angle, tx, ty) in (0.2f64..5.0, -3.0f64..3.0, -10.0f64..10.0, -10.0f64..10.0),
        ) {
            let mut seen = mask(bits);
            for s in seen.iter_mut().take(MIN_SEEN) {
                *s = true;
            }
            let (p, q) = (pts_of(&c[..2 * NJ2]), pts_of(&c[2 * NJ2..]));
            let d = d_i_seen(&p, &q, &seen);
            prop_assert!(d.is_some_and(|d| d.is_finite() && d >= 0.0), "{:?}", d);
            let (mut p2, mut q2) = (p, q);
            for i in 0..NJ2 {
                if !seen[i] {
                    p2[i] = DVec2::new(junk, f64::NAN);
                    q2[i] = DVec2::splat(junk * 3.0);
                }
            }
            prop_assert_eq!(d_i_seen(&p2, &q2, &seen), d);
            // The pruned search reads such ICs unchanged (hidden points at 0 add nothing).
            let (pi, qi) = (Ic::from_raw_seen(&p, &seen).unwrap(), Ic::from_raw_seen(&q, &seen).unwrap());
            let pruned = d_i_within(&pi, &Weights::of(&pi), &Query::new(qi), f64::INFINITY);
            prop_assert_eq!(pruned.map(f64::to_bits), d.map(f64::to_bits));
            prop_assert!(d_i_seen(&p, &p, &seen).unwrap() < 1e-12);
            let r = DVec2::from_angle(angle) * scale;
            let moved = q.map(|x| r.rotate(x) + DVec2::new(tx, ty));
            let dm = d_i_seen(&p, &moved, &seen).unwrap();
            prop_assert!((dm - d.unwrap()).abs() < 1e-9, "{} vs {:?}", dm, d);
        }

        /// Fewer than three seen, or every seen point at one place: no d_I, never a panic.
        #[test]
        fn too_little_seen_is_none(
            c in proptest::collection::vec(-2.0f64..2.0, NJ2 * 2),
            first in 0usize..NJ2, second in 0usize..NJ2,
        ) {
            let p = pts_of(&c);
            let mut seen = [false; NJ2];
            seen[first] = true;
            seen[second] = true;
            prop_assert!(Ic::from_raw_seen(&p, &seen).is_none());
            let mut same = p;
            let mut all = [false; NJ2];
            for i in [first, second, (first + 1) % NJ2] {
                all[i] = true;
                same[i] = DVec2::new(0.5, 0.5);
            }
            prop_assert!(Ic::from_raw_seen(&same, &all).is_none());
        }
    }

    proptest! {
        #[test]
        fn bounded_d_i_agrees_on_random_points(
            coords in proptest::collection::vec(-2.0f64..2.0, NJ2 * 4), bound in 0.0f64..2.0,
        ) {
            let pts = |o: usize| -> [DVec2; NJ2] {
                std::array::from_fn(|k| DVec2::new(coords[o + 2 * k], coords[o + 2 * k + 1]))
            };
            let p = Ic::new(normalize(&pts(0)).unwrap_or([DVec2::ZERO; NJ2]));
            let q = Ic::new(normalize(&pts(2 * NJ2)).unwrap_or([DVec2::ZERO; NJ2]));
            let d = d_i(&p, &q);
            let got = d_i_within(&p, &Weights::of(&p), &Query::new(q), bound);
            match got {
                Some(x) => prop_assert_eq!(x.to_bits(), d.to_bits()),
                None => prop_assert!(d > bound, "pruned although {d} <= {bound}"),
            }
        }

        #[test]
        fn lanes_equal_one_view_at_a_time(
            coords in proptest::collection::vec(-2.0f64..2.0, NJ2 * 2 * 6),
            bounds in proptest::collection::vec(0.0f64..2.5, LANES),
            active in proptest::collection::vec(proptest::bool::ANY, LANES),
            nviews in 1usize..=LANES,
        ) {
            let pts = |o: usize| -> Ic {
                let raw: [DVec2; NJ2] = std::array::from_fn(|k| {
                    DVec2::new(coords[o + 2 * k], coords[o + 2 * k + 1])
                });
                Ic::new(normalize(&raw).unwrap_or([DVec2::ZERO; NJ2]))
            };
            // The annotation, and views that are noisy copies of it and of random points.
            let p = pts(0);
            let w = Weights::of(&p);
            let real = Ic::from_raw(&projected(View::new(0.4, 1.5))).unwrap();
            let queries: Vec<Query> = (0..nviews)
                .map(|l| match l % 3 {
                    0 => Query::new(p.clone()),
                    1 => Query::new(real.clone()),
                    _ => Query::new(pts((l % 5 + 1) * 2 * NJ2)),
                })
                .collect();
            let mut bs = [0.0; LANES];
            let mut act = [false; LANES];
            for l in 0..LANES {
                bs[l] = if l == 3 { f64::INFINITY } else { bounds[l] };
                act[l] = active[l];
            }
            let block = ViewBlock::new(&queries);
            let mut out = [Some(-1.0); LANES];
            d_i_within_lanes(&p, &w, &block, &queries, &bs, act, &mut out);
            for l in 0..nviews {
                if act[l] {
                    let one = d_i_within(&p, &w, &queries[l], bs[l]);
                    prop_assert_eq!(out[l].map(f64::to_bits), one.map(f64::to_bits), "lane {}", l);
                } else {
                    prop_assert_eq!(out[l], Some(-1.0), "inactive lane {} untouched", l);
                }
            }
        }

        #[test]
        fn d_i_is_similarity_invariant(
            angle in -3.1f64..3.1, scale in 0.01f64..100.0, tx in -50.0f64..50.0, ty in -50.0f64..50.0,
            psi in -3.0f64..3.0, phi in 0.3f64..2.8,
        ) {
            let p = Ic::from_raw(&projected(View::new(0.4, 1.5))).unwrap();
            let q0 = projected(View::new(psi, phi));
            let rot = DVec2::from_angle(angle);
            let q1 = q0.map(|x| rot.rotate(x) * scale + DVec2::new(tx, ty));
            let a = d_i(&p, &Ic::from_raw(&q0).unwrap());
            let b = d_i(&p, &Ic::from_raw(&q1).unwrap());
            prop_assert!((a - b).abs() < 1e-9, "{a} vs {b}");
            prop_assert!(a >= 0.0);
        }

        #[test]
        fn arbitrary_points_never_break_d_i(coords in proptest::collection::vec(-3.0f64..3.0, NJ2 * 2)) {
            let mut pts = [DVec2::ZERO; NJ2];
            for (k, p) in pts.iter_mut().enumerate() {
                // Snap to a coarse grid so coincident and collinear points are common.
                *p = DVec2::new((coords[2 * k]).round(), (coords[2 * k + 1] * 0.0).round());
                if k % 3 == 0 { p.y = coords[2 * k + 1].round(); }
            }
            let q = Ic::new(normalize(&pts).unwrap_or([DVec2::ZERO; NJ2]));
            let p = Ic::from_raw(&projected(View::new(0.4, 1.5))).unwrap();
            prop_assert!(d_i(&p, &q).is_finite());
            prop_assert!(d_i(&q, &p).is_finite());
        }
    }
}
