//! The 3D dissimilarities of SPEC 8: D_C (Cartesian after Kabsch), D_I3 (interaction coordinates
//! on the 3D Delaunay edges) and D_S (3D shape contexts), each with a prepared form of a pose,
//! an exact lower bound for pruning, and early abandoning above a bound.

use crate::delaunay3;
use glam::{DMat3, DVec3};
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::Seen;
use pairlift_core::skeleton::{NJ, NJ2, PosePair, joint};

pub use pairlift_core::align::kabsch;

/// PA-MPJPE: the mean joint distance after the least-squares similarity (rotation, translation
/// and scale) of `s` onto `g`, over the given joints (all 34, or one person's 17).
pub fn pa_mpjpe(g: &[DVec3], s: &[DVec3]) -> f64 {
    let n = g.len().min(s.len());
    let cg = g[..n].iter().copied().sum::<DVec3>() / n as f64;
    let cs = s[..n].iter().copied().sum::<DVec3>() / n as f64;
    let mut a = [DVec3::ZERO; NJ2];
    let mut b = [DVec3::ZERO; NJ2];
    for k in 0..n {
        a[k] = g[k] - cg;
        b[k] = s[k] - cs;
    }
    let r = kabsch(&a, &b);
    let num: f64 = (0..n).map(|k| a[k].dot(r * b[k])).sum();
    let den: f64 = (0..n)
        .map(|k| b[k].length_squared())
        .sum::<f64>()
        .max(1e-18);
    let scale = (num / den).max(0.0);
    (0..n)
        .map(|k| (a[k] - r * b[k] * scale).length())
        .sum::<f64>()
        / n as f64
}

/// A pose prepared for D_C and D_I3: centred joints, distances to the centroid, Delaunay edges.
#[derive(Clone, Debug)]
pub struct Prepared {
    /// The joints minus their centroid, metres.
    pub centred: [DVec3; NJ2],
    /// |joint - centroid|, for the D_C lower bound.
    pub radial: [f32; NJ2],
    /// 3D Delaunay edges (i < j), their lengths and weights 1 / max(beta, length).
    pub edges: Vec<(u8, u8)>,
    /// Each edge's length, metres.
    pub lens: Vec<f64>,
    /// Each edge's weight 1 / max(beta, length), beta = 0.05 m (SPEC 8).
    pub weights: Vec<f64>,
    /// The sum of `weights`, the D_I3 term's denominator.
    pub wsum: f64,
    /// Every pairwise joint distance (i < j, row-major upper triangle), for the D_I3 bound.
    pub pairwise: Box<[f32; PAIRS]>,
}

/// Joint pairs i < j of a pose-pair.
pub const PAIRS: usize = NJ2 * (NJ2 - 1) / 2;

/// Index of pair (i, j), i < j, in [`Prepared::pairwise`].
#[inline]
fn pair_index(i: usize, j: usize) -> usize {
    i * (2 * NJ2 - i - 1) / 2 + (j - i - 1)
}

/// beta of D_I3, metres (SPEC 8).
pub const BETA3: f64 = 0.05;

impl Prepared {
    /// Prepares a pose (its tetrahedralisation is the costly part, about 0.1 ms).
    pub fn new(p: &PosePair) -> Self {
        let c = p.0.iter().copied().sum::<DVec3>() / NJ2 as f64;
        let centred = p.0.map(|x| x - c);
        let radial = centred.map(|x| x.length() as f32);
        // Tetrahedralise in the pair's own frame (SPEC 3): the edge set is then exactly the same
        // for any rotation of the pose, whatever the floating point does at near-ties.
        let canonical: Vec<DVec3> = match LocalFrame::of(p) {
            Ok(f) => centred.iter().map(|x| f.to_local(*x)).collect(),
            Err(_) => centred.to_vec(),
        };
        let edges = delaunay3::edges(&canonical);
        let lens: Vec<f64> = edges
            .iter()
            .map(|&(i, j)| (centred[i as usize] - centred[j as usize]).length())
            .collect();
        let weights: Vec<f64> = lens.iter().map(|l| 1.0 / l.max(BETA3)).collect();
        let wsum = weights.iter().sum();
        let mut pairwise = Box::new([0f32; PAIRS]);
        for i in 0..NJ2 {
            for j in i + 1..NJ2 {
                pairwise[pair_index(i, j)] = (centred[i] - centred[j]).length() as f32;
            }
        }
        Prepared {
            centred,
            radial,
            edges,
            lens,
            weights,
            wsum,
            pairwise,
        }
    }
}

