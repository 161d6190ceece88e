//! Coverage C(G, S) = mean over g of min over s of D(g, s) (eq. 13), exact, at several prefix
//! lengths of S in one pass (1k, 10k, 100k samples), pruned by exact lower bounds and early
//! abandoning, parallel over G.

use crate::metrics::{Prepared, ShapeContext, d_c, d_c_lower, d_i3, d_i3_bounded, d_s_bounded};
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
}

/// Poses prepared once for a metric.
pub enum Set {
    Rigid(Vec<Prepared>),
    Context(Vec<ShapeContext>),
}

impl Set {
    /// Prepares poses for `metric` (in parallel).
    pub fn new(metric: Metric, poses: &[PosePair]) -> Self {
        match metric {
            Metric::ShapeContext => Set::Context(poses.par_iter().map(ShapeContext::new).collect()),
            _ => Set::Rigid(poses.par_iter().map(Prepared::new).collect()),
        }
    }

    /// How many poses.
    pub fn len(&self) -> usize {
        match self {
            Set::Rigid(v) => v.len(),
            Set::Context(v) => v.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Prunes counted by a coverage run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Work {
    pub pairs: u64,
    pub exact: u64,
}

/// C(G, S[..n]) for every n in `prefixes` (ascending, clamped to |S|), exact, and the work done.
pub fn coverage(metric: Metric, g: &Set, s: &Set, prefixes: &[usize]) -> (Vec<f64>, Work) {
    let per_g: Vec<(Vec<f64>, Work)> = (0..g.len())
        .into_par_iter()
        .map(|gi| {
            let mut out = Vec::with_capacity(prefixes.len());
            let mut best = f64::INFINITY;
            let mut work = Work::default();
            let mut next = 0;
            for si in 0..s.len() {
                while next < prefixes.len() && prefixes[next] <= si {
                    out.push(best);
                    next += 1;
                }
                work.pairs += 1;
                let d = match (metric, g, s) {
                    (Metric::Cartesian, Set::Rigid(gv), Set::Rigid(sv)) => {
                        if d_c_lower(&gv[gi], &sv[si]) >= best {
                            continue;
                        }
                        work.exact += 1;
                        d_c(&gv[gi], &sv[si])
                    }
                    (Metric::InteractionCoordinates, Set::Rigid(gv), Set::Rigid(sv)) => {
                        // The edge-length bound costs about what the exact value does here, so
                        // the exact value is computed with early abandoning instead.
                        work.exact += 1;
                        d_i3_bounded(&gv[gi], &sv[si], best)
                    }
                    (Metric::ShapeContext, Set::Context(gv), Set::Context(sv)) => {
                        work.exact += 1;
                        d_s_bounded(&gv[gi], &sv[si], best)
                    }
                    _ => panic!("a Set prepared for another metric"),
                };
                if d < best {
                    best = d;
                }
            }
            while out.len() < prefixes.len() {
                out.push(best);
            }
            (out, work)
        })
        .collect();
    let n = per_g.len().max(1) as f64;
    let mut c = vec![0.0; prefixes.len()];
    let mut work = Work::default();
    for (v, w) in &per_g {
        for (a, b) in c.iter_mut().zip(v) {
            *a += b / n;
        }
        work.pairs += w.pairs;
        work.exact += w.exact;
    }
    (c, work)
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
        let g = jittered(15, 1, 0.03);
        let s = jittered(120, 2, 0.05);
        let prefixes = [10, 60, 120];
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
                c[0] >= c[1] && c[1] >= c[2],
                "more samples never cover worse"
            );
            assert_eq!(work.pairs, 15 * 120);
            eprintln!(
                "{}: coverage {c:?}, {} of {} pairs scored exactly",
                m.name(),
                work.exact,
                work.pairs
            );
        }
    }
}
