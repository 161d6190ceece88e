//! Coverage C(G, S) = mean over g of min over s of D(g, s) (eq. 13), exact, at several prefix
//! lengths of S in one pass (1k, 10k, 100k samples), pruned by exact lower bounds and early
//! abandoning, parallel over G.

use crate::metrics::{
    Prepared, ShapeContext, d_c, d_c_lower, d_i3, d_i3_bounded, d_i3_lower_fast, d_s_bounded,
};
use pairlift_core::PosePair;
use rayon::prelude::*;

/// A 3D dissimilarity of SPEC 8.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// D_C, metres.
    Cartesian,
    /// D_I3.
    InteractionCoordinates,
    /// D_S.
    ShapeContext,
}

impl Metric {
    /// The name used in reports.
    pub fn name(&self) -> &'static str {
        match self {
            Metric::Cartesian => "D_C",
            Metric::InteractionCoordinates => "D_I3",
            Metric::ShapeContext => "D_S",
        }
    }

    /// The unit of the metric's values (and so of coverage under it).
    pub fn unit(&self) -> &'static str {
        match self {
            Metric::Cartesian => "m",
            Metric::InteractionCoordinates | Metric::ShapeContext => "unitless",
        }
    }
}

/// Poses prepared once for a metric, each distinct pose once: an MCMC run repeats its state at
/// every rejection, and a repeat can never be nearer than its first occurrence (which every
/// prefix holding the repeat also holds), so coverage is exact without the repeats.
pub struct Set {
    poses: Poses,
    /// Each prepared pose's index among the poses given (ascending).
    index: Vec<usize>,
    /// How many of the poses given each prepared pose stands for.
    multiplicity: Vec<usize>,
    /// Each given pose's prepared pose (its index into `index`).
    slot: Vec<usize>,
    /// How many poses were given, repeats included.
    given: usize,
}

enum Poses {
    Rigid(Vec<Prepared>),
    Context(Vec<ShapeContext>),
}

impl Set {
    /// Prepares the distinct poses for `metric` (in parallel).
    pub fn new(metric: Metric, poses: &[PosePair]) -> Self {
        let mut seen = std::collections::HashMap::with_capacity(poses.len());
        let mut index = Vec::new();
        let mut multiplicity = Vec::new();
        let mut slot = Vec::with_capacity(poses.len());
        for (i, p) in poses.iter().enumerate() {
            let key = p.0.map(|x| x.to_array().map(f64::to_bits));
            let k = *seen.entry(key).or_insert_with(|| {
                index.push(i);
                multiplicity.push(0);
                index.len() - 1
            });
            multiplicity[k] += 1;
            slot.push(k);
        }
        let distinct: Vec<&PosePair> = index.iter().map(|&i| &poses[i]).collect();
        let poses_ = match metric {
            Metric::ShapeContext => {
                Poses::Context(distinct.par_iter().map(|p| ShapeContext::new(p)).collect())
            }
            _ => Poses::Rigid(distinct.par_iter().map(|p| Prepared::new(p)).collect()),
        };
        Set {
            poses: poses_,
            index,
            multiplicity,
            slot,
            given: poses.len(),
        }
    }

    /// How many poses were given (repeats included).
    pub fn len(&self) -> usize {
        self.given
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.given == 0
    }

    /// How many distinct poses.
    pub fn distinct(&self) -> usize {
        self.index.len()
    }

    /// The prepared poses among the first `n` given.
    fn prepared_below(&self, n: usize) -> usize {
        self.index.partition_point(|&i| i < n)
    }
}

/// Prunes counted by a coverage run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Work {
    /// Sample-to-ground-truth pairs considered (each under a lower bound first).
    pub pairs: u64,
    /// Of those, the pairs whose bound did not prune them, scored exactly.
    pub exact: u64,
}

/// Candidates scored first in each segment: those of least lower bound (a tight best early).
const SEEDS: usize = 8;

