//! `pairlift lift eval`: the held-out salsa evaluation of lifting (issue 6 item 4), and
//! `pairlift lift bench`: retrieval speed and recall@1 against brute force.

use crate::explain::{Database, ExplainScratch, ExplainSettings, build_index, explain};
use crate::reference::{ClipSettings, close, salsa_clips};
use anyhow::{Context, Result, bail};
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::{ALL_SEEN, Ic};
use pairlift_core::knowledge::{Frame, KnowledgeBase, pixels_to_camera};
use pairlift_core::lift::{LiftSettings, lift};
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::pose::{NP, Params, bone_offset, fk, ik};
use pairlift_core::prior::{Anatomical, PhysicalPrior};
use pairlift_core::retrieval::{
    BuildSettings, Hit, Index, Sample, Scratch, SearchSettings, ViewSetSpec, brute_force,
    refine_view,
};
use pairlift_core::sampler::run::{Density, SampleSettings, Session, VecSink, run as sample_run};
use pairlift_core::skeleton::{NJ, NJ2, PosePair};
use pairlift_core::synth::realistic_view;
use pairlift_core::view::{Camera, SIGMA_V, ViewKde};
use pairlift_eval::metrics::pa_mpjpe;
use pairlift_io::json::{annotations_json, write_atomic};
use pairlift_io::run::RunFolder;
use pairlift_io::salsa::{TAKES, Take, load_takes};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Widths of the naive sampling around lifting + IK (method b): per person.
const NAIVE_SWING: f64 = 0.10;
const NAIVE_ROOT_ROT: f64 = 0.05;
const NAIVE_ROOT_T: f64 = 0.02;
/// Shortlist sizes of the recall/time sweep.
const SWEEP: [usize; 7] = [16, 32, 64, 128, 256, 512, 1024];

/// The held-out evaluation of lifting on salsa.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift lift eval --data ../shared/data/cmu-salsa --out lift-eval
  pairlift lift eval --data ../shared/data/cmu-salsa --out lift-eval --report docs/results/lifting.md

Builds a knowledge base from the knowledge-base takes, samples a run, lifts the held-out takes'
annotations by retrieval and by lifting + IK, and reports PA-MPJPE (metres, lower is better)
against their ground truth. Each run replaces the run folder and results in --out.")]
pub struct Args {
    #[command(flatten)]
    split: Split,
    /// Working folder (created): the knowledge base, the run and its index, results.json.
    #[arg(long)]
    out: PathBuf,
    /// Write the markdown table here (e.g. docs/results/lifting.md).
    #[arg(long)]
    report: Option<PathBuf>,
    /// A small configuration for CI (under two minutes).
    #[arg(long)]
    quick: bool,
    /// Knowledge-base clips of 20 frames (default 75; 15 with --quick).
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    clips: Option<usize>,
    /// Steps a chain (default 750; 150 with --quick).
    #[arg(long, value_parser = crate::commands::cli::args::count::<u64>)]
    steps: Option<u64>,
    /// Chains, each from its own seed (default 8; 4 with --quick).
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    chains: Option<usize>,
    /// Test frames (default 200; 20 with --quick).
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    test: Option<usize>,
    /// Views of the retrieval databases (default 64; 16 with --quick).
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    views: Option<usize>,
    /// Sample from the best seed alone, its chains started over a pool of this many lifted
    /// annotations (`pairlift sample --lifted-starts --jump-pool N`; 0, the default: a seed
    /// a chain, as before).
    #[arg(long, default_value_t = 0)]
    lifted_starts: usize,
}

/// The salsa data and its held-out split, shared by `lift eval` and `lift bench`.
#[derive(clap::Args)]
struct Split {
    /// The cmu-salsa folder.
    #[arg(long)]
    data: PathBuf,
    /// Seed of every random choice (clips, views, sampler, perturbations).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Takes of the knowledge base, the sampler and the database.
    #[arg(long, value_delimiter = ',', default_value = "01,02,03,04,05,06,07")]
    kb_takes: Vec<String>,
    /// Held-out takes the test frames come from.
    #[arg(long, value_delimiter = ',', default_value = "09,10,11,12,13,14,15")]
    test_takes: Vec<String>,
}

/// Loads the takes, checking names and that the two sets are disjoint.
fn takes(data: &Path, kb: &[String], test: &[String]) -> Result<Vec<Take>> {
    for t in kb.iter().chain(test) {
        if !TAKES.contains(&t.as_str()) {
            bail!(
                "take {t:?} is not in the salsa data; takes are {}",
                TAKES.join(",")
            );
        }
    }
    if let Some(t) = kb.iter().find(|t| test.contains(t)) {
        bail!("held out: take {t} is both a knowledge-base and a test take");
    }
    if !data.join("60").is_dir() || !data.join("61").is_dir() {
        bail!(
            "{}: not a cmu-salsa folder (it needs 60/ and 61/ with the BVH takes)",
            data.display()
        );
    }
    let all: Vec<String> = kb.iter().chain(test).cloned().collect();
    Ok(load_takes(data, &all)?)
}

