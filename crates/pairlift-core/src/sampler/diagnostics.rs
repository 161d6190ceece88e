//! Convergence diagnostics across chains, computed exactly as ArviZ's defaults do (Vehtari,
//! Gelman, Simpson, Carpenter, Buerkner 2021, "Rank-normalization, folding, and localization"):
//!
//! - [`rank_rhat`] is `az.rhat(method="rank")`: the larger of the split R-hat of the
//!   rank-normalised draws and of the rank-normalised folded draws |x - median| (the median of
//!   the split draws).
//! - [`split_rhat`] is the first of those two alone, `az.rhat(method="z_scale")`.
//! - [`bulk_ess`] is `az.ess(method="bulk")`: the ESS of the rank-normalised split chains.
//! - [`tail_ess`] is `az.ess(method="tail")`: the smaller of the ESS of the split indicator chains
//!   1{x <= q05} and 1{x <= q95}, where q05 and q95 are the type-7 quantiles (R's default, what
//!   ArviZ uses) of all chains' draws pooled and unsplit (the middle draw of an odd length
//!   included); an indicator that is constant counts as the number of draws, as in ArviZ.
//!
//! Rank normalisation is ArviZ's: pooled average ranks r of the S split draws, mapped to the
//! normal quantile of (r - 3/8) / (S + 1/4). The ESS is ArviZ's `_ess`: FFT autocovariances,
//! Geyer's initial positive then monotone sequence, tau at least 1 / log10(S). The tests check all
//! four functions against numbers printed by ArviZ itself (`diagnostics_reference.py` next to
//! this file).
//!
//! Conventions shared by all four functions:
//! - Chains of unequal length are truncated to the first `L` draws of each, `L` the length of the
//!   shortest chain (the draws every chain has, at the same iteration); the result is ArviZ's on
//!   that `(chains, L)` array. Draws past `L` are ignored, NaN or not.
//! - NaN is returned for no chains, fewer than 4 draws a chain (`L < 4`), or a NaN among the `L`
//!   draws, as ArviZ does.
//! - Constant input (every draw equal) gives NaN. ArviZ agrees for R-hat (0/0) but reports the
//!   number of draws as the ESS; NaN is returned instead, since a stuck trace has no meaningful
//!   effective sample size (the R package posterior, from the same authors, returns NA there).
//! - Chains each constant but not all equal give R-hat = infinity (no within-chain variance), and
//!   the ESS ArviZ's formulas give, as ArviZ does.
//! - [`split_rhat`] alone is also defined for a single chain (from its two halves); ArviZ and
//!   [`rank_rhat`] give NaN there. ESS is defined for a single chain in both.
//! - Nothing panics: infinite draws are ranked like any other value.
//!
//! Written here because no small, maintained Rust crate provides them.

use std::f64::consts::TAU;

/// The 5% and 95% quantiles whose indicator ESS the tail ESS is (ArviZ's `prob=(0.05, 0.95)`).
const TAIL_PROBS: [f64; 2] = [0.05, 0.95];

/// Evaluates a polynomial with coefficients from the highest power down (Horner).
fn horner(coefficients: &[f64], x: f64) -> f64 {
    coefficients.iter().fold(0.0, |acc, c| acc * x + c)
}

