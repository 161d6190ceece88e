//! `pairlift sample`: MCMC from seeds to a run folder; `--resume` continues an interrupted run.

use crate::run::{Job, Outcome, Start, continuation, new_meta, run_job_with};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pairlift_core::PosePair;
use pairlift_core::likelihood::DissimilarityKind;
use pairlift_core::pose::{fk, gauge_params};
use pairlift_core::posterior::Target;
use pairlift_core::sampler::gaussian::Widths;
use pairlift_core::sampler::latent::LatentSettings;
use pairlift_core::sampler::run::{ProposalKind, Reference, SampleSettings, ViewsMode};
use pairlift_core::sampler::velocity::DStar;
use pairlift_io::lock::WriterLock;
use pairlift_io::run::{RUN_FORMAT_VERSION, Status, read_meta, read_run_json, run_format_version};
use serde_json::{Value, json};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// The library's defaults, which the flags' defaults are.
static DEFAULTS: std::sync::LazyLock<SampleSettings> =
    std::sync::LazyLock::new(SampleSettings::default);

/// Sample 3D pose-pairs by Metropolis-Hastings from seeds, guided by 2D annotations.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift sample --annotations ann.json --seeds seed.json --out run1 --chains 4 --steps 5000
  pairlift sample --annotations ann.json --bvh 60_01.bvh 61_01.bvh --frame 1200 --out run2
  pairlift sample --resume run1        # after Ctrl-C or a kill: continues bit-identically
  pairlift sample --resume run1 --steps 20000   # extends a finished run to 20,000 steps a chain
  pairlift sample --annotations ann.json --seeds seed.json --skeleton body.json --out run3
  pairlift sample --resume run1 --steps 40000 --zarr   # and run1/run.zarr for ArviZ at the end