/// Close frames of some takes, `n` of them evenly spread (all if fewer).
fn close_frames(takes: &[Take], names: &[String], n: usize) -> Vec<PosePair> {
    let all: Vec<PosePair> = takes
        .iter()
        .filter(|t| names.contains(&t.name))
        .flat_map(|t| t.pairs.iter().copied())
        .filter(|p| close(p, 1.0) && LocalFrame::of(p).is_ok())
        .collect();
    pairlift_core::math::evenly(&all, n)
}

/// Test queries: each pair projected under a realistic view of its own local frame.
fn queries(pairs: &[PosePair], seed: u64) -> Vec<([glam::DVec2; NJ2], Ic)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    pairs
        .iter()
        .map(|p| {
            let v = realistic_view(&mut rng);
            let f = LocalFrame::of(p).expect("close frames have a local frame");
            let mut pts = [glam::DVec2::ZERO; NJ2];
            Camera::new(&f, v).project_pair(&p.0, &mut pts);
            let ic = Ic::from_raw(&pts).expect("a projected pair is not degenerate");
            (pts, ic)
        })
        .collect()
}

fn to_sample(p: &PosePair) -> Sample {
    p.0.map(|x| [x.x as f32, x.y as f32, x.z as f32])
}

/// PA-MPJPE of the pair, and the mean of the two persons' own.
fn errors(g: &PosePair, s: &PosePair) -> (f64, f64) {
    let a = pa_mpjpe(&g.0[..NJ], &s.0[..NJ]);
    let b = pa_mpjpe(&g.0[NJ..], &s.0[NJ..]);
    (pa_mpjpe(&g.0, &s.0), 0.5 * (a + b))
}