/// D_C: mean joint distance after aligning s onto g.
pub fn d_c(g: &Prepared, s: &Prepared) -> f64 {
    let r = kabsch(&g.centred, &s.centred);
    g.centred
        .iter()
        .zip(&s.centred)
        .map(|(a, b)| (*a - r * *b).length())
        .sum::<f64>()
        / NJ2 as f64
}

/// A lower bound on D_C without alignment: mean | |g_k - g0| - |s_k - s0| | (rotation invariant).
pub fn d_c_lower(g: &Prepared, s: &Prepared) -> f64 {
    g.radial
        .iter()
        .zip(&s.radial)
        .map(|(a, b)| (a - b).abs())
        .sum::<f32>() as f64
        / NJ2 as f64
}

fn d_i3_terms(g: &Prepared, s: &Prepared, rot: Option<&DMat3>) -> f64 {
    let sp = |k: u8| match rot {
        Some(r) => *r * s.centred[k as usize],
        None => s.centred[k as usize],
    };
    let diff = |i: u8, j: u8| -> f64 {
        let ug = g.centred[i as usize] - g.centred[j as usize];
        match rot {
            Some(_) => (ug - (sp(i) - sp(j))).length(),
            // Without the rotation only the lengths are known: | |u_g| - |u_s| | <= |u_g - u_s|.
            None => (ug.length() - (s.centred[i as usize] - s.centred[j as usize]).length()).abs(),
        }
    };
    let a: f64 = g
        .edges
        .iter()
        .zip(&g.weights)
        .map(|(&(i, j), w)| w * diff(i, j))
        .sum::<f64>()
        / g.wsum;
    let b: f64 = s
        .edges
        .iter()
        .zip(&s.weights)
        .map(|(&(i, j), w)| w * diff(i, j))
        .sum::<f64>()
        / s.wsum;
    a + b
}

/// D_I3: eq. 8 in 3D after the rigid alignment of s onto g, edges of each pose's own
/// tetrahedralisation, beta = 0.05 m (a rigid map keeps s's edge lengths and weights).
pub fn d_i3(g: &Prepared, s: &Prepared) -> f64 {
    d_i3_bounded(g, s, f64::INFINITY)
}

/// D_I3, stopping early (returning a value above `bound`) once its partial sum exceeds it.
pub fn d_i3_bounded(g: &Prepared, s: &Prepared, bound: f64) -> f64 {
    let r = kabsch(&g.centred, &s.centred);
    let sr: [DVec3; NJ2] = s.centred.map(|x| r * x);
    let diff = |i: u8, j: u8| {
        let (i, j) = (i as usize, j as usize);
        ((g.centred[i] - g.centred[j]) - (sr[i] - sr[j])).length()
    };
    let mut total = 0.0;
    let inv = 1.0 / g.wsum;
    for (&(i, j), w) in g.edges.iter().zip(&g.weights) {
        total += w * inv * diff(i, j);
    }
    if total > bound {
        return total;
    }
    let inv = 1.0 / s.wsum;
    for (&(i, j), w) in s.edges.iter().zip(&s.weights) {
        total += w * inv * diff(i, j);
    }
    total
}

/// A lower bound on D_I3 from edge lengths alone (no alignment).
pub fn d_i3_lower(g: &Prepared, s: &Prepared) -> f64 {
    d_i3_terms(g, s, None)
}

