//! K chains from one or more seeds, advanced in parallel in blocks; each block's records reach a
//! [`Sink`] step by step, chain by chain within a step, so the output is the same for any
//! number of threads and any block size.

use super::clip::{ClipSettings, clip_move};
use super::gaussian::{Gaussian, Widths};
use super::jump::{
    JumpMove, JumpSettings, PoolEntry, PoolSeed, PoolSize, lifted_pool, refined_seed,
};
use super::kernel::{Cycle, DiagonalMove, MoveCount, State, ViewMoves};
use super::latent::{
    AnnotationJump, AnnotationWalk, DepthSlide, DescriptorIndex, GraphStats, LatentSettings, Lifts,
    NeighbourGraph, ReAnchor, Reflections,
};
use super::pair::{Checkpoint, Record, Walker, chain_rng};
use super::velocity::{VelocityBiased, VelocitySettings};
use crate::likelihood::{Dissimilarity, Likelihood};
use crate::pose::{Chart, NP2, Params, Skeleton, free_mask};
use crate::posterior::{C, PairEval, PairPosterior, Target, Truncation, reference_level};
use crate::prior::{JointLimits, PhysicalPrior};
use crate::view::{View, ViewKde};
use rayon::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Which proposal the chains use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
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
    /// Chains; chain k starts from seed k mod the seeds given.
    pub chains: usize,
    /// Steps a chain.
    pub steps: u64,
    /// Steps a chain between writes and checkpoints.
    pub block: u64,
    /// Record every `thin`-th step.
    pub thin: u64,
    /// View samples m a likelihood (auxiliary variables of each chain, SPEC 6).
    pub views: usize,
    /// Random seed; with the chain index it fixes every random stream.
    pub seed: u64,
    /// Truncation constant c of eq. 11.
    pub c: f64,
    /// The theta proposal.
    pub proposal: ProposalKind,
    /// Widths of the Gaussian proposal.
    pub widths: Widths,
    /// The velocity-biased proposal of eq. 12.
    pub velocity: VelocitySettings,
    /// Sample the prior alone (no likelihood), as in the paper's Fig. 6(a).
    pub prior_only: bool,
    /// The likelihood bandwidth sigma_l the chains use.
    pub sigma_l: f64,
    /// The likelihood's 2D dissimilarity (runs from before it was a setting used d_I).
    #[serde(default)]
    pub dissimilarity: crate::likelihood::DissimilarityKind,
    /// Whether the view samples move (auxiliary variables) or stay as drawn (run format 1).
    #[serde(default = "ViewsMode::format1")]
    pub views_mode: ViewsMode,
    /// How the truncation's reference level log f0 is set (run format 1: the chain's views).
    #[serde(default = "Reference::format1")]
    pub reference: Reference,
    /// With [`Reference::BestView`]: how much worse (in the dissimilarity's units, d_I by
    /// default) than the seed's best view a state's best view may match at the reference level.
    #[serde(default)]
    pub reference_margin: f64,
    /// Evaluations with which each seed is first refined on the density (0: none): a compass
    /// search on log prior + l against the seed's best-matching annotation
    /// ([`super::jump::refine_on_annotation`]), so that the reference level is that of a seed
    /// that explains an annotation as well as it can.
    #[serde(default)]
    pub refine_seed: usize,
    /// Search every view to its best annotation at every step, even where the chain's
    /// decisions need only the views that count in L-hat (the same samples, slower: for
    /// tests and benchmarks of [`crate::likelihood::Resolve::Contributing`]).
    #[serde(default)]
    pub exhaustive: bool,
    /// The view moves (with auxiliary views).
    #[serde(default)]
    pub view_moves: ViewMoveSettings,
    /// The jump move ([`super::jump`]).
    #[serde(default = "JumpSettings::off")]
    pub jump: JumpSettings,
    /// The clip-following move ([`super::clip`]).
    #[serde(default = "ClipSettings::off")]
    pub clip: ClipSettings,
    /// Warm-up steps a chain before sampling: proposal scales adapt, nothing is recorded, then
    /// the scales are frozen (run format 1 had none).
    #[serde(default)]
    pub warmup: u64,
    /// Let bone lengths move within this many metres of the seed's (the paper's translation
    /// along the bone); `None` (the default): each person's bones stay the seed's.
    #[serde(default)]
    pub bone_tolerance: Option<f64>,
    /// The joint target: SPEC 6's max over annotations, or SPEC 6b's latent annotation (run
    /// folders from before the setting read as max).
    #[serde(default)]
    pub target: Target,
    /// Sampler v3's moves on the latent target ([`super::latent`]).
    #[serde(default)]
    pub latent: LatentSettings,
}

