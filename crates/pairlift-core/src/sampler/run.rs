//! K chains from one or more seeds, advanced in parallel in blocks; each block's records reach a
//! [`Sink`] in chain order, so the output is the same for any number of threads.

use super::gaussian::{Gaussian, Widths};
use super::pair::{Checkpoint, Record, chain_rng, run_block};
use super::velocity::{VelocityBiased, VelocitySettings};
use super::{ChainState, Proposal};
use crate::likelihood::{Dissimilarity, Likelihood};
use crate::pose::{NP2, Params};
use crate::posterior::{C, PairEval, PairPosterior, Truncation};
use crate::prior::{JointLimits, PhysicalPrior};
use crate::view::{View, ViewKde};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// Which proposal the chains use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProposalKind {
    /// The velocity-biased proposal of eq. 12 (the paper's default with a likelihood).
    Velocity,
    /// The unbiased Gaussian proposal.
    Gaussian,
}

/// Everything a run needs besides its data.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampleSettings {
    pub chains: usize,
    /// Steps a chain.
    pub steps: u64,
    /// Steps a chain between writes and checkpoints.
    pub block: u64,
    /// Record every `thin`-th step.
    pub thin: u64,
    /// View samples m a likelihood (fixed per chain).
    pub views: usize,
    pub seed: u64,
    /// Truncation constant c of eq. 11.
    pub c: f64,
    pub proposal: ProposalKind,
    /// Widths of the Gaussian proposal.
    pub widths: Widths,
    pub velocity: VelocitySettings,
    /// Sample the prior alone (no likelihood), as in the paper's Fig. 6(a).
    pub prior_only: bool,
    /// The likelihood bandwidth sigma_l the chains use.
    pub sigma_l: f64,
    /// The likelihood's 2D dissimilarity (runs from before it was a setting used d_I).
    #[serde(default)]
    pub dissimilarity: crate::likelihood::DissimilarityKind,
}

impl Default for SampleSettings {
    fn default() -> Self {
        SampleSettings {
            chains: 2,
            steps: 1000,
            block: 100,
            thin: 1,
            views: 16,
            seed: 1,
            c: C,
            proposal: ProposalKind::Velocity,
            widths: Widths::DEFAULT,
            velocity: VelocitySettings::default(),
            prior_only: false,
            sigma_l: crate::likelihood::SIGMA_L,
            dissimilarity: crate::likelihood::DissimilarityKind::InteractionCoordinates,
        }
    }
}

/// What a run reports after each block.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Steps taken by every chain together.
    pub steps: u64,
    /// Steps asked for, all chains together.
    pub total: u64,
    pub accepted: u64,
}

/// Where a run's output goes (the run folder, in pairlift-io).
pub trait Sink {
    /// Receives one block: records in chain order, then every chain's checkpoint.
    fn block(&mut self, records: &[Record], checkpoints: &[Checkpoint]) -> Result<(), String>;
}

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("seed {seed} has density zero under chain {chain}'s views: {why}")]
    SeedDensityZero {
        seed: usize,
        chain: usize,
        why: String,
    },
    #[error("no seeds: a run needs at least one seed pose-pair")]
    NoSeeds,
    #[error("resume: {0}")]
    Resume(String),
    #[error("writing the run: {0}")]
    Sink(String),
}

/// One chain's final figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ChainSummary {
    pub chain: usize,
    pub steps: u64,
    pub accepted: u64,
    pub acceptance: f64,
    pub log_f0: f64,
    pub seed_index: usize,
}

struct Chain<'a, L: JointLimits, D: Dissimilarity, A> {
    index: usize,
    target: PairPosterior<'a, L, D>,
    state: ChainState<Params, PairEval, A>,
    rng: ChaCha8Rng,
    log_f0: f64,
}

fn seed_density_why(e: &PairEval) -> String {
    if e.prior.log_prior == f64::NEG_INFINITY {
        format!(
            "{} joints break their limits (more than 8)",
            e.prior.n_invalid
        )
    } else if e.log_likelihood == f64::NEG_INFINITY {
        "its local frame is undefined (pelvises coincide or backbones along the pelvis line)".into()
    } else {
        "log density is not finite".into()
    }
}

