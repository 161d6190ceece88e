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
