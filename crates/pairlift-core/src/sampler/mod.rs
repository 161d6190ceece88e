//! Metropolis-Hastings (sec. 5, eq. 10): a target and a proposal behind two traits, one chain's
//! step, and the chain statistics.

pub mod diagnostics;
pub mod gaussian;
pub mod pair;
pub mod run;
pub mod velocity;

use rand::{Rng, RngExt};

/// A log density to sample, with whatever its evaluation found (the cache).
pub trait Target {
    type State: Clone;
    type Cache: Clone;
    /// The log target density at `x` (-infinity: density zero) and the evaluation's cache.
    fn evaluate(&self, x: &Self::State) -> (f64, Self::Cache);
    /// The same as [`Target::evaluate`], given the cache of a nearby state to start from
    /// (a speed-up only; the result must not depend on it).
    fn evaluate_near(&self, x: &Self::State, near: &Self::Cache) -> (f64, Self::Cache) {
        let _ = near;
        self.evaluate(x)
    }
}

/// A proposal Q(x' | x). State-dependent proposals derive per-state data (`Aux`, e.g. the
/// velocity-biased variances) from the state and its cache, so that the chain can compute the
/// Hastings term Q(x | x') / Q(x' | x) from both ends.
pub trait Proposal<T: Target> {
    type Aux: Clone;
    /// The proposal's data at state `x`.
    fn aux(&self, target: &T, x: &T::State, cache: &T::Cache) -> Self::Aux;
    /// Draws x' ~ Q(. | x).
    fn draw<R: Rng + ?Sized>(&self, x: &T::State, aux: &Self::Aux, rng: &mut R) -> T::State;
    /// log Q(to | from) up to a constant shared by all states.
    fn log_q(&self, to: &T::State, from: &T::State, aux_from: &Self::Aux) -> f64;
}

/// One chain's current state with everything derived from it.
#[derive(Clone, Debug)]
pub struct ChainState<S, C, A> {
    pub x: S,
    pub log_target: f64,
    pub cache: C,
    pub aux: A,
    /// Steps taken.
    pub steps: u64,
    /// Proposals accepted.
    pub accepted: u64,
}

impl<S: Clone, C: Clone, A: Clone> ChainState<S, C, A> {
    /// Starts a chain at `x`.
    pub fn start<T, P>(target: &T, proposal: &P, x: S) -> Self
    where
        T: Target<State = S, Cache = C>,
        P: Proposal<T, Aux = A>,
    {
        let (log_target, cache) = target.evaluate(&x);
        let aux = proposal.aux(target, &x, &cache);
        ChainState {
            x,
            log_target,
            cache,
            aux,
            steps: 0,
            accepted: 0,
        }
    }

    /// The acceptance rate so far.
    pub fn acceptance(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.accepted as f64 / self.steps as f64
        }
    }
}

/// One Metropolis-Hastings step (eq. 10); returns whether the proposal was accepted.
pub fn step<T, P, R>(
    target: &T,
    proposal: &P,
    s: &mut ChainState<T::State, T::Cache, P::Aux>,
    rng: &mut R,
) -> bool
where
    T: Target,
    P: Proposal<T>,
    R: Rng + ?Sized,
{
    s.steps += 1;
    let y = proposal.draw(&s.x, &s.aux, rng);
    // The uniform is drawn every step, so the random stream does not depend on the outcome.
    let u: f64 = rng.random();
    let (lt, cache) = target.evaluate_near(&y, &s.cache);
    if lt == f64::NEG_INFINITY || lt.is_nan() {
        return false;
    }
    let aux = proposal.aux(target, &y, &cache);
    let log_alpha =
        lt - s.log_target + proposal.log_q(&s.x, &y, &aux) - proposal.log_q(&y, &s.x, &s.aux);
    if u.ln() < log_alpha {
        s.x = y;
        s.log_target = lt;
        s.cache = cache;
        s.aux = aux;
        s.accepted += 1;
        true
    } else {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::StandardNormal;

    /// A 1-D standard normal target.
    struct Normal;
    impl Target for Normal {
        type State = f64;
        type Cache = ();
        fn evaluate(&self, x: &f64) -> (f64, ()) {
            (-0.5 * x * x, ())
        }
    }

    /// A state-dependent Gaussian proposal: sigma(x) = 0.3 + 0.8 |x|.
    struct Widening {
        hastings: bool,
    }
    impl<T: Target<State = f64>> Proposal<T> for Widening {
        type Aux = f64;
        fn aux(&self, _: &T, x: &f64, _: &T::Cache) -> f64 {
            0.3 + 0.8 * x.abs()
        }
        fn draw<R: Rng + ?Sized>(&self, x: &f64, sigma: &f64, rng: &mut R) -> f64 {
            x + sigma * rng.sample::<f64, _>(StandardNormal)
        }
        fn log_q(&self, to: &f64, from: &f64, sigma: &f64) -> f64 {
            if !self.hastings {
                return 0.0;
            }
            -(to - from).powi(2) / (2.0 * sigma * sigma) - sigma.ln()
        }
    }

    fn moments(hastings: bool) -> (f64, f64) {
        let p = Widening { hastings };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(42);
        let mut s = ChainState::start(&Normal, &p, 0.0);
        let n = 200_000;
        let (mut m1, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            step(&Normal, &p, &mut s, &mut rng);
            m1 += s.x;
            m2 += s.x * s.x;
        }
        (m1 / n as f64, m2 / n as f64 - (m1 / n as f64).powi(2))
    }

    #[test]
    fn a_state_dependent_proposal_recovers_the_target() {
        // Mean 0 and variance 1 within 0.05 (the chain's standard errors are about 0.01).
        let (mean, var) = moments(true);
        assert!(
            mean.abs() < 0.05 && (var - 1.0).abs() < 0.05,
            "mean {mean}, var {var}"
        );
    }

    #[test]
    fn dropping_the_hastings_term_is_wrong() {
        // Without Q(x|x')/Q(x'|x) the wide proposals far out are over-accepted: the variance inflates.
        let (mean, var) = moments(false);
        assert!(mean.abs() < 0.1, "mean {mean}");
        assert!(
            (var - 1.0).abs() > 0.2,
            "variance {var} should be off without the Hastings term"
        );
    }
}