/// The default reference margin (d_I units): see docs/sampler.md for the study that set it.
pub const REFERENCE_MARGIN: f64 = 0.01;

/// Whether a chain's view samples move.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum ViewsMode {
    /// Views are auxiliary variables of the chain with their own moves: the theta-marginal is
    /// the paper's view-marginalised posterior (SPEC 6).
    Auxiliary,
    /// Views are drawn once a chain and kept (pairlift 0.1's sampler).
    Frozen,
}

impl ViewsMode {
    fn format1() -> Self {
        ViewsMode::Frozen
    }
}

/// The reference level log f0 of eq. 11 ([`crate::posterior::reference_level`] computes the
/// best-view one).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Reference {
    /// log prior(seed) + max_v l(seed, v) - log m, the same for every chain.
    BestView,
    /// The seed's log posterior under the chain's own first views (pairlift 0.1).
    ChainViews,
}

impl Reference {
    fn format1() -> Self {
        Reference::ChainViews
    }
}

/// Settings of the view moves.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewMoveSettings {
    /// A sweep over all views every this many steps.
    pub every: u64,
    /// Probability of a fresh KDE draw (else a local step).
    pub independence: f64,
    /// Local step widths, radians, one drawn at random a move.
    pub scales: Vec<f64>,
}

impl Default for ViewMoveSettings {
    fn default() -> Self {
        ViewMoveSettings {
            every: 5,
            independence: 0.5,
            scales: vec![0.003, 0.03, 0.3],
        }
    }
}

impl SampleSettings {
    /// How far the chains' searches go: only the views that count in L-hat, unless the run
    /// asks for every view (`exhaustive`) or its velocity proposal reads every view's best
    /// annotation (D* as eq. 12 writes it).
    pub fn resolve(&self) -> crate::likelihood::Resolve {
        use crate::likelihood::Resolve;
        let every_view_d_star = self.proposal == ProposalKind::Velocity
            && !self.prior_only
            && self.velocity.d_star == super::velocity::DStar::EveryView;
        if self.exhaustive || every_view_d_star {
            Resolve::Every
        } else {
            Resolve::Contributing
        }
    }
}

impl Default for SampleSettings {
    fn default() -> Self {
        SampleSettings {
            chains: 2,
            steps: 1000,
            block: 100,
            thin: 1,
            // m = 4: per second of sampling it closed as much of the gap as m = 1 and twice as
            // much as m = 16, on two seeds (docs/performance.md).
            views: 4,
            seed: 1,
            c: C,
            proposal: ProposalKind::Velocity,
            widths: Widths::DEFAULT,
            velocity: VelocitySettings::default(),
            prior_only: false,
            sigma_l: crate::likelihood::SIGMA_L,
            dissimilarity: crate::likelihood::DissimilarityKind::InteractionCoordinates,
            views_mode: ViewsMode::Auxiliary,
            reference: Reference::BestView,
            reference_margin: REFERENCE_MARGIN,
            refine_seed: 0,
            exhaustive: false,
            view_moves: ViewMoveSettings::default(),
            bone_tolerance: None,
            warmup: 500,
            clip: ClipSettings::default(),
            jump: JumpSettings::default(),
            target: Target::Max,
            latent: LatentSettings::default(),
        }
    }
}

