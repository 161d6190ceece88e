//! `pairlift sample`: MCMC from seeds to a run folder; `--resume` continues an interrupted run.

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use pairlift_core::PosePair;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{
    Candidates, Cartesian, Dissimilarity, DissimilarityKind, InteractionCoordinates, Likelihood,
    ShapeContext2d,
};
use pairlift_core::pose::{Params, Skeleton, fk, gauge_params};
use pairlift_core::sampler::diagnostics::{bulk_ess, rank_rhat, split_rhat, tail_ess};
use pairlift_core::sampler::gaussian::Widths;
use pairlift_core::sampler::pair::{Checkpoint, Record};
use pairlift_core::sampler::run::{ProposalKind, Reference, SampleSettings, Sink, ViewsMode, run};
use pairlift_core::skeleton::{NJ, joint};
use pairlift_core::view::{SIGMA_V, ViewKde};
use pairlift_io::run::{
    RUN_FORMAT_VERSION, RunFolder, for_each_sample, read_checkpoints, read_run_json,
    run_format_version,
};
use serde_json::{Value, json};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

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
    /// Joint mapping for --bvh (TOML or JSON; default: the CMU salsa mapping).
    #[arg(long, requires = "bvh")]
    mapping: Option<PathBuf>,
    /// The run folder to create.
    #[arg(long, required_unless_present = "resume")]
    out: Option<PathBuf>,
    /// Chains, run in parallel.
    #[arg(long, default_value_t = 2)]
    chains: usize,
    /// Steps a chain.
    #[arg(long, default_value_t = 1000)]
    steps: u64,
    /// Steps between writes and checkpoints.
    #[arg(long, default_value_t = 100)]
    block: u64,
    /// Warm-up steps a chain before sampling: the proposal scale adapts, nothing is recorded.
    #[arg(long, default_value_t = 500)]
    warmup: u64,
    /// Keep every N-th step.
    #[arg(long, default_value_t = 1)]
    thin: u64,
    /// View samples m a likelihood (auxiliary variables of each chain).
    #[arg(long, default_value_t = 16)]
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
    #[arg(long, default_value_t = pairlift_core::sampler::run::REFERENCE_MARGIN)]
    reference_margin: f64,
    /// A clip-following move every N steps (0: none, the default): from the annotation the
    /// state matches best, towards its clip's next or previous frame.
    #[arg(long, default_value_t = 0)]
    clip_every: u64,
    /// The clip move's Gaussian widths as a fraction of the Gaussian proposal's.
    #[arg(long, default_value_t = pairlift_core::sampler::clip::CLIP_WIDTH_SCALE)]
    clip_width_scale: f64,
    /// A data-driven jump every N steps (0: none, the default): to a pose lifted from one of
    /// --jump-pool annotations, refit to the run's skeleton, with the view it was annotated
    /// under (only lifts inside the truncation window enter the pool; run.json says how many).
    #[arg(long, default_value_t = 0)]
    jump_every: u64,
    /// Annotations lifted for the jump pool (spread evenly over the knowledge base).
    #[arg(long, default_value_t = 200)]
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
    #[arg(long, value_name = "METRES")]
    bone_tolerance: Option<f64>,
    /// Random seed; with the chain index it fixes every random stream.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Truncation constant c of eq. 11.
    #[arg(long, default_value_t = 100.0)]
    c: f64,
    /// Proposal: velocity (eq. 12) or gaussian.
    #[arg(long, default_value = "velocity", value_parser = ["velocity", "gaussian"])]
    proposal: String,
    /// Scale the proposal widths sigma_0.
    #[arg(long, default_value_t = 1.0)]
    width_scale: f64,
    /// The likelihood bandwidth sigma_l (the paper's and SPEC 6's is 0.01).
    #[arg(long, default_value_t = 0.01)]
    sigma_l: f64,
    /// Scale of the lifted annotated motion in the velocity-biased proposal (1 = eq. 12 as
    /// written, which stalls: see docs/sampler.md).
    #[arg(long, default_value_t = 0.1)]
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
    #[arg(long)]
    threads: Option<usize>,
}