/// [`d_i3_lower`] from the prepared distance tables (about a tenth of D_I3's cost), lowered by
/// a slack far above the rounding of the f32 tables, so that it stays a lower bound.
pub fn d_i3_lower_fast(g: &Prepared, s: &Prepared) -> f64 {
    let term = |edges: &[(u8, u8)], lens: &[f64], weights: &[f64], wsum: f64, other: &[f32]| {
        let mut t = 0.0;
        for ((&(i, j), l), w) in edges.iter().zip(lens).zip(weights) {
            let (i, j) = (i.min(j) as usize, i.max(j) as usize);
            t += w * (l - other[pair_index(i, j)] as f64).abs();
        }
        t / wsum
    };
    let lb = term(&g.edges, &g.lens, &g.weights, g.wsum, &s.pairwise[..])
        + term(&s.edges, &s.lens, &s.weights, s.wsum, &g.pairwise[..]);
    lb * (1.0 - 1e-5) - 1e-6
}

/// The centroid of the seen joints (the origin where none is seen).
fn seen_centroid(p: &PosePair, seen: &Seen) -> DVec3 {
    let n = seen.iter().filter(|x| **x).count();
    let sum: DVec3 =
        p.0.iter()
            .zip(seen)
            .filter(|(_, s)| **s)
            .map(|(x, _)| *x)
            .sum();
    sum / n.max(1) as f64
}

/// The seen joints minus `c`, hidden ones at 0 (so that the Kabsch sum reads them as nothing).
fn seen_centred(p: &PosePair, seen: &Seen, c: DVec3) -> [DVec3; NJ2] {
    std::array::from_fn(|k| if seen[k] { p.0[k] - c } else { DVec3::ZERO })
}

/// The rigid map (rotation and translation, no scale, no reflection) of `s` onto `g` fitted on
/// the seen joints alone (Kabsch about the seen centroids): `x -> to + r (x - from)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidSeen {
    /// The rotation.
    pub r: DMat3,
    /// s's seen centroid.
    pub from: DVec3,
    /// g's seen centroid.
    pub to: DVec3,
}

impl RigidSeen {
    /// The fit of `s` onto `g` over `seen`; what hidden joints hold is not read.
    pub fn fit(g: &PosePair, s: &PosePair, seen: &Seen) -> Self {
        let (to, from) = (seen_centroid(g, seen), seen_centroid(s, seen));
        let r = kabsch(&seen_centred(g, seen, to), &seen_centred(s, seen, from));
        RigidSeen { r, from, to }
    }

    /// The image of `x`.
    pub fn apply(&self, x: DVec3) -> DVec3 {
        self.to + self.r * (x - self.from)
    }
}

/// D_C over what is seen: the mean distance of the seen joints after the rigid alignment of
/// `s` onto `g` fitted on them alone (with every joint seen, [`d_c`]). No allocation, so that
/// a run's every sample can be ranked by it.
pub fn d_c_seen(g: &PosePair, s: &PosePair, seen: &Seen) -> f64 {
    let (cg, cs) = (seen_centroid(g, seen), seen_centroid(s, seen));
    let (a, b) = (seen_centred(g, seen, cg), seen_centred(s, seen, cs));
    let r = kabsch(&a, &b);
    let n = seen.iter().filter(|x| **x).count();
    a.iter()
        .zip(&b)
        .zip(seen)
        .filter(|(_, s)| **s)
        .map(|((x, y), _)| (*x - r * *y).length())
        .sum::<f64>()
        / n.max(1) as f64
}

/// A pose prepared for D_I3 over what is seen: the seen joints about their centroid and the
/// edges of the 3D Delaunay tetrahedralisation of the seen points alone.
#[derive(Clone, Debug)]
pub struct PreparedSeen {
    /// Which joints are seen.
    pub seen: Seen,
    /// The seen joints minus their centroid, metres; hidden joints at 0.
    pub centred: [DVec3; NJ2],
    /// Delaunay edges of the seen points (i < j, joint numbers 0-33).
    pub edges: Vec<(u8, u8)>,
    /// Each edge's weight 1 / max(beta, length), beta = [`BETA3`].
    pub weights: Vec<f64>,
}