Each person keeps the seed's bone lengths (or --skeleton's) for the whole run; samples are
written in person A's root frame (A's pelvis at the origin, A facing +z, up +y).
The run folder holds samples.npy (float32 [N, 34, 3]; rows step by step, chain by chain within
a step), samples.csv, run.json and checkpoint/commit.json (what the run has committed; a kill at
any moment loses at most the block in progress).
Exit codes: 0 done, 2 error, 130 interrupted (Ctrl-C, SIGTERM): --resume continues.")]
pub struct Args {
    /// Continue the run in this folder (after Ctrl-C or a kill; every option comes from its
    /// run.json); with --steps, extend a run to that many steps a chain.
    #[arg(long, conflicts_with_all = RESUME_CONFLICTS)]
    resume: Option<PathBuf>,
    /// The 2D annotations (pairlift.annotations2d).
    #[arg(long, required_unless_present = "resume")]
    annotations: Option<PathBuf>,
    /// Seed pose-pairs (pairlift.posepairs3d); chain k starts from seed k mod their number.
    #[arg(long, conflicts_with = "bvh")]
    seeds: Option<PathBuf>,
    /// A seed from a BVH pair of takes (person A's file, person B's file), with --frame.
    #[arg(long, num_args = 2, value_names = ["A_BVH", "B_BVH"])]
    bvh: Vec<PathBuf>,
    /// The frame of the BVH takes to seed from.
    #[arg(long, requires = "bvh", allow_negative_numbers = true, value_parser = crate::commands::cli::args::index)]
    frame: Option<usize>,
    /// Joint mapping for --bvh: `pairlift` (the names `pairlift convert` writes, centimetres),
    /// `salsa` (SPEC 9), or a mapping file (.toml or .json). Default: `pairlift` for files
    /// with pairlift's joint names, else `salsa`.
    #[arg(long, requires = "bvh", value_parser = crate::commands::cli::mapping::parse)]
    mapping: Option<crate::commands::cli::mapping::Mapping>,
    /// The run folder to create.
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Chains, run in parallel.
    #[arg(long, default_value_t = DEFAULTS.chains, value_parser = crate::commands::cli::args::count::<usize>)]
    chains: usize,
    /// Steps a chain [default: 1000]; with --resume, extends the run to this many.
    #[arg(long, value_parser = crate::commands::cli::args::count::<u64>)]
    steps: Option<u64>,
    /// Steps between writes and checkpoints.
    #[arg(long, default_value_t = DEFAULTS.block, value_parser = crate::commands::cli::args::count::<u64>)]
    block: u64,
    /// Warm-up steps a chain before sampling: the proposal scale adapts, nothing is recorded.
    #[arg(long, default_value_t = DEFAULTS.warmup)]
    warmup: u64,
    /// Keep every N-th step.
    #[arg(long, default_value_t = DEFAULTS.thin, value_parser = crate::commands::cli::args::count::<u64>)]
    thin: u64,
    /// View samples m a likelihood (auxiliary variables of each chain; the max target only:
    /// the latent target holds one).
    #[arg(long, default_value_t = DEFAULTS.views, value_parser = crate::commands::cli::args::count::<usize>)]
    views: usize,
    /// How each chain's view samples move.
    #[arg(long, value_enum, default_value_t = DEFAULTS.views_mode)]
    views_mode: ViewsMode,
    /// The truncation's reference level log f0 (eq. 11).
    #[arg(long, value_enum, default_value_t = DEFAULTS.reference)]
    reference: Reference,
    /// With --reference best-view: how much worse than the seed's best view (in d_I) a
    /// sample's best view may match at the reference level log f0.
    #[arg(long, default_value_t = pairlift_core::sampler::run::REFERENCE_MARGIN,
        value_parser = crate::commands::cli::args::non_negative)]
    reference_margin: f64,
    /// Evaluations with which each seed is first refined on the density (0: none, the
    /// default): a compass search on log prior + l against the annotation it matches best.
    #[arg(long, default_value_t = DEFAULTS.refine_seed)]
    refine_seed: usize,
    /// A clip-following move every N steps (0: none, the default): from the annotation the
    /// state matches best, towards its clip's next or previous frame.
    #[arg(long, default_value_t = DEFAULTS.clip.every)]
    clip_every: u64,
    /// The clip move's Gaussian widths as a fraction of the Gaussian proposal's.
    #[arg(long, default_value_t = pairlift_core::sampler::clip::CLIP_WIDTH_SCALE,
        value_parser = crate::commands::cli::args::positive)]
    clip_width_scale: f64,
    /// A data-driven jump every N steps (0: none, the default): to a pose lifted from one of
    /// --jump-pool annotations, refit to the run's skeleton, with the view it was annotated
    /// under (only lifts inside the truncation window enter the pool; run.json says how many).
    #[arg(long, default_value_t = DEFAULTS.jump.every)]
    jump_every: u64,
    /// Annotations lifted for the jump pool (spread evenly over the knowledge base).
    #[arg(long, default_value_t = DEFAULTS.jump.pool, value_parser = crate::commands::cli::args::count::<usize>)]
    jump_pool: usize,
    /// Start the chains spread evenly over the jump pool (lifted annotations; chain 0 at the
    /// seed), all chains on the seed's one density.
    #[arg(long)]
    lifted_starts: bool,
    /// The joint target: `max` scores m views by their best annotations (SPEC 6; every step
    /// reads every annotation); `latent` holds one view and the annotation it explains
    /// (SPEC 6b; a step reads one annotation, and moves carry the chain between annotations
    /// and depth reflections). docs/sampler.md says what each measures.
    /// (Default latent: at equal wall time it closed more of the coverage gap than max on both
    /// salsa protocols, docs/sampler.md; the library's SampleSettings::default() keeps max.)
    #[arg(long, value_enum, default_value_t = Target::Latent)]
    target: Target,
    /// Latent target: nearest annotations each annotation is linked to in the annotation walk's
    /// graph (besides its clip's neighbouring frames).
    #[arg(long, default_value_t = DEFAULTS.latent.neighbours)]
    neighbours: usize,
    /// Latent target: an annotation move every N steps (0: none).
    #[arg(long, default_value_t = DEFAULTS.latent.annotation_every)]
    annotation_every: u64,
    /// Latent target: a depth reflection of a bone or limb every N steps (0: none).
    #[arg(long, default_value_t = DEFAULTS.latent.reflect_every)]
    reflect_every: u64,
    /// Latent target: a depth slide of person B along the view every N steps (0: none).
    #[arg(long, default_value_t = DEFAULTS.latent.slide_every)]
    slide_every: u64,
    /// Latent target: re-anchor the annotation every N steps among the --reanchor-candidates
    /// that explain the state best (0: none).
    #[arg(long, default_value_t = DEFAULTS.latent.reanchor_every)]
    reanchor_every: u64,
    /// Latent target: how many best annotations a re-anchoring chooses among.
    #[arg(long, default_value_t = DEFAULTS.latent.reanchor_candidates, value_parser = crate::commands::cli::args::count::<usize>)]
    reanchor_candidates: usize,
    /// Latent target: a re-anchoring scores by d_I the N annotations nearest the state's
    /// projection by descriptor (0: every annotation, a cost that grows with the knowledge base).
    #[arg(long, default_value_t = DEFAULTS.latent.reanchor_pool)]
    reanchor_pool: usize,
    /// Latent target: a jump to another annotation's lift every N steps (0: none).
    #[arg(long, default_value_t = DEFAULTS.latent.jump_every)]
    annotation_jump_every: u64,
    /// Latent target: annotations lifted for the jumps (spread evenly over the knowledge base;
    /// run.json's jump_pool says how many entered the window).
    #[arg(long, default_value_t = DEFAULTS.latent.jump_lifts)]
    jump_lifts: usize,
    /// Latent target: the depth slide's standard deviation, metres.
    #[arg(long, default_value_t = DEFAULTS.latent.slide_width, value_parser = crate::commands::cli::args::positive)]
    slide_width: f64,
    /// A sweep of view moves every N steps.
    #[arg(long, default_value_t = DEFAULTS.view_moves.every, value_parser = clap::value_parser!(u64).range(1..))]
    view_every: u64,
    /// Bone lengths for both persons (pairlift.skeleton JSON, as run.json's "skeleton");
    /// the seeds are refit to it. Default: each seed's own.
    #[arg(long, value_name = "SKELETON.json")]
    skeleton: Option<PathBuf>,
    /// Let bone lengths move (the paper's translation along the bone) within this many
    /// metres of the skeleton's. Default: fixed.
    #[arg(long, value_name = "METRES", value_parser = crate::commands::cli::args::positive)]
    bone_tolerance: Option<f64>,
    /// Random seed; with the chain index it fixes every random stream.
    #[arg(long, default_value_t = DEFAULTS.seed)]
    seed: u64,
    /// Truncation constant c of eq. 11 (above 1; inf: no truncation).
    #[arg(long, default_value_t = DEFAULTS.c, value_parser = crate::commands::cli::args::above_one)]
    c: f64,
    /// The theta proposal.
    #[arg(long, value_enum, default_value_t = DEFAULTS.proposal)]
    proposal: ProposalKind,
    /// Scale the proposal widths sigma_0.
    #[arg(long, default_value_t = 1.0, value_parser = crate::commands::cli::args::positive)]
    width_scale: f64,
    /// The likelihood bandwidth sigma_l (the paper's and SPEC 6's is 0.01).
    #[arg(long, default_value_t = DEFAULTS.sigma_l, value_parser = crate::commands::cli::args::positive)]
    sigma_l: f64,
    /// Scale of the lifted annotated motion in the velocity-biased proposal (1 = eq. 12 as
    /// written, which stalls: see docs/sampler.md).
    #[arg(long, default_value_t = DEFAULTS.velocity.scale, value_parser = crate::commands::cli::args::non_negative)]
    velocity_scale: f64,
    /// Which views' best annotations make the velocity proposal's D* (eq. 12): those that
    /// count in L-hat at f64 precision (the default; the others need not be searched to their
    /// best), or every view's, as eq. 12 is written (every view searched every step).
    #[arg(long, value_enum, default_value_t = DEFAULTS.velocity.d_star)]
    d_star: DStar,
    /// Search every view to its best annotation at every step, as if the decisions needed it:
    /// the same samples, slower (to check or time the default's shortcut).
    #[arg(long)]
    exhaustive: bool,
    /// Use Akhter & Black's joint-angle limits from this jointAngleModel_v2.mat (your copy).
    #[arg(long, value_name = "MAT")]
    akhter_black: Option<PathBuf>,
    /// The likelihood's 2D dissimilarity (the paper's Fig. 9 compares them).
    #[arg(long, value_enum, default_value_t = DEFAULTS.dissimilarity)]
    dissimilarity: DissimilarityKind,
    /// Sample the prior alone (no likelihood; Gaussian proposal), the paper's Fig. 6(a).
    #[arg(long)]
    prior_only: bool,
    /// For tests: behave as if Ctrl-C came after this many blocks.
    #[arg(long, hide = true)]
    interrupt_after_blocks: Option<u64>,
    /// Seconds between progress lines on stderr when it is not a terminal (a log, CI); a
    /// terminal gets a progress bar.
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    progress_every: f64,
    /// Threads (default: all cores); the output does not depend on it.
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    threads: Option<usize>,
    /// When this session ends (complete or interrupted), write RUN_DIR/run.zarr, a Zarr store
    /// for ArviZ / xarray, from the committed samples (docs/formats.md); also with --resume.
    #[arg(long)]
    zarr: bool,
}