pub fn load_seeds(a: &Args) -> Result<(Vec<PosePair>, Value)> {
    if let Some(p) = &a.seeds {
        let pairs = pairlift_io::json::read_posepairs(p)?;
        if pairs.is_empty() {
            bail!("{}: no pose-pairs to seed from", p.display());
        }
        return Ok((pairs, json!({"seeds": p})));
    }
    if a.bvh.len() == 2 {
        let frame = a.frame.context("--bvh needs --frame F")?;
        let m = match &a.mapping {
            Some(p) => pairlift_io::bvh::JointMapping::read(p)?,
            None => pairlift_io::bvh::JointMapping::cmu_salsa(),
        };
        let pairs = pairlift_io::bvh::load_pair(&a.bvh[0], &a.bvh[1], &m)?;
        let pair = *pairs.get(frame).with_context(|| {
            format!(
                "{}: frame {frame} asked for, the takes have {} frames",
                a.bvh[0].display(),
                pairs.len()
            )
        })?;
        return Ok((
            vec![pair],
            json!({"bvh": a.bvh, "frame": frame, "mapping": a.mapping}),
        ));
    }
    bail!("no seed: give --seeds PAIRS.json, or --bvh A.bvh B.bvh --frame F")
}

/// Writes each block to the run folder and keeps run.json current.
struct FolderSink {
    folder: RunFolder,
    meta: Value,
    started: Instant,
    elapsed_before: f64,
}

impl FolderSink {
    fn meta_with(&self, status: &str, cps: &[Checkpoint]) -> Value {
        let mut m = self.meta.clone();
        m["status"] = json!(status);
        m["samples"] = json!(self.folder.rows());
        m["elapsed_s"] = json!(self.elapsed_before + self.started.elapsed().as_secs_f64());
        m["chains"] = cps
            .iter()
            .map(|c| json!({"chain": c.chain, "steps": c.steps, "accepted": c.accepted,
                "acceptance": if c.steps > 0 { c.accepted as f64 / c.steps as f64 } else { 0.0 }, "log_f0": c.log_f0,
                "moves": c.moves.iter().map(|m| json!({"move": m.name, "proposed": m.proposed,
                    "accepted": m.accepted, "acceptance": m.acceptance()})).collect::<Vec<_>>()}))
            .collect();
        m
    }
}

impl Sink for FolderSink {
    fn block(&mut self, records: &[Record], cps: &[Checkpoint]) -> std::result::Result<(), String> {
        self.folder.append(records).map_err(|e| e.to_string())?;
        self.folder.checkpoint(cps).map_err(|e| e.to_string())?;
        let m = self.meta_with("running", cps);
        self.folder.write_run_json(&m).map_err(|e| e.to_string())
    }
}

fn angle_at(j: &[[f32; 3]], a: usize, b: usize, c: usize) -> f64 {
    let v = |k: usize| glam::DVec3::new(j[k][0] as f64, j[k][1] as f64, j[k][2] as f64);
    (v(a) - v(b)).angle_between(v(c) - v(b))
}

/// Samples a chain the diagnostics keep at least (at most twice as many, evenly spaced).
pub const DIAGNOSTIC_CAP: usize = 65_536;