impl SampleSettings {
    /// The settings `pairlift sample` runs with when given no flags: sampler v3 (the latent
    /// target of SPEC 6b, its one view and its moves), otherwise [`SampleSettings::default`].
    pub fn latent_target() -> Self {
        SampleSettings {
            views: 1,
            target: Target::Latent,
            ..SampleSettings::default()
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
    /// Accepted theta moves of every chain together.
    pub accepted: u64,
}

/// Where a run's output goes (the run folder, in pairlift-io).
pub trait Sink {
    /// Receives one block: its records (by step, then chain), then every chain's checkpoint
    /// after it; a sink that keeps the run commits the two together.
    fn block(&mut self, records: &[Record], checkpoints: &[Checkpoint]) -> Result<(), SinkError>;
}

/// Why a run could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The seed is outside the density (a chain could not start).
    #[error("seed {seed} has density zero under chain {chain}'s views: {why}")]
    SeedDensityZero {
        /// Index of the seed.
        seed: usize,
        /// Index of the chain.
        chain: usize,
        /// Which part of the density is zero.
        why: String,
    },
    /// No seed was given.
    #[error("no seeds: a run needs at least one seed pose-pair")]
    NoSeeds,
    #[error("resume: no checkpoint for chain {chain}")]
    /// A resumed run lacks a chain's checkpoint.
    NoCheckpoint {
        /// The chain.
        chain: usize,
    },
    #[error("resume: chain {chain}: {found} parameters, {NP2} expected")]
    /// A checkpoint's theta has the wrong length.
    ParameterCount {
        /// The chain.
        chain: usize,
        /// Parameters in the checkpoint.
        found: usize,
    },
    #[error(
        "resume: chain {chain}: the checkpoint does not hold the latent target's one view and \
         annotation of this knowledge base (a checkpoint of another run or target)"
    )]
    /// A latent-target checkpoint without its annotation and one view, or with an annotation
    /// past the knowledge base.
    LatentCheckpoint {
        /// The chain.
        chain: usize,
    },
    #[error(
        "resume: chain {chain}: the checkpoint's move statistics do not match this run's moves \
         (a checkpoint of another sampler version)"
    )]
    /// A checkpoint's moves are not this run's.
    OtherMoves {
        /// The chain.
        chain: usize,
    },
    /// (chain, step, warm-up steps) of the first chain and of one at another moment.
    #[error(
        "resume: chain {} is at step {} (warm-up {}), chain {} at step {} (warm-up {}): the \
         checkpoints are not of one moment of the run",
        first.0, first.1, first.2, odd.0, odd.1, odd.2
    )]
    NotOneMoment {
        /// (chain, steps, warm-up steps) of the first chain.
        first: (usize, u64, u64),
        /// (chain, steps, warm-up steps) of a chain at another moment.
        odd: (usize, u64, u64),
    },
    /// A shard's chains are not chains of the run.
    #[error("chains {start}..{end} asked for, the run has chains 0..{chains}")]
    ChainRange {
        /// The first chain asked for.
        start: usize,
        /// One past the last.
        end: usize,
        /// The run's chains.
        chains: usize,
    },
    /// (The sink's error is the source: `{:#}` shows it after this.)
    #[error("writing the run")]
    Sink(#[source] SinkError),
}

/// Why a [`Sink`] could not take a block (its source kept: the file, the I/O error).
pub type SinkError = Box<dyn std::error::Error + Send + Sync>;

/// One chain's final figures.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ChainSummary {
    /// The chain's index.
    pub chain: usize,
    /// Sampling steps taken.
    pub steps: u64,
    /// Accepted theta moves.
    pub accepted: u64,
    /// Accepted over proposed theta moves.
    pub acceptance: f64,
    /// The reference level log f0 of the chain's truncation window.
    pub log_f0: f64,
    /// The seed the chain started from.
    pub seed_index: usize,
    /// Each move type's proposals and acceptances.
    pub moves: Vec<MoveCount>,
    /// Entries of the chain's jump pool (0 without jumps).
    pub jump_pool: usize,
    /// With the latent target: its annotation graph's size and components before linking.
    pub annotation_graph: Option<GraphStats>,
}

struct Chain<'a, L: JointLimits, D: Dissimilarity> {
    seed_index: usize,
    target: PairPosterior<'a, L, D>,
    walker: Walker,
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
    } else if e.log_reference == f64::NEG_INFINITY {
        "person B's root rotation vector is longer than pi (not in the gauge of pose::gauge_params)"
            .into()
    } else {
        "log density is not finite".into()
    }
}

