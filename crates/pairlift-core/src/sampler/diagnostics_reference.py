#!/usr/bin/env python3
"""Reference values for the tests in diagnostics.rs, computed by ArviZ itself.

    python3 -m pip install numpy arviz
    python3 crates/pairlift-core/src/sampler/diagnostics_reference.py           # the table
    python3 crates/pairlift-core/src/sampler/diagnostics_reference.py --draws   # and the draws

The draws come from a tiny explicit generator (SplitMix64 -> uniform in (0, 1) -> Box-Muller)
that the Rust test `reference::draws` replicates line by line, so both sides see the same
numbers without a RNG library. For each set the script prints ArviZ's default diagnostics:
az.rhat(method="rank"), az.ess(method="bulk"), az.ess(method="tail"), plus
az.rhat(method="z_scale") (what `split_rhat` computes), and a checksum of the draws (their sum
and the first draw) with which the Rust test checks it generated the same data.

Chains of unequal length are truncated to their first `min(len)` draws before ArviZ sees them,
the convention diagnostics.rs documents.
"""

import math
import sys
import warnings

import arviz as az
import numpy as np
from scipy.stats import norm

MASK = (1 << 64) - 1


class SplitMix64:
    """SplitMix64 (Steele, Lea, Flood 2014); the Rust test has the same few lines."""

    def __init__(self, seed):
        self.state = seed & MASK

    def next_u64(self):
        self.state = (self.state + 0x9E3779B97F4A7C15) & MASK
        z = self.state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
        return z ^ (z >> 31)

    def uniform(self):
        """Uniform in (0, 1): the top 53 bits, offset by half a step."""
        return ((self.next_u64() >> 11) + 0.5) * (1.0 / 9007199254740992.0)

    def normal(self):
        """One Box-Muller normal from two uniforms (the sine half is discarded)."""
        u1 = self.uniform()
        u2 = self.uniform()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(math.tau * u2)


def ar1(g, n, rho):
    """A stationary AR(1) with unit marginal variance, started from its stationary law."""
    s = math.sqrt(1.0 - rho * rho)
    x = g.normal()
    out = [x]
    for _ in range(n - 1):
        x = rho * x + s * g.normal()
        out.append(x)
    return out


def make(name):
    """The draws of one test set: a list of chains (lists of floats)."""
    if name == "iid":
        g = SplitMix64(1)
        return [[g.normal() for _ in range(200)] for _ in range(4)]
    if name == "ar1":
        g = SplitMix64(2)
        return [ar1(g, 200, 0.9) for _ in range(4)]
    if name == "shifted":
        g = SplitMix64(3)
        return [[g.normal() + 0.4 * c for _ in range(200)] for c in range(4)]
    if name == "heavy":
        # Cauchy draws (a ratio of two normals), AR(1)-correlated through the numerator.
        g = SplitMix64(4)
        out = []
        for _ in range(4):
            num = ar1(g, 200, 0.5)
            out.append([a / g.normal() for a in num])
        return out
    if name == "unequal_var":
        # Equal means (0), standard deviations 1, 1, 1, 3: the bulk R-hat stays near 1, the
        # folded one does not.
        g = SplitMix64(5)
        sd = [1.0, 1.0, 1.0, 3.0]
        return [[sd[c] * g.normal() for _ in range(200)] for c in range(4)]
    if name == "volatility":
        # x = exp(s) e with s a slow AR(1) (rho 0.98, sd 1) and e iid: the sign is iid, so the
        # bulk mixes well, but the tails (where exp(s) is large) come in long runs: tail ESS is
        # far below bulk ESS.
        g = SplitMix64(6)
        out = []
        for _ in range(4):
            s = ar1(g, 200, 0.98)
            out.append([math.exp(v) * g.normal() for v in s])
        return out
    if name == "unequal_len":
        # Lengths 200, 203, 199, 250: truncated to the first 199 (odd, so the split drops the
        # middle draw).
        g = SplitMix64(7)
        return [ar1(g, n, 0.5) for n in (200, 203, 199, 250)]
    if name == "discrete":
        # Heavy ties: an AR(1) rounded to halves.
        g = SplitMix64(8)
        return [[math.floor(2.0 * v) / 2.0 for v in ar1(g, 200, 0.5)] for _ in range(4)]
    if name == "capped":
        # min(z, -1.7): over 95% of the draws tie at the maximum, so the 95% quantile indicator
        # is constant (ArviZ then counts its ESS as the number of draws).
        g = SplitMix64(9)
        return [[min(g.normal(), -1.7) for _ in range(200)] for _ in range(4)]
    if name == "one_chain":
        # ESS is defined for a single chain; ArviZ's rank R-hat wants two.
        g = SplitMix64(10)
        return [ar1(g, 200, 0.5)]
    if name == "short":
        # 4 chains x 5 draws, the fewest ArviZ accepts, odd.
        g = SplitMix64(11)
        return [[g.normal() for _ in range(5)] for _ in range(4)]
    if name == "chain_constant":
        # Each chain constant, at 0, 1, 2, 3: no within-chain variance, R-hat = inf.
        return [[float(c)] * 10 for c in range(4)]
    raise KeyError(name)


# Probabilities at which `normal_quantile` is checked against scipy's norm.ppf (what ArviZ uses).
QUANTILE_PROBS = [1e-300, 1e-20, 1e-10, 1e-5, 0.001, 0.02425, 0.05, 0.075, 0.1, 0.3, 0.4999,
                  0.5, 0.7, 0.925, 0.975, 0.999, 1.0 - 1e-10]

NAMES = [
    "iid",
    "ar1",
    "shifted",
    "heavy",
    "unequal_var",
    "volatility",
    "unequal_len",
    "discrete",
    "capped",
    "one_chain",
    "short",
    "chain_constant",
]


def scalar(x):
    return float(np.asarray(x))


def rust(x):
    """A float as a Rust literal (repr is the shortest round-trip form)."""
    if math.isnan(x):
        return "f64::NAN"
    if math.isinf(x):
        return "f64::INFINITY" if x > 0 else "f64::NEG_INFINITY"
    r = repr(x)
    return r if ("." in r or "e" in r) else r + ".0"


def main():
    warnings.filterwarnings("ignore")
    show_draws = "--draws" in sys.argv
    print(f"// arviz {az.__version__}, numpy {np.__version__}")
    print("// (name, rank R-hat, bulk ESS, tail ESS, z_scale R-hat, sum of draws, first draw)")
    for name in NAMES:
        chains = make(name)
        n = min(len(c) for c in chains)
        ary = np.array([c[:n] for c in chains], dtype=float)
        if show_draws:
            print(f"// {name}: {ary.shape}")
            for c in ary:
                print("//   " + " ".join(repr(float(v)) for v in c))
        rhat = scalar(az.rhat(ary, method="rank"))
        bulk = scalar(az.ess(ary, method="bulk"))
        tail = scalar(az.ess(ary, method="tail"))
        zrhat = scalar(az.rhat(ary, method="z_scale"))
        total = math.fsum(v for c in chains for v in c)
        print(
            f'("{name}", {rust(rhat)}, {rust(bulk)}, {rust(tail)}, {rust(zrhat)}, '
            f"{rust(total)}, {rust(chains[0][0])}),"
        )
    print("// (p, scipy.stats.norm.ppf(p))")
    for p in QUANTILE_PROBS:
        print(f"({rust(p)}, {rust(float(norm.ppf(p)))}),")


if __name__ == "__main__":
    main()