/// Options a resumed run takes from its run.json, so they cannot be given with --resume.
const RESUME_CONFLICTS: [&str; 34] = [
    "annotations",
    "out",
    "seeds",
    "bvh",
    "frame",
    "mapping",
    "chains",
    "block",
    "warmup",
    "thin",
    "views",
    "views_mode",
    "reference",
    "reference_margin",
    "refine_seed",
    "clip_every",
    "clip_width_scale",
    "jump_every",
    "jump_pool",
    "lifted_starts",
    "view_every",
    "skeleton",
    "bone_tolerance",
    "seed",
    "c",
    "proposal",
    "width_scale",
    "sigma_l",
    "velocity_scale",
    "d_star",
    "exhaustive",
    "akhter_black",
    "dissimilarity",
    "prior_only",
];

/// Steps a chain when --steps is not given.
const DEFAULT_STEPS: u64 = 1000;

/// The exit code of a run that stopped before its end (Ctrl-C, SIGTERM): its folder is
/// consistent and `--resume` continues it.
pub const EXIT_INTERRUPTED: u8 = 130;

/// A run stopped before its end; `main` exits with [`EXIT_INTERRUPTED`].
#[derive(Debug)]
pub struct Interrupted(pub PathBuf);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "interrupted: {} is consistent; continue it with `pairlift sample --resume {}`",
            self.0.display(),
            self.0.display()
        )
    }
}

