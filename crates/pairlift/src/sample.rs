//! `pairlift sample`: MCMC from seeds to a run folder; `--resume` continues an interrupted run.

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pairlift::run::{Job, Outcome, new_meta, run_job_with};
use pairlift_core::PosePair;
use pairlift_core::likelihood::DissimilarityKind;
use pairlift_core::pose::{fk, gauge_params};
use pairlift_core::sampler::gaussian::Widths;
use pairlift_core::sampler::run::{ProposalKind, Reference, SampleSettings, ViewsMode};
use pairlift_io::run::{RUN_FORMAT_VERSION, read_checkpoints, read_run_json, run_format_version};
use serde_json::{Value, json};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Sample 3D pose-pairs by Metropolis-Hastings from seeds, guided by 2D annotations.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift sample --annotations ann.json --seeds seed.json --out run1 --chains 4 --steps 5000
  pairlift sample --annotations ann.json --bvh 60_01.bvh 61_01.bvh --frame 1200 --out run2
  pairlift sample --resume run1        # after Ctrl-C or a kill: continues bit-identically
  pairlift sample --annotations ann.json --seeds seed.json --skeleton body.json --out run3

Each person keeps the seed's bone lengths (or --skeleton's) for the whole run; samples are
written in person A's root frame (A's pelvis at the origin, A facing +z, up +y).
The run folder holds samples.npy (float32 [N, 34, 3]), samples.csv, run.json and checkpoint/.")]
pub struct Args {
    /// Continue the run in this folder (all other options come from its run.json).
    #[arg(long, conflicts_with_all = ["annotations", "out"])]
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
    #[arg(long, requires = "bvh")]
    frame: Option<usize>,
    /// Joint mapping for --bvh: `pairlift` (the names `pairlift convert` writes, centimetres),
    /// `salsa` (SPEC 9), or a mapping file (.toml or .json). Default: `pairlift` for files
    /// with pairlift's joint names, else `salsa`.
    #[arg(long, requires = "bvh", value_parser = crate::mapping::parse)]
    mapping: Option<crate::mapping::Mapping>,
    /// The run folder to create.
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Chains, run in parallel.
    #[arg(long, default_value_t = 2, value_parser = crate::cli_args::count::<usize>)]
    chains: usize,
    /// Steps a chain.
    #[arg(long, default_value_t = 1000, value_parser = crate::cli_args::count::<u64>)]
    steps: u64,
    /// Steps between writes and checkpoints.
    #[arg(long, default_value_t = 100, value_parser = crate::cli_args::count::<u64>)]
    block: u64,
    /// Warm-up steps a chain before sampling: the proposal scale adapts, nothing is recorded.
    #[arg(long, default_value_t = 500)]
    warmup: u64,
    /// Keep every N-th step.
    #[arg(long, default_value_t = 1, value_parser = crate::cli_args::count::<u64>)]
    thin: u64,
    /// View samples m a likelihood (auxiliary variables of each chain).
    #[arg(long, default_value_t = 16, value_parser = crate::cli_args::count::<usize>)]
    views: usize,
    /// auxiliary: the views move with the chain (the paper's view-marginalised posterior);
    /// frozen: drawn once a chain and kept (pairlift 0.1).
    #[arg(long, default_value = "auxiliary", value_parser = ["auxiliary", "frozen"])]
    views_mode: String,
    /// The truncation's reference log f0: best-view (log prior + the seed's best l over all
    /// views - log m, the same for every chain) or chain-views (the seed under the chain's
    /// first views, pairlift 0.1).
    #[arg(long, default_value = "best-view", value_parser = ["best-view", "chain-views"])]
    reference: String,
    /// With --reference best-view: how much worse than the seed's best view (in d_I) a
    /// sample's best view may match at the reference level log f0.
    #[arg(long, default_value_t = pairlift_core::sampler::run::REFERENCE_MARGIN,
        value_parser = crate::cli_args::non_negative)]
    reference_margin: f64,
    /// A clip-following move every N steps (0: none, the default): from the annotation the
    /// state matches best, towards its clip's next or previous frame.
    #[arg(long, default_value_t = 0)]
    clip_every: u64,
    /// The clip move's Gaussian widths as a fraction of the Gaussian proposal's.
    #[arg(long, default_value_t = pairlift_core::sampler::clip::CLIP_WIDTH_SCALE,
        value_parser = crate::cli_args::positive)]
    clip_width_scale: f64,
    /// A data-driven jump every N steps (0: none, the default): to a pose lifted from one of
    /// --jump-pool annotations, refit to the run's skeleton, with the view it was annotated
    /// under (only lifts inside the truncation window enter the pool; run.json says how many).
    #[arg(long, default_value_t = 0)]
    jump_every: u64,
    /// Annotations lifted for the jump pool (spread evenly over the knowledge base).
    #[arg(long, default_value_t = 200, value_parser = crate::cli_args::count::<usize>)]
    jump_pool: usize,
    /// A sweep of view moves every N steps.
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    view_every: u64,
    /// Bone lengths for both persons (pairlift.skeleton JSON, as run.json's "skeleton");
    /// the seeds are refit to it. Default: each seed's own.
    #[arg(long, value_name = "SKELETON.json")]
    skeleton: Option<PathBuf>,
    /// Let bone lengths move (the paper's translation along the bone) within this many
    /// metres of the skeleton's. Default: fixed.
    #[arg(long, value_name = "METRES", value_parser = crate::cli_args::positive)]
    bone_tolerance: Option<f64>,
    /// Random seed; with the chain index it fixes every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Truncation constant c of eq. 11 (above 1; inf: no truncation).
    #[arg(long, default_value_t = 100.0, value_parser = crate::cli_args::above_one)]
    c: f64,
    /// Proposal: velocity (eq. 12) or gaussian.
    #[arg(long, default_value = "velocity", value_parser = ["velocity", "gaussian"])]
    proposal: String,
    /// Scale the proposal widths sigma_0.
    #[arg(long, default_value_t = 1.0, value_parser = crate::cli_args::positive)]
    width_scale: f64,
    /// The likelihood bandwidth sigma_l (the paper's and SPEC 6's is 0.01).
    #[arg(long, default_value_t = 0.01, value_parser = crate::cli_args::positive)]
    sigma_l: f64,
    /// Scale of the lifted annotated motion in the velocity-biased proposal (1 = eq. 12 as
    /// written, which stalls: see docs/sampler.md).
    #[arg(long, default_value_t = 0.1, value_parser = crate::cli_args::non_negative)]
    velocity_scale: f64,
    /// Use Akhter & Black's joint-angle limits from this jointAngleModel_v2.mat (your copy).
    #[arg(long, value_name = "MAT")]
    akhter_black: Option<PathBuf>,
    /// The likelihood's 2D dissimilarity: interaction-coordinates (the paper's d_I), cartesian
    /// or shape-context (the alternatives of the paper's Fig. 9).
    #[arg(long, default_value = "interaction-coordinates",
        value_parser = ["interaction-coordinates", "cartesian", "shape-context"])]
    dissimilarity: String,
    /// Sample the prior alone (no likelihood; Gaussian proposal), the paper's Fig. 6(a).
    #[arg(long)]
    prior_only: bool,
    /// For tests: behave as if Ctrl-C came after this many blocks.
    #[arg(long, hide = true)]
    interrupt_after_blocks: Option<u64>,
    /// Threads (default: all cores); the output does not depend on it.
    #[arg(long, value_parser = crate::cli_args::count::<usize>)]
    threads: Option<usize>,
}