impl PreparedSeen {
    /// Prepares a pose's seen joints (hidden ones are not read). Tetrahedralised in the pair's
    /// own frame where both pelvises and thoraxes are seen, as [`Prepared::new`] is.
    pub fn new(p: &PosePair, seen: &Seen) -> Self {
        let c = seen_centroid(p, seen);
        let centred = seen_centred(p, seen, c);
        let index: Vec<u8> = (0..NJ2 as u8).filter(|k| seen[*k as usize]).collect();
        let frame_joints = [
            joint::PELVIS,
            joint::THORAX,
            NJ + joint::PELVIS,
            NJ + joint::THORAX,
        ];
        let frame = frame_joints
            .iter()
            .all(|j| seen[*j])
            .then(|| LocalFrame::of(p).ok())
            .flatten();
        let canonical: Vec<DVec3> = index
            .iter()
            .map(|&k| {
                let x = centred[k as usize];
                frame.map_or(x, |f| f.to_local(x))
            })
            .collect();
        let edges: Vec<(u8, u8)> = delaunay3::edges(&canonical)
            .into_iter()
            .map(|(i, j)| (index[i as usize], index[j as usize]))
            .collect();
        let weights = edges
            .iter()
            .map(|&(i, j)| {
                1.0 / (centred[i as usize] - centred[j as usize])
                    .length()
                    .max(BETA3)
            })
            .collect();
        PreparedSeen {
            seen: *seen,
            centred,
            edges,
            weights,
        }
    }
}

/// D_I3 over what is seen: SPEC 8's D_I3 after the rigid alignment of s onto g fitted on the
/// seen joints, over the edges of each pose's tetrahedralisation of its seen points (with every
/// joint seen, [`d_i3`]). Both are meant to be prepared with the same seen set; otherwise the
/// joints both see count, and edges touching any other joint are left out.
pub fn d_i3_seen(g: &PreparedSeen, s: &PreparedSeen) -> f64 {
    let both: Seen = std::array::from_fn(|k| g.seen[k] && s.seen[k]);
    let on = |p: &PreparedSeen| -> [DVec3; NJ2] {
        if p.seen == both {
            return p.centred;
        }
        // Recentred on the common set.
        let n = both.iter().filter(|x| **x).count().max(1) as f64;
        let c = (0..NJ2)
            .filter(|k| both[*k])
            .map(|k| p.centred[k])
            .sum::<DVec3>()
            / n;
        std::array::from_fn(|k| {
            if both[k] {
                p.centred[k] - c
            } else {
                DVec3::ZERO
            }
        })
    };
    let (gc, sc) = (on(g), on(s));
    let r = kabsch(&gc, &sc);
    let sr: [DVec3; NJ2] = sc.map(|x| r * x);
    let term = |p: &PreparedSeen| {
        let (mut t, mut wsum) = (0.0, 0.0);
        for (&(i, j), w) in p.edges.iter().zip(&p.weights) {
            let (i, j) = (i as usize, j as usize);
            if both[i] && both[j] {
                t += w * ((gc[i] - gc[j]) - (sr[i] - sr[j])).length();
                wsum += w;
            }
        }
        if wsum > 0.0 { t / wsum } else { 0.0 }
    };
    term(g) + term(s)
}

/// Shape-context bins: 5 log-radius x 8 azimuth x 4 elevation = 160.
pub const SC_R: usize = 5;
/// Azimuth bins of a shape context (the full circle about the local j axis).
pub const SC_AZ: usize = 8;
/// Elevation bins of a shape context (-90 to +90 degrees from the i-k plane).
pub const SC_EL: usize = 4;

/// A pose's 3D shape contexts: for each joint, the bins of the 33 others, in the pair's own
/// local frame (SPEC 3; world axes where it is undefined), radii relative to the mean pairwise
/// distance, log-spaced from 1/8 to 2. Stored per joint as a 160-bit occupancy set and the
/// counts of the occupied bins in bin order.
#[derive(Clone, Debug)]
pub struct ShapeContext {
    occupied: [[u64; 3]; NJ2],
    counts: [[u8; NJ2 - 1]; NJ2],
}