/// The least `exact` over `lo..hi` below `best` (else `best`), scoring first the [`SEEDS`]
/// candidates of least `lower`, then the rest in order, skipping any whose lower bound is not
/// below the best so far. Exact: a skipped candidate's value is at least its bound.
/// `exact(si, bound)` may return any value above `bound` once it knows it is above it.
fn segment_best(
    (lo, hi): (usize, usize),
    mut best: f64,
    lower: &dyn Fn(usize) -> f64,
    exact: &dyn Fn(usize, f64) -> f64,
    bounds: &mut Vec<(f64, usize)>,
    work: &mut Work,
) -> f64 {
    bounds.clear();
    bounds.extend((lo..hi).map(|si| (lower(si), si)));
    work.pairs += (hi - lo) as u64;
    let k = SEEDS.min(bounds.len());
    if k > 0 && k < bounds.len() {
        bounds.select_nth_unstable_by(k - 1, |a, b| a.0.total_cmp(&b.0));
    }
    let mut seeded = [usize::MAX; SEEDS];
    for (slot, &(lb, si)) in seeded.iter_mut().zip(&bounds[..k]) {
        *slot = si;
        if lb < best {
            work.exact += 1;
            best = best.min(exact(si, best));
        }
    }
    for &(lb, si) in bounds[k..].iter() {
        if lb < best && !seeded.contains(&si) {
            work.exact += 1;
            best = best.min(exact(si, best));
        }
    }
    best
}

/// The nearest-sample distances of one pass over G and S: for each ground-truth pose and
/// prefix, min over the first n samples of D(g, s).
pub struct Minima {
    /// Per distinct ground-truth pose, its minimum at each prefix.
    per_distinct: Vec<Vec<f64>>,
    /// How many given ground-truth poses each distinct one stands for.
    multiplicity: Vec<usize>,
    /// Each given ground-truth pose's distinct pose.
    slot: Vec<usize>,
    /// How many prefixes.
    prefixes: usize,
    /// The prunes counted.
    pub work: Work,
}

impl Minima {
    /// C(G, S[..n]) at each prefix: the mean of the minima over the given ground truth.
    pub fn coverage(&self) -> Vec<f64> {
        let n = self.slot.len().max(1) as f64;
        let mut c = vec![0.0; self.prefixes];
        for (v, m) in self.per_distinct.iter().zip(&self.multiplicity) {
            for (a, b) in c.iter_mut().zip(v) {
                for _ in 0..*m {
                    *a += b / n;
                }
            }
        }
        c
    }

    /// The minima at prefix number `k`, one for each ground-truth pose in the order given.
    pub fn per_g(&self, k: usize) -> Vec<f64> {
        self.slot.iter().map(|&d| self.per_distinct[d][k]).collect()
    }
}

/// C(G, S[..n]) for every n in `prefixes` (ascending, clamped to |S|), exact, and the work done.
pub fn coverage(metric: Metric, g: &Set, s: &Set, prefixes: &[usize]) -> (Vec<f64>, Work) {
    let m = minima(metric, g, s, prefixes);
    (m.coverage(), m.work)
}

/// min over S[..n] of D(g, s) for every ground-truth pose g and every n in `prefixes`
/// (ascending, clamped to |S|), exact.
///
/// For each ground-truth pose, S is taken in the segments between prefixes; in each, the
/// candidates of least lower bound (D_C: radial distances; D_I3: edge lengths) are scored first
/// and the rest are skipped where their bound is not below the best so far. D_S has no cheap
/// bound and abandons each comparison early instead.
pub fn minima(metric: Metric, g: &Set, s: &Set, prefixes: &[usize]) -> Minima {
    let ends: Vec<usize> = prefixes
        .iter()
        .map(|p| s.prepared_below((*p).min(s.len())))
        .collect();
    let per_g: Vec<(Vec<f64>, Work)> = (0..g.distinct())
        .into_par_iter()
        .map_init(Vec::new, |bounds, gi| {
            let mut out = Vec::with_capacity(ends.len());
            let mut best = f64::INFINITY;
            let mut work = Work::default();
            let mut lo = 0;
            for &hi in &ends {
                if hi > lo {
                    best = match (metric, &g.poses, &s.poses) {
                        (Metric::Cartesian, Poses::Rigid(gv), Poses::Rigid(sv)) => segment_best(
                            (lo, hi),
                            best,
                            &|si| d_c_lower(&gv[gi], &sv[si]),
                            &|si, _| d_c(&gv[gi], &sv[si]),
                            bounds,
                            &mut work,
                        ),
                        (Metric::InteractionCoordinates, Poses::Rigid(gv), Poses::Rigid(sv)) => {
                            segment_best(
                                (lo, hi),
                                best,
                                &|si| d_i3_lower_fast(&gv[gi], &sv[si]),
                                &|si, b| d_i3_bounded(&gv[gi], &sv[si], b),
                                bounds,
                                &mut work,
                            )
                        }
                        (Metric::ShapeContext, Poses::Context(gv), Poses::Context(sv)) => {
                            segment_best(
                                (lo, hi),
                                best,
                                &|_| 0.0,
                                &|si, b| d_s_bounded(&gv[gi], &sv[si], b),
                                bounds,
                                &mut work,
                            )
                        }
                        _ => panic!("a Set prepared for another metric"),
                    };
                    lo = hi;
                }
                out.push(best);
            }
            (out, work)
        })
        .collect();
    let mut work = Work::default();
    let mut per_distinct = Vec::with_capacity(per_g.len());
    for (v, w) in per_g {
        per_distinct.push(v);
        work.pairs += w.pairs;
        work.exact += w.exact;
    }
    Minima {
        per_distinct,
        multiplicity: g.multiplicity.clone(),
        slot: g.slot.clone(),
        prefixes: prefixes.len(),
        work,
    }
}