impl std::error::Error for Interrupted {}

/// The pose-pairs of a BVH pair of takes, person A's file then person B's, each one person.
pub fn bvh_seed_pairs(
    a: &std::path::Path,
    b: &std::path::Path,
    mapping: Option<&crate::commands::cli::mapping::Mapping>,
) -> Result<Vec<PosePair>> {
    // pairlift writes BVH in centimetres unless told otherwise (convert --bvh-unit).
    let one = |p: &std::path::Path| -> Result<Vec<pairlift_core::skeleton::Person>> {
        let (mut persons, _) = crate::commands::cli::mapping::bvh_persons(p, mapping, 100.0)?;
        if persons.len() != 1 {
            bail!(
                "{}: holds {} persons; --bvh takes one file a person (convert -o A.bvh -o B.bvh \
                 writes them so)",
                p.display(),
                persons.len()
            );
        }
        Ok(persons.remove(0))
    };
    let (pa, pb) = (one(a)?, one(b)?);
    pairlift_io::bvh::pair_takes(&pa, &pb).with_context(|| {
        format!(
            "pairing {} (person A) with {} (person B)",
            a.display(),
            b.display()
        )
    })
}

/// How run.json names a mapping.
fn mapping_name(m: &crate::commands::cli::mapping::Mapping) -> Value {
    match m {
        crate::commands::cli::mapping::Mapping::Pairlift => json!("pairlift"),
        crate::commands::cli::mapping::Mapping::Salsa => json!("salsa"),
        crate::commands::cli::mapping::Mapping::File(p) => json!(p),
    }
}