impl ShapeContext {
    /// The shape contexts of a pose.
    pub fn new(p: &PosePair) -> Self {
        let (i, j, k) = match LocalFrame::of(p) {
            Ok(f) => (f.i, f.j, f.k),
            Err(_) => (DVec3::X, DVec3::Y, DVec3::Z),
        };
        let mut mean = 0.0;
        for a in 0..NJ2 {
            for b in a + 1..NJ2 {
                mean += (p.0[a] - p.0[b]).length();
            }
        }
        mean /= (NJ2 * (NJ2 - 1) / 2) as f64;
        let mean = mean.max(1e-9);
        let mut bins = [[0u8; NJ2 - 1]; NJ2];
        let (lo, hi) = ((1.0f64 / 8.0).ln(), 2f64.ln());
        for (a, row) in bins.iter_mut().enumerate() {
            let mut n = 0;
            for b in 0..NJ2 {
                if a == b {
                    continue;
                }
                let d = p.0[b] - p.0[a];
                let r = d.length() / mean;
                let rb = if r <= 0.0 {
                    0
                } else {
                    (((r.ln() - lo) / (hi - lo)) * SC_R as f64)
                        .floor()
                        .clamp(0.0, (SC_R - 1) as f64) as usize
                };
                let (x, y, z) = (d.dot(i), d.dot(j), d.dot(k));
                let az = ((z.atan2(x) + std::f64::consts::PI) / std::f64::consts::TAU
                    * SC_AZ as f64)
                    .floor()
                    .clamp(0.0, (SC_AZ - 1) as f64) as usize;
                let el_angle = y.atan2((x * x + z * z).sqrt());
                let el = ((el_angle + std::f64::consts::FRAC_PI_2) / std::f64::consts::PI
                    * SC_EL as f64)
                    .floor()
                    .clamp(0.0, (SC_EL - 1) as f64) as usize;
                row[n] = (rb * SC_AZ * SC_EL + az * SC_EL + el) as u8;
                n += 1;
            }
            row.sort_unstable();
        }
        let mut occupied = [[0u64; 3]; NJ2];
        let mut counts = [[0u8; NJ2 - 1]; NJ2];
        for a in 0..NJ2 {
            let mut k = 0;
            for (idx, &b) in bins[a].iter().enumerate() {
                let (w, bit) = (b as usize / 64, b as usize % 64);
                if occupied[a][w] & (1 << bit) == 0 {
                    occupied[a][w] |= 1 << bit;
                    if idx > 0 {
                        k += 1;
                    }
                }
                counts[a][k] += 1;
            }
        }
        ShapeContext { occupied, counts }
    }
}

/// The rank of bin `b` among the occupied bins of `set` (how many are below it).
#[inline]
fn rank(set: &[u64; 3], w: usize, bit: usize) -> usize {
    let below = (0..w).map(|k| set[k].count_ones()).sum::<u32>();
    (below + (set[w] & ((1u64 << bit) - 1)).count_ones()) as usize
}

/// chi^2 of two joints' normalised histograms: 0.5 sum (a - b)^2 / (a + b) over bins equals
/// 1 - 2 sum_{shared bins} a b / (a + b), so only the bins both occupy are visited.
#[inline]
fn chi2(sa: &[u64; 3], ca: &[u8; NJ2 - 1], sb: &[u64; 3], cb: &[u8; NJ2 - 1]) -> f64 {
    let n = (NJ2 - 1) as f64;
    let mut shared = 0.0;
    for w in 0..3 {
        let mut both = sa[w] & sb[w];
        while both != 0 {
            let bit = both.trailing_zeros() as usize;
            both &= both - 1;
            let x = ca[rank(sa, w, bit)] as f64 / n;
            let y = cb[rank(sb, w, bit)] as f64 / n;
            shared += x * y / (x + y);
        }
    }
    1.0 - 2.0 * shared
}

/// D_S: the mean chi^2 cost between corresponding joints' shape contexts; stops early (returning
/// a value above `bound`) once the partial cost exceeds it.
pub fn d_s_bounded(g: &ShapeContext, s: &ShapeContext, bound: f64) -> f64 {
    let limit = bound * NJ2 as f64;
    let mut total = 0.0;
    for k in 0..NJ2 {
        total += chi2(&g.occupied[k], &g.counts[k], &s.occupied[k], &s.counts[k]);
        if total > limit {
            return total / NJ2 as f64;
        }
    }
    total / NJ2 as f64
}