/// `n` Gaussian perturbations of a pair's parameters (swing angles, root rotation and
/// translation; bone lengths kept), the pair itself first.
fn perturb(p: &PosePair, n: usize, rng: &mut ChaCha8Rng) -> Vec<Sample> {
    let base = ik(p);
    let mut out = vec![to_sample(p)];
    while out.len() < n {
        let mut q: Params = base;
        for person in 0..2 {
            let o = person * NP;
            let mut g =
                |s: f64| s * <StandardNormal as Distribution<f64>>::sample(&StandardNormal, rng);
            for k in 0..3 {
                q.0[o + k] += g(NAIVE_ROOT_ROT);
                q.0[o + 3 + k] += g(NAIVE_ROOT_T);
            }
            for c in 1..NJ {
                q.0[o + bone_offset(c)] += g(NAIVE_SWING);
                q.0[o + bone_offset(c) + 1] += g(NAIVE_SWING);
            }
        }
        out.push(to_sample(&fk(&q)));
    }
    out
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

fn median(x: &[f64]) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Whether an index's top hit is brute force's best (same d_I), and its d_I excess over it.
fn compare(got: Option<&Hit>, best: Option<&Hit>) -> (bool, f64) {
    match (got, best) {
        (Some(h), Some(b)) => (
            h.d_i <= b.d_i * (1.0 + 1e-12),
            (h.d_i / b.d_i.max(1e-300) - 1.0).max(0.0),
        ),
        _ => (false, f64::NAN),
    }
}

/// The machine, the revision and the command, for a report's head (read as `eval salsa` reads
/// them).
fn provenance() -> String {
    let args: Vec<String> = std::env::args_os()
        .skip(1)
        .map(|a| a.to_string_lossy().into_owned())
        .collect();
    format!(
        "Command: `pairlift {}`\n\nMachine: {}; git revision {}.\n",
        args.join(" "),
        crate::commands::eval::report::machine(),
        crate::commands::eval::report::revision()
    )
}

/// One method's per-frame results.
#[derive(Default)]
struct Column {
    pair: Vec<f64>,
    person: Vec<f64>,
    d_i: Vec<f64>,
}

impl Column {
    fn push(&mut self, e: (f64, f64), d_i: f64) {
        self.pair.push(e.0);
        self.person.push(e.1);
        self.d_i.push(d_i);
    }

    fn row(&self, name: &str, frames: usize) -> String {
        format!(
            "| {name} | {} of {frames} | {:.3} | {:.3} | {:.3} | {:.3} | {} |\n",
            self.pair.len(),
            mean(&self.pair),
            median(&self.pair),
            mean(&self.person),
            median(&self.person),
            if self.d_i.iter().all(|d| d.is_nan()) {
                "-".to_string()
            } else {
                format!("{:.4}", mean(&self.d_i))
            }
        )
    }

    fn json(&self) -> serde_json::Value {
        json!({"frames": self.pair.len(), "pair_mean": mean(&self.pair), "pair_median": median(&self.pair),
               "person_mean": mean(&self.person), "person_median": median(&self.person), "d_I_mean": mean(&self.d_i)})
    }
}

/// What one test frame gives each method.
struct FrameResult {
    lift: Option<((f64, f64), f64)>,
    naive: Option<((f64, f64), f64)>,
    run: ((f64, f64), f64),
    oracle: (f64, f64),
    self_gt: ((f64, f64), f64),
    held_in: ((f64, f64), f64),
    /// Per shortlist of [`SWEEP`]: whether top-1 is brute force's, the search time (s) and
    /// top-1's d_I over brute force's, less 1.
    sweep: Vec<(bool, f64, f64)>,
    brute_secs: f64,
}

/// d_I of a prepared projection of a pair under the orthographic camera looking along -z.
fn d_i_front(p: &PosePair, query: &Ic) -> f64 {
    let pts: [glam::DVec2; NJ2] = p.0.map(|x| x.truncate());
    Ic::from_raw(&pts).map_or(f64::NAN, |q| pairlift_core::interaction::d_i(query, &q))
}

/// A retrieval database made of pose-pairs (the ground-truth floors).
fn pairs_index(pairs: &[PosePair], views: ViewSetSpec) -> Result<Database> {
    let samples: Vec<Sample> = pairs.iter().map(to_sample).collect();
    let index = index_over(&samples, views)?;
    Ok(Database { samples, index })
}

/// The index of samples under views, the other settings the defaults.
fn index_over(samples: &[Sample], views: ViewSetSpec) -> Result<Index> {
    let settings = BuildSettings {
        views,
        ..BuildSettings::default()
    };
    Ok(Index::build(samples, &settings)?)
}

/// Best hits whose view is refined, as `pairlift lift` does by default.
const REFINE: usize = 4;

/// The top-1 explanation of a query as `pairlift lift` gives it: PA-MPJPE errors and d_I.
fn top1(g: &PosePair, db: &Database, q: &Ic, buf: &mut ExplainScratch) -> ((f64, f64), f64) {
    let (samples, index) = (&db.samples, &db.index);
    let wanted = ExplainSettings {
        top: 1,
        min_dc: 0.0,
        search: SearchSettings::default(),
        refine: REFINE,
    };
    let best = explain(samples, index, q, &ALL_SEEN, &wanted, buf);
    best.first().map_or(((f64::NAN, f64::NAN), f64::NAN), |e| {
        (errors(g, &PosePair::from_stored(&samples[e.sample])), e.d_i)
    })
}

/// Runs the held-out evaluation: knowledge base and seeds, the sampling run and its index, the
/// test set, each method's results per frame, then the report, results.json and stdout.
pub fn run(a: Args) -> Result<()> {
    if let Some(p) = &a.report {
        crate::commands::cli::output::check_report("--report", p)?;
    }
    let t0 = Instant::now();
    let sizes = Sizes::of(&a)?;
    let takes = takes(&a.split.data, &a.split.kb_takes, &a.split.test_takes)?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let prep = prepare(&a, &sizes, &takes, t0)?;
    let sampled = sample(&a, &sizes, &prep)?;
    let test = test_set(&a, &takes, &sizes, &sampled)?;

    let t_eval = Instant::now();
    let results = Scorer {
        test: &test,
        db: &sampled.db,
        prior: &prep.prior,
        seed: a.split.seed,
        n_unique: sampled.n_unique,
    }
    .all();
    let eval_secs = t_eval.elapsed().as_secs_f64();

    let cols = columns(&results);
    let report = Report {
        a: &a,
        sizes: &sizes,
        prep: &prep,
        sampled: &sampled,
        tests: test.queries.len(),
        cols: &cols,
        results: &results,
        eval_secs,
        total: t0.elapsed().as_secs_f64(),
    };
    let (md, sweep_json) = report.markdown();
    if let Some(p) = &a.report {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        write_atomic(p, md.as_bytes())?;
    }
    write_atomic(
        &a.out.join("results.json"),
        serde_json::to_string_pretty(&report.results_json(sweep_json))?.as_bytes(),
    )?;
    print!("{md}");
    Ok(())
}

/// An evaluation's sizes: the flags, or their defaults (smaller with `--quick`).
struct Sizes {
    clips: usize,
    steps: u64,
    chains: usize,
    test: usize,
    views: ViewSetSpec,
}

impl Sizes {
    /// The sizes `a` asks for; an error unless each is at least 1.
    fn of(a: &Args) -> Result<Sizes> {
        let q = a.quick;
        let s = Sizes {
            clips: a.clips.unwrap_or(if q { 15 } else { 75 }),
            steps: a.steps.unwrap_or(if q { 150 } else { 750 }),
            chains: a.chains.unwrap_or(if q { 4 } else { 8 }),
            test: a.test.unwrap_or(if q { 20 } else { 200 }),
            views: ViewSetSpec {
                count: a.views.unwrap_or(if q { 16 } else { 64 }),
                ..ViewSetSpec::default()
            },
        };
        if s.clips == 0 || s.steps == 0 || s.test == 0 || s.chains == 0 || s.views.count == 0 {
            bail!("--clips, --steps, --chains, --test and --views must be at least 1");
        }
        Ok(s)
    }
}

/// The knowledge base of the knowledge-base takes, the prior, and the chains' seeds.
struct Prepared {
    kb: KnowledgeBase,
    prior: PhysicalPrior<Anatomical>,
    seeds: Vec<Params>,
    /// How many annotations were lifted to choose the seeds from.
    tried: usize,
}

/// Builds the knowledge base from clips of the knowledge-base takes (written to
/// `out/annotations.json`) and lifts the chains' seeds from its annotations.
fn prepare(a: &Args, sizes: &Sizes, takes: &[Take], t0: Instant) -> Result<Prepared> {
    // Knowledge base and seed from the knowledge-base takes.
    let cs = ClipSettings {
        clips: sizes.clips,
        seed: a.split.seed,
        ..ClipSettings::default()
    };
    let (seqs, _, _) = salsa_clips(takes, &a.split.kb_takes, &cs)?;
    write_atomic(
        &a.out.join("annotations.json"),
        annotations_json(&seqs).as_bytes(),
    )?;
    let kb = KnowledgeBase::new(&seqs)?;
    let prior = crate::default_prior();
    let frames: Vec<_> = seqs.iter().flat_map(|s| &s.frames).collect();
    let (seeds, tried) = seeds(&frames, &prior, sizes.chains);
    if seeds.is_empty() {
        bail!("no knowledge-base annotation lifts to a valid seed");
    }
    eprintln!(
        "knowledge base: {} annotations; {} seeds lifted ({:.1}s)",
        kb.len(),
        seeds.len(),
        t0.elapsed().as_secs_f64()
    );
    Ok(Prepared {
        kb,
        prior,
        seeds,
        tried,
    })
}

/// The chains' seeds from the knowledge base's annotations, and how many were tried.
fn seeds(
    frames: &[&Frame],
    prior: &PhysicalPrior<Anatomical>,
    n_chains: usize,
) -> (Vec<Params>, usize) {
    // Seeds: the `n_chains` best valid lifts (lowest energy) of annotations spread over the
    // knowledge base, one a chain.
    let tried = (4 * n_chains).max(20).min(frames.len());
    let mut lifted: Vec<_> = (0..tried)
        .map(|k| pixels_to_camera(&frames[k * frames.len() / tried].persons))
        .filter_map(|pts| lift(&pts, prior, &LiftSettings::default()).ok())
        .collect();
    lifted.sort_by(|x, y| x.energy.1.total_cmp(&y.energy.1));
    let seeds = lifted
        .iter()
        .take(n_chains)
        .map(|l| pairlift_core::pose::gauge_params(&l.pair))
        .collect();
    (seeds, tried)
}

/// How many of the prepared seeds the run uses: the best alone with lifted starts, else all.
fn run_seeds(a: &Args, prep: &Prepared) -> usize {
    if a.lifted_starts > 0 {
        1
    } else {
        prep.seeds.len()
    }
}

/// The sampling run, written as a run folder, and its retrieval index.
struct Sampled {
    db: Database,
    sample_secs: f64,
    build_secs: f64,
    /// The run's distinct samples (the index's entries over its views).
    n_unique: usize,
    /// Entries of the jump pool (the seed and the lifts inside its window).
    pool: usize,
}

/// Samples the chains from the seeds, writes them as the run folder `out/run` and builds its
/// index there.
fn sample(a: &Args, sizes: &Sizes, prep: &Prepared) -> Result<Sampled> {
    // The sampling run, written as a run folder, and its index.
    let kde = ViewKde::new(prep.kb.views(), SIGMA_V).context("no views")?;
    let likelihood = Likelihood::new(&prep.kb, Candidates::Exact);
    let mut settings = SampleSettings {
        chains: sizes.chains,
        steps: sizes.steps,
        seed: a.split.seed,
        ..SampleSettings::default()
    };
    if a.lifted_starts > 0 {
        settings.jump.lifted_starts = true;
        settings.jump.pool = a.lifted_starts;
    }
    let mut sink = VecSink::default();
    let stop = std::sync::atomic::AtomicBool::new(false);
    let t_sample = Instant::now();
    let chains = sample_run(
        &Density {
            prior: &prep.prior,
            likelihood: &likelihood,
            kde: &kde,
        },
        &prep.seeds[..run_seeds(a, prep)],
        &settings,
        Session {
            resume: None,
            sink: &mut sink,
            stop: &stop,
            progress: &mut |_| {},
        },
    )?;
    let sample_secs = t_sample.elapsed().as_secs_f64();
    let pool = chains.first().map_or(0, |c| c.jump_pool);
    let run_dir = a.out.join("run");
    let run_json = json!({"pairlift": env!("CARGO_PKG_VERSION"), "made_by": "pairlift lift eval",
        "settings": {"chains": sizes.chains, "steps": sizes.steps, "seed": a.split.seed}, "chains": chains});
    write_run_folder(&run_dir, &sink, &run_json)?;
    let (db, build_secs) = build_index(
        &run_dir,
        &BuildSettings {
            views: sizes.views,
            ..BuildSettings::default()
        },
    )?;
    let n_unique = db.index.len() / sizes.views.count;
    eprintln!(
        "run: {} samples ({} distinct) in {sample_secs:.1}s; index {} entries in {build_secs:.1}s",
        db.samples.len(),
        n_unique,
        db.index.len()
    );
    Ok(Sampled {
        db,
        sample_secs,
        build_secs,
        n_unique,
        pool,
    })
}

/// Writes the sink's records as the run folder `run_dir` with `run_json`, replacing an old run
/// there.
fn write_run_folder(run_dir: &Path, sink: &VecSink, run_json: &serde_json::Value) -> Result<()> {
    if run_dir.join("run.json").is_file() {
        std::fs::remove_dir_all(run_dir)
            .with_context(|| format!("removing the old {}", run_dir.display()))?;
    }
    let mut folder = RunFolder::create(pairlift_io::lock::WriterLock::acquire(run_dir)?)?;
    folder.append(&sink.records)?;
    folder.commit(&[])?;
    folder.write_run_json(run_json)?;
    Ok(())
}

/// The held-out test frames with their queries, and what the run is measured against.
struct TestSet {
    pairs: Vec<PosePair>,
    queries: Vec<([glam::DVec2; NJ2], Ic)>,
    /// (d): the test pairs themselves.
    self_db: Database,
    /// (d'): held-in mocap, as many pairs as the run has distinct samples.
    held_in_db: Database,
    /// The run's distinct samples, for the oracle (c*).
    unique: Vec<PosePair>,
}

/// Close frames of the test takes under realistic views, the ground-truth databases (the test
/// pairs, held-in mocap) and the run's distinct samples.
fn test_set(a: &Args, takes: &[Take], sizes: &Sizes, sampled: &Sampled) -> Result<TestSet> {
    // Held-out test frames and the ground-truth databases.
    let pairs = close_frames(takes, &a.split.test_takes, sizes.test);
    let queries = queries(&pairs, a.split.seed ^ 0x7e57);
    let self_db = pairs_index(&pairs, sizes.views)?;
    let held_in_pairs = close_frames(takes, &a.split.kb_takes, sampled.n_unique.max(1));
    let held_in_db = pairs_index(&held_in_pairs, sizes.views)?;
    let samples = &sampled.db.samples;
    let repeat = pairlift_core::retrieval::repeats(samples);
    let unique: Vec<PosePair> = (0..samples.len())
        .filter(|&s| !repeat[s])
        .map(|s| PosePair::from_stored(&samples[s]))
        .collect();
    Ok(TestSet {
        pairs,
        queries,
        self_db,
        held_in_db,
        unique,
    })
}

/// What scoring a test frame needs: the test set, the run's database and the prior.
struct Scorer<'a> {
    test: &'a TestSet,
    db: &'a Database,
    prior: &'a PhysicalPrior<Anatomical>,
    /// Seed of (b)'s perturbations (plus the frame's index).
    seed: u64,
    /// (b)'s pose-pairs a frame: as many as the run has distinct samples.
    n_unique: usize,
}