/// The standard normal quantile function, Wichura's AS241 (PPND16, relative error ~1e-16).
//
// The coefficients are quoted with the paper's 20 digits (as in CPython's statistics module);
// the compiler rounds them to the nearest f64.
#[allow(clippy::excessive_precision)]
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 8] = [
        2.5090809287301226727e+3,
        3.3430575583588128105e+4,
        6.7265770927008700853e+4,
        4.5921953931549871457e+4,
        1.3731693765509461125e+4,
        1.9715909503065514427e+3,
        1.3314166789178437745e+2,
        3.3871328727963666080e+0,
    ];
    const B: [f64; 8] = [
        5.2264952788528545610e+3,
        2.8729085735721942674e+4,
        3.9307895800092710610e+4,
        2.1213794301586595867e+4,
        5.3941960214247511077e+3,
        6.8718700749205790830e+2,
        4.2313330701600911252e+1,
        1.0,
    ];
    const C: [f64; 8] = [
        7.74545014278341407640e-4,
        2.27238449892691845833e-2,
        2.41780725177450611770e-1,
        1.27045825245236838258e+0,
        3.64784832476320460504e+0,
        5.76949722146069140550e+0,
        4.63033784615654529590e+0,
        1.42343711074968357734e+0,
    ];
    const D: [f64; 8] = [
        1.05075007164441684324e-9,
        5.47593808499534494600e-4,
        1.51986665636164571966e-2,
        1.48103976427480074590e-1,
        6.89767334985100004550e-1,
        1.67638483018380384940e+0,
        2.05319162663775882187e+0,
        1.0,
    ];
    const E: [f64; 8] = [
        2.01033439929228813265e-7,
        2.71155556874348757815e-5,
        1.24266094738807843860e-3,
        2.65321895265761230930e-2,
        2.96560571828504891230e-1,
        1.78482653991729133580e+0,
        5.46378491116411436990e+0,
        6.65790464350110377720e+0,
    ];
    const F: [f64; 8] = [
        2.04426310338993978564e-15,
        1.42151175831644588870e-7,
        1.84631831751005468180e-5,
        7.86869131145613259100e-4,
        1.48753612908506148525e-2,
        1.36929880922735805310e-1,
        5.99832206555887937690e-1,
        1.0,
    ];
    if p.is_nan() {
        return f64::NAN;
    }
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * horner(&A, r) / horner(&B, r);
    }
    let r = (-(if q <= 0.0 { p } else { 1.0 - p }).ln()).sqrt();
    let x = if r <= 5.0 {
        horner(&C, r - 1.6) / horner(&D, r - 1.6)
    } else {
        horner(&E, r - 5.0) / horner(&F, r - 5.0)
    };
    if q < 0.0 { -x } else { x }
}

/// The first `L` draws of every chain (`L` the shortest length); None if ArviZ would return NaN
/// (no chains, `L < 4`, a NaN among those draws).
fn truncated(chains: &[Vec<f64>]) -> Option<Vec<&[f64]>> {
    let len = chains.iter().map(Vec::len).min()?;
    if len < 4 {
        return None;
    }
    let out: Vec<&[f64]> = chains.iter().map(|c| &c[..len]).collect();
    if out.iter().any(|c| c.iter().any(|x| x.is_nan())) {
        return None;
    }
    Some(out)
}

/// Whether every draw of every chain is the same value.
fn is_constant(chains: &[&[f64]]) -> bool {
    let first = chains[0][0];
    chains.iter().all(|c| c.iter().all(|x| *x == first))
}

/// Splits each chain in two halves of `L / 2` draws (the middle draw of an odd `L` dropped),
/// ordered as ArviZ stacks them: every first half, then every second half.
fn split<T: AsRef<[f64]>>(chains: &[T]) -> Vec<Vec<f64>> {
    let half = chains[0].as_ref().len() / 2;
    let firsts = chains.iter().map(|c| c.as_ref()[..half].to_vec());
    let seconds = chains.iter().map(|c| {
        let c = c.as_ref();
        c[c.len() - half..].to_vec()
    });
    firsts.chain(seconds).collect()
}

/// Replaces draws by normal scores of their pooled ranks (ArviZ's `_z_scale`): ties share the
/// average rank r, and the score is the normal quantile of (r - 3/8) / (S + 1/4) (Blom).
fn z_scale(seqs: &[Vec<f64>]) -> Vec<Vec<f64>> {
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
        let z = normal_quantile((rank - 0.375) / (s - 0.75 + 1.0));
        for item in &all[k..=e] {
            out[item.1][item.2] = z;
        }
        k = e + 1;
    }
    out
}

/// The median of all draws of all sequences (the mean of the two middle ones for an even count).
fn median(seqs: &[Vec<f64>]) -> f64 {
    let mut all: Vec<f64> = seqs.iter().flatten().copied().collect();
    all.sort_by(f64::total_cmp);
    let n = all.len();
    if n % 2 == 1 {
        all[n / 2]
    } else {
        (all[n / 2 - 1] + all[n / 2]) / 2.0
    }
}