/// The same by brute force, every pair scored in full (the oracle of the tests).
pub fn coverage_brute(
    metric: Metric,
    g: &[PosePair],
    s: &[PosePair],
    prefixes: &[usize],
) -> Vec<f64> {
    let d = |a: &PosePair, b: &PosePair| match metric {
        Metric::Cartesian => d_c(&Prepared::new(a), &Prepared::new(b)),
        Metric::InteractionCoordinates => d_i3(&Prepared::new(a), &Prepared::new(b)),
        Metric::ShapeContext => crate::metrics::d_s(&ShapeContext::new(a), &ShapeContext::new(b)),
    };
    prefixes
        .iter()
        .map(|&n| {
            g.iter()
                .map(|a| {
                    s[..n.min(s.len())]
                        .iter()
                        .map(|b| d(a, b))
                        .fold(f64::INFINITY, f64::min)
                })
                .sum::<f64>()
                / g.len() as f64
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;
    use rand::{RngExt, SeedableRng};

    fn jittered(n: usize, seed: u64, amp: f64) -> Vec<PosePair> {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let mut p = pairlift_core::demo::couple(r.random_range(0.0..8.0));
                for x in p.0.iter_mut() {
                    *x += DVec3::new(
                        r.random_range(-amp..amp),
                        r.random_range(-amp..amp),
                        r.random_range(-amp..amp),
                    );
                }
                p
            })
            .collect()
    }

    #[test]
    fn pruned_coverage_equals_brute_force() {
        let mut g = jittered(15, 1, 0.03);
        g.push(g[3]);
        // Repeats as an MCMC run makes them (a rejected step repeats the state), and one far
        // back: each distinct pose is prepared and scored once.
        let mut s = Vec::new();
        for (k, p) in jittered(80, 2, 0.05).into_iter().enumerate() {
            s.extend(std::iter::repeat_n(p, 1 + k % 3));
        }
        s.insert(100, s[5]);
        let prefixes = [10, 61, 100, 101, s.len(), s.len() + 50];
        for m in [
            Metric::Cartesian,
            Metric::InteractionCoordinates,
            Metric::ShapeContext,
        ] {
            let (c, work) = coverage(m, &Set::new(m, &g), &Set::new(m, &s), &prefixes);
            let b = coverage_brute(m, &g, &s, &prefixes);
            for (x, y) in c.iter().zip(&b) {
                assert!((x - y).abs() < 1e-12, "{}: {x} vs {y}", m.name());
            }
            assert!(
                c.windows(2).all(|w| w[0] >= w[1]),
                "more samples never cover worse"
            );
            assert_eq!(work.pairs, 15 * 80);
            // The per-g minima behind it, in the order of G (the repeat of g[3] included).
            let m_ = minima(m, &Set::new(m, &g), &Set::new(m, &s), &prefixes);
            assert_eq!(m_.coverage(), c, "the same arithmetic as coverage");
            for (k, &n) in prefixes.iter().enumerate() {
                let per_g = m_.per_g(k);
                assert_eq!(per_g.len(), g.len());
                for (gi, v) in per_g.iter().enumerate() {
                    let b = coverage_brute(m, &g[gi..=gi], &s, &[n])[0];
                    assert!((v - b).abs() < 1e-12, "{}: g {gi} at {n}", m.name());
                }
                let mean = per_g.iter().sum::<f64>() / g.len() as f64;
                assert!((mean - c[k]).abs() < 1e-12);
            }
            eprintln!(
                "{}: coverage {c:?}, {} of {} pairs scored exactly",
                m.name(),
                work.exact,
                work.pairs
            );
        }
    }
}