impl Scorer<'_> {
    /// Every test frame's results, in parallel with scratch buffers a thread.
    fn all(&self) -> Vec<FrameResult> {
        (0..self.test.queries.len())
            .into_par_iter()
            .map_init(
                || (ExplainScratch::default(), (Scratch::default(), Vec::new())),
                |(ex, buf), k| self.frame(k, ex, buf),
            )
            .collect()
    }

    /// Test frame `k` by each method, brute force's time and the index's shortlist sweep.
    fn frame(
        &self,
        k: usize,
        ex: &mut ExplainScratch,
        buf: &mut (Scratch, Vec<Hit>),
    ) -> FrameResult {
        let g = &self.test.pairs[k];
        let (pts, query) = &self.test.queries[k];
        let lifted = lift(pts, self.prior, &LiftSettings::default()).ok();
        let lift = lifted
            .as_ref()
            .map(|l| (errors(g, &l.pair), d_i_front(&l.pair, query)));
        let naive = lifted
            .as_ref()
            .and_then(|l| self.naive(k, g, &l.pair, query));
        let run = top1(g, self.db, query, ex);
        let oracle = self
            .test
            .unique
            .iter()
            .map(|s| errors(g, s))
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .unwrap_or((f64::NAN, f64::NAN));
        let self_gt = top1(g, &self.test.self_db, query, ex);
        let held_in = top1(g, &self.test.held_in_db, query, ex);
        let tb = Instant::now();
        let bf = brute_force(&self.db.samples, self.db.index.views(), query);
        let brute_secs = tb.elapsed().as_secs_f64();
        let sweep = self.sweep(query, bf.as_ref(), buf);
        FrameResult {
            lift,
            naive,
            run,
            oracle,
            self_gt,
            held_in,
            sweep,
            brute_secs,
        }
    }

    /// (b) for frame `k`: the exact d_I minimum over perturbations of its lift `pair`.
    fn naive(
        &self,
        k: usize,
        g: &PosePair,
        pair: &PosePair,
        query: &Ic,
    ) -> Option<((f64, f64), f64)> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed.wrapping_add(k as u64));
        let cloud = perturb(pair, self.n_unique.max(1), &mut rng);
        let views = self.db.index.views();
        brute_force(&cloud, views, query).map(|h| {
            let (_, d) = refine_view(&cloud[h.sample], views[h.view], query);
            (errors(g, &PosePair::from_stored(&cloud[h.sample])), d)
        })
    }

    /// The index's search at each shortlist of [`SWEEP`], against brute force's best `bf`.
    fn sweep(
        &self,
        query: &Ic,
        bf: Option<&Hit>,
        buf: &mut (Scratch, Vec<Hit>),
    ) -> Vec<(bool, f64, f64)> {
        SWEEP
            .iter()
            .map(|&c| {
                let s = SearchSettings {
                    shortlist: c,
                    ..SearchSettings::default()
                };
                let t = Instant::now();
                self.db
                    .index
                    .search(&self.db.samples, query, &s, &mut buf.0, &mut buf.1);
                let secs = t.elapsed().as_secs_f64();
                let (hit, excess) = compare(buf.1.first(), bf);
                (hit, secs, excess)
            })
            .collect()
    }
}