pub fn load_seeds(a: &Args) -> Result<(Vec<PosePair>, Value)> {
    if let Some(p) = &a.seeds {
        let pairs = pairlift_io::json::read_posepairs(p)?;
        if pairs.is_empty() {
            bail!("{}: no pose-pairs to seed from", p.display());
        }
        crate::commands::cli::pair_check::check(&p.display().to_string(), &pairs)?;
        return Ok((pairs, json!({"seeds": p})));
    }
    if a.bvh.len() == 2 {
        let frame = a.frame.context("--bvh needs --frame F")?;
        let pairs = bvh_seed_pairs(&a.bvh[0], &a.bvh[1], a.mapping.as_ref())?;
        let pair = *pairs.get(frame).with_context(|| {
            format!(
                "{}: frame {frame} asked for, the takes have {} frames",
                a.bvh[0].display(),
                pairs.len()
            )
        })?;
        crate::commands::cli::pair_check::check(
            &format!("{} frame {frame}", a.bvh[0].display()),
            &[pair],
        )?;
        return Ok((
            vec![pair],
            json!({"bvh": a.bvh, "frame": frame, "mapping": a.mapping.as_ref().map(mapping_name)}),
        ));
    }
    bail!("no seed: give --seeds PAIRS.json, or --bvh A.bvh B.bvh --frame F")
}

/// Bytes a chain takes, and each of its view samples, measured as the slope of the peak
/// resident memory of `sample --steps 1 --warmup 0` over 20,000 to 40,000 chains (10.5 kB a
/// chain at --views 1) and views (2.2 kB a view at --chains 1), rounded up.
const CHAIN_BYTES: f64 = 11_000.0;
const VIEW_BYTES: f64 = 2_400.0;

/// The memory a new run of `a` needs: its chains with their view samples, and one block of
/// records in memory before it is written.
fn run_bytes(a: &Args, steps: u64) -> f64 {
    run_memory(a.chains, a.views, a.block.min(steps) / a.thin)
}

/// The memory a run of `chains` chains with `views` view samples each takes, bytes, with
/// `records` records a chain held per block (measured: 11 kB a chain and 2.4 kB a view).
pub fn run_memory(chains: usize, views: usize, records: u64) -> f64 {
    let record = std::mem::size_of::<pairlift_core::sampler::pair::Record>() as f64;
    chains as f64 * (CHAIN_BYTES + views as f64 * VIEW_BYTES + (records + 1) as f64 * record)
}

/// The largest --reference-margin taken: d_I lies between 0 and about 2, so a margin beyond
/// this is a typo (1e308 overflowed the level to -infinity).
const MAX_REFERENCE_MARGIN: f64 = 100.0;

/// What a new run is refused for before anything is read or written: options that do nothing,
/// --thin above --steps, a request that does not fit in memory, a place it cannot be written.
fn check_new_run(a: &Args, steps: u64, out: &std::path::Path, ann: &std::path::Path) -> Result<()> {
    if a.bvh.is_empty() && (a.frame.is_some() || a.mapping.is_some()) {
        bail!(
            "--frame and --mapping choose the seed of --bvh A.bvh B.bvh; without --bvh they do nothing"
        );
    }
    if a.jump_pool != DEFAULTS.jump.pool && !a.lifted_starts && a.jump_every == 0 {
        bail!(
            "--jump-pool sizes the pool of lifted annotations of --jump-every and \
             --lifted-starts; without either it does nothing"
        );
    }
    let margin_default = pairlift_core::sampler::run::REFERENCE_MARGIN;
    if a.reference_margin != margin_default && a.reference == Reference::ChainViews {
        bail!(
            "--reference-margin widens --reference best-view's level; with --reference \
             chain-views it does nothing"
        );
    }
    if a.reference_margin > MAX_REFERENCE_MARGIN {
        bail!(
            "--reference-margin {:e} is a difference of d_I, which lies between 0 and about 2: \
             give at most {MAX_REFERENCE_MARGIN}",
            a.reference_margin
        );
    }
    if a.thin > steps {
        bail!(
            "--thin {} keeps every {}-th step of --steps {steps}: no sample would be written; ask \
             for --thin at most --steps",
            a.thin,
            a.thin,
        );
    }
    crate::commands::cli::memory::check(
        &format!("--chains {} with --views {}", a.chains, a.views),
        run_bytes(a, steps),
    )?;
    if !ann.is_file() {
        bail!("--annotations {}: no such file", ann.display());
    }
    // An existing run folder is the run code's to judge (it points to --resume).
    if crate::commands::cli::output::is_run_folder(out) {
        return Ok(());
    }
    crate::commands::cli::output::check_dir("--out", out, &[], false)
}

