//! The pair posterior as a [`Model`] over (theta, views), a chain's checkpoint and records, and
//! one chain's block of steps.

use super::kernel::{Kernel, Model, MoveCount, Phase, State};
use crate::likelihood::Dissimilarity;
use crate::pose::Params;
use crate::posterior::{PairEval, PairPosterior};
use crate::prior::JointLimits;
use crate::view::{View, ViewKde};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

impl<L: JointLimits, D: Dissimilarity> Model for PairPosterior<'_, L, D> {
    type Eval = PairEval;
    fn evaluate(&self, theta: &Params, views: &[View], near: Option<&PairEval>) -> PairEval {
        self.evaluate_near(theta, views, near)
    }
    fn evaluate_view(&self, theta: &Params, e: &PairEval, i: usize, v: View) -> PairEval {
        PairPosterior::evaluate_view(self, theta, e, i, v)
    }
    fn log_target(&self, e: &PairEval) -> f64 {
        e.log_target
    }
    fn kde(&self) -> &ViewKde {
        self.kde
    }
    fn look_ahead(
        &self,
        _theta: &Params,
        e: &PairEval,
        proposals: &[View],
    ) -> Vec<crate::likelihood::ViewMatch> {
        PairPosterior::look_ahead(self, e, proposals)
    }
    fn evaluate_view_above(
        &self,
        theta: &Params,
        e: &PairEval,
        i: usize,
        v: View,
        ahead: Option<&crate::likelihood::ViewMatch>,
        floor: f64,
    ) -> Option<PairEval> {
        PairPosterior::evaluate_view_above(self, theta, e, i, v, ahead.copied(), floor)
    }
}

impl<L: JointLimits, D: Dissimilarity> super::jump::DominantView for PairPosterior<'_, L, D> {
    fn dominant_view(&self, e: &PairEval) -> Option<usize> {
        let mut best: Option<usize> = None;
        for (i, m) in e.matches.iter().enumerate() {
            if best.is_none_or(|b| m.l > e.matches[b].l) {
                best = Some(i);
            }
        }
        best
    }
}

/// The random stream of chain `index` under run seed `seed`: ChaCha8, one stream a chain, so
/// output does not depend on how chains are spread over threads.
pub fn chain_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(index as u64);
    r
}

/// A chain's resumable position: its state (theta in the chain's coordinates, see
/// [`crate::pose::Chart`], and views), counts, random stream position and each move type's
/// statistics.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    /// The chain's index.
    pub chain: usize,
    /// The parameters theta in the chain's chart (108 numbers).
    pub theta: Vec<f64>,
    /// Sampling steps taken.
    pub steps: u64,
    /// Steps whose theta move was accepted.
    pub accepted: u64,
    /// ChaCha8 word position of the chain's stream.
    pub word_pos: u128,
    /// The chain's view samples.
    pub views: Vec<View>,
    /// The reference level log f0 of the chain's truncation window.
    pub log_f0: f64,
    /// Each move type's proposals and acceptances (absent in run format 1).
    #[serde(default)]
    pub moves: Vec<MoveCount>,
    /// Warm-up steps done (they are not recorded).
    #[serde(default)]
    pub warmup: u64,
    /// With the latent target (SPEC 6b): the annotation the chain's state explains (its index
    /// in the knowledge base).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub annotation: Option<usize>,
}

/// What a draw of the latent target (SPEC 6b) holds besides theta: its view and annotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LatentDraw {
    /// The annotation the state explains (its index in the knowledge base).
    pub annotation: usize,
    /// The annotation's sequence (its index in the knowledge base's order) and frame.
    pub sequence: usize,
    /// The annotation's frame number.
    pub frame: i64,
    /// The state's view.
    pub view: View,
}

/// One recorded step of one chain.
#[derive(Clone, Debug)]
pub struct Record {
    /// The chain's index.
    pub chain: usize,
    /// The step (1-based, sampling steps only).
    pub step: u64,
    /// Whether the step's theta move was accepted.
    pub accepted: bool,
    /// log prior (eq. 2) of the state.
    pub log_prior: f64,
    /// log L (eq. 5) of the state under its views.
    pub log_likelihood: f64,
    /// log prior + log L.
    pub log_posterior: f64,
    /// Joint positions, float32 as stored (person A's root frame: the gauge).
    pub joints: [[f32; 3]; crate::skeleton::NJ2],
    /// With the latent target: the draw's annotation and view.
    pub latent: Option<LatentDraw>,
}

/// One chain as it moves: its state, its moves' counters, the steps it has taken and its
/// random stream (the parts a block of steps changes).
pub struct Walker {
    /// The chain's index (its random stream and its rows in the run).
    pub index: usize,
    /// Where the chain is: theta, its views and their evaluation.
    pub state: State<PairEval>,
    /// Each move's proposed and accepted counts and its adapted scale.
    pub counts: Vec<MoveCount>,
    /// Sampling steps taken.
    pub steps: u64,
    /// Warm-up steps taken.
    pub warm: u64,
    /// The chain's random stream ([`chain_rng`]).
    pub rng: ChaCha8Rng,
    /// Whether the chain samples the latent target (its records then carry a and v).
    pub latent: bool,
}

impl Walker {
    /// Advances the chain by `n` applications of `kernel`, recording every `thin`-th step; the
    /// first counter's acceptances mark a record accepted.
    pub fn run_block<M, K>(&mut self, model: &M, kernel: &K, n: u64, thin: u64) -> Vec<Record>
    where
        M: Model<Eval = PairEval>,
        K: Kernel<M> + ?Sized,
    {
        let mut out = Vec::with_capacity((n / thin.max(1)) as usize + 1);
        for _ in 0..n {
            self.steps += 1;
            let before = self.counts.first().map_or(0, |c| c.accepted);
            kernel.apply(
                model,
                &mut self.state,
                &mut self.rng,
                self.steps,
                Phase::Sampling,
                &mut self.counts,
            );
            let acc = self.counts.first().map_or(0, |c| c.accepted) > before;
            if self.steps.is_multiple_of(thin.max(1)) {
                let e = &self.state.eval;
                out.push(Record {
                    chain: self.index,
                    step: self.steps,
                    accepted: acc,
                    log_prior: e.prior.log_prior,
                    log_likelihood: e.log_likelihood,
                    log_posterior: e.log_posterior,
                    joints: e.pair.to_stored(),
                    latent: self.latent.then(|| LatentDraw {
                        annotation: e.annotation(),
                        sequence: 0,
                        frame: 0,
                        view: self.state.views[0],
                    }),
                });
            }
        }
        out
    }

    /// Advances the chain by `n` warm-up steps (adapting, recording nothing).
    pub fn warm_up<M, K>(&mut self, model: &M, kernel: &K, n: u64)
    where
        M: Model<Eval = PairEval>,
        K: Kernel<M> + ?Sized,
    {
        for _ in 0..n {
            self.warm += 1;
            kernel.apply(
                model,
                &mut self.state,
                &mut self.rng,
                self.warm,
                Phase::Warmup(self.warm),
                &mut self.counts,
            );
        }
    }
}