/// The methods, in the order of [`columns`].
const METHODS: [&str; 6] = [
    "(a) lifting + IK (`pairlift_core::lift`)",
    "(b) naive sampling around (a), then exact retrieval",
    "(c) retrieval from the pairlift run (index, top 1)",
    "(c*) best sample of the run by PA-MPJPE (oracle, no 2D)",
    "(d) retrieval from the test pairs themselves (floor)",
    "(d') retrieval from held-in mocap, as many pairs as (c)",
];

/// The frames' results by method, in the order of [`METHODS`].
fn columns(results: &[FrameResult]) -> [Column; 6] {
    let mut cols: [Column; 6] = Default::default();
    for r in results {
        if let Some((e, d)) = r.lift {
            cols[0].push(e, d);
        }
        if let Some((e, d)) = r.naive {
            cols[1].push(e, d);
        }
        cols[2].push(r.run.0, r.run.1);
        cols[3].push(r.oracle, f64::NAN);
        cols[4].push(r.self_gt.0, r.self_gt.1);
        cols[5].push(r.held_in.0, r.held_in.1);
    }
    cols
}

/// Everything the report and results.json say.
struct Report<'a> {
    a: &'a Args,
    sizes: &'a Sizes,
    prep: &'a Prepared,
    sampled: &'a Sampled,
    /// Test frames.
    tests: usize,
    cols: &'a [Column; 6],
    results: &'a [FrameResult],
    eval_secs: f64,
    total: f64,
}

