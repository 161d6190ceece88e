//! The posterior of eq. 1 and its truncation (eq. 11, SPEC 7), in log space.

/// The paper's truncation constant c.
pub const C: f64 = 100.0;

/// The truncation window of eq. 11 about the seed's log density.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Truncation {
    /// log f0, the seed's log posterior.
    pub log_f0: f64,
    /// log c.
    pub log_c: f64,
}

impl Truncation {
    /// The window for a seed of log density `log_f0` and constant `c` (> 1).
    pub fn new(log_f0: f64, c: f64) -> Self {
        Truncation {
            log_f0,
            log_c: c.ln(),
        }
    }

    /// log f-bar: -infinity below log f0 - log c, clamped to log f0 + log c above.
    pub fn apply(&self, log_post: f64) -> f64 {
        if log_post.is_nan() || log_post < self.log_f0 - self.log_c {
            f64::NEG_INFINITY
        } else {
            log_post.min(self.log_f0 + self.log_c)
        }
    }
}

/// log f(theta | D) up to a constant: log prior + log likelihood.
pub fn log_posterior(log_prior: f64, log_likelihood: f64) -> f64 {
    if log_prior == f64::NEG_INFINITY || log_likelihood == f64::NEG_INFINITY {
        f64::NEG_INFINITY
    } else {
        log_prior + log_likelihood
    }
}

use crate::likelihood::{Dissimilarity, Likelihood, ViewMatch};
use crate::pose::{Params, fk};
use crate::prior::{JointLimits, PhysicalPrior, PriorEval};
use crate::skeleton::PosePair;
use crate::view::View;

/// Everything one evaluation of the pair posterior found.
#[derive(Clone, Debug)]
pub struct PairEval {
    /// The pair's joint positions.
    pub pair: PosePair,
    pub prior: PriorEval,
    /// log L; -infinity where the pair has no local frame.
    pub log_likelihood: f64,
    /// log prior + log L, untruncated.
    pub log_posterior: f64,
    /// The truncated log density the chain targets (eq. 11).
    pub log_target: f64,
    /// Each view sample's best annotation.
    pub matches: Vec<ViewMatch>,
}

/// The truncated pair posterior of eq. 11 over a fixed set of view samples.
///
/// The views are fixed for a chain ("common random views"): a fresh draw at each evaluation
/// makes log L a noisy estimate (its spread on salsa is hundreds of nats against a truncation
/// window of +-4.6), which freezes a pseudo-marginal chain; fixed views make the target a
/// deterministic function, so plain Metropolis-Hastings is exact for it, and different chains
/// draw different views.
pub struct PairPosterior<'a, L: JointLimits, D: Dissimilarity> {
    pub prior: &'a PhysicalPrior<L>,
    pub likelihood: &'a Likelihood<'a, D>,
    pub views: Vec<View>,
    /// `None`: no likelihood term (prior only, as in the paper's Fig. 6a).
    pub use_likelihood: bool,
    pub truncation: Option<Truncation>,
}

impl<L: JointLimits, D: Dissimilarity> PairPosterior<'_, L, D> {
    /// Evaluates the posterior at parameters `theta`.
    pub fn evaluate(&self, theta: &Params) -> PairEval {
        self.evaluate_near(theta, &[])
    }

    /// As [`PairPosterior::evaluate`], each view's search starting from the best annotation of
    /// a nearby state (`near`, e.g. the chain's current state): faster, the same result.
    pub fn evaluate_near(&self, theta: &Params, near: &[ViewMatch]) -> PairEval {
        let pair = fk(theta);
        let prior = self.prior.evaluate(&pair, theta);
        let mut matches = Vec::with_capacity(self.views.len());
        let log_likelihood = if !self.use_likelihood {
            0.0
        } else if prior.log_prior == f64::NEG_INFINITY {
            f64::NEG_INFINITY
        } else {
            let mut hints = [0usize; 64];
            let nh = near.len().min(hints.len());
            for (h, m) in hints.iter_mut().zip(&near[..nh]) {
                *h = m.best;
            }
            self.likelihood
                .log_likelihood_from(&pair, &self.views, &hints[..nh], &mut matches)
                .unwrap_or(f64::NEG_INFINITY)
        };
        let log_posterior = log_posterior(prior.log_prior, log_likelihood);
        let log_target = match self.truncation {
            Some(t) => t.apply(log_posterior),
            None => log_posterior,
        };
        PairEval {
            pair,
            prior,
            log_likelihood,
            log_posterior,
            log_target,
            matches,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncation_clamps_and_cuts() {
        let t = Truncation::new(-500.0, C);
        let w = C.ln();
        assert_eq!(t.apply(-500.0 - w - 1e-9), f64::NEG_INFINITY);
        assert_eq!(t.apply(-500.0 - w), -500.0 - w);
        assert_eq!(t.apply(-480.0), -500.0 + w);
        assert_eq!(t.apply(-501.0), -501.0);
        assert_eq!(t.apply(f64::NAN), f64::NEG_INFINITY);
        assert_eq!(log_posterior(f64::NEG_INFINITY, 3.0), f64::NEG_INFINITY);
    }
}
