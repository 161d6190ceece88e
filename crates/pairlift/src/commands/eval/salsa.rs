//! `pairlift eval salsa`: the paper's salsa evaluation (sec. 6, Figs. 6-9 and 11) end to end,
//! for two protocols, written as one report.
//!
//! Stages, each kept in the work folder so that running the command again continues where it
//! stopped: prepare the data, sample each density from the same seed, measure coverage, gap
//! closed and plausibility, embed by MDS, draw, report.

use super::coverage::read_samples;
use super::report::{self, Density, ProtocolResult, Results, RunResult};
use crate::commands::prepare;
use crate::commands::sample::{Report, run_job_until};
use crate::reference::close;
use crate::run::{Job, Start, continuation, new_meta};
use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, DissimilarityKind, Likelihood};
use pairlift_core::math::evenly;
use pairlift_core::sampler::run::{ProposalKind, SampleSettings};
use pairlift_core::view::{SIGMA_V, View, ViewKde};
use pairlift_eval::coverage::{Metric, Set, minima};
use pairlift_eval::gap::{Gap, gap_closed};
use pairlift_eval::metrics::{Prepared, d_c, d_i3};
use pairlift_eval::plots::{Group, Panel, Series, write_coverage, write_scatter};
use pairlift_eval::sheet::{nearest_row, write_sheet};
use pairlift_io::json::write_atomic;
use pairlift_io::run::{Status, read_checkpoints, read_meta};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Run the salsa evaluation and write its report.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift eval salsa --out eval-salsa --report docs/results/salsa.md
  pairlift eval salsa --out /tmp/eval-quick --quick          # a small version (CI)

Two protocols: `paper` (knowledge base and ground truth from all takes, as the paper's sec. 6)
and `held-out` (knowledge base from --held-out-kb takes, ground truth from --held-out-gt takes).
Densities, all from the same seed: interaction coordinates, Cartesian, shape context (each with
the velocity-biased proposal), prior only (unbiased proposal); and, for the paper protocol, the
interaction-coordinate likelihood with the unbiased proposal (the ablation of Figs. 6-7).
Gap closed (SPEC 8) against each protocol's oracle set (data/oracle.json: the mocap pose-pairs
behind its annotations; never given to the sampler), with a 95 % bootstrap interval over the
ground truth (--bootstrap replicates).
Everything is kept in --out: run the same command again after an interruption to continue.")]
pub struct SalsaArgs {
    /// The cmu-salsa folder (default: $PAIRLIFT_DATA/cmu-salsa).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Work folder: prepared data, runs, cached measurements.
    #[arg(long)]
    out: PathBuf,
    /// The report (default OUT/salsa.md); its pictures are written beside it.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Knowledge-base clips a protocol.
    #[arg(long, default_value_t = 300, value_parser = crate::commands::cli::args::count::<usize>)]
    clips: usize,
    /// Frames a clip.
    #[arg(long, default_value_t = 20, value_parser = crate::commands::cli::args::count::<usize>)]
    clip_len: usize,
    /// Ground-truth pose-pairs a protocol (coverage is measured over all of them).
    #[arg(long, default_value_t = 600, value_parser = crate::commands::cli::args::count::<usize>)]
    gt: usize,
    /// Samples a density (all chains together).
    #[arg(long, default_value_t = 100_000, value_parser = crate::commands::cli::args::count::<usize>)]
    samples: usize,
    /// Sample counts the tables report (the curves have more points).
    #[arg(long, value_delimiter = ',', default_value = "1000,10000,100000", value_parser = crate::commands::cli::args::count::<usize>)]
    at: Vec<usize>,
    /// Chains a density.
    #[arg(long, default_value_t = 2, value_parser = crate::commands::cli::args::count::<usize>)]
    chains: usize,
    /// View samples m of the likelihood.
    #[arg(long, default_value_t = 16, value_parser = crate::commands::cli::args::count::<usize>)]
    views: usize,
    /// Random seed of data preparation and sampling.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The take whose frame seeds every chain.
    #[arg(long, default_value = "01")]
    seed_take: String,
    /// The frame of --seed-take.
    #[arg(long, default_value_t = 1200)]
    seed_frame: usize,
    /// Knowledge-base takes of the held-out protocol.
    #[arg(long, value_delimiter = ',', default_value = "01,02,03,04,05,06,07")]
    held_out_kb: Vec<String>,
    /// Ground-truth takes of the held-out protocol.
    #[arg(long, value_delimiter = ',', default_value = "09,10,11,12,13,14,15")]
    held_out_gt: Vec<String>,
    /// Ground-truth pairs in the MDS picture.
    #[arg(long, default_value_t = 300, value_parser = crate::commands::cli::args::count::<usize>)]
    mds_gt: usize,
    /// Samples of each density and sample count in the MDS picture.
    #[arg(long, default_value_t = 150, value_parser = crate::commands::cli::args::count::<usize>)]
    mds_samples: usize,
    /// Samples a run whose plausibility (best d_I to the annotations) is measured.
    #[arg(long, default_value_t = 300, value_parser = crate::commands::cli::args::count::<usize>)]
    plausibility_samples: usize,
    /// Views over which plausibility takes the best d_I.
    #[arg(long, default_value_t = 32, value_parser = crate::commands::cli::args::count::<usize>)]
    plausibility_views: usize,
    /// A small version for CI: 10 clips of 10 frames, 60 ground-truth pairs, 1,000 samples.
    #[arg(long)]
    quick: bool,
    /// Bootstrap replicates of the gap closed's interval (resampling the ground truth).
    #[arg(long, default_value_t = pairlift_eval::gap::REPLICATES, value_parser = crate::commands::cli::args::count::<usize>)]
    bootstrap: usize,
    /// Threads (default: all cores); results do not depend on it.
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    threads: Option<usize>,
}