/// The kernel of a run: the theta move (velocity-biased or Gaussian) every step, the
/// clip-following move every `clip.every` steps, the jump move over `pool` every `jump.every`
/// steps, then, with moving views, a sweep of view moves every `view_moves.every` steps. The
/// theta move's counter comes first (a record's `accepted`).
pub fn kernel_for<'k, 'a, L: JointLimits, D: Dissimilarity>(
    settings: &SampleSettings,
    pool: Vec<PoolEntry>,
    latent: Option<(Arc<NeighbourGraph>, Arc<DescriptorIndex>, Arc<Lifts>)>,
) -> Cycle<'k, PairPosterior<'a, L, D>>
where
    'a: 'k,
{
    if let Some((graph, index, lifts)) = latent {
        return latent_kernel(settings, graph, index, lifts);
    }
    let free = free_mask(settings.bone_tolerance.is_some());
    let cycle = match (settings.proposal, settings.prior_only) {
        (ProposalKind::Gaussian, _) | (_, true) => {
            Cycle::new().with(DiagonalMove::new(Gaussian::new(settings.widths, &free)), 1)
        }
        (ProposalKind::Velocity, false) => Cycle::new().with(
            DiagonalMove::new(VelocityBiased::new(settings.velocity, &free)),
            1,
        ),
    };
    let cycle = if settings.clip.every > 0 && !settings.prior_only {
        cycle.with(clip_move(&settings.clip, &free), settings.clip.every)
    } else {
        cycle
    };
    let cycle = if settings.jump.every > 0 && !settings.prior_only {
        let j = &settings.jump;
        let sigma = settings.widths.scaled(j.width_scale).vector(&free);
        cycle.with(JumpMove::new(pool, sigma, j.view_width), j.every)
    } else {
        cycle
    };
    if settings.views_mode == ViewsMode::Auxiliary && !settings.prior_only {
        let v = &settings.view_moves;
        cycle.with(ViewMoves::new(v.independence, v.scales.clone()), v.every)
    } else {
        cycle
    }
}

/// Sampler v3's kernel on the latent target (SPEC 6b): the theta move every step (its D* the
/// state's annotation), the view moves on the one view, then the annotation walk over `graph`,
/// the re-anchoring (its candidates sought in `index`), the jumps between `lifts`, the depth
/// reflections and the depth slide, each every so many steps as the settings' `latent` field
/// says (0: never). The clip and jump moves of the max target are not part of it.
pub fn latent_kernel<'k, 'a, L: JointLimits, D: Dissimilarity>(
    settings: &SampleSettings,
    graph: Arc<NeighbourGraph>,
    index: Arc<DescriptorIndex>,
    lifts: Arc<Lifts>,
) -> Cycle<'k, PairPosterior<'a, L, D>>
where
    'a: 'k,
{
    let free = free_mask(settings.bone_tolerance.is_some());
    let cycle = match settings.proposal {
        ProposalKind::Gaussian => {
            Cycle::new().with(DiagonalMove::new(Gaussian::new(settings.widths, &free)), 1)
        }
        ProposalKind::Velocity => Cycle::new().with(
            DiagonalMove::new(VelocityBiased::new(settings.velocity, &free)),
            1,
        ),
    };
    let v = &settings.view_moves;
    let cycle = cycle.with(ViewMoves::new(v.independence, v.scales.clone()), v.every);
    let l = &settings.latent;
    let never = u64::MAX;
    let every = |n: u64| if n == 0 { never } else { n };
    cycle
        .with(
            AnnotationWalk::new(graph.clone()),
            every(l.annotation_every),
        )
        .with(
            match l.reanchor_pool {
                0 => ReAnchor::new(l.reanchor_candidates),
                pool => ReAnchor::among(l.reanchor_candidates, index, pool),
            },
            every(l.reanchor_every),
        )
        .with(
            AnnotationJump::new(lifts, graph, &free),
            every(l.jump_every),
        )
        .with(Reflections::new(), every(l.reflect_every))
        .with(DepthSlide::new(l.slide_width), every(l.slide_every))
}

/// The latent target's lifts for its annotation jumps: `n` annotations spread evenly over the
/// knowledge base, each lifted ([`super::jump::lift_annotation`]) to `skeleton` in `chart`, kept
/// where its level log prior + l is at least `floor` (inside the truncation window).
/// Deterministic, and the same for every chain of the seed.
pub fn latent_lifts<L: JointLimits, D: Dissimilarity>(
    prior: &PhysicalPrior<L>,
    likelihood: &Likelihood<'_, D>,
    (skeleton, chart): (&Skeleton, &Chart),
    n: usize,
    floor: f64,
) -> Lifts {
    let total = likelihood.knowledge().len();
    let picks: Vec<usize> = (0..n.min(total))
        .map(|i| i * total / n.min(total))
        .collect();
    let found: Vec<Option<(usize, PoolEntry)>> = picks
        .par_iter()
        .map(|&k| {
            let (entry, level) =
                super::jump::lift_annotation(prior, likelihood, k, skeleton, chart)?;
            (level >= floor).then_some((k, entry))
        })
        .collect();
    Lifts::new(found.into_iter().flatten().collect())
}