/// D_S without a bound.
pub fn d_s(g: &ShapeContext, s: &ShapeContext) -> f64 {
    d_s_bounded(g, s, f64::INFINITY)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;
    use proptest::prelude::*;

    fn moved(p: &PosePair, angle: f64, t: DVec3) -> PosePair {
        let r = DQuat::from_axis_angle(DVec3::new(0.2, 1.0, 0.4).normalize(), angle);
        PosePair(p.0.map(|x| r * x + t))
    }

    #[test]
    fn hand_checked_cases() {
        let a = pairlift_core::demo::couple(1.0);
        let pa = Prepared::new(&a);
        assert!(d_c(&pa, &pa) < 1e-12 && d_i3(&pa, &pa) < 1e-12);
        assert!(d_s(&ShapeContext::new(&a), &ShapeContext::new(&a)).abs() < 1e-12);
        // Scaling about the centroid by 1 + e leaves R = I: D_C = e * mean |g_k - g0|, and each
        // edge differs by e |u_e| (both poses share the same tetrahedralisation).
        let e = 0.05;
        let c = a.0.iter().copied().sum::<DVec3>() / NJ2 as f64;
        let b = PosePair(a.0.map(|x| c + (x - c) * (1.0 + e)));
        let pb = Prepared::new(&b);
        let want_c = e * pa.centred.iter().map(|x| x.length()).sum::<f64>() / NJ2 as f64;
        assert!(
            (d_c(&pa, &pb) - want_c).abs() < 1e-12,
            "{} vs {want_c}",
            d_c(&pa, &pb)
        );
        assert_eq!(pa.edges, pb.edges);
        let t1: f64 = pa
            .lens
            .iter()
            .zip(&pa.weights)
            .map(|(l, w)| w * e * l)
            .sum::<f64>()
            / pa.wsum;
        let t2: f64 = pa
            .lens
            .iter()
            .map(|l| e * l / (l * (1.0 + e)).max(BETA3))
            .sum::<f64>()
            / pa.lens
                .iter()
                .map(|l| 1.0 / (l * (1.0 + e)).max(BETA3))
                .sum::<f64>();
        assert!((d_i3(&pa, &pb) - (t1 + t2)).abs() < 1e-12);
        // One joint moved to another shape-context bin costs chi^2 = 0.5 * 2 * (1/33) for each
        // joint that sees it (and more for its own context).
        let mut m = a;
        m.0[13].y += 0.5;
        assert!(d_s(&ShapeContext::new(&a), &ShapeContext::new(&m)) > 0.0);
    }

    proptest! {
        #[test]
        fn rigid_motions_do_not_change_the_metrics(
            angle in -3.0f64..3.0, tx in -2.0f64..2.0, t in 0.0f64..8.0,
            seed in 0u64..1_000_000,
        ) {
            use rand::{RngExt, SeedableRng};
            let a = pairlift_core::demo::couple(t);
            // Independent jitter of up to 2 cm, as in real capture, from a seed (shrinking cannot
            // make it structured): the procedural couple is symmetric, and its exact ties (joints
            // on one sphere, on a bin edge) have no unique tetrahedralisation or bin.
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let mut b = pairlift_core::demo::couple((t + 1.3) % 8.0);
            for p in b.0.iter_mut() {
                *p += DVec3::new(rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02));
            }
            let (pa, pb) = (Prepared::new(&a), Prepared::new(&b));
            let pm = Prepared::new(&moved(&b, angle, DVec3::new(tx, 0.3, -tx)));
            prop_assert!((d_c(&pa, &pb) - d_c(&pa, &pm)).abs() < 1e-9);
            prop_assert!((d_i3(&pa, &pb) - d_i3(&pa, &pm)).abs() < 1e-9);
            prop_assert!(d_c_lower(&pa, &pb) <= d_c(&pa, &pb) + 1e-6);
            prop_assert!(d_i3_lower(&pa, &pb) <= d_i3(&pa, &pb) + 1e-9);
            let fast = d_i3_lower_fast(&pa, &pb);
            prop_assert!(fast <= d_i3(&pa, &pb) && fast <= d_i3_lower(&pa, &pb));
            prop_assert!(fast >= d_i3_lower(&pa, &pb) * (1.0 - 1e-4) - 1e-5, "the table bound is the same bound");
            let (sa, sm) = (ShapeContext::new(&b), ShapeContext::new(&moved(&b, angle, DVec3::ZERO)));
            // The contexts live in the pair's own frame: a rotation changes nothing but the odd
            // point that float noise moves across a bin edge.
            prop_assert!(d_s(&sa, &sm) < 0.01, "D_S of a rotated pose {}", d_s(&sa, &sm));
        }
    }
}
#[cfg(test)]
mod seen_tests {
    use super::*;
    use pairlift_core::interaction::ALL_SEEN;
    use pairlift_core::knowledge::TORSO;
    use proptest::prelude::*;

