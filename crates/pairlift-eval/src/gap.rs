//! Gap closed (SPEC 8): how far a sample set S goes from its seed towards perfect lifting of
//! the knowledge base,
//!     gap(S) = (C(G, {s0}) - C(G, S)) / (C(G, {s0}) - C(G, O)),
//! with a percentile-bootstrap interval over the ground truth G.
//!
//! The inputs are the per-g minima min over X of D(g, x) for X = {s0}, S and O (one value for
//! each ground-truth pose, in the same order), computed once; a bootstrap replicate draws |G|
//! ground-truth poses with replacement and re-averages the three vectors at the same draws.

use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Bootstrap replicates by default.
pub const REPLICATES: usize = 1000;

/// The random seed of the bootstrap's draws: fixed, so every call with the same |G| and number
/// of replicates uses the same replicates (the same for every density and metric of a protocol).
pub const BOOTSTRAP_SEED: u64 = 0x6761_7063_6c6f_7365;

/// The interval's coverage: 95 %, from the 2.5th and 97.5th percentiles of the replicates.
pub const LEVEL: f64 = 0.95;

/// The gap closed by a sample set, its bootstrap interval, and the three coverages behind it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gap {
    /// gap(S); NaN where C(G, O) is not below C(G, {s0}) (no gap to close).
    pub gap: f64,
    /// The interval's lower end; NaN where a replicate had no gap to close.
    pub lo: f64,
    /// The interval's upper end; NaN as `lo`.
    pub hi: f64,
    /// C(G, {s0}): coverage by the seed alone.
    pub seed: f64,
    /// C(G, S).
    pub samples: f64,
    /// C(G, O): coverage by the oracle set.
    pub oracle: f64,
}

/// The gap closed from per-g minima of the seed, the sample set and the oracle set (each one
/// value a ground-truth pose, aligned), with a [`LEVEL`] percentile-bootstrap interval over
/// `replicates` resamplings of the ground truth (none: the interval is the point itself).
pub fn gap_closed(seed: &[f64], samples: &[f64], oracle: &[f64], replicates: usize) -> Gap {
    let n = seed.len();
    assert!(
        samples.len() == n && oracle.len() == n,
        "per-g minima of different ground truths: {n}, {}, {}",
        samples.len(),
        oracle.len()
    );
    let mean_at = |v: &[f64], at: &mut dyn Iterator<Item = usize>| {
        at.map(|i| v[i]).sum::<f64>() / n.max(1) as f64
    };
    let ratio = |at: &[usize]| {
        let (cs, c, co) = (
            mean_at(seed, &mut at.iter().copied()),
            mean_at(samples, &mut at.iter().copied()),
            mean_at(oracle, &mut at.iter().copied()),
        );
        let den = cs - co;
        (if den > 0.0 { (cs - c) / den } else { f64::NAN }, cs, c, co)
    };
    let all: Vec<usize> = (0..n).collect();
    let (gap, cs, c, co) = ratio(&all);
    let mut out = Gap {
        gap,
        lo: gap,
        hi: gap,
        seed: cs,
        samples: c,
        oracle: co,
    };
    if replicates == 0 || n == 0 || !gap.is_finite() {
        return out;
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(BOOTSTRAP_SEED);
    let mut at = vec![0; n];
    let mut reps = Vec::with_capacity(replicates);
    for _ in 0..replicates {
        for i in at.iter_mut() {
            *i = rng.random_range(0..n);
        }
        reps.push(ratio(&at).0);
    }
    if reps.iter().any(|r| !r.is_finite()) {
        (out.lo, out.hi) = (f64::NAN, f64::NAN);
        return out;
    }
    reps.sort_by(f64::total_cmp);
    let tail = (1.0 - LEVEL) / 2.0;
    (out.lo, out.hi) = (percentile(&reps, tail), percentile(&reps, 1.0 - tail));
    out
}

/// The `q` quantile of sorted values, linear between order statistics (R's type 7).
fn percentile(sorted: &[f64], q: f64) -> f64 {
    let x = q * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x - x.floor());
    match sorted.get(i + 1) {
        Some(next) if f > 0.0 => sorted[i] + f * (next - sorted[i]),
        _ => sorted[i],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_alone_closes_nothing_and_the_oracle_everything() {
        let seed = [0.5, 0.4, 0.7, 0.3, 0.6];
        let oracle = [0.1, 0.2, 0.05, 0.1, 0.3];
        let g0 = gap_closed(&seed, &seed, &oracle, REPLICATES);
        assert_eq!((g0.gap, g0.lo, g0.hi), (0.0, 0.0, 0.0));
        let g1 = gap_closed(&seed, &oracle, &oracle, REPLICATES);
        assert_eq!((g1.gap, g1.lo, g1.hi), (1.0, 1.0, 1.0));
        assert_eq!(g1.samples, g1.oracle);
    }

    #[test]
    fn hand_computed_gap_and_an_interval_around_it() {
        // C(G, {s0}) = 0.5, C(G, O) = 0.1, C(G, S) = 0.3: half the gap closed.
        let seed = [0.4, 0.6, 0.5, 0.5];
        let samples = [0.2, 0.4, 0.3, 0.3];
        let oracle = [0.1, 0.1, 0.0, 0.2];
        let g = gap_closed(&seed, &samples, &oracle, REPLICATES);
        assert!((g.seed - 0.5).abs() < 1e-15);
        assert!((g.samples - 0.3).abs() < 1e-15);
        assert!((g.oracle - 0.1).abs() < 1e-15);
        assert!((g.gap - 0.5).abs() < 1e-12, "{g:?}");
        assert!(g.lo < g.gap && g.gap < g.hi, "{g:?}");
        // Every replicate of these lies between the extreme ratios of single ground-truth poses
        // (0.2/0.3 .. 0.2/0.5 are the tightest and loosest per-g terms).
        assert!(g.lo >= 0.4 - 1e-12 && g.hi <= 2.0 / 3.0 + 1e-12, "{g:?}");
        // The same draws every time.
        assert_eq!(gap_closed(&seed, &samples, &oracle, REPLICATES), g);
    }

    #[test]
    fn an_interval_is_degenerate_when_every_term_is_equal() {
        let n = 37;
        let g = gap_closed(&vec![0.3; n], &vec![0.2; n], &vec![0.1; n], REPLICATES);
        assert!(g.gap.is_finite());
        assert_eq!((g.lo, g.hi), (g.gap, g.gap));
        assert!((g.gap - 0.5).abs() < 1e-12);
    }

    #[test]
    fn no_gap_to_close_is_not_a_number() {
        let g = gap_closed(&[0.2, 0.2], &[0.1, 0.1], &[0.3, 0.2], REPLICATES);
        assert!(g.gap.is_nan() && g.lo.is_nan() && g.hi.is_nan());
        // Some replicates without a gap (here: those drawing the second pose only): no interval.
        let g = gap_closed(&[0.2, 0.2], &[0.1, 0.1], &[0.1, 0.2], REPLICATES);
        assert!((g.gap - 2.0).abs() < 1e-12 && g.lo.is_nan());
    }

    #[test]
    fn percentiles_interpolate() {
        let v = [0.0, 1.0, 2.0, 3.0, 4.0];
        assert_eq!(percentile(&v, 0.0), 0.0);
        assert_eq!(percentile(&v, 1.0), 4.0);
        assert_eq!(percentile(&v, 0.5), 2.0);
        assert!((percentile(&v, 0.025) - 0.1).abs() < 1e-12);
    }
}