pub fn run_cmd(a: Args) -> Result<()> {
    if !(a.progress_every.is_finite() && a.progress_every > 0.0) {
        bail!(
            "--progress-every must be a number of seconds above 0, got {}",
            a.progress_every
        );
    }
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting up threads")?;
    }
    let job = job_of(&a)?;
    let skeleton = a.skeleton.clone();
    run_job(
        job,
        Report {
            summary: true,
            progress_every_s: a.progress_every,
        },
    )
    .map_err(|e| match (&skeleton, e.downcast_ref::<pairlift_core::sampler::run::RunError>()) {
        (Some(sk), Some(pairlift_core::sampler::run::RunError::SeedDensityZero { .. })) => e.context(format!(
            "with --skeleton {}: the seeds are refit to its bone lengths, and a skeleton of other \
             proportions (a child's, another unit) can put their joints beyond their limits; check \
             its bones are an adult's in metres, or drop --skeleton",
            sk.display()
        )),
        _ => e,
    })
    .and_then(|o| {
        if a.zarr {
            export_zarr(&o)?;
        }
        if o.complete {
            Ok(())
        } else {
            Err(Interrupted(o.dir).into())
        }
    })
}

/// The threads asked for (`--threads`; `None`: all cores).
pub fn threads(a: &Args) -> Option<usize> {
    a.threads
}

/// Whether the arguments ask for run.zarr at the end of the session (`--zarr`).
pub fn wants_zarr(a: &Args) -> bool {
    a.zarr
}

