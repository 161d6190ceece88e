//! Convergence diagnostics across chains: rank-normalised split R-hat and bulk effective sample
//! size (Vehtari, Gelman, Simpson, Carpenter, Buerkner 2021), as Stan and ArviZ report them.
//! Written here because no small, maintained Rust crate provides them; the tests check them on
//! chains whose answers are known (iid, shifted, AR(1)).

/// The standard normal quantile function (Acklam's rational approximation, |error| < 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let pl = 0.02425;
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < pl {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - pl {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// Splits each chain in two halves (the odd middle draw dropped), all of the same length.
fn split(chains: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = chains.iter().map(|c| c.len()).min().unwrap_or(0) / 2;
    chains
        .iter()
        .flat_map(|c| [c[..n].to_vec(), c[c.len() - n..].to_vec()])
        .collect()
}

/// Replaces draws by normal scores of their pooled ranks (ties share the average rank).
fn rank_normalize(seqs: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let mut all: Vec<(f64, usize, usize)> = seqs
        .iter()
        .enumerate()
        .flat_map(|(i, s)| s.iter().enumerate().map(move |(j, x)| (*x, i, j)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let s = all.len() as f64;
    let mut out: Vec<Vec<f64>> = seqs.iter().map(|q| vec![0.0; q.len()]).collect();
    let mut k = 0;
    while k < all.len() {
        let mut e = k;
        while e + 1 < all.len() && all[e + 1].0 == all[k].0 {
            e += 1;
        }
        let rank = (k + e) as f64 / 2.0 + 1.0;
        let z = normal_quantile((rank - 0.375) / (s + 0.25));
        for item in &all[k..=e] {
            out[item.1][item.2] = z;
        }
        k = e + 1;
    }
    out
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

fn rhat_of(seqs: &[Vec<f64>]) -> f64 {
    let n = seqs[0].len() as f64;
    let means: Vec<f64> = seqs.iter().map(|s| mean(s)).collect();
    let grand = mean(&means);
    let b = n / (means.len() as f64 - 1.0) * means.iter().map(|m| (m - grand).powi(2)).sum::<f64>();
    let w = mean(
        &seqs
            .iter()
            .zip(&means)
            .map(|(s, m)| s.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0))
            .collect::<Vec<_>>(),
    );
    if w <= 0.0 {
        return if b <= 0.0 { 1.0 } else { f64::INFINITY };
    }
    (((n - 1.0) / n * w + b / n) / w).sqrt()
}

/// Rank-normalised split R-hat of a statistic over chains; NaN with fewer than 4 draws a chain.
pub fn split_rhat(chains: &[Vec<f64>]) -> f64 {
    let s = split(chains);
    if s.len() < 2 || s[0].len() < 2 {
        return f64::NAN;
    }
    rhat_of(&rank_normalize(&s))
}

/// Bulk effective sample size of a statistic over chains (rank-normalised split chains, Geyer's
/// initial monotone sequence); NaN with fewer than 4 draws a chain.
pub fn bulk_ess(chains: &[Vec<f64>]) -> f64 {
    let s = split(chains);
    if s.len() < 2 || s[0].len() < 4 {
        return f64::NAN;
    }
    let z = rank_normalize(&s);
    let m = z.len();
    let n = z[0].len();
    let means: Vec<f64> = z.iter().map(|c| mean(c)).collect();
    // Autocovariance of each sequence at lag t, computed on demand: Geyer's sum stops early.
    let acov = |c: &[f64], mu: f64, t: usize| {
        (0..n - t)
            .map(|i| (c[i] - mu) * (c[i + t] - mu))
            .sum::<f64>()
            / n as f64
    };
    let w = mean(
        &z.iter()
            .zip(&means)
            .map(|(c, mu)| acov(c, *mu, 0) * n as f64 / (n as f64 - 1.0))
            .collect::<Vec<_>>(),
    );
    let grand = mean(&means);
    let b = n as f64 / (m as f64 - 1.0) * means.iter().map(|x| (x - grand).powi(2)).sum::<f64>();
    let var_plus = (n as f64 - 1.0) / n as f64 * w + b / n as f64;
    if var_plus <= 0.0 {
        return f64::NAN;
    }
    let rho = |t: usize| {
        1.0 - (w - mean(
            &z.iter()
                .zip(&means)
                .map(|(c, mu)| acov(c, *mu, t))
                .collect::<Vec<_>>(),
        )) / var_plus
    };
    // Geyer: sum pairs P_k = rho_2k + rho_2k+1 while positive, forced monotone.
    let mut tau = -1.0;
    let mut prev = f64::INFINITY;
    let mut t = 0;
    while t + 1 < n {
        let p = (rho(t) + rho(t + 1)).min(prev);
        if p <= 0.0 {
            break;
        }
        tau += 2.0 * p;
        prev = p;
        t += 2;
    }
    let total = (m * n) as f64;
    (total / tau.max(1.0 / total.log10().max(1.0))).min(total * total.log10().max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_distr::StandardNormal;

    fn chains(k: usize, n: usize, rho: f64, shift: f64) -> Vec<Vec<f64>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        (0..k)
            .map(|c| {
                let mut x = 0.0;
                (0..n)
                    .map(|_| {
                        x = rho * x
                            + (1.0 - rho * rho).sqrt() * rng.sample::<f64, _>(StandardNormal);
                        x + shift * c as f64
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn quantiles() {
        assert!(normal_quantile(0.5).abs() < 1e-9);
        assert!((normal_quantile(0.975) - 1.959963984540054).abs() < 1e-8);
        assert!((normal_quantile(0.001) + 3.090232306167814).abs() < 1e-8);
    }

    #[test]
    fn iid_chains_mix() {
        let c = chains(4, 1000, 0.0, 0.0);
        let r = split_rhat(&c);
        let e = bulk_ess(&c);
        assert!(r < 1.01, "{r}");
        assert!((e - 4000.0).abs() < 600.0, "{e}");
    }

    #[test]
    fn shifted_chains_do_not() {
        assert!(split_rhat(&chains(4, 1000, 0.0, 1.0)) > 1.3);
    }

    #[test]
    fn ar1_ess_matches_theory() {
        // AR(1), rho = 0.9: ESS = N (1 - rho) / (1 + rho) = 4 x 5000 x 0.0526 = 1053.
        let e = bulk_ess(&chains(4, 5000, 0.9, 0.0));
        assert!((e - 1053.0).abs() < 300.0, "{e}");
    }
}