impl Report<'_> {
    /// The markdown report, and the recall sweep's rows for results.json.
    fn markdown(&self) -> (String, Vec<serde_json::Value>) {
        let mut md = String::from("# Lifting on salsa, held out (issue 6)\n\n");
        md.push_str(&provenance());
        self.setup(&mut md);
        self.methods_table(&mut md);
        let sweep_json = self.recall_table(&mut md);
        let _ = writeln!(
            md,
            "\nBrute force: {:.1} ms a query ({} entries, both cores).",
            self.brute_ms(),
            self.sampled.db.index.len()
        );
        (md, sweep_json)
    }

    /// The time taken, and how the knowledge base, the run, the test and the databases are made.
    fn setup(&self, md: &mut String) {
        let (a, s, db) = (self.a, self.sizes, &self.sampled.db);
        let _ = writeln!(
            md,
            "\nTime: {:.0} s in all (sampling {:.0} s, index {:.1} s, \
             the {} test frames {:.0} s); seed {}.\n",
            self.total,
            self.sampled.sample_secs,
            self.sampled.build_secs,
            self.tests,
            self.eval_secs,
            a.split.seed
        );
        let _ = writeln!(
            md,
            "Knowledge base and sampler: takes {} ({} clips of 20 frames = {} annotations, \
             `pairlift prepare salsa`'s clips and views); the seeds are lifting + IK of the {} \
             lowest-energy valid lifts of {} annotations spread over them, {}. Sampling: \
             {} chains x {} steps, exact candidates, default proposal: {} samples, \
             {} distinct. Test: {} close frames (pelvises under 1 m) spread evenly over the \
             held-out takes {}, each projected under a random realistic view of its own local frame \
             (`synth::realistic_view`). Retrieval databases: every distinct sample under {} views \
             (phi {:.2} to {:.2} rad); top 1 by exact d_I after the index's shortlist of {}.\n",
            a.split.kb_takes.join(","),
            s.clips,
            self.prep.kb.len(),
            run_seeds(a, self.prep),
            self.prep.tried,
            if a.lifted_starts > 0 {
                format!(
                    "one for the whole run, its chains started over {} lifted annotations \
                     (`--lifted-starts`)",
                    self.sampled.pool
                )
            } else {
                "one a chain".into()
            },
            s.chains,
            s.steps,
            db.samples.len(),
            self.sampled.n_unique,
            self.tests,
            a.split.test_takes.join(","),
            s.views.count,
            s.views.phi_min,
            s.views.phi_max,
            SearchSettings::default().shortlist
        );
    }

    /// PA-MPJPE and d_I of each method, and what (a), (b), (d) and (d') are.
    fn methods_table(&self, md: &mut String) {
        md.push_str("PA-MPJPE in metres (similarity-aligned: over all 34 joints for the pair, each person's 17 for per person, then the mean of the two).\n\n");
        md.push_str("| method | frames | pair mean | pair median | per person mean | per person median | mean d_I |\n|---|---|---|---|---|---|---|\n");
        for (c, n) in self.cols.iter().zip(METHODS) {
            md.push_str(&c.row(n, self.tests));
        }
        let n_unique = self.sampled.n_unique;
        let _ = writeln!(
            md,
            "\n(b) perturbs (a)'s parameters by Gaussians of {NAIVE_SWING} rad (swing angles), \
             {NAIVE_ROOT_ROT} rad (root rotation) and {NAIVE_ROOT_T} m (root translation), per person, \
             bone lengths kept: {n_unique} pose-pairs including (a) itself (as many as (c) has distinct \
             samples), then takes the exact d_I minimum over them x the same views. (a)'s d_I is that of \
             its own orthographic camera. (d) finds the test frame itself, under the nearest of the \
             database's views: what the retrieval loses by the view grid alone. (d') is the realistic \
             floor of retrieval from a motion database of the knowledge-base takes.\n"
        );
    }

    /// Recall@1, d_I excess and query time of the index at each shortlist of [`SWEEP`]; the
    /// rows are returned for results.json.
    fn recall_table(&self, md: &mut String) -> Vec<serde_json::Value> {
        md.push_str("\nRecall@1 of the index against brute force (the exact d_I minimum over all samples x views) on the test frames, the mean excess of top 1's d_I over brute force's, and the time a query (one thread, the other busy with brute force):\n\n| shortlist | probe | recall@1 | d_I excess | ms a query |\n|---|---|---|---|---|\n");
        let results = self.results;
        let mut sweep_json = Vec::new();
        for (i, c) in SWEEP.iter().enumerate() {
            let hits = results.iter().filter(|r| r.sweep[i].0).count();
            let ms = 1e3 * mean(&results.iter().map(|r| r.sweep[i].1).collect::<Vec<_>>());
            let recall = hits as f64 / results.len() as f64;
            let excess = mean(&results.iter().map(|r| r.sweep[i].2).collect::<Vec<_>>());
            let _ = writeln!(
                md,
                "| {c} | {} | {recall:.3} | {:.1} % | {ms:.2} |",
                SearchSettings::default().probe,
                100.0 * excess
            );
            sweep_json.push(
                json!({"shortlist": c, "recall_at_1": recall, "d_I_excess": excess, "ms": ms}),
            );
        }
        sweep_json
    }

    /// Brute force's mean time a query, ms.
    fn brute_ms(&self) -> f64 {
        1e3 * mean(
            &self
                .results
                .iter()
                .map(|r| r.brute_secs)
                .collect::<Vec<_>>(),
        )
    }

    /// results.json: each method's result, the recall sweep, brute force and the sizes.
    fn results_json(&self, sweep_json: Vec<serde_json::Value>) -> serde_json::Value {
        let db = &self.sampled.db;
        json!({"methods": METHODS.iter().zip(self.cols).map(|(n, c)| json!({"method": n, "result": c.json()})).collect::<Vec<_>>(),
            "recall": sweep_json, "brute_force_ms": self.brute_ms(), "entries": db.index.len(), "samples": db.samples.len(),
            "distinct_samples": self.sampled.n_unique, "seconds": self.total})
    }
}