/// The type-7 quantile (R's default, ArviZ's `quantile`) of sorted draws, computed in the order
/// of scipy's `mquantiles(alphap=1, betap=1)` so that `x <= q` agrees with ArviZ draw by draw.
fn quantile_type7(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    // scipy's m = alphap + p (1 - alphap - betap) with alphap = betap = 1, exactly 1 - p.
    let m = 1.0 - p;
    let aleph = n as f64 * p + m;
    let k = aleph.clamp(1.0, (n - 1) as f64).floor();
    let gamma = (aleph - k).clamp(0.0, 1.0);
    let k = k as usize;
    (1.0 - gamma) * sorted[k - 1] + gamma * sorted[k]
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// The sample variance (divisor n - 1).
fn variance(x: &[f64]) -> f64 {
    let mu = mean(x);
    x.iter().map(|v| (v - mu).powi(2)).sum::<f64>() / (x.len() as f64 - 1.0)
}

/// ArviZ's `_rhat` of equal-length sequences: sqrt((B / W + n - 1) / n), B = n var(means), W the
/// mean within-sequence variance (inf for W = 0 < B, NaN for W = B = 0).
fn rhat_of(seqs: &[Vec<f64>]) -> f64 {
    let n = seqs[0].len() as f64;
    let means: Vec<f64> = seqs.iter().map(|s| mean(s)).collect();
    let between = n * variance(&means);
    let within = mean(&seqs.iter().map(|s| variance(s)).collect::<Vec<_>>());
    ((between / within + n - 1.0) / n).sqrt()
}

/// In-place iterative radix-2 FFT of (re, im), length a power of two; `inverse` flips the sign
/// of the exponent and does not scale.
fn fft(re: &mut [f64], im: &mut [f64], inverse: bool) {
    let n = re.len();
    let mut j = 0;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let sign = if inverse { 1.0 } else { -1.0 };
    // Twiddles exp(sign 2 pi i k / n), each evaluated directly (no error-accumulating recurrence).
    let twiddles: Vec<(f64, f64)> = (0..n / 2)
        .map(|k| {
            let a = sign * TAU * k as f64 / n as f64;
            (a.cos(), a.sin())
        })
        .collect();
    let mut len = 2;
    while len <= n {
        let step = n / len;
        for start in (0..n).step_by(len) {
            for k in 0..len / 2 {
                let (wr, wi) = twiddles[k * step];
                let (a, b) = (start + k, start + k + len / 2);
                let xr = re[b] * wr - im[b] * wi;
                let xi = re[b] * wi + im[b] * wr;
                re[b] = re[a] - xr;
                im[b] = im[a] - xi;
                re[a] += xr;
                im[a] += xi;
            }
        }
        len <<= 1;
    }
}

/// Autocovariances of a sequence at lags 0..n (divisor n), by FFT as ArviZ's `autocov`.
fn autocov(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let m = (2 * n).next_power_of_two();
    let mu = mean(x);
    let mut re: Vec<f64> = x.iter().map(|v| v - mu).collect();
    re.resize(m, 0.0);
    let mut im = vec![0.0; m];
    fft(&mut re, &mut im, false);
    for (r, i) in re.iter_mut().zip(im.iter_mut()) {
        *r = *r * *r + *i * *i;
        *i = 0.0;
    }
    fft(&mut re, &mut im, true);
    re.truncate(n);
    re.iter().map(|c| c / m as f64 / n as f64).collect()
}

/// ArviZ's `_ess` of equal-length sequences: Geyer's initial positive sequence of the combined
/// autocorrelations, made monotone, with the number of draws for a constant input.
fn ess_of(seqs: &[Vec<f64>]) -> f64 {
    let (lo, hi) = seqs
        .iter()
        .flatten()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(*x), hi.max(*x))
        });
    let m = seqs.len();
    let n = seqs[0].len();
    let size = (m * n) as f64;
    // numpy's finfo(float).resolution, ArviZ's threshold for "constant".
    if hi - lo < 1e-15 {
        return size;
    }
    let acov: Vec<Vec<f64>> = seqs.iter().map(|s| autocov(s)).collect();
    let means: Vec<f64> = seqs.iter().map(|s| mean(s)).collect();
    let nf = n as f64;
    let mean_acov = |t: usize| acov.iter().map(|a| a[t]).sum::<f64>() / m as f64;
    let mean_var = mean_acov(0) * nf / (nf - 1.0);
    let mut var_plus = mean_var * (nf - 1.0) / nf;
    if m > 1 {
        var_plus += variance(&means);
    }
    let rho = |t: usize| 1.0 - (mean_var - mean_acov(t)) / var_plus;

    let mut rho_hat = vec![0.0; n];
    let mut even = 1.0;
    rho_hat[0] = even;
    let mut odd = rho(1);
    rho_hat[1] = odd;
    // Geyer's initial positive sequence.
    let mut t = 1;
    while t + 3 < n && even + odd > 0.0 {
        even = rho(t + 1);
        odd = rho(t + 2);
        if even + odd >= 0.0 {
            rho_hat[t + 1] = even;
            rho_hat[t + 2] = odd;
        }
        t += 2;
    }
    // max_t = t - 2 in ArviZ, which is -1 when the loop did not run; `last` = max_t + 1 >= 0.
    let last = t - 1;
    if even > 0.0 {
        rho_hat[last] = even;
    }
    // Geyer's initial monotone sequence.
    let mut t = 1;
    while t + 3 <= last {
        if rho_hat[t + 1] + rho_hat[t + 2] > rho_hat[t - 1] + rho_hat[t] {
            rho_hat[t + 1] = (rho_hat[t - 1] + rho_hat[t]) / 2.0;
            rho_hat[t + 2] = rho_hat[t + 1];
        }
        t += 2;
    }
    let tau = -1.0 + 2.0 * rho_hat[..last].iter().sum::<f64>() + rho_hat[last];
    let floor = 1.0 / size.log10();
    let tau = if floor > tau { floor } else { tau };
    if rho_hat.iter().any(|r| r.is_nan()) {
        return f64::NAN;
    }
    size / tau
}