/// The pose-pairs of a BVH pair of takes, person A's file then person B's, each one person.
fn bvh_seed_pairs(
    a: &std::path::Path,
    b: &std::path::Path,
    mapping: Option<&crate::mapping::Mapping>,
) -> Result<Vec<PosePair>> {
    // pairlift writes BVH in centimetres unless told otherwise (convert --bvh-unit).
    let one = |p: &std::path::Path| -> Result<Vec<pairlift_core::skeleton::Person>> {
        let (mut persons, _) = crate::mapping::bvh_persons(p, mapping, 100.0)?;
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
fn mapping_name(m: &crate::mapping::Mapping) -> Value {
    match m {
        crate::mapping::Mapping::Pairlift => json!("pairlift"),
        crate::mapping::Mapping::Salsa => json!("salsa"),
        crate::mapping::Mapping::File(p) => json!(p),
    }
}

pub fn load_seeds(a: &Args) -> Result<(Vec<PosePair>, Value)> {
    if let Some(p) = &a.seeds {
        let pairs = pairlift_io::json::read_posepairs(p)?;
        if pairs.is_empty() {
            bail!("{}: no pose-pairs to seed from", p.display());
        }
        crate::pair_check::check(&p.display().to_string(), &pairs)?;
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
        crate::pair_check::check(&format!("{} frame {frame}", a.bvh[0].display()), &[pair])?;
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
fn run_bytes(a: &Args) -> f64 {
    let per_block = a.block.min(a.steps) / a.thin + 1;
    let record = std::mem::size_of::<pairlift_core::sampler::pair::Record>() as f64;
    a.chains as f64 * (CHAIN_BYTES + a.views as f64 * VIEW_BYTES + per_block as f64 * record)
}

/// What a new run is refused for before anything is read or written: options that do nothing,
/// --thin above --steps, a request that does not fit in memory, a place it cannot be written.
fn check_new_run(a: &Args, out: &std::path::Path, ann: &std::path::Path) -> Result<()> {
    if a.bvh.is_empty() && (a.frame.is_some() || a.mapping.is_some()) {
        bail!(
            "--frame and --mapping choose the seed of --bvh A.bvh B.bvh; without --bvh they do nothing"
        );
    }
    if a.thin > a.steps {
        bail!(
            "--thin {} keeps every {}-th step of --steps {}: no sample would be written; ask for \
             --thin at most --steps",
            a.thin,
            a.thin,
            a.steps
        );
    }
    crate::memory::check(
        &format!("--chains {} with --views {}", a.chains, a.views),
        run_bytes(a),
    )?;
    if !ann.is_file() {
        bail!("--annotations {}: no such file", ann.display());
    }
    // An existing run folder is the run code's to judge (it points to --resume).
    if crate::output::is_run_folder(out) {
        return Ok(());
    }
    crate::output::check_dir("--out", out, &[], false)
}

pub fn run_cmd(a: Args) -> Result<()> {
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting up threads")?;
    }
    let (dir, meta, settings, resume, seeds, ann_path) = match &a.resume {
        Some(dir) => {
            let meta = read_run_json(dir)?;
            let version = run_format_version(&meta);
            if version != RUN_FORMAT_VERSION {
                bail!(
                    "{}: this run folder is of run format {version} (pairlift's sampler v1); this \
                     pairlift writes format {RUN_FORMAT_VERSION} and cannot continue it. Its samples \
                     still open in view, lift and eval; start a new run to sample further",
                    dir.join("run.json").display()
                );
            }
            let settings: SampleSettings = serde_json::from_value(meta["settings"].clone())
                .with_context(|| {
                    format!("{}: settings unreadable", dir.join("run.json").display())
                })?;
            if meta["status"] == "complete" {
                bail!(
                    "{}: the run is complete ({} samples); nothing to resume",
                    dir.display(),
                    meta["samples"]
                );
            }
            let cps = read_checkpoints(dir)?;
            let seeds: Vec<PosePair> =
                serde_json::from_value::<Vec<Vec<[f64; 3]>>>(meta["seed_pairs"].clone())
                    .context("run.json: seed_pairs unreadable")?
                    .iter()
                    .map(|p| PosePair::from_rows(&std::array::from_fn(|k| p[k])))
                    .collect();
            let ann = PathBuf::from(
                meta["inputs"]["annotations"]
                    .as_str()
                    .context("run.json: inputs.annotations")?,
            );
            (dir.clone(), meta, settings, Some(cps), seeds, ann)
        }
        None => {
            let out = a.out.clone().expect("clap requires --out");
            let ann = a.annotations.clone().expect("clap requires --annotations");
            check_new_run(&a, &out, &ann)?;
            let (mut seeds, seed_src) = load_seeds(&a)?;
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
                steps: a.steps,
                block: a.block,
                thin: a.thin,
                views: a.views,
                seed: a.seed,
                c: a.c,
                proposal: if a.proposal == "gaussian" {
                    ProposalKind::Gaussian
                } else {
                    ProposalKind::Velocity
                },
                prior_only: a.prior_only,
                sigma_l: a.sigma_l,
                dissimilarity: DissimilarityKind::parse(&a.dissimilarity)
                    .context("clap checks --dissimilarity")?,
                views_mode: if a.views_mode == "frozen" {
                    ViewsMode::Frozen
                } else {
                    ViewsMode::Auxiliary
                },
                reference: if a.reference == "chain-views" {
                    Reference::ChainViews
                } else {
                    Reference::BestView
                },
                bone_tolerance: a.bone_tolerance,
                reference_margin: a.reference_margin,
                warmup: a.warmup,
                ..SampleSettings::default()
            };
            settings.view_moves.every = a.view_every;
            settings.clip.every = a.clip_every;
            settings.jump.every = a.jump_every;
            settings.jump.pool = a.jump_pool;
            settings.clip.sigma = Widths::DEFAULT.scaled(a.clip_width_scale);
            settings.widths = settings.widths.scaled(a.width_scale);
            settings.velocity.sigma0 = settings.velocity.sigma0.scaled(a.width_scale);
            settings.velocity.scale = a.velocity_scale;
            let ann_abs =
                std::fs::canonicalize(&ann).with_context(|| format!("{}", ann.display()))?;
            let mut meta = new_meta(&ann_abs, seed_src, &settings, &seeds);
            if let Some(p) = &a.akhter_black {
                let p = std::fs::canonicalize(p).with_context(|| p.display().to_string())?;
                meta["prior"]["limits"] = json!("akhter-black");
                meta["prior"]["akhter_black"] = json!(p);
            }
            (out, meta, settings, None, seeds, ann_abs)
        }
    };
    run_job(
        Job {
            dir,
            meta,
            settings,
            resume,
            seeds,
            annotations: ann_path,
            interrupt_after_blocks: a.interrupt_after_blocks,
        },
        true,
    )
    .map(|_| ())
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
pub fn run_job(job: Job, verbose: bool) -> Result<Outcome> {
    let stop = stop_on_ctrl_c(
        "stopping after this block (press Ctrl-C again to quit at once; --resume continues)",
    )?;
    run_job_until(job, &stop, verbose)
}

/// Runs a job until it ends or `stop` is set, with a progress bar on a terminal and (where
/// `verbose`) the closing summary line.
pub fn run_job_until(job: Job, stop: &AtomicBool, verbose: bool) -> Result<Outcome> {
    let (dir, chains) = (job.dir.clone(), job.settings.chains);
    let total = (job.settings.warmup + job.settings.steps) * chains as u64;
    let bar = if std::io::stderr().is_terminal() {
        ProgressBar::new(total)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  {msg}  eta {eta}")
            .expect("a valid template"),
    );
    let o = run_job_with(job, stop, &mut |p| {
        bar.set_position(p.steps);
        bar.set_message(format!(
            "acceptance {:.3}",
            p.accepted as f64 / p.steps.max(1) as f64
        ));
    })?;
    bar.finish_and_clear();
    if verbose {
        eprintln!(
            "{}: {} samples from {chains} chains, {} steps in {:.1} s ({:.1} steps/s), acceptance {:.3}{}",
            dir.display(),
            o.samples,
            o.steps,
            o.elapsed_s,
            o.steps as f64 / o.elapsed_s.max(1e-9),
            o.accepted as f64 / o.steps.max(1) as f64,
            if o.complete {
                ""
            } else {
                "; interrupted: continue with --resume"
            }
        );
    }
    Ok(o)
}
