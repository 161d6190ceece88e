//! The pair posterior as a sampling target, and K chains run in parallel in blocks.

use super::{ChainState, Proposal, Target, step};
use crate::likelihood::Dissimilarity;
use crate::pose::Params;
use crate::posterior::{PairEval, PairPosterior};
use crate::prior::JointLimits;
use crate::view::View;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

impl<L: JointLimits, D: Dissimilarity> Target for PairPosterior<'_, L, D> {
    type State = Params;
    type Cache = PairEval;
    fn evaluate(&self, x: &Params) -> (f64, PairEval) {
        let e = PairPosterior::evaluate(self, x);
        (e.log_target, e)
    }
    fn evaluate_near(&self, x: &Params, near: &PairEval) -> (f64, PairEval) {
        let e = PairPosterior::evaluate_near(self, x, &near.matches);
        (e.log_target, e)
    }
}

/// The random stream of chain `index` under run seed `seed`: ChaCha8, one stream a chain, so
/// output does not depend on how chains are spread over threads.
pub fn chain_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(index as u64);
    r
}

/// A chain's resumable position: its state, counts, random stream position and its views.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    pub chain: usize,
    pub theta: Vec<f64>,
    pub steps: u64,
    pub accepted: u64,
    /// ChaCha8 word position of the chain's stream.
    pub word_pos: u128,
    pub views: Vec<View>,
    /// The seed's log posterior under this chain's views (log f0).
    pub log_f0: f64,
}

/// One recorded step of one chain.
#[derive(Clone, Debug)]
pub struct Record {
    pub chain: usize,
    pub step: u64,
    pub accepted: bool,
    pub log_prior: f64,
    pub log_likelihood: f64,
    pub log_posterior: f64,
    /// Joint positions, float32 as stored.
    pub joints: [[f32; 3]; crate::skeleton::NJ2],
}

/// Advances one chain by `n` steps, recording every `thin`-th step.
pub fn run_block<T, P>(
    target: &T,
    proposal: &P,
    state: &mut ChainState<Params, PairEval, P::Aux>,
    rng: &mut ChaCha8Rng,
    chain: usize,
    n: u64,
    thin: u64,
) -> Vec<Record>
where
    T: Target<State = Params, Cache = PairEval>,
    P: Proposal<T>,
{
    let mut out = Vec::with_capacity((n / thin.max(1)) as usize + 1);
    for _ in 0..n {
        let acc = step(target, proposal, state, rng);
        if state.steps % thin.max(1) == 0 {
            let e = &state.cache;
            out.push(Record {
                chain,
                step: state.steps,
                accepted: acc,
                log_prior: e.prior.log_prior,
                log_likelihood: e.log_likelihood,
                log_posterior: e.log_posterior,
                joints: e.pair.0.map(|p| [p.x as f32, p.y as f32, p.z as f32]),
            });
        }
    }
    out
}