/// The density a run samples (eqs. 1-11): the physical prior, the likelihood over the
/// knowledge base and the view density.
pub struct Density<'a, L: JointLimits, D: Dissimilarity> {
    /// The physical prior (eq. 2, SPEC 7).
    pub prior: &'a PhysicalPrior<L>,
    /// The likelihood of a pose-pair under views (eqs. 5-8).
    pub likelihood: &'a Likelihood<'a, D>,
    /// The density of the annotations' views (SPEC 6).
    pub kde: &'a ViewKde,
}

/// What belongs to this session of a run: the checkpoints it resumes from (`None` for a new
/// run), where its samples go, the flag that stops it (after a whole block), whom to tell of
/// its progress.
pub struct Session<'a> {
    /// Every chain's checkpoint to continue from, or `None` to start at the seeds.
    pub resume: Option<&'a [Checkpoint]>,
    /// Takes each block's records and checkpoints.
    pub sink: &'a mut dyn Sink,
    /// Set to stop the run after the block under way.
    pub stop: &'a AtomicBool,
    /// Called after every block.
    pub progress: &'a mut dyn FnMut(&Progress),
}

/// Runs the chains from seeds (parameters in the gauge of [`crate::pose::gauge_params`]) on
/// `density`, writing to `session`'s sink. Returns each chain's summary.
pub fn run<L: JointLimits, D: Dissimilarity>(
    density: &Density<'_, L, D>,
    seeds: &[Params],
    settings: &SampleSettings,
    session: Session<'_>,
) -> Result<Vec<ChainSummary>, RunError> {
    run_chains(density, seeds, settings, 0..settings.chains, session)
}