    /// The demo couple at `t`, and another moment of it with up to 2 cm of jitter from `seed`
    /// (as the tests above: no exact ties).
    fn two_poses(t: f64, seed: u64) -> (PosePair, PosePair) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut jitter = |mut p: PosePair| {
            for x in p.0.iter_mut() {
                *x += DVec3::new(
                    rng.random_range(-0.02..0.02),
                    rng.random_range(-0.02..0.02),
                    rng.random_range(-0.02..0.02),
                );
            }
            p
        };
        let a = jitter(pairlift_core::demo::couple(t));
        let b = jitter(pairlift_core::demo::couple((t + 1.3) % 8.0));
        (a, b)
    }

    /// Every joint seen but those of `hide` that are not torso joints.
    fn seen_but(hide: &[usize]) -> Seen {
        let mut seen = ALL_SEEN;
        for &h in hide {
            if !TORSO.contains(&(h % NJ)) {
                seen[h] = false;
            }
        }
        seen
    }

    proptest! {
        #[test]
        fn with_every_joint_seen_they_are_d_c_and_d_i3(t in 0.0f64..8.0, seed in 0u64..1_000_000) {
            let (a, b) = two_poses(t, seed);
            let (pa, pb) = (Prepared::new(&a), Prepared::new(&b));
            let (sa, sb) = (PreparedSeen::new(&a, &ALL_SEEN), PreparedSeen::new(&b, &ALL_SEEN));
            prop_assert_eq!(&sa.edges, &pa.edges);
            prop_assert!((d_c_seen(&a, &b, &ALL_SEEN) - d_c(&pa, &pb)).abs() < 1e-9);
            prop_assert!((d_i3_seen(&sa, &sb) - d_i3(&pa, &pb)).abs() < 1e-9);
        }

        #[test]
        fn hidden_joints_are_not_read(
            t in 0.0f64..8.0, seed in 0u64..1_000_000,
            hide in proptest::collection::vec(0usize..NJ2, 1..20),
            keep_torso in any::<bool>(), far in 10.0f64..1e4,
        ) {
            let (a, b) = two_poses(t, seed);
            let seen = if keep_torso {
                seen_but(&hide)
            } else {
                let mut s = ALL_SEEN;
                for &h in &hide { s[h] = false; }
                s
            };
            prop_assume!(seen.iter().filter(|x| **x).count() >= 4);
            let mut fa = a;
            let mut fb = b;
            for k in (0..NJ2).filter(|k| !seen[*k]) {
                fa.0[k] = DVec3::new(far, -far * 0.5, far * k as f64);
                fb.0[k] = DVec3::new(-far * k as f64, far, 0.3);
            }
            prop_assert_eq!(d_c_seen(&a, &b, &seen), d_c_seen(&fa, &fb, &seen));
            let (sa, sb) = (PreparedSeen::new(&a, &seen), PreparedSeen::new(&b, &seen));
            let (sfa, sfb) = (PreparedSeen::new(&fa, &seen), PreparedSeen::new(&fb, &seen));
            prop_assert_eq!(&sa.edges, &sfa.edges);
            prop_assert_eq!(d_i3_seen(&sa, &sb), d_i3_seen(&sfa, &sfb));
            prop_assert_eq!(RigidSeen::fit(&a, &b, &seen), RigidSeen::fit(&fa, &fb, &seen));
        }

        #[test]
        fn a_rigid_motion_of_s_changes_nothing(
            t in 0.0f64..8.0, seed in 0u64..1_000_000, angle in -3.0f64..3.0, tx in -2.0f64..2.0,
            hide in proptest::collection::vec(0usize..NJ2, 0..20),
        ) {
            let (a, b) = two_poses(t, seed);
            let seen = seen_but(&hide);
            let r = glam::DQuat::from_axis_angle(DVec3::new(0.2, 1.0, 0.4).normalize(), angle);
            let m = PosePair(b.0.map(|x| r * x + DVec3::new(tx, 0.3, -tx)));
            prop_assert!((d_c_seen(&a, &b, &seen) - d_c_seen(&a, &m, &seen)).abs() < 1e-9);
            let (sa, sb, sm) = (
                PreparedSeen::new(&a, &seen),
                PreparedSeen::new(&b, &seen),
                PreparedSeen::new(&m, &seen),
            );
            prop_assert_eq!(&sb.edges, &sm.edges);
            prop_assert!((d_i3_seen(&sa, &sb) - d_i3_seen(&sa, &sm)).abs() < 1e-9);
            // The fitted map takes m's seen joints back onto where b's land.
            let (fb, fm) = (RigidSeen::fit(&a, &b, &seen), RigidSeen::fit(&a, &m, &seen));
            for k in (0..NJ2).filter(|k| seen[*k]) {
                prop_assert!((fb.apply(b.0[k]) - fm.apply(m.0[k])).length() < 1e-9);
            }
        }
    }

    #[test]
    fn a_pose_is_at_zero_from_itself_over_any_seen_set() {
        let (a, _) = two_poses(2.0, 7);
        let seen = seen_but(&[12, 13, 15, 16, NJ + 3]);
        let p = PreparedSeen::new(&a, &seen);
        assert!(d_c_seen(&a, &a, &seen) < 1e-12 && d_i3_seen(&p, &p) < 1e-12);
        assert!(
            p.edges
                .iter()
                .all(|&(i, j)| seen[i as usize] && seen[j as usize])
        );
        // Against a pose prepared with more joints seen, only the common joints count.
        let full = PreparedSeen::new(&a, &ALL_SEEN);
        assert!(d_i3_seen(&p, &full) < 1e-12);
    }
}