/// Rank-normalised split R-hat without folding, `az.rhat(method="z_scale")` (also for 1 chain).
pub fn split_rhat(chains: &[Vec<f64>]) -> f64 {
    match truncated(chains) {
        Some(c) if !is_constant(&c) => rhat_of(&z_scale(&split(&c))),
        _ => f64::NAN,
    }
}

/// ArviZ's default R-hat, `az.rhat(method="rank")`: max of split R-hat of z(x) and z(|x - med|).
pub fn rank_rhat(chains: &[Vec<f64>]) -> f64 {
    let c = match truncated(chains) {
        Some(c) if c.len() >= 2 && !is_constant(&c) => c,
        _ => return f64::NAN,
    };
    let s = split(&c);
    let bulk = rhat_of(&z_scale(&s));
    let med = median(&s);
    let folded: Vec<Vec<f64>> = s
        .iter()
        .map(|q| q.iter().map(|x| (x - med).abs()).collect())
        .collect();
    let tail = rhat_of(&z_scale(&folded));
    // Python's max(bulk, tail), NaN handling included.
    if tail > bulk { tail } else { bulk }
}

/// Bulk effective sample size, `az.ess(method="bulk")`: ESS of the rank-normalised split chains.
pub fn bulk_ess(chains: &[Vec<f64>]) -> f64 {
    match truncated(chains) {
        Some(c) if !is_constant(&c) => ess_of(&z_scale(&split(&c))),
        _ => f64::NAN,
    }
}