/// The densities compared, in the paper's colours (Fig. 9: red, green, blue, black).
pub const DENSITIES: [Density; 5] = [
    Density {
        key: DissimilarityKind::InteractionCoordinates.name(),
        label: "interaction coord.",
        colour: (220, 30, 30),
        dissimilarity: Some(DissimilarityKind::InteractionCoordinates),
        velocity: true,
    },
    Density {
        key: DissimilarityKind::Cartesian.name(),
        label: "Cartesian",
        colour: (20, 150, 40),
        dissimilarity: Some(DissimilarityKind::Cartesian),
        velocity: true,
    },
    Density {
        key: DissimilarityKind::ShapeContext.name(),
        label: "shape context",
        colour: (30, 70, 220),
        dissimilarity: Some(DissimilarityKind::ShapeContext),
        velocity: true,
    },
    Density {
        key: "prior-only",
        label: "prior only",
        colour: (0, 0, 0),
        dissimilarity: None,
        velocity: false,
    },
    Density {
        key: "interaction-coordinates-unbiased",
        label: "IC, unbiased prop.",
        colour: (230, 140, 20),
        dissimilarity: Some(DissimilarityKind::InteractionCoordinates),
        velocity: false,
    },
];

const METRICS: [Metric; 3] = [
    Metric::InteractionCoordinates,
    Metric::Cartesian,
    Metric::ShapeContext,
];

/// The sizes of one evaluation, after --quick.
struct Sizes {
    clips: usize,
    clip_len: usize,
    gt: usize,
    samples: usize,
    at: Vec<usize>,
    mds_gt: usize,
    mds_samples: usize,
    plausibility_samples: usize,
}

impl Sizes {
    fn of(a: &SalsaArgs) -> Self {
        if a.quick {
            return Sizes {
                clips: 10,
                clip_len: 10,
                gt: 60,
                samples: 1000,
                at: vec![100, 1000],
                mds_gt: 40,
                mds_samples: 20,
                plausibility_samples: 20,
            };
        }
        let mut at: Vec<usize> = a.at.iter().map(|n| (*n).min(a.samples)).collect();
        at.sort_unstable();
        at.dedup();
        Sizes {
            clips: a.clips,
            clip_len: a.clip_len,
            gt: a.gt,
            samples: a.samples,
            at,
            mds_gt: a.mds_gt,
            mds_samples: a.mds_samples,
            plausibility_samples: a.plausibility_samples,
        }
    }