/// R-hat, ESS and distance from the seed over the run folder's samples (evenly thinned past
/// [`DIAGNOSTIC_CAP`] samples a chain, so that memory does not grow with the run).
pub fn diagnostics(dir: &Path, chains: usize, seeds: &[PosePair], elapsed: f64) -> Result<Value> {
    let names = [
        "root_distance",
        "a_l_knee_angle",
        "b_r_elbow_angle",
        "a_b_head_distance",
    ];
    let mut series: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); chains]; names.len()];
    let mut travel = vec![(0.0f64, 0.0f64); chains];
    // Memory flat in the number of samples: past 2 x DIAGNOSTIC_CAP samples a chain the series
    // keep every other one and the stride doubles (evenly spaced; unchanged below the cap).
    let mut seen = vec![0u64; chains];
    let mut stride = vec![1u64; chains];
    for_each_sample(dir, |c, j| {
        if c >= chains {
            return;
        }
        let s = &seeds[c % seeds.len()];
        let mean: f64 = (0..2 * NJ)
            .map(|k| {
                (glam::DVec3::new(j[k][0] as f64, j[k][1] as f64, j[k][2] as f64) - s.0[k]).length()
            })
            .sum::<f64>()
            / (2 * NJ) as f64;
        travel[c] = (mean, travel[c].1.max(mean));
        let i = seen[c];
        seen[c] += 1;
        if !i.is_multiple_of(stride[c]) {
            return;
        }
        if series[0][c].len() >= 2 * DIAGNOSTIC_CAP {
            for sr in series.iter_mut() {
                let kept: Vec<f64> = sr[c].iter().copied().step_by(2).collect();
                sr[c] = kept;
            }
            stride[c] *= 2;
            if !i.is_multiple_of(stride[c]) {
                return;
            }
        }
        let d = |a: usize, b: usize| {
            ((j[a][0] - j[b][0]).powi(2)
                + (j[a][1] - j[b][1]).powi(2)
                + (j[a][2] - j[b][2]).powi(2))
            .sqrt() as f64
        };
        series[0][c].push(d(joint::PELVIS, NJ + joint::PELVIS));
        series[1][c].push(angle_at(j, joint::L_HIP, joint::L_KNEE, joint::L_ANKLE));
        series[2][c].push(angle_at(
            j,
            NJ + joint::R_SHOULDER,
            NJ + joint::R_ELBOW,
            NJ + joint::R_WRIST,
        ));
        series[3][c].push(d(joint::HEAD, NJ + joint::HEAD));
    })?;
    let mut out = serde_json::Map::new();
    for (n, s) in names.iter().zip(&series) {
        let ess = bulk_ess(s);
        out.insert(
            n.to_string(),
            json!({"rhat": rank_rhat(s), "split_rhat": split_rhat(s), "bulk_ess": ess,
                "tail_ess": tail_ess(s), "ess_per_s": ess / elapsed.max(1e-9)}),
        );
    }
    out.insert("thinned_every".into(), json!(stride));
    out.insert(
        "distance_from_seed_m".into(),
        travel
            .iter()
            .map(|(last, max)| json!({"last": last, "max": max}))
            .collect(),
    );
    Ok(Value::Object(out))
}

/// A sampling run to start or continue, however it was asked for (CLI, demo).
pub struct Job {
    pub dir: PathBuf,
    pub meta: Value,
    pub settings: SampleSettings,
    pub resume: Option<Vec<Checkpoint>>,
    pub seeds: Vec<PosePair>,
    pub annotations: PathBuf,
    pub interrupt_after_blocks: Option<u64>,
    /// Print the closing summary line.
    pub verbose: bool,
}