/// Tail effective sample size, `az.ess(method="tail")`: min ESS of the 5% and 95% indicators.
pub fn tail_ess(chains: &[Vec<f64>]) -> f64 {
    let c = match truncated(chains) {
        Some(c) if !is_constant(&c) => c,
        _ => return f64::NAN,
    };
    let mut pooled: Vec<f64> = c.iter().flat_map(|x| x.iter().copied()).collect();
    pooled.sort_by(f64::total_cmp);
    let [low, high] = TAIL_PROBS.map(|p| {
        let q = quantile_type7(&pooled, p);
        let indicator: Vec<Vec<f64>> = c
            .iter()
            .map(|x| x.iter().map(|v| f64::from(u8::from(*v <= q))).collect())
            .collect();
        ess_of(&split(&indicator))
    });
    // Python's min(low, high).
    if high < low { high } else { low }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_distr::StandardNormal;

    /// Output of `python3 diagnostics_reference.py` with ArviZ 0.23.4 (numpy 2.4.6, scipy 1.17.1,
    /// Python 3.11.7): (set, az.rhat(method="rank"), az.ess(method="bulk"),
    /// az.ess(method="tail"), az.rhat(method="z_scale"), sum of the draws, first draw).
    #[allow(clippy::type_complexity)]
    const ARVIZ: [(&str, f64, f64, f64, f64, f64, f64); 12] = [
        (
            "iid",
            1.0034434717456522,
            766.1336377373736,
            842.2326098625209,
            0.9980039930371413,
            31.690970557222585,
            -0.028249746095854695,
        ),
        (
            "ar1",
            1.1340909345213315,
            60.97266229032176,
            102.51969571284509,
            1.016798821510731,
            -67.37021689544979,
            -0.00547782865381088,
        ),
        (
            "shifted",
            1.0941220413176729,
            31.509917690037273,
            585.280533464515,
            1.0941220413176729,
            493.88698615428217,
            -0.6410515695262362,
        ),
        (
            "heavy",
            1.0033999984111799,
            799.1006543258416,
            698.1308480180049,
            0.9959652295987232,
            990.5359141958033,
            -1.054890396574789,
        ),
        (
            "unequal_var",
            1.10848916570987,
            769.6315196010687,
            45.053747535701376,
            0.9962519583748223,
            25.284626040026644,
            0.019979106634035845,
        ),
        (
            "volatility",
            1.1127712914384453,
            728.6938759042016,
            159.5822494980335,
            1.0000483089580336,
            -53.407221843079746,
            -0.6520303902270429,
        ),
        (
            "unequal_len",
            1.0126433059572906,
            307.725863365705,
            538.5706848336289,
            1.0126433059572906,
            -50.73232389969609,
            1.3649922974572282,
        ),
        (
            "discrete",
            1.0051295665769018,
            278.67407862538863,
            537.6909758903862,
            1.0051295665769018,
            -204.0,
            -1.0,
        ),
        (
            "capped",
            1.0006919661048657,
            728.9815230510983,
            800.0,
            1.0006919661048657,
            -1377.3767434740091,
            -1.7,
        ),
        (
            "one_chain",
            f64::NAN,
            67.26826321025293,
            127.63679350406481,
            f64::NAN,
            21.07571863232282,
            -0.2557955448738956,
        ),
        (
            "short",
            0.9962810808731726,
            19.265919722494797,
            16.0,
            0.9962810808731726,
            3.7559100690000906,
            -0.11777151165953513,
        ),
        (
            "chain_constant",
            f64::INFINITY,
            10.0,
            10.0,
            f64::INFINITY,
            60.0,
            0.0,
        ),
    ];

    /// (p, scipy.stats.norm.ppf(p)) from the same script (scipy 1.17.1, what ArviZ calls).
    const SCIPY_NORM_PPF: [(f64, f64); 17] = [
        (1e-300, -37.0470962993612),
        (1e-20, -9.262340089798409),
        (1e-10, -6.361340902404056),
        (1e-05, -4.264890793922825),
        (0.001, -3.090232306167813),
        (0.02425, -1.972961051311885),
        (0.05, -1.6448536269514729),
        (0.075, -1.4395314709384563),
        (0.1, -1.2815515655446004),
        (0.3, -0.5244005127080409),
        (0.4999, -0.0002506628300880075),
        (0.5, 0.0),
        (0.7, 0.5244005127080407),
        (0.925, 1.4395314709384563),
        (0.975, 1.959963984540054),
        (0.999, 3.090232306167813),
        (0.9999999999, 6.361340889697422),
    ];

    /// The few lines of `SplitMix64` in diagnostics_reference.py, to draw the same numbers.
    struct SplitMix64(u64);

    impl SplitMix64 {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
            z ^ (z >> 31)
        }

        fn uniform(&mut self) -> f64 {
            ((self.next_u64() >> 11) as f64 + 0.5) * (1.0 / 9007199254740992.0)
        }

        fn normal(&mut self) -> f64 {
            let u1 = self.uniform();
            let u2 = self.uniform();
            (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
        }

        fn normals(&mut self, n: usize) -> Vec<f64> {
            (0..n).map(|_| self.normal()).collect()
        }

        fn ar1(&mut self, n: usize, rho: f64) -> Vec<f64> {
            let s = (1.0 - rho * rho).sqrt();
            let mut x = self.normal();
            let mut out = vec![x];
            for _ in 1..n {
                x = rho * x + s * self.normal();
                out.push(x);
            }
            out
        }
    }

    /// The draws of one test set, as `make` in diagnostics_reference.py.
    fn draws(name: &str) -> Vec<Vec<f64>> {
        let rng = |seed| SplitMix64(seed);
        match name {
            "iid" => {
                let mut g = rng(1);
                (0..4).map(|_| g.normals(200)).collect()
            }
            "ar1" => {
                let mut g = rng(2);
                (0..4).map(|_| g.ar1(200, 0.9)).collect()
            }
            "shifted" => {
                let mut g = rng(3);
                (0..4)
                    .map(|c| (0..200).map(|_| g.normal() + 0.4 * c as f64).collect())
                    .collect()
            }
            "heavy" => {
                let mut g = rng(4);
                (0..4)
                    .map(|_| {
                        let num = g.ar1(200, 0.5);
                        num.iter().map(|a| a / g.normal()).collect()
                    })
                    .collect()
            }
            "unequal_var" => {
                let mut g = rng(5);
                [1.0, 1.0, 1.0, 3.0]
                    .iter()
                    .map(|sd| (0..200).map(|_| sd * g.normal()).collect())
                    .collect()
            }
            "volatility" => {
                let mut g = rng(6);
                (0..4)
                    .map(|_| {
                        let s = g.ar1(200, 0.98);
                        s.iter().map(|v| v.exp() * g.normal()).collect()
                    })
                    .collect()
            }
            "unequal_len" => {
                let mut g = rng(7);
                [200, 203, 199, 250]
                    .iter()
                    .map(|n| g.ar1(*n, 0.5))
                    .collect()
            }
            "discrete" => {
                let mut g = rng(8);
                (0..4)
                    .map(|_| {
                        let x = g.ar1(200, 0.5);
                        x.iter().map(|v| (2.0 * v).floor() / 2.0).collect()
                    })
                    .collect()
            }
            "capped" => {
                let mut g = rng(9);
                (0..4)
                    .map(|_| (0..200).map(|_| g.normal().min(-1.7)).collect())
                    .collect()
            }
            "one_chain" => vec![rng(10).ar1(200, 0.5)],
            "short" => {
                let mut g = rng(11);
                (0..4).map(|_| g.normals(5)).collect()
            }
            "chain_constant" => (0..4).map(|c| vec![c as f64; 10]).collect(),
            _ => unreachable!("{name}"),
        }
    }

    /// |a - b| / |b|; 0 when both are NaN or the same infinity.
    fn rel(a: f64, b: f64) -> f64 {
        if (a.is_nan() && b.is_nan()) || (a.is_infinite() && a == b) {
            0.0
        } else if b == 0.0 {
            a.abs()
        } else {
            (a - b).abs() / b.abs()
        }
    }

    #[test]
    fn quantiles_match_scipy() {
        let mut worst: f64 = 0.0;
        for (p, z) in SCIPY_NORM_PPF {
            let e = rel(normal_quantile(p), z);
            assert!(e < 1e-14, "p = {p}: {} vs scipy {z}", normal_quantile(p));
            worst = worst.max(e);
        }
        eprintln!("max relative difference from scipy's norm.ppf: {worst:e}");
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
        assert_eq!(normal_quantile(1.0), f64::INFINITY);
        assert!(normal_quantile(f64::NAN).is_nan());
    }

    #[test]
    fn generator_matches_the_python_script() {
        for (name, .., sum, first) in ARVIZ {
            let d = draws(name);
            let total: f64 = d.iter().flatten().sum();
            let scale: f64 = d.iter().flatten().map(|x| x.abs()).sum();
            assert!(
                (total - sum).abs() <= 1e-12 * scale,
                "{name}: sum {total} vs {sum}"
            );
            assert!(
                rel(d[0][0], first) <= 1e-15,
                "{name}: {} vs {first}",
                d[0][0]
            );
        }
    }

    /// Every set against ArviZ to 1e-6 relative (measured: max 1.7e-15, with
    /// `cargo test ... matches_arviz -- --nocapture`). Dropping the folded R-hat fails
    /// "unequal_var" (rank R-hat 1.108, unfolded 0.996), tail ESS = bulk ESS fails
    /// "volatility", "unequal_var", "shifted", ...
    #[test]
    fn matches_arviz() {
        let mut worst = (0.0, "");
        for (name, rhat, bulk, tail, zrhat, ..) in ARVIZ {
            let d = draws(name);
            let mut ours = vec![
                ("rank_rhat", rank_rhat(&d), rhat),
                ("bulk_ess", bulk_ess(&d), bulk),
                ("tail_ess", tail_ess(&d), tail),
            ];
            if d.len() >= 2 {
                ours.push(("split_rhat", split_rhat(&d), zrhat));
            } else {
                // ArviZ wants two chains; split_rhat also takes one chain's two halves.
                assert!(zrhat.is_nan() && split_rhat(&d).is_finite());
            }
            for (what, got, want) in ours {
                let e = rel(got, want);
                assert!(
                    e <= 1e-6,
                    "{name} {what}: {got} vs ArviZ {want} (rel {e:e})"
                );
                if e > worst.0 {
                    worst = (e, name);
                }
            }
        }
        eprintln!(
            "max relative difference from ArviZ: {:e} ({})",
            worst.0, worst.1
        );
    }

    #[test]
    fn folding_catches_unequal_variances() {
        // Equal means, one chain three times wider: only the folded R-hat sees it.
        let d = draws("unequal_var");
        assert!(split_rhat(&d) < 1.01, "{}", split_rhat(&d));
        assert!(rank_rhat(&d) > 1.05, "{}", rank_rhat(&d));
    }

    #[test]
    fn tail_ess_differs_from_bulk_ess() {
        for name in ["volatility", "unequal_var"] {
            let d = draws(name);
            let (b, t) = (bulk_ess(&d), tail_ess(&d));
            assert!(t < 0.5 * b, "{name}: tail {t}, bulk {b}");
        }
    }

    #[test]
    fn unequal_lengths_use_the_first_draws_of_the_shortest_length() {
        let d = draws("unequal_len");
        let mut cut: Vec<Vec<f64>> = d.iter().map(|c| c[..199].to_vec()).collect();
        for f in [rank_rhat, split_rhat, bulk_ess, tail_ess] {
            assert_eq!(f(&d).to_bits(), f(&cut).to_bits());
        }
        // Draws past the shortest length are not looked at, NaN or not.
        let mut longer = d.clone();
        longer[3].push(f64::NAN);
        assert_eq!(rank_rhat(&longer).to_bits(), rank_rhat(&d).to_bits());
        cut[0].truncate(3);
        assert!(bulk_ess(&cut).is_nan());
    }

    #[test]
    fn degenerate_input_gives_nan_without_panicking() {
        let all = |d: &[Vec<f64>]| [rank_rhat(d), split_rhat(d), bulk_ess(d), tail_ess(d)];
        // Constant: ArviZ gives R-hat NaN and ESS = the number of draws (40); NaN here.
        assert!(
            all(&[vec![2.5; 10], vec![2.5; 10], vec![2.5; 10], vec![2.5; 10]])
                .iter()
                .all(|x| x.is_nan())
        );
        // Fewer than 4 draws a chain (ArviZ: NaN).
        let mut g = SplitMix64(12);
        assert!(
            all(&[g.normals(3), g.normals(3)])
                .iter()
                .all(|x| x.is_nan())
        );
        // A NaN among the draws (ArviZ: NaN).
        let mut d = vec![g.normals(50), g.normals(50)];
        d[1][7] = f64::NAN;
        assert!(all(&d).iter().all(|x| x.is_nan()));
        // No chains, or empty ones.
        assert!(all(&[]).iter().all(|x| x.is_nan()));
        assert!(all(&[vec![], vec![]]).iter().all(|x| x.is_nan()));
        // One chain: no rank R-hat (ArviZ: NaN), but ESS.
        let one = [g.normals(50)];
        assert!(rank_rhat(&one).is_nan() && bulk_ess(&one).is_finite());
        // Infinite draws are ranked like others (ArviZ returns finite values too).
        let mut d = vec![g.normals(50), g.normals(50)];
        d[0][3] = f64::INFINITY;
        d[1][9] = f64::NEG_INFINITY;
        assert!(all(&d).iter().all(|x| x.is_finite()), "{:?}", all(&d));
    }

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
    fn iid_chains_mix() {
        let c = chains(4, 1000, 0.0, 0.0);
        let r = rank_rhat(&c);
        let e = bulk_ess(&c);
        assert!(r < 1.01, "{r}");
        assert!((e - 4000.0).abs() < 600.0, "{e}");
        assert!((tail_ess(&c) - 4000.0).abs() < 1000.0, "{}", tail_ess(&c));
    }

    #[test]
    fn shifted_chains_do_not() {
        assert!(split_rhat(&chains(4, 1000, 0.0, 1.0)) > 1.3);
        assert!(rank_rhat(&chains(4, 1000, 0.0, 1.0)) > 1.3);
    }

    #[test]
    fn ar1_ess_matches_theory() {
        // AR(1), rho = 0.9: ESS = N (1 - rho) / (1 + rho) = 4 x 5000 x 0.0526 = 1053.
        let e = bulk_ess(&chains(4, 5000, 0.9, 0.0));
        assert!((e - 1053.0).abs() < 300.0, "{e}");
    }
}