/// Runs only chains `chains` of the run `settings` describes (a shard, for runs spread over
/// processes or machines): each chain's random stream, states and records are exactly those it
/// has in the whole run, so shards merged step by step, chain by chain, are the whole run.
pub fn run_chains<L: JointLimits, D: Dissimilarity>(
    density: &Density<'_, L, D>,
    seeds: &[Params],
    settings: &SampleSettings,
    chains: std::ops::Range<usize>,
    session: Session<'_>,
) -> Result<Vec<ChainSummary>, RunError> {
    if chains.is_empty() || chains.end > settings.chains {
        return Err(RunError::ChainRange {
            start: chains.start,
            end: chains.end,
            chains: settings.chains,
        });
    }
    let range = chains;
    let &Density {
        prior,
        likelihood,
        kde,
    } = density;
    let Session {
        resume,
        sink,
        stop,
        progress,
    } = session;
    if seeds.is_empty() {
        return Err(RunError::NoSeeds);
    }
    let latent = settings.target == Target::Latent && !settings.prior_only;
    let m = if settings.prior_only {
        0
    } else if latent {
        1
    } else {
        settings.views
    };
    let lik = (!settings.prior_only).then_some(likelihood);
    // Each seed's chart centres B's root rotation on the seed; chains start at its origin.
    let (charts, mut starts): (Vec<Chart>, Vec<Params>) = seeds.iter().map(Chart::start).unzip();
    let refined: Vec<Params>;
    let seeds = if settings.refine_seed > 0 && !settings.prior_only {
        refined = seeds
            .iter()
            .zip(&charts)
            .zip(starts.iter_mut())
            .map(|((seed, chart), start)| {
                match refined_seed(prior, likelihood, chart, start, settings.refine_seed) {
                    Some((x, _)) => {
                        *start = x;
                        chart.to_params(&x)
                    }
                    None => *seed,
                }
            })
            .collect();
        &refined[..]
    } else {
        seeds
    };
    let make_target = |k: usize, log_f0: Option<f64>| PairPosterior {
        prior,
        likelihood,
        kde,
        use_likelihood: !settings.prior_only,
        truncation: log_f0.map(|f| Truncation::new(f, settings.c)),
        bones: settings
            .bone_tolerance
            .map(|t| (Skeleton::of(&seeds[k]), t)),
        chart: charts[k],
        resolve: settings.resolve(),
        target: settings.target,
    };
    // The best-view reference of each seed, once (it does not depend on the chain).
    let jumps = (settings.jump.every > 0 || settings.jump.lifted_starts) && !settings.prior_only;
    // The latent target's jumps need the window's floor to choose their lifts, on resume too.
    let latent_jumps = latent && (settings.latent.jump_every > 0 || settings.jump.lifted_starts);
    let mut references: Vec<Option<(f64, Option<View>)>> = vec![None; seeds.len()];
    // The seeds this range's chains start from (chain k starts from seed k mod their number).
    let used = |k: usize| range.clone().any(|c| c % seeds.len() == k);
    if (resume.is_none() && settings.reference == Reference::BestView) || jumps || latent_jumps {
        for (k, s) in seeds.iter().enumerate().take(settings.chains) {
            if !used(k) {
                continue;
            }
            references[k] = Some(
                reference_level(prior, lik, s, m, settings.reference_margin).ok_or_else(|| {
                    RunError::SeedDensityZero {
                        seed: k,
                        chain: k,
                        // One view: the latent target has exactly one, and the reason is
                        // the prior's or the frame's, not the view's.
                        why: seed_density_why(
                            &make_target(k, None).evaluate(
                                &starts[k],
                                &[View::new(0.0, std::f64::consts::FRAC_PI_2)],
                            ),
                        ),
                    }
                })?,
            );
        }
    }
    // The latent target's annotation graph, once for every chain.
    let graph = latent.then(|| {
        let index = DescriptorIndex::build(likelihood.knowledge());
        let graph =
            NeighbourGraph::build_with(likelihood.knowledge(), settings.latent.neighbours, &index);
        (Arc::new(graph), Arc::new(index))
    });
    // One kernel a seed (the jump pool is the seed's: its skeleton, chart and window).
    let mut pool_sizes = vec![0; seeds.len()];
    let mut lifted_starts: Vec<Vec<PoolEntry>> = vec![Vec::new(); seeds.len()];
    // With the latent target, the annotation each lifted start explains (None: the seed's).
    let mut lifted_annotations: Vec<Vec<Option<usize>>> = vec![Vec::new(); seeds.len()];
    let kernels: Vec<Cycle<'_, PairPosterior<'_, L, D>>> = (0..seeds.len())
        .map(|k| {
            let pool = match references[k] {
                Some((f0, Some(v))) if jumps && !latent => lifted_pool(
                    prior,
                    likelihood,
                    &PoolSeed {
                        skeleton: &Skeleton::of(&seeds[k]),
                        chart: &charts[k],
                        theta: starts[k],
                        view: v,
                    },
                    &PoolSize {
                        lifts: settings.jump.pool,
                        views: m,
                        floor: f0 - settings.c.ln(),
                    },
                ),
                _ => Vec::new(),
            };
            pool_sizes[k] = pool.len();
            if settings.jump.lifted_starts {
                lifted_starts[k] = pool.clone();
            }
            let latent = graph.as_ref().map(|g| {
                let lifts = match references[k] {
                    Some((f0, _)) if latent_jumps => latent_lifts(
                        prior,
                        likelihood,
                        (&Skeleton::of(&seeds[k]), &charts[k]),
                        settings.latent.jump_lifts,
                        f0 - settings.c.ln(),
                    ),
                    _ => Lifts::default(),
                };
                pool_sizes[k] = lifts.len();
                if settings.jump.lifted_starts {
                    let seed = PoolEntry {
                        theta: starts[k],
                        view: references[k]
                            .and_then(|r| r.1)
                            .unwrap_or(View::new(0.0, 1.5)),
                    };
                    lifted_starts[k] = std::iter::once(seed)
                        .chain(lifts.entries().iter().map(|e| e.1))
                        .collect();
                    lifted_annotations[k] = std::iter::once(None)
                        .chain(lifts.entries().iter().map(|e| Some(e.0)))
                        .collect();
                }
                (g.0.clone(), g.1.clone(), Arc::new(lifts))
            });
            kernel_for::<L, D>(settings, pool, latent)
        })
        .collect();
    if let Some(cps) = resume
        && let Some(first) = cps.first()
        && let Some(odd) = cps
            .iter()
            .find(|c| (c.steps, c.warmup) != (first.steps, first.warmup))
    {
        return Err(RunError::NotOneMoment {
            first: (first.chain, first.steps, first.warmup),
            odd: (odd.chain, odd.steps, odd.warmup),
        });
    }
    let mut chains: Vec<Chain<'_, L, D>> = Vec::with_capacity(range.len());
    for index in range.clone() {
        let seed_index = index % seeds.len();
        let lifted = &lifted_starts[seed_index];
        let entry = (!lifted.is_empty())
            .then(|| lifted_entry(index, seeds.len(), settings.chains, lifted.len()));
        let start_annotation =
            entry.and_then(|i| lifted_annotations[seed_index].get(i).copied().flatten());
        let lifted = entry.map(|i| lifted[i]);
        let start = lifted.as_ref().map_or(&starts[seed_index], |e| &e.theta);
        let (target, state, counts, (steps, warm), rng, log_f0) = match resume {
            None => {
                let mut rng = chain_rng(settings.seed, index);
                let mut views: Vec<View> = (0..m).map(|_| kde.sample(&mut rng)).collect();
                let log_f0 = match references[seed_index]
                    .filter(|_| settings.reference == Reference::BestView)
                {
                    Some((f0, best)) => {
                        if let (Some(v), Some(first)) =
                            (lifted.map(|e| e.view).or(best), views.first_mut())
                        {
                            *first = v;
                        }
                        f0
                    }
                    None => {
                        make_target(seed_index, None)
                            .evaluate(start, &views)
                            .log_posterior
                    }
                };
                let target = make_target(seed_index, Some(log_f0));
                let state = match start_annotation {
                    Some(a) if latent => {
                        let e = target.evaluate_latent(start, &views, Some(a));
                        State::from_eval(&target, *start, views, e)
                    }
                    _ => State::new(&target, *start, views),
                };
                if !state.log_target.is_finite() {
                    return Err(RunError::SeedDensityZero {
                        seed: seed_index,
                        chain: index,
                        why: if log_f0.is_finite() {
                            seed_density_why(&state.eval)
                        } else {
                            seed_density_why(
                                &make_target(seed_index, None).evaluate(start, &state.views),
                            )
                        },
                    });
                }
                let counts = kernels[seed_index].counters();
                (target, state, counts, (0, 0), rng, log_f0)
            }
            Some(cps) => {
                let cp = cps
                    .iter()
                    .find(|c| c.chain == index)
                    .ok_or(RunError::NoCheckpoint { chain: index })?;
                if cp.theta.len() != NP2 {
                    return Err(RunError::ParameterCount {
                        chain: index,
                        found: cp.theta.len(),
                    });
                }
                let counts = kernels[seed_index].counters();
                if cp.moves.len() != counts.len()
                    || cp.moves.iter().zip(&counts).any(|(a, b)| a.name != b.name)
                {
                    return Err(RunError::OtherMoves { chain: index });
                }
                let theta = Params(std::array::from_fn(|k| cp.theta[k]));
                let target = make_target(seed_index, Some(cp.log_f0));
                let state = match cp.annotation {
                    Some(a) if latent => {
                        if a >= likelihood.knowledge().len() || cp.views.len() != 1 {
                            return Err(RunError::LatentCheckpoint { chain: index });
                        }
                        State::from_eval(
                            &target,
                            theta,
                            cp.views.clone(),
                            target.evaluate_latent(&theta, &cp.views, Some(a)),
                        )
                    }
                    None if latent => return Err(RunError::LatentCheckpoint { chain: index }),
                    _ => State::new(&target, theta, cp.views.clone()),
                };
                let mut rng = chain_rng(settings.seed, index);
                rng.set_word_pos(cp.word_pos);
                (
                    target,
                    state,
                    cp.moves.clone(),
                    (cp.steps, cp.warmup),
                    rng,
                    cp.log_f0,
                )
            }
        };
        chains.push(Chain {
            seed_index,
            target,
            walker: Walker {
                index,
                state,
                counts,
                steps,
                warm,
                rng,
                latent,
            },
            log_f0,
        });
    }
    let total = (settings.warmup.saturating_add(settings.steps)).saturating_mul(range.len() as u64);
    let seed_of = |i: usize| i % seeds.len();
    loop {
        let (warm, done) = (chains[0].walker.warm, chains[0].walker.steps);
        if done >= settings.steps || stop.load(Ordering::SeqCst) {
            break;
        }
        let records: Vec<Record> = if warm < settings.warmup {
            let n = settings.block.max(1).min(settings.warmup - warm);
            chains.par_iter_mut().for_each(|c| {
                c.walker.warm_up(&c.target, &kernels[c.seed_index], n);
                if c.walker.warm == settings.warmup {
                    // Sampling statistics start afresh; the adapted scales stay.
                    for m in &mut c.walker.counts {
                        m.proposed = 0;
                        m.accepted = 0;
                        m.settled_by_bound = 0;
                        m.moved_far = 0;
                    }
                }
            });
            Vec::new()
        } else {
            let n = settings.block.max(1).min(settings.steps - done);
            let blocks: Vec<Vec<Record>> = chains
                .par_iter_mut()
                .map(|c| {
                    c.walker
                        .run_block(&c.target, &kernels[c.seed_index], n, settings.thin)
                })
                .collect();
            // Rows step by step, chain by chain within a step (the chains go in lockstep): so
            // the files do not depend on --block, nor on where a run was interrupted, resumed
            // or extended.
            let per = blocks.first().map_or(0, Vec::len);
            let mut rows: Vec<Record> = (0..per)
                .flat_map(|i| blocks.iter().map(move |b| b[i].clone()))
                .collect();
            // A latent draw names its annotation's sequence and frame.
            let entries = likelihood.knowledge().entries();
            for l in rows.iter_mut().filter_map(|r| r.latent.as_mut()) {
                if let Some(e) = entries.get(l.annotation) {
                    (l.sequence, l.frame) = (e.sequence, e.frame);
                }
            }
            rows
        };
        let cps: Vec<Checkpoint> = chains.iter().map(checkpoint_of).collect();
        sink.block(&records, &cps).map_err(RunError::Sink)?;
        progress(&Progress {
            steps: chains.iter().map(|c| c.walker.warm + c.walker.steps).sum(),
            total,
            accepted: chains.iter().map(|c| c.walker.counts[0].accepted).sum(),
        });
    }
    Ok(chains
        .iter()
        .map(|c| ChainSummary {
            chain: c.walker.index,
            steps: c.walker.steps,
            accepted: c.walker.counts[0].accepted,
            acceptance: c.walker.counts[0].acceptance(),
            log_f0: c.log_f0,
            seed_index: seed_of(c.walker.index),
            moves: c.walker.counts.clone(),
            jump_pool: pool_sizes[c.seed_index],
            annotation_graph: graph.as_ref().map(|g| g.0.stats()),
        })
        .collect())
}