/// Retrieval speed and recall@1 against brute force on a database made from salsa mocap.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift lift bench --data ../shared/data/cmu-salsa --samples 100000
  pairlift lift bench --data ../shared/data/cmu-salsa --samples 1000000 --queries 200

Prints the index's build time, its query time against brute force and recall@1 at each
shortlist size.")]
pub struct BenchArgs {
    #[command(flatten)]
    split: Split,
    /// Samples in the database: close frames of the knowledge-base takes, then Gaussian
    /// perturbations of them (as `lift eval`'s (b)) while more are asked for.
    #[arg(long, default_value_t = 100_000, value_parser = crate::commands::cli::args::count::<usize>)]
    samples: usize,
    /// Views a sample.
    #[arg(long, default_value_t = 64, value_parser = crate::commands::cli::args::count::<usize>)]
    views: usize,
    /// Queries: close frames of the test takes under random realistic views.
    #[arg(long, default_value_t = 40, value_parser = crate::commands::cli::args::count::<usize>)]
    queries: usize,
    /// Probes (coarse lists scanned) to try.
    #[arg(long, value_delimiter = ',', default_value = "4,8,16", value_parser = crate::commands::cli::args::count::<usize>)]
    probes: Vec<usize>,
    /// Shortlists to try.
    #[arg(long, value_delimiter = ',', default_value = "64,256,1024", value_parser = crate::commands::cli::args::count::<usize>)]
    shortlists: Vec<usize>,
    /// Write the markdown table here.
    #[arg(long)]
    report: Option<PathBuf>,
}

