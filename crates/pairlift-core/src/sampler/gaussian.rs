//! The unbiased Gaussian proposal: theta' = theta + sigma_0 * N(0, I), per-parameter sigma_0.

use super::{Proposal, Target};
use crate::pose::{NP, NP2, Params, bone_offset};
use crate::skeleton::NJ;
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

/// Per-parameter proposal widths sigma_0 of one person's 54 parameters, by kind.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Widths {
    /// Root rotation (radians, each of 3 rotation-vector components).
    pub root_rotation: f64,
    /// Root translation (metres).
    pub root_translation: f64,
    /// Swing angles (radians).
    pub swing: f64,
    /// Bone lengths (metres).
    pub length: f64,
}

impl Widths {
    /// pairlift's defaults in SPEC units (chosen by the mixing study in docs/sampler.md).
    pub const DEFAULT: Widths = Widths {
        root_rotation: 0.01,
        root_translation: 0.005,
        swing: 0.02,
        length: 0.002,
    };

    /// The 108 widths, in parameter order.
    pub fn vector(&self) -> [f64; NP2] {
        let mut s = [0.0; NP2];
        for p in 0..2 {
            let o = p * NP;
            s[o..o + 3].fill(self.root_rotation);
            s[o + 3..o + 6].fill(self.root_translation);
            for c in 1..NJ {
                let b = o + bone_offset(c);
                s[b] = self.swing;
                s[b + 1] = self.swing;
                s[b + 2] = self.length;
            }
        }
        s
    }

    /// The same widths scaled by `k`.
    pub fn scaled(&self, k: f64) -> Widths {
        Widths {
            root_rotation: self.root_rotation * k,
            root_translation: self.root_translation * k,
            swing: self.swing * k,
            length: self.length * k,
        }
    }
}

/// Draws theta + sigma * z for per-parameter sigma.
pub fn draw_diag<R: Rng + ?Sized>(x: &Params, sigma: &[f64; NP2], rng: &mut R) -> Params {
    let mut y = *x;
    for (v, s) in y.0.iter_mut().zip(sigma) {
        *v += s * rng.sample::<f64, _>(StandardNormal);
    }
    y
}

/// log N(to; from, diag sigma^2) without the constant.
pub fn log_q_diag(to: &Params, from: &Params, sigma: &[f64; NP2]) -> f64 {
    to.0.iter()
        .zip(&from.0)
        .zip(sigma)
        .map(|((a, b), s)| -(a - b).powi(2) / (2.0 * s * s) - s.ln())
        .sum()
}

/// The unbiased Gaussian proposal with fixed widths.
#[derive(Clone, Debug)]
pub struct Gaussian {
    sigma: [f64; NP2],
}

impl Gaussian {
    /// A proposal with these widths.
    pub fn new(w: Widths) -> Self {
        Gaussian { sigma: w.vector() }
    }
}

impl<T: Target<State = Params>> Proposal<T> for Gaussian {
    type Aux = ();
    fn aux(&self, _: &T, _: &Params, _: &T::Cache) {}
    fn draw<R: Rng + ?Sized>(&self, x: &Params, _: &(), rng: &mut R) -> Params {
        draw_diag(x, &self.sigma, rng)
    }
    fn log_q(&self, to: &Params, from: &Params, _: &()) -> f64 {
        log_q_diag(to, from, &self.sigma)
    }
}