#[cfg(test)]
mod regressions {
    use super::*;

    #[test]
    fn a_rotation_keeps_the_tetrahedralisation() {
        // Two cases CI found (seeds 837439 and 515693): a super-tetrahedron fixed in world axes
        // lost different hull tetrahedra for a rotated copy; poses are now tetrahedralised in
        // their own local frame.
        for (angle, t, seed) in [
            (-2.7757128199918446f64, 0.8258837951027974f64, 837439u64),
            (-0.9998700579697917, 2.480455204413617, 515693),
        ] {
            one_case(angle, t, seed);
        }
    }

    fn one_case(angle: f64, t: f64, seed: u64) {
        use rand::{RngExt, SeedableRng};
        let a = pairlift_core::demo::couple(t);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut b = pairlift_core::demo::couple((t + 1.3) % 8.0);
        for p in b.0.iter_mut() {
            *p += DVec3::new(
                rng.random_range(-0.02..0.02),
                rng.random_range(-0.02..0.02),
                rng.random_range(-0.02..0.02),
            );
        }
        let r = glam::DQuat::from_axis_angle(DVec3::new(0.2, 1.0, 0.4).normalize(), angle);
        let m = PosePair(b.0.map(|x| r * x));
        let (pa, pb, pm) = (Prepared::new(&a), Prepared::new(&b), Prepared::new(&m));
        assert_eq!(pb.edges, pm.edges);
        assert!((d_i3(&pa, &pb) - d_i3(&pa, &pm)).abs() < 1e-9);
    }
}