    /// The curves' sample counts: 1-2-5 steps from 100 to all samples, and the table's.
    fn curve(&self) -> Vec<usize> {
        let mut v: Vec<usize> = Vec::new();
        let mut d = 100;
        while d <= self.samples {
            v.extend([d, 2 * d, 5 * d].into_iter().filter(|n| *n <= self.samples));
            d *= 10;
        }
        v.extend(&self.at);
        v.push(self.samples);
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// Coverage of one run, cached beside it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
struct CoverageCache {
    samples: usize,
    gt: usize,
    prefixes: Vec<usize>,
    /// Per metric (report name), the coverage at each prefix.
    coverage: Vec<(String, Vec<f64>)>,
    /// Per metric, seconds to measure.
    seconds: Vec<(String, f64)>,
    plausibility: (f64, f64),
    /// The plausibility's 90th percentile (absent in caches made before it was measured).
    #[serde(default)]
    plausibility_p90: Option<f64>,
    /// Mean and largest D_C (metres, aligned) from the seed over the plausibility samples.
    #[serde(default)]
    spread: Option<(f64, f64)>,
    /// The sample counts of `nearest`: the tables' (a subset of `prefixes`).
    #[serde(default)]
    nearest_at: Vec<usize>,
    /// Per metric, at each of `nearest_at`, min over the samples of D(g, s) for each
    /// ground-truth pair g in order: what the gap closed's bootstrap re-averages.
    #[serde(default)]
    nearest: Vec<(String, Vec<Vec<f64>>)>,
}

pub fn run(a: SalsaArgs) -> Result<()> {
    if let Some(p) = &a.report {
        crate::commands::cli::output::check_report("--report", p)?;
    }
    let t0 = Instant::now();
    let revision = report::revision();
    // The command as a user types it (the program's own path replaced by its name).
    let command = std::iter::once("pairlift".to_string())
        .chain(
            std::env::args_os()
                .skip(1)
                .map(|a| a.to_string_lossy().into_owned()),
        )
        .collect::<Vec<_>>()
        .join(" ");
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting up threads")?;
    }
    if a.chains == 0 || a.views == 0 {
        bail!("--chains and --views must be at least 1");
    }
    let sizes = Sizes::of(&a);
    if sizes.samples < a.chains || !sizes.samples.is_multiple_of(a.chains) {
        bail!(
            "--samples {} must be a multiple of --chains {}",
            sizes.samples,
            a.chains
        );
    }
    let data = a
        .data
        .clone()
        .unwrap_or_else(|| pairlift_io::data::data_dir().join("cmu-salsa"));
    if !data.join("60").is_dir() || !data.join("61").is_dir() {
        bail!(
            "{}: not a cmu-salsa folder (it needs 60/ and 61/ with the BVH takes); give --data or set PAIRLIFT_DATA",
            data.display()
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let report_path = a.report.clone().unwrap_or_else(|| a.out.join("salsa.md"));
    let stop = crate::commands::sample::stop_on_ctrl_c(
        "stopping after this block; run the same command again to continue",
    )?;

    // The one seed of every chain: a real frame of the salsa couple.
    let (lead, follow) = pairlift_io::salsa::take_paths(&data, &a.seed_take);
    let pairs =
        pairlift_io::bvh::load_pair(&lead, &follow, &pairlift_io::bvh::JointMapping::cmu_salsa())?;
    let seed = *pairs.get(a.seed_frame).with_context(|| {
        format!(
            "{}: --seed-frame {} asked for, the take has {} frames",
            lead.display(),
            a.seed_frame,
            pairs.len()
        )
    })?;
    if !close(&seed, 1.0) {
        bail!(
            "take {} frame {} is not a close interaction (pelvises over 1 m apart): choose another --seed-frame",
            a.seed_take,
            a.seed_frame
        );
    }

    let all_takes: Vec<String> = pairlift_io::salsa::TAKES
        .iter()
        .map(|s| s.to_string())
        .collect();
    let protocols = [
        ("paper", all_takes.clone(), all_takes.clone()),
        ("held-out", a.held_out_kb.clone(), a.held_out_gt.clone()),
    ];
    let mut results = Vec::new();
    for (pi, (name, kb_takes, gt_takes)) in protocols.iter().enumerate() {
        let dir = a.out.join(name);
        let data_dir = dir.join("data");
        prepare_once(&a, &sizes, &data, &data_dir, kb_takes, gt_takes)?;
        let gt = pairlift_io::json::read_posepairs(&data_dir.join("ground_truth.json"))?;
        let ann = data_dir.join("annotations.json");
        let seqs = pairlift_io::json::read_annotations(&ann)?;
        let kb = KnowledgeBase::new(&seqs).with_context(|| ann.display().to_string())?;
        drop(seqs);
        let densities: &[Density] = if pi == 0 { &DENSITIES } else { &DENSITIES[..4] };
        let plaus_views = plausibility_views(&kb, a.plausibility_views, a.seed)?;
        let gt_sets: Vec<Set> = METRICS.iter().map(|m| Set::new(*m, &gt)).collect();
        // The baseline every density starts from (the seed alone as the sample set) and the
        // reference of the gap closed (the oracle set), each g's nearest distance once.
        let oracle = oracle_once(&data, &data_dir, kb.len())?;
        let refs = references_once(&dir, &gt_sets, &seed, &oracle)?;
        let seed_coverage: Vec<(String, f64)> = refs
            .iter()
            .map(|r| (r.metric.clone(), r.seed_coverage))
            .collect();
        let oracle_coverage: Vec<(String, f64)> = refs
            .iter()
            .map(|r| (r.metric.clone(), r.oracle_coverage))
            .collect();
        // The reference rows through the same function as every run: 0 and 1 by definition.
        let gap_of = |pick: &dyn Fn(&References) -> &[f64]| -> Vec<(String, Gap)> {
            refs.iter()
                .map(|r| {
                    let g = gap_closed(&r.seed, pick(r), &r.oracle, a.bootstrap);
                    (r.metric.clone(), g)
                })
                .collect()
        };
        let seed_gap = gap_of(&|r| &r.seed);
        let oracle_gap = gap_of(&|r| &r.oracle);
        let gt_plausibility =
            plausibility(&kb, &evenly(&gt, sizes.plausibility_samples), &plaus_views);
        let mut runs = Vec::new();
        for d in densities {
            let run_dir = dir.join("runs").join(d.key);
            sample_once(&a, &sizes, d, &run_dir, &ann, &seed, &stop)?;
            let cov = coverage_once(&sizes, &run_dir, &gt_sets, &kb, &plaus_views, &seed)?;
            runs.push(run_result(d, &run_dir, &cov, &refs, a.bootstrap)?);
        }
        results.push(ProtocolResult {
            name: name.to_string(),
            kb_takes: kb_takes.clone(),
            gt_takes: gt_takes.clone(),
            annotations: kb.len(),
            ground_truth: gt.len(),
            gt_plausibility,
            seed_coverage,
            oracle_pairs: oracle.len(),
            oracle_coverage,
            seed_gap,
            oracle_gap,
            runs,
        });
    }

    // Pictures beside the report.
    let pic_dir = report_path
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."));
    std::fs::create_dir_all(&pic_dir).with_context(|| format!("creating {}", pic_dir.display()))?;
    let stem = report_path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "salsa".into());
    let mut pictures = Vec::new();
    for p in &results {
        let file = format!("{stem}-coverage-{}.png", p.name);
        write_coverage(&pic_dir.join(&file), &coverage_panels(p), "samples")?;
        pictures.push((
            format!("Coverage, {} protocol (lower is better)", p.name),
            file,
        ));
    }
    eprintln!("eval salsa: MDS embedding");
    let paper_dir = a.out.join("paper");
    let (mds_file, explained) = mds_picture(&sizes, &paper_dir, &seed, &pic_dir, &stem)?;
    pictures.push(("MDS of D_I3 (paper protocol)".into(), mds_file));
    let sheet_file = format!("{stem}-sheet.png");
    sheet_picture(&paper_dir, &pic_dir.join(&sheet_file))?;
    pictures.push((
        "Samples beside their nearest annotations (paper protocol, interaction coordinates)".into(),
        sheet_file,
    ));

    let res = Results {
        command,
        quick: a.quick,
        seed: a.seed,
        seed_take: a.seed_take.clone(),
        seed_frame: a.seed_frame,
        chains: a.chains,
        views: a.views,
        samples: sizes.samples,
        at: sizes.at.clone(),
        clips: sizes.clips,
        clip_len: sizes.clip_len,
        plausibility_samples: sizes.plausibility_samples,
        plausibility_views: a.plausibility_views,
        bootstrap: a.bootstrap,
        mds_explained: explained,
        mds_gt: sizes.mds_gt,
        mds_samples: sizes.mds_samples,
        protocols: results,
        pictures,
        seconds: t0.elapsed().as_secs_f64(),
    };
    write_atomic(
        &a.out.join("results.json"),
        serde_json::to_string_pretty(&res)?.as_bytes(),
    )?;
    let notes = report::notes_for(&report_path);
    let md = report::render(&res, &report::machine(), &revision, notes.as_deref());
    write_atomic(&report_path, md.as_bytes())?;
    eprintln!(
        "eval salsa: wrote {} in {:.0} s",
        report_path.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Prepares a protocol's data, unless the folder already holds it with the same settings.
fn prepare_once(
    a: &SalsaArgs,
    sizes: &Sizes,
    data: &Path,
    out: &Path,
    kb_takes: &[String],
    gt_takes: &[String],
) -> Result<()> {
    let args = prepare::Args {
        what: "salsa".into(),
        data: data.to_path_buf(),
        out: out.to_path_buf(),
        gt: sizes.gt,
        clips: sizes.clips,
        clip_len: sizes.clip_len,
        stride: 4,
        max_pelvis: 1.0,
        kb_takes: kb_takes.to_vec(),
        gt_takes: gt_takes.to_vec(),
        seed: a.seed,
        // The work folder is eval salsa's own: it is reused or refused below, never mixed.
        force: true,
    };
    let want = json!({"gt": sizes.gt, "clips": sizes.clips, "clip_len": sizes.clip_len,
        "seed": a.seed, "kb_takes": kb_takes, "gt_takes": gt_takes});
    if let Ok(text) = std::fs::read_to_string(out.join("prepare.json"))
        && let Ok(have) = serde_json::from_str::<Value>(&text)
    {
        let same = ["gt", "clips", "clip_len", "seed", "kb_takes", "gt_takes"]
            .iter()
            .all(|k| have[*k] == want[*k]);
        if same {
            return Ok(());
        }
        bail!(
            "{}: prepared with other settings; remove the work folder or choose another --out",
            out.display()
        );
    }
    prepare::run(args)
}

/// The settings of one density's run.
fn settings_of(a: &SalsaArgs, sizes: &Sizes, d: &Density) -> SampleSettings {
    SampleSettings {
        chains: a.chains,
        steps: (sizes.samples / a.chains) as u64,
        views: a.views,
        seed: a.seed,
        proposal: if d.velocity {
            ProposalKind::Velocity
        } else {
            ProposalKind::Gaussian
        },
        prior_only: d.dissimilarity.is_none(),
        dissimilarity: d.dissimilarity.unwrap_or_default(),
        ..SampleSettings::default()
    }
}

/// Samples one density into `dir`: reuses a complete run with the same settings, resumes an
/// interrupted one, refuses a folder made otherwise.
fn sample_once(
    a: &SalsaArgs,
    sizes: &Sizes,
    d: &Density,
    dir: &Path,
    ann: &Path,
    seed: &PosePair,
    stop: &AtomicBool,
) -> Result<()> {
    let settings = settings_of(a, sizes, d);
    let mut start = Start::New;
    let mut meta = None;
    if dir.join("run.json").is_file() {
        let have = read_meta(dir)?;
        if have.settings != settings {
            bail!(
                "{}: a run with other settings; remove it or choose another --out",
                dir.display()
            );
        }
        if have.status == Status::Complete {
            return Ok(());
        }
        start = continuation(dir)?;
        meta = Some(have);
    } else if let Some(parent) = dir.parent() {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    eprintln!("eval salsa: {}: sampling", dir.display());
    let ann_abs = std::fs::canonicalize(ann).with_context(|| ann.display().to_string())?;
    let meta = match meta {
        Some(m) => m,
        None => new_meta(
            &ann_abs,
            json!({"salsa_take": a.seed_take, "frame": a.seed_frame}),
            &settings,
            std::slice::from_ref(seed),
        ),
    };
    run_job_until(
        Job {
            dir: dir.to_path_buf(),
            meta,
            settings,
            start,
            seeds: vec![*seed],
            annotations: ann_abs,
            interrupt_after_blocks: None,
            lock: None,
        },
        stop,
        Report::default(),
    )?;
    if stop.load(Ordering::SeqCst) {
        bail!("interrupted: run the same command again to continue");
    }
    Ok(())
}

/// Views for plausibility, drawn once from the knowledge base's view KDE (the same for every
/// density of a protocol).
pub(super) fn plausibility_views(kb: &KnowledgeBase, n: usize, seed: u64) -> Result<Vec<View>> {
    let kde = ViewKde::new(kb.views(), SIGMA_V).context("the knowledge base has no views")?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x706c_6175_7369_626c);
    Ok((0..n.max(1)).map(|_| kde.sample(&mut rng)).collect())
}

/// Mean, median and 90th percentile over `pairs` of the best d_I of any of their projections
/// (under `views`) to any annotation: how plausible, as 2D, the pose-pairs look.
pub(super) fn plausibility(
    kb: &KnowledgeBase,
    pairs: &[PosePair],
    views: &[View],
) -> (f64, f64, f64) {
    let lik = Likelihood::new(kb, Candidates::Exact);
    let mut best: Vec<f64> = pairs
        .par_iter()
        .map(|p| {
            let mut m = Vec::new();
            match lik.log_likelihood(p, views, &mut m) {
                Ok(_) => m.iter().map(|x| x.d).fold(f64::INFINITY, f64::min),
                Err(_) => f64::INFINITY,
            }
        })
        .collect();
    best.retain(|d| d.is_finite());
    if best.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    best.sort_by(f64::total_cmp);
    let mean = best.iter().sum::<f64>() / best.len() as f64;
    let p90 = best[((best.len() as f64 * 0.9).ceil() as usize).clamp(1, best.len()) - 1];
    (mean, best[best.len() / 2], p90)
}

/// Coverage and plausibility of one run, measured once and cached in `RUN/coverage.json`.
fn coverage_once(
    sizes: &Sizes,
    dir: &Path,
    gt_sets: &[Set],
    kb: &KnowledgeBase,
    views: &[View],
    seed: &PosePair,
) -> Result<CoverageCache> {
    let cache = dir.join("coverage.json");
    let prefixes = sizes.curve();
    let gt = gt_sets.first().map(|s| s.len()).unwrap_or(0);
    let spread_of = |samples: &[PosePair]| {
        let s0 = Prepared::new(seed);
        let d: Vec<f64> = evenly(samples, sizes.plausibility_samples)
            .par_iter()
            .map(|p| d_c(&s0, &Prepared::new(p)))
            .collect();
        let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
        (mean, d.iter().copied().fold(0.0, f64::max))
    };
    if let Ok(text) = std::fs::read_to_string(&cache)
        && let Ok(mut c) = serde_json::from_str::<CoverageCache>(&text)
        && c.prefixes == prefixes
        && c.samples == sizes.samples
        && c.gt == gt
    {
        let nearest_ok = c.nearest_at == sizes.at
            && c.nearest.len() == METRICS.len()
            && c.nearest
                .iter()
                .all(|(_, v)| v.len() == sizes.at.len() && v.iter().all(|g| g.len() == gt));
        if c.spread.is_none() || c.plausibility_p90.is_none() || !nearest_ok {
            let samples = read_samples(dir, sizes.samples)?;
            if c.spread.is_none() {
                c.spread = Some(spread_of(&samples));
            }
            if c.plausibility_p90.is_none() {
                let p = plausibility(kb, &evenly(&samples, sizes.plausibility_samples), views);
                c.plausibility_p90 = Some(p.2);
            }
            if !nearest_ok {
                // Measured before the gap closed was: the per-g minima at the tables' counts.
                eprintln!("eval salsa: {}: nearest samples for the gap", dir.display());
                c.nearest_at = sizes.at.clone();
                c.nearest = METRICS
                    .iter()
                    .zip(gt_sets)
                    .map(|(m, g)| {
                        let mm = minima(*m, g, &Set::new(*m, &samples), &sizes.at);
                        let v = (0..sizes.at.len()).map(|k| mm.per_g(k)).collect();
                        (m.name().to_string(), v)
                    })
                    .collect();
            }
            write_atomic(&cache, serde_json::to_string_pretty(&c)?.as_bytes())?;
        }
        return Ok(c);
    }
    let samples = read_samples(dir, sizes.samples)?;
    if samples.len() < sizes.samples {
        bail!(
            "{}: {} samples, {} expected; remove the folder to sample it again",
            dir.display(),
            samples.len(),
            sizes.samples
        );
    }
    let plaus = plausibility(kb, &evenly(&samples, sizes.plausibility_samples), views);
    let mut out = CoverageCache {
        samples: samples.len(),
        gt,
        prefixes: prefixes.clone(),
        coverage: Vec::new(),
        seconds: Vec::new(),
        plausibility: (plaus.0, plaus.1),
        plausibility_p90: Some(plaus.2),
        spread: Some(spread_of(&samples)),
        nearest_at: sizes.at.clone(),
        nearest: Vec::new(),
    };
    for (m, g) in METRICS.iter().zip(gt_sets) {
        let t = Instant::now();
        let s = Set::new(*m, &samples);
        let mm = minima(*m, g, &s, &prefixes);
        let c = mm.coverage();
        let nearest = sizes
            .at
            .iter()
            .map(|n| {
                let k = prefixes
                    .iter()
                    .position(|p| p == n)
                    .expect("the curve holds the tables' counts");
                mm.per_g(k)
            })
            .collect();
        out.nearest.push((m.name().to_string(), nearest));
        let secs = t.elapsed().as_secs_f64();
        eprintln!(
            "eval salsa: {}: {} x {} in {secs:.1} s",
            m.name(),
            gt,
            samples.len()
        );
        out.coverage.push((m.name().to_string(), c));
        out.seconds.push((m.name().to_string(), secs));
    }
    write_atomic(&cache, serde_json::to_string_pretty(&out)?.as_bytes())?;
    Ok(out)
}

/// Each ground-truth pair's distance to the seed and to its nearest oracle pair, for one metric.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
struct References {
    metric: String,
    seed: Vec<f64>,
    oracle: Vec<f64>,
    /// C(G, {s0}) and C(G, O), averaged as the coverage tables are.
    seed_coverage: f64,
    oracle_coverage: f64,
}

/// The references of a protocol's gap closed, cached in `DIR/references.json`.
#[derive(Serialize, Deserialize)]
struct ReferenceCache {
    gt: usize,
    oracle: usize,
    seed: Vec<[f64; 3]>,
    metrics: Vec<References>,
}

/// The per-g minima of the seed alone and of the oracle set, for every metric: measured once
/// and cached in `DIR/references.json` (measured again where G, O or the seed differ).
fn references_once(
    dir: &Path,
    gt_sets: &[Set],
    seed: &PosePair,
    oracle: &[PosePair],
) -> Result<Vec<References>> {
    let cache = dir.join("references.json");
    let gt = gt_sets.first().map_or(0, |s| s.len());
    let seed_rows = seed.to_rows().to_vec();
    if let Ok(text) = std::fs::read_to_string(&cache)
        && let Ok(c) = serde_json::from_str::<ReferenceCache>(&text)
        && c.gt == gt
        && c.oracle == oracle.len()
        && c.seed == seed_rows
        && c.metrics
            .iter()
            .map(|r| r.metric.as_str())
            .eq(METRICS.iter().map(|m| m.name()))
    {
        return Ok(c.metrics);
    }
    let metrics = references(gt_sets, seed, oracle);
    let c = ReferenceCache {
        gt,
        oracle: oracle.len(),
        seed: seed_rows,
        metrics,
    };
    write_atomic(&cache, serde_json::to_string_pretty(&c)?.as_bytes())?;
    Ok(c.metrics)
}

/// The per-g minima of the seed alone and of the oracle set, for every metric.
fn references(gt_sets: &[Set], seed: &PosePair, oracle: &[PosePair]) -> Vec<References> {
    METRICS
        .iter()
        .zip(gt_sets)
        .map(|(m, g)| {
            let t = Instant::now();
            let s0 = minima(*m, g, &Set::new(*m, std::slice::from_ref(seed)), &[1]);
            let o = minima(*m, g, &Set::new(*m, oracle), &[oracle.len()]);
            eprintln!(
                "eval salsa: {}: {} x {} oracle pairs in {:.1} s",
                m.name(),
                g.len(),
                oracle.len(),
                t.elapsed().as_secs_f64()
            );
            References {
                metric: m.name().to_string(),
                seed: s0.per_g(0),
                oracle: o.per_g(0),
                seed_coverage: s0.coverage()[0],
                oracle_coverage: o.coverage()[0],
            }
        })
        .collect()
}

/// A protocol's oracle set (`DIR/oracle.json`), written from views.json first where the folder
/// was prepared before `prepare salsa` wrote it; one pair an annotation.
fn oracle_once(data: &Path, dir: &Path, annotations: usize) -> Result<Vec<PosePair>> {
    let path = dir.join("oracle.json");
    if !path.is_file() {
        eprintln!("eval salsa: {}: writing it from views.json", path.display());
        prepare::backfill_oracle(data, dir, annotations)?;
    }
    let oracle = pairlift_io::json::read_posepairs(&path)?;
    if oracle.len() != annotations {
        bail!(
            "{}: {} pose-pairs for {} annotations; remove it to write it again",
            path.display(),
            oracle.len(),
            annotations
        );
    }
    Ok(oracle)
}

/// What the report shows of one run.
fn run_result(
    d: &Density,
    dir: &Path,
    cov: &CoverageCache,
    refs: &[References],
    bootstrap: usize,
) -> Result<RunResult> {
    let m = read_meta(dir)?;
    let root = m
        .diagnostics
        .as_ref()
        .and_then(|d| d.summaries.get("root_distance"));
    let acceptance =
        m.chains.iter().map(|c| c.acceptance).sum::<f64>() / m.chains.len().max(1) as f64;
    Ok(RunResult {
        density: *d,
        prefixes: cov.prefixes.clone(),
        coverage: cov.coverage.clone(),
        coverage_seconds: cov.seconds.iter().map(|x| x.1).sum(),
        plausibility: (
            cov.plausibility.0,
            cov.plausibility.1,
            cov.plausibility_p90.unwrap_or(f64::NAN),
        ),
        acceptance,
        steps_per_s: m.steps_per_s.unwrap_or(f64::NAN),
        seconds: m.elapsed_s,
        // Rank R-hat (ArviZ's default); runs of format 1 recorded the split R-hat alone.
        rhat: root.map_or(f64::NAN, |d| {
            if d.rhat.is_nan() {
                d.split_rhat
            } else {
                d.rhat
            }
        }),
        ess: root.map_or(f64::NAN, |d| d.bulk_ess),
        spread: cov.spread.unwrap_or((f64::NAN, f64::NAN)),
        gap_at: cov.nearest_at.clone(),
        gap: refs
            .iter()
            .filter_map(|r| {
                let (_, per_n) = cov.nearest.iter().find(|c| c.0 == r.metric)?;
                let g = per_n
                    .iter()
                    .map(|s| gap_closed(&r.seed, s, &r.oracle, bootstrap))
                    .collect();
                Some((r.metric.to_string(), g))
            })
            .collect(),
    })
}

/// Fig. 9's panels for one protocol: one a metric, one line a density.
fn coverage_panels(p: &ProtocolResult) -> Vec<Panel> {
    METRICS
        .iter()
        .map(|m| Panel {
            title: m.name().to_string(),
            y_label: format!("coverage ({}), lower is better", m.unit()),
            series: p
                .runs
                .iter()
                .filter_map(|r| {
                    let c = r.coverage.iter().find(|c| c.0 == m.name())?;
                    Some(Series {
                        label: r.density.label.to_string(),
                        colour: r.density.colour,
                        dashed: !r.density.velocity && r.density.dissimilarity.is_some(),
                        points: r
                            .prefixes
                            .iter()
                            .map(|n| *n as f64)
                            .zip(c.1.iter().copied())
                            .collect(),
                    })
                })
                .collect(),
        })
        .collect()
}

/// Fig. 8: one classical-MDS embedding (symmetrised D_I3) of ground truth, the
/// interaction-coordinate and prior-only samples at each table sample count, and the seed.
fn mds_picture(
    sizes: &Sizes,
    dir: &Path,
    seed: &PosePair,
    pic_dir: &Path,
    stem: &str,
) -> Result<(String, f64)> {
    let gt = pairlift_io::json::read_posepairs(&dir.join("data/ground_truth.json"))?;
    let mut pts: Vec<PosePair> = evenly(&gt, sizes.mds_gt);
    let n_gt = pts.len();
    let mut groups: Vec<(usize, usize, usize, usize)> = Vec::new(); // (at, density, start, len)
    for (di, key) in [(0, "interaction-coordinates"), (3, "prior-only")] {
        let samples = read_samples(&dir.join("runs").join(key), sizes.samples)?;
        for &n in &sizes.at {
            let pick = evenly(&samples[..n.min(samples.len())], sizes.mds_samples);
            groups.push((n, di, pts.len(), pick.len()));
            pts.extend(pick);
        }
    }
    pts.push(*seed);
    let prepared: Vec<Prepared> = pts.par_iter().map(Prepared::new).collect();
    let n = pts.len();
    let rows: Vec<Vec<f64>> = (0..n)
        .into_par_iter()
        .map(|i| {
            (0..n)
                .map(|j| {
                    if i == j {
                        0.0
                    } else {
                        d_i3(&prepared[i], &prepared[j])
                    }
                })
                .collect()
        })
        .collect();
    let flat: Vec<f64> = rows.concat();
    let e = pairlift_eval::mds::classical_mds(&flat, n)?;
    let panels: Vec<(String, Vec<Group>)> = sizes
        .at
        .iter()
        .map(|&at| {
            let mut g = vec![Group {
                label: "ground truth".into(),
                colour: (60, 120, 230),
                cross: false,
                points: e.points[..n_gt].to_vec(),
            }];
            for (gat, di, start, len) in &groups {
                if *gat == at {
                    let d = &DENSITIES[*di];
                    g.push(Group {
                        label: if *di == 0 {
                            "IC samples".into()
                        } else {
                            d.label.to_string()
                        },
                        colour: if *di == 0 {
                            (210, 40, 190)
                        } else {
                            (40, 170, 60)
                        },
                        cross: false,
                        points: e.points[*start..start + len].to_vec(),
                    });
                }
            }
            g.push(Group {
                label: "seed".into(),
                colour: (0, 0, 0),
                cross: true,
                points: vec![e.points[n - 1]],
            });
            (format!("{} samples", report::count(at)), g)
        })
        .collect();
    let file = format!("{stem}-mds.png");
    write_scatter(&pic_dir.join(&file), &panels)?;
    Ok((file, e.explained))
}

/// Fig. 11: each interaction-coordinate chain at a third, two thirds and its end, beside the
/// three nearest annotations under the chain's own views.
fn sheet_picture(dir: &Path, png: &Path) -> Result<()> {
    let run = dir.join("runs/interaction-coordinates");
    let ann = dir.join("data/annotations.json");
    let seqs = pairlift_io::json::read_annotations(&ann)?;
    let kb = KnowledgeBase::new(&seqs).with_context(|| ann.display().to_string())?;
    let cps = read_checkpoints(&run)?;
    let thin = read_meta(&run)?.settings.thin;
    let mut per_chain: Vec<Vec<PosePair>> = vec![Vec::new(); cps.len()];
    pairlift_io::run::for_each_sample(&run, |c, j| {
        if let Some(v) = per_chain.get_mut(c) {
            v.push(PosePair::from_stored(j));
        }
    })?;
    let mut rows = Vec::new();
    for (c, samples) in per_chain.iter().enumerate() {
        let n = samples.len();
        for at in [n / 3, 2 * n / 3, n.saturating_sub(1)] {
            if let Some(p) = samples.get(at)
                && let Some(r) = nearest_row(
                    &kb,
                    p,
                    &cps[c].views,
                    3,
                    format!("chain {c}, step {}", (at as u64 + 1) * thin),
                )
            {
                rows.push(r);
            }
        }
    }
    write_sheet(png, &rows)?;
    Ok(())
}