/// Runs the chains; `resume` continues from checkpoints. Stops early (after a whole block) when
/// `stop` is set. Returns each chain's summary.
#[allow(clippy::too_many_arguments)]
pub fn run<L: JointLimits, D: Dissimilarity>(
    prior: &PhysicalPrior<L>,
    likelihood: &Likelihood<'_, D>,
    kde: &ViewKde,
    seeds: &[Params],
    settings: &SampleSettings,
    resume: Option<&[Checkpoint]>,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Vec<ChainSummary>, RunError> {
    match (settings.proposal, settings.prior_only) {
        (ProposalKind::Gaussian, _) | (_, true) => run_with(
            prior,
            likelihood,
            kde,
            seeds,
            settings,
            resume,
            sink,
            stop,
            progress,
            &Gaussian::new(settings.widths),
        ),
        (ProposalKind::Velocity, false) => {
            let p = VelocityBiased::new(settings.velocity);
            run_with(
                prior, likelihood, kde, seeds, settings, resume, sink, stop, progress, &p,
            )
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_with<'a, L, D, P>(
    prior: &'a PhysicalPrior<L>,
    likelihood: &'a Likelihood<'a, D>,
    kde: &ViewKde,
    seeds: &[Params],
    settings: &SampleSettings,
    resume: Option<&[Checkpoint]>,
    sink: &mut dyn Sink,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
    proposal: &P,
) -> Result<Vec<ChainSummary>, RunError>
where
    L: JointLimits,
    D: Dissimilarity,
    P: for<'t> Proposal<PairPosterior<'a, L, D>> + Sync,
    <P as Proposal<PairPosterior<'a, L, D>>>::Aux: Send,
{
    if seeds.is_empty() {
        return Err(RunError::NoSeeds);
    }
    let make_target = |views: Vec<View>, trunc: Option<Truncation>| PairPosterior {
        prior,
        likelihood,
        views,
        use_likelihood: !settings.prior_only,
        truncation: trunc,
    };
    let mut chains: Vec<Chain<'a, L, D, P::Aux>> = Vec::with_capacity(settings.chains);
    for index in 0..settings.chains {
        let seed_index = index % seeds.len();
        let chain = match resume {
            None => {
                let mut rng = chain_rng(settings.seed, index);
                let m = if settings.prior_only {
                    0
                } else {
                    settings.views
                };
                let views: Vec<View> = (0..m).map(|_| kde.sample(&mut rng)).collect();
                let e = make_target(views.clone(), None).evaluate(&seeds[seed_index]);
                if !e.log_posterior.is_finite() {
                    return Err(RunError::SeedDensityZero {
                        seed: seed_index,
                        chain: index,
                        why: seed_density_why(&e),
                    });
                }
                let target = make_target(views, Some(Truncation::new(e.log_posterior, settings.c)));
                let state = ChainState::start(&target, proposal, seeds[seed_index]);
                Chain {
                    index,
                    target,
                    state,
                    rng,
                    log_f0: e.log_posterior,
                }
            }
            Some(cps) => {
                let cp = cps
                    .iter()
                    .find(|c| c.chain == index)
                    .ok_or_else(|| RunError::Resume(format!("no checkpoint for chain {index}")))?;
                if cp.theta.len() != NP2 {
                    return Err(RunError::Resume(format!(
                        "chain {index}: {} parameters, 108 expected",
                        cp.theta.len()
                    )));
                }
                let theta = Params(std::array::from_fn(|k| cp.theta[k]));
                let target = make_target(
                    cp.views.clone(),
                    Some(Truncation::new(cp.log_f0, settings.c)),
                );
                let mut state = ChainState::start(&target, proposal, theta);
                state.steps = cp.steps;
                state.accepted = cp.accepted;
                let mut rng = chain_rng(settings.seed, index);
                rng.set_word_pos(cp.word_pos);
                Chain {
                    index,
                    target,
                    state,
                    rng,
                    log_f0: cp.log_f0,
                }
            }
        };
        chains.push(chain);
    }
    let total = settings.steps * settings.chains as u64;
    let seed_of = |i: usize| i % seeds.len();
    loop {
        let done = chains[0].state.steps;
        if done >= settings.steps || stop.load(Ordering::SeqCst) {
            break;
        }
        let n = settings.block.max(1).min(settings.steps - done);
        let blocks: Vec<Vec<Record>> = chains
            .par_iter_mut()
            .map(|c| {
                run_block(
                    &c.target,
                    proposal,
                    &mut c.state,
                    &mut c.rng,
                    c.index,
                    n,
                    settings.thin,
                )
            })
            .collect();
        let records: Vec<Record> = blocks.into_iter().flatten().collect();
        let cps: Vec<Checkpoint> = chains
            .iter()
            .map(|c| Checkpoint {
                chain: c.index,
                theta: c.state.x.0.to_vec(),
                steps: c.state.steps,
                accepted: c.state.accepted,
                word_pos: c.rng.get_word_pos(),
                views: c.target.views.clone(),
                log_f0: c.log_f0,
            })
            .collect();
        sink.block(&records, &cps).map_err(RunError::Sink)?;
        progress(&Progress {
            steps: chains.iter().map(|c| c.state.steps).sum(),
            total,
            accepted: chains.iter().map(|c| c.state.accepted).sum(),
        });
    }
    Ok(chains
        .iter()
        .map(|c| ChainSummary {
            chain: c.index,
            steps: c.state.steps,
            accepted: c.state.accepted,
            acceptance: c.state.acceptance(),
            log_f0: c.log_f0,
            seed_index: seed_of(c.index),
        })
        .collect())
}

/// A sink that keeps every record in memory (for library use and tests; a run folder streams).
#[derive(Default)]
pub struct VecSink {
    pub records: Vec<Record>,
    pub checkpoints: Vec<Checkpoint>,
}

impl Sink for VecSink {
    fn block(&mut self, records: &[Record], checkpoints: &[Checkpoint]) -> Result<(), String> {
        self.records.extend_from_slice(records);
        self.checkpoints = checkpoints.to_vec();
        Ok(())
    }
}