pub fn run_bench(a: BenchArgs) -> Result<()> {
    if let Some(p) = &a.report {
        crate::commands::cli::output::check_report("--report", p)?;
    }
    // A sample and its joints (about 1 kB), and an index entry a sample and view (its
    // interaction coordinates and list assignment, about 300 bytes).
    let (n, m) = (a.samples as f64, a.views as f64);
    crate::commands::cli::memory::check(
        &format!("--samples {} with --views {}", a.samples, a.views),
        n * 1000.0 + n * m * 300.0,
    )?;
    let takes = takes(&a.split.data, &a.split.kb_takes, &a.split.test_takes)?;
    let base = close_frames(&takes, &a.split.kb_takes, a.samples);
    let mut rng = ChaCha8Rng::seed_from_u64(a.split.seed);
    let mut samples: Vec<Sample> = base.iter().map(to_sample).collect();
    let mut k = 0;
    while samples.len() < a.samples {
        let extra = perturb(&base[k % base.len()], 2, &mut rng);
        samples.push(extra[1]);
        k += 1;
    }
    let views = ViewSetSpec {
        count: a.views,
        ..ViewSetSpec::default()
    };
    let t = Instant::now();
    let index = index_over(&samples, views)?;
    let build = t.elapsed().as_secs_f64();
    let test = queries(
        &close_frames(&takes, &a.split.test_takes, a.queries),
        a.split.seed ^ 0x7e57,
    );
    let t = Instant::now();
    let truth: Vec<_> = test
        .iter()
        .map(|(_, q)| brute_force(&samples, index.views(), q))
        .collect();
    let brute_ms = 1e3 * t.elapsed().as_secs_f64() / test.len() as f64;
    let mut md = String::from("# Retrieval: speed and recall@1 against brute force\n\n");
    md.push_str(&provenance());
    let _ = writeln!(
        md,
        "\nDatabase: {} samples ({} close salsa frames of takes {}, the rest Gaussian perturbations \
         of them) x {} views = {} entries, {} coarse lists, {:.0} MB in memory; built in {build:.1} s \
         (both cores). Queries: {} close frames of takes {} under random realistic views. Brute \
         force (exact d_I minimum over every entry, both cores): {brute_ms:.0} ms a query.\n",
        samples.len(),
        base.len(),
        a.split.kb_takes.join(","),
        views.count,
        index.len(),
        index.parts().centroids.len(),
        index.memory_bytes() as f64 / 1e6,
        test.len(),
        a.split.test_takes.join(",")
    );
    md.push_str("| probe | shortlist | recall@1 | d_I excess of top 1 | ms a query (one thread) |\n|---|---|---|---|---|\n");
    let (mut scratch, mut hits) = (Scratch::default(), Vec::new());
    for &probe in &a.probes {
        for &shortlist in &a.shortlists {
            let s = SearchSettings {
                probe,
                shortlist,
                exact: 1,
            };
            let t = Instant::now();
            let mut found = Vec::with_capacity(test.len());
            for ((_, q), bf) in test.iter().zip(&truth) {
                index.search(&samples, q, &s, &mut scratch, &mut hits);
                found.push(compare(hits.first(), bf.as_ref()));
            }
            let ms = 1e3 * t.elapsed().as_secs_f64() / test.len() as f64;
            let recall = found.iter().filter(|f| f.0).count() as f64 / test.len() as f64;
            let excess = mean(&found.iter().map(|f| f.1).collect::<Vec<_>>());
            let _ = writeln!(
                md,
                "| {probe} | {shortlist} | {recall:.3} | {:.1} % | {ms:.2} |",
                100.0 * excess
            );
        }
    }
    if let Some(p) = &a.report {
        write_atomic(p, md.as_bytes())?;
    }
    print!("{md}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_mean() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
        assert_eq!(mean(&[1.0, 2.0]), 1.5);
    }
}