/// The pool entry chain `index` starts at with lifted starts (`seeds` seeds, `chains` chains in
/// the whole run, `pool` entries): its seed's chains j = 0, 1, .. spread evenly over the pool
/// (entry j K / J of K for J chains), or round it when there are more chains than entries. Entry
/// 0, the seed itself, is chain j = 0's.
pub fn lifted_entry(index: usize, seeds: usize, chains: usize, pool: usize) -> usize {
    let j = index / seeds;
    let per_seed = (chains.saturating_sub(index % seeds)).div_ceil(seeds);
    if per_seed <= pool {
        j * pool / per_seed.max(1)
    } else {
        j % pool
    }
}

fn checkpoint_of<L: JointLimits, D: Dissimilarity>(c: &Chain<'_, L, D>) -> Checkpoint {
    Checkpoint {
        chain: c.walker.index,
        theta: c.walker.state.theta.0.to_vec(),
        steps: c.walker.steps,
        accepted: c.walker.counts[0].accepted,
        word_pos: c.walker.rng.get_word_pos(),
        views: c.walker.state.views.clone(),
        log_f0: c.log_f0,
        moves: c.walker.counts.clone(),
        warmup: c.walker.warm,
        annotation: c.walker.latent.then(|| c.walker.state.eval.annotation()),
    }
}

/// A sink that keeps every record in memory (for library use and tests; a run folder streams).
#[derive(Default)]
pub struct VecSink {
    /// Every record, chain by chain within a step.
    pub records: Vec<Record>,
    /// The last checkpoint of every chain.
    pub checkpoints: Vec<Checkpoint>,
}

impl Sink for VecSink {
    fn block(&mut self, records: &[Record], checkpoints: &[Checkpoint]) -> Result<(), SinkError> {
        self.records.extend_from_slice(records);
        self.checkpoints = checkpoints.to_vec();
        Ok(())
    }
}