/// The run.json skeleton of a new run.
pub fn new_meta(
    annotations: &Path,
    seed_source: Value,
    settings: &SampleSettings,
    seeds: &[PosePair],
) -> Value {
    json!({
        "format": "pairlift.run", "version": RUN_FORMAT_VERSION, "pairlift": env!("CARGO_PKG_VERSION"),
        "command": std::env::args().collect::<Vec<_>>(),
        "inputs": {"annotations": annotations, "seed_source": seed_source},
        "settings": settings,
        "likelihood": {"dissimilarity": if settings.prior_only { "none" } else { settings.dissimilarity.name() },
            "candidates": "exact", "sigma_v": SIGMA_V},
        "prior": {"limits": "anatomical", "capsules": "one-bone-apart", "alpha": 10.0, "sigma_p": 0.05, "max_invalid": 8},
        "seed_pairs": seeds.iter().map(|p| p.to_rows().to_vec()).collect::<Vec<_>>(),
        "gauge": "person A's root frame: A's pelvis at the origin, A's left/up/forward along +x/+y/+z",
    })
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
            if a.chains == 0 || a.steps == 0 {
                bail!("--chains and --steps must be at least 1");
            }
            if !(a.c > 1.0 && a.width_scale > 0.0 && a.sigma_l > 0.0) {
                bail!("--c must be above 1, --width-scale and --sigma-l above 0");
            }
            let (mut seeds, seed_src) = load_seeds(&a)?;
            if let Some(p) = &a.skeleton {
                let sk = pairlift_io::json::read_skeleton(p)?;
                seeds = seeds
                    .iter()
                    .map(|s| fk(&sk.refit(&gauge_params(s))))
                    .collect();
            }
            if !(a.reference_margin.is_finite() && a.reference_margin >= 0.0) {
                bail!(
                    "--reference-margin must be a finite number >= 0, got {}",
                    a.reference_margin
                );
            }
            if let Some(t) = a.bone_tolerance
                && !(t.is_finite() && t > 0.0 && t <= 0.2)
            {
                bail!("--bone-tolerance must be above 0 and at most 0.2 m, got {t}");
            }
            let mut settings = SampleSettings {
                chains: a.chains,
                steps: a.steps,
                block: a.block.max(1),
                thin: a.thin.max(1),
                views: a.views.max(1),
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
            if !(a.clip_width_scale.is_finite() && a.clip_width_scale > 0.0) {
                bail!(
                    "--clip-width-scale must be above 0, got {}",
                    a.clip_width_scale
                );
            }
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
    run_job(Job {
        dir,
        meta,
        settings,
        resume,
        seeds,
        annotations: ann_path,
        interrupt_after_blocks: a.interrupt_after_blocks,
        verbose: true,
    })
    .map(|_| ())
}

/// Removes the files a new run folder was made with (and the folder, where that empties it).
fn remove_new_run(dir: &Path) {
    for f in ["samples.npy", "samples.csv", "run.json"] {
        let _ = std::fs::remove_file(dir.join(f));
    }
    if let Ok(rd) = std::fs::read_dir(dir.join("checkpoint")) {
        for e in rd.flatten() {
            let name = e.file_name();
            if name.to_string_lossy().starts_with("chain-") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let _ = std::fs::remove_dir(dir.join("checkpoint"));
    let _ = std::fs::remove_dir(dir);
}

/// What a finished (or interrupted) run did.
pub struct Outcome {
    pub steps: u64,
    pub accepted: u64,
}

/// Runs a job to its end or to an interruption (Ctrl-C), writing the run folder.
pub fn run_job(job: Job) -> Result<Outcome> {
    let stop = stop_on_ctrl_c(
        "stopping after this block (press Ctrl-C again to quit at once; --resume continues)",
    )?;
    run_job_with(job, &stop, std::io::stderr().is_terminal())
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

/// Runs a job until it ends or `stop` is set (checked after each block), without touching the
/// process's signal handlers: for runs started inside a long-lived process (`pairlift view`).
pub fn run_job_with(job: Job, stop: &AtomicBool, progress_bar: bool) -> Result<Outcome> {
    let seqs = pairlift_io::json::read_annotations(&job.annotations)?;
    let kb = KnowledgeBase::new(&seqs).with_context(|| job.annotations.display().to_string())?;
    drop(seqs);
    let kde = ViewKde::new(kb.views(), SIGMA_V).context("no views")?;
    let (sigma_l, exact) = (job.settings.sigma_l, Candidates::Exact);
    match job.settings.dissimilarity {
        DissimilarityKind::InteractionCoordinates => {
            let lik = Likelihood::with(&kb, InteractionCoordinates, sigma_l, exact);
            run_loaded(job, &lik, &kde, stop, progress_bar)
        }
        DissimilarityKind::Cartesian => {
            let lik = Likelihood::with(&kb, Cartesian, sigma_l, exact);
            run_loaded(job, &lik, &kde, stop, progress_bar)
        }
        DissimilarityKind::ShapeContext => {
            let lik = Likelihood::with(&kb, ShapeContext2d, sigma_l, exact);
            run_loaded(job, &lik, &kde, stop, progress_bar)
        }
    }
}

/// [`run_job_with`] once the knowledge base is loaded and the likelihood built.
fn run_loaded<D: Dissimilarity>(
    job: Job,
    lik: &Likelihood<'_, D>,
    kde: &ViewKde,
    stop: &AtomicBool,
    progress_bar: bool,
) -> Result<Outcome> {
    let Job {
        dir,
        meta,
        settings,
        resume,
        seeds,
        annotations: _,
        interrupt_after_blocks,
        verbose,
    } = job;
    // A new run writes its seeds in the gauge of its samples (person A's root frame), with the
    // skeleton each keeps; a resumed run reads them back and takes the same path to theta.
    let mut meta = meta;
    let seeds: Vec<PosePair> = if resume.is_none() {
        let fixed: Vec<PosePair> = seeds.iter().map(|p| fk(&gauge_params(p))).collect();
        meta["seed_pairs"] = json!(
            fixed
                .iter()
                .map(|p| p.to_rows().to_vec())
                .collect::<Vec<_>>()
        );
        meta["skeletons"] = fixed
            .iter()
            .map(|p| pairlift_io::json::skeleton_value(&Skeleton::of(&gauge_params(p))))
            .collect();
        fixed
    } else {
        seeds
    };
    let akhter = meta["prior"]["akhter_black"].as_str().map(PathBuf::from);
    let prior = pairlift::prior_with(akhter.as_deref()).map_err(anyhow::Error::msg)?;
    let folder = match &resume {
        None => RunFolder::create(&dir)?,
        Some(cps) => RunFolder::reopen(&dir, cps.iter().map(|c| c.steps / settings.thin).sum())?,
    };
    let elapsed_before = meta["elapsed_s"].as_f64().unwrap_or(0.0);
    let mut sink = FolderSink {
        folder,
        meta,
        started: Instant::now(),
        elapsed_before,
    };
    // run.json exists from the start, so a folder is never without its settings.
    let start_meta = sink.meta_with("running", resume.as_deref().unwrap_or(&[]));
    sink.folder.write_run_json(&start_meta)?;
    let total = (settings.warmup + settings.steps) * settings.chains as u64;
    let bar = if progress_bar {
        ProgressBar::new(total)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  {msg}  eta {eta}")
            .expect("a valid template"),
    );
    let thetas: Vec<Params> = seeds.iter().map(gauge_params).collect();
    let interrupt_after = interrupt_after_blocks;
    let mut blocks_done = 0u64;
    let result = run(
        &prior,
        lik,
        kde,
        &thetas,
        &settings,
        resume.as_deref(),
        &mut sink,
        stop,
        &mut |p| {
            blocks_done += 1;
            if interrupt_after.is_some_and(|k| blocks_done >= k) {
                stop.store(true, Ordering::SeqCst);
            }
            bar.set_position(p.steps);
            bar.set_message(format!(
                "acceptance {:.3}",
                p.accepted as f64 / p.steps.max(1) as f64
            ));
        },
    );
    let summaries = match result {
        Ok(s) => s,
        Err(e) => {
            // A new run that failed before its first block leaves nothing behind.
            if resume.is_none() && sink.folder.rows() == 0 {
                remove_new_run(&dir);
            }
            return Err(e.into());
        }
    };
    bar.finish_and_clear();
    let steps_done: u64 = summaries.iter().map(|s| s.steps).sum();
    let complete = summaries.iter().all(|s| s.steps >= settings.steps);
    let elapsed = sink.elapsed_before + sink.started.elapsed().as_secs_f64();
    let cps = read_checkpoints(&dir)?;
    let mut m = sink.meta_with(if complete { "complete" } else { "interrupted" }, &cps);
    m["steps_per_s"] = json!(steps_done as f64 / elapsed.max(1e-9));
    let accepted: u64 = summaries.iter().map(|s| s.accepted).sum();
    m["accepted_per_s"] = json!(accepted as f64 / elapsed.max(1e-9));
    m["diagnostics"] = diagnostics(&dir, settings.chains, &seeds, elapsed)?;
    m["jump_pool"] = json!(summaries.iter().map(|s| s.jump_pool).collect::<Vec<_>>());
    sink.folder.write_run_json(&m)?;
    if verbose {
        eprintln!(
            "{}: {} samples from {} chains, {steps_done} steps in {elapsed:.1} s ({:.1} steps/s), acceptance {:.3}{}",
            dir.display(),
            sink.folder.rows(),
            settings.chains,
            steps_done as f64 / elapsed.max(1e-9),
            accepted as f64 / steps_done.max(1) as f64,
            if complete {
                ""
            } else {
                "; interrupted: continue with --resume"
            }
        );
    }
    Ok(Outcome {
        steps: steps_done,
        accepted,
    })
}
