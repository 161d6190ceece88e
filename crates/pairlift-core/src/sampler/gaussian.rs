//! The unbiased Gaussian proposal: theta' = theta + sigma_0 * N(0, I) on the free parameters.

use super::kernel::{Model, Widths as ProposalWidths};
use crate::pose::{NP, NP2, Params, bone_offset};
use crate::skeleton::NJ;

/// Per-parameter proposal widths sigma_0 of one person's 54 parameters, by kind.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Widths {
    /// Root rotation (radians, each of 3 rotation-vector components).
    pub root_rotation: f64,
    /// Root translation (metres).
    pub root_translation: f64,
    /// Swing angles (radians).
    pub swing: f64,
    /// Bone lengths (metres), used only where bone lengths may move.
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

    /// The 108 widths, in parameter order, 0 where `free` holds a parameter fixed.
    pub fn vector(&self, free: &[bool; NP2]) -> [f64; NP2] {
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
        for (w, f) in s.iter_mut().zip(free) {
            if !f {
                *w = 0.0;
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

/// The unbiased Gaussian proposal with fixed widths.
#[derive(Clone, Debug)]
pub struct Gaussian {
    sigma: [f64; NP2],
}

impl Gaussian {
    /// A proposal with these widths on the free parameters.
    pub fn new(w: Widths, free: &[bool; NP2]) -> Self {
        Gaussian {
            sigma: w.vector(free),
        }
    }
}

impl<M: Model> ProposalWidths<M> for Gaussian {
    fn name(&self) -> &'static str {
        "gaussian"
    }
    fn state_dependent(&self) -> bool {
        false
    }
    fn widths(&self, _: &M, _: &Params, _: &M::Eval) -> [f64; NP2] {
        self.sigma
    }
}