/// The job `pairlift sample` runs for these arguments, after every check it makes before any
/// work (a new run's seeds read and its run.json drafted; a resumed run's read back).
pub fn job_of(a: &Args) -> Result<Job> {
    // One writer per run folder: the lock comes before the folder is looked at, so that what
    // it holds cannot change between the look and the writing.
    let mut lock = None;
    let (dir, meta, settings, start, seeds, ann_path) = match &a.resume {
        Some(dir) => {
            if dir.is_dir() {
                lock = Some(WriterLock::acquire(dir)?);
            }
            let start = continuation(dir)?;
            let run_json = dir.join("run.json");
            let version = run_format_version(&read_run_json(dir)?);
            if version > RUN_FORMAT_VERSION {
                bail!(
                    "{}: this run folder is of run format {version}, written by a later pairlift; \
                     this pairlift ({}) writes format {RUN_FORMAT_VERSION} and cannot continue it: \
                     update pairlift to continue the run",
                    run_json.display(),
                    env!("CARGO_PKG_VERSION")
                );
            }
            if version != RUN_FORMAT_VERSION {
                bail!(
                    "{}: this run folder is of run format {version} (an earlier pairlift); this \
                     pairlift writes format {RUN_FORMAT_VERSION} and cannot continue it. Its \
                     samples still open in view, lift and eval; start a new run to sample further",
                    run_json.display()
                );
            }
            let mut meta = read_meta(dir)?;
            let mut settings = meta.settings.clone();
            let at = match &start {
                Start::Resume(c) => c.chains.first().map_or(0, |cp| cp.steps),
                _ => 0,
            };
            match a.steps {
                Some(n) if n < at => bail!(
                    "{}: the run is at step {at} a chain; --steps {n} would drop samples (give \
                     --steps {at} or more to extend it)",
                    dir.display()
                ),
                Some(n) => settings.steps = n,
                None if at >= settings.steps && meta.status == Status::Complete => bail!(
                    "{}: the run is complete ({} steps a chain, {} samples); to sample further, \
                     extend it with --resume {} --steps N (N above {at})",
                    dir.display(),
                    settings.steps,
                    meta.samples,
                    dir.display()
                ),
                None => {}
            }
            if settings.thin > settings.steps {
                bail!(
                    "--steps {} is below the run's --thin {}: no step would be recorded",
                    settings.steps,
                    settings.thin
                );
            }
            meta.settings = settings.clone();
            if matches!(start, Start::Again) {
                eprintln!(
                    "{}: the run committed no samples before it stopped; starting it again from \
                     its run.json",
                    dir.display()
                );
                meta.elapsed_s = 0.0;
            }
            let seeds = meta.seeds();
            let ann = meta.inputs.annotations.clone();
            (dir.clone(), meta, settings, start, seeds, ann)
        }
        None => {
            let out = a.out.clone().expect("clap requires --out");
            let ann = a.annotations.clone().expect("clap requires --annotations");
            let steps = a.steps.unwrap_or(DEFAULT_STEPS);
            check_new_run(a, steps, &out, &ann)?;
            lock = Some(WriterLock::acquire(&out)?);
            crate::run::check_new_dir(&out)?;
            let (mut seeds, seed_src) = load_seeds(a)?;
            if let Some(p) = &a.skeleton {
                let sk = pairlift_io::json::read_skeleton(p)?;
                seeds = seeds
                    .iter()
                    .map(|s| fk(&sk.refit(&gauge_params(s))))
                    .collect();
            }
            if let Some(t) = a.bone_tolerance
                && t > 0.2
            {
                bail!("--bone-tolerance must be above 0 and at most 0.2 m, got {t}");
            }
            let mut settings = SampleSettings {
                chains: a.chains,
                steps,
                block: a.block,
                thin: a.thin,
                views: a.views,
                seed: a.seed,
                c: a.c,
                proposal: a.proposal,
                prior_only: a.prior_only,
                sigma_l: a.sigma_l,
                dissimilarity: a.dissimilarity,
                views_mode: a.views_mode,
                reference: a.reference,
                bone_tolerance: a.bone_tolerance,
                reference_margin: a.reference_margin,
                refine_seed: a.refine_seed,
                warmup: a.warmup,
                ..SampleSettings::default()
            };
            settings.view_moves.every = a.view_every;
            settings.clip.every = a.clip_every;
            settings.jump.every = a.jump_every;
            settings.jump.pool = a.jump_pool;
            settings.jump.lifted_starts = a.lifted_starts;
            settings.clip.sigma = Widths::DEFAULT.scaled(a.clip_width_scale);
            settings.widths = settings.widths.scaled(a.width_scale);
            settings.velocity.sigma0 = settings.velocity.sigma0.scaled(a.width_scale);
            settings.velocity.scale = a.velocity_scale;
            settings.velocity.d_star = a.d_star;
            settings.exhaustive = a.exhaustive;
            settings.target = a.target;
            settings.latent = LatentSettings {
                neighbours: a.neighbours,
                annotation_every: a.annotation_every,
                reflect_every: a.reflect_every,
                slide_every: a.slide_every,
                slide_width: a.slide_width,
                reanchor_every: a.reanchor_every,
                reanchor_candidates: a.reanchor_candidates,
                reanchor_pool: a.reanchor_pool,
                jump_every: a.annotation_jump_every,
                jump_lifts: a.jump_lifts,
            };
            if a.reanchor_candidates > 256 {
                bail!(
                    "--reanchor-candidates {} is more than the 256 a re-anchoring weighs (8 by \
                     default)",
                    a.reanchor_candidates
                );
            }
            if a.reanchor_pool > 0 && a.reanchor_pool < a.reanchor_candidates {
                bail!(
                    "--reanchor-pool {} is below --reanchor-candidates {}: the pool is what the \
                     candidates are chosen from (0 for every annotation)",
                    a.reanchor_pool,
                    a.reanchor_candidates
                );
            }
            if a.reanchor_pool > 100_000 {
                bail!(
                    "--reanchor-pool {} is more than 100000 (64 by default; 0 scores every \
                     annotation)",
                    a.reanchor_pool
                );
            }
            if a.neighbours > 256 {
                bail!(
                    "--neighbours {} is more than the 256 this graph allows (8 by default)",
                    a.neighbours
                );
            }
            if a.target == Target::Latent && !a.prior_only {
                // The latent target holds one view (SPEC 6b); --views is the max target's m.
                settings.views = 1;
                let max_only = [
                    ("--clip-every", a.clip_every > 0),
                    ("--jump-every", a.jump_every > 0),
                    ("--exhaustive", a.exhaustive),
                ];
                if let Some((flag, _)) = max_only.iter().find(|f| f.1) {
                    bail!(
                        "{flag} is a move of the max target; --target latent moves between \
                         annotations with --annotation-every (drop {flag}, or add --target max)"
                    );
                }
            }
            let ann_abs =
                std::fs::canonicalize(&ann).with_context(|| format!("{}", ann.display()))?;
            let mut meta = new_meta(&ann_abs, seed_src, &settings, &seeds);
            if let Some(p) = &a.akhter_black {
                let p = std::fs::canonicalize(p).with_context(|| p.display().to_string())?;
                meta.prior.limits = "akhter-black".into();
                meta.prior.akhter_black = Some(p);
            }
            (out, meta, settings, Start::New, seeds, ann_abs)
        }
    };
    Ok(Job {
        dir,
        meta,
        settings,
        start,
        seeds,
        annotations: ann_path,
        interrupt_after_blocks: a.interrupt_after_blocks,
        lock,
    })
}

/// `--zarr`: the session's run folder as RUN_DIR/run.zarr, from its committed samples (built
/// beside it and renamed into place; the next session removes it before its first commit).
pub fn export_zarr(o: &Outcome) -> Result<()> {
    if o.samples == 0 {
        eprintln!(
            "{}: no samples committed yet (the run stopped in its warm-up), so no {} was written",
            o.dir.display(),
            crate::arviz::RUN_ZARR
        );
        return Ok(());
    }
    let dest = o.dir.join(crate::arviz::RUN_ZARR);
    let e = crate::arviz::write_store(&o.dir, &dest).with_context(|| {
        format!(
            "the run folder {} is consistent, its ArviZ store was not written; write it with \
             `pairlift convert {} -o run.zarr`",
            o.dir.display(),
            o.dir.display()
        )
    })?;
    eprintln!("{e}");
    Ok(())
}

/// A stop flag for Ctrl-C: the first press sets it (the job stops after its block) and prints
/// `hint`; a second press quits at once. Once per process (the handler is global).
pub fn stop_on_ctrl_c(hint: &'static str) -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\n{hint}");
    })
    .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

/// Runs a job to its end or to an interruption (Ctrl-C), writing the run folder.
pub fn run_job(job: Job, report: Report) -> Result<Outcome> {
    let stop = stop_on_ctrl_c(
        "stopping after this block (press Ctrl-C again to quit at once; --resume continues)",
    )?;
    run_job_until(job, &stop, report)
}

/// What a run prints on stderr.
#[derive(Clone, Copy, Debug)]
pub struct Report {
    /// The closing summary line and the warnings.
    pub summary: bool,
    /// Seconds between progress lines where stderr is not a terminal (a log file, CI); on a
    /// terminal a progress bar.
    pub progress_every_s: f64,
}

impl Default for Report {
    fn default() -> Self {
        Report {
            summary: true,
            progress_every_s: 30.0,
        }
    }
}

/// Runs a job until it ends or `stop` is set, with a progress bar on a terminal (else a line
/// every `report.progress_every_s`) and, where asked, the closing summary and warnings.
pub fn run_job_until(job: Job, stop: &AtomicBool, report: Report) -> Result<Outcome> {
    let (dir, chains) = (job.dir.clone(), job.settings.chains);
    let total =
        (job.settings.warmup.saturating_add(job.settings.steps)).saturating_mul(chains as u64);
    let terminal = std::io::stderr().is_terminal();
    let bar = if terminal {
        ProgressBar::new(total)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  {msg}  eta {eta}")
            .expect("a valid template"),
    );
    let started = std::time::Instant::now();
    let mut last_line = 0.0;
    let o = run_job_with(job, stop, &mut |p| {
        let acceptance = p.accepted as f64 / p.steps.max(1) as f64;
        bar.set_position(p.steps);
        bar.set_message(format!("acceptance {acceptance:.3}"));
        let t = started.elapsed().as_secs_f64();
        if !terminal && t - last_line >= report.progress_every_s {
            last_line = t;
            eprintln!(
                "{}: {}/{} steps ({:.0} %), acceptance {acceptance:.3}, {:.0} s",
                dir.display(),
                p.steps,
                p.total,
                100.0 * p.steps as f64 / p.total.max(1) as f64,
                t
            );
        }
    })?;
    bar.finish_and_clear();
    if report.summary {
        eprintln!(
            "{}: {} samples from {chains} chains, {} steps in {:.1} s ({:.1} steps/s), acceptance {:.3}",
            dir.display(),
            o.samples,
            o.steps,
            o.elapsed_s,
            o.steps as f64 / o.elapsed_s.max(1e-9),
            o.accepted as f64 / o.steps.max(1) as f64,
        );
        for t in &o.travel {
            eprintln!("  {t}");
        }
        for w in &o.warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(o)
}
