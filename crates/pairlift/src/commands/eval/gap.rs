//! `pairlift eval gap`: the gap closed of one run (SPEC 8), with its bootstrap interval.

use super::coverage::read_samples;
use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_eval::coverage::{Metric, Set, minima};
use pairlift_eval::gap::{LEVEL, REPLICATES, gap_closed};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The gap closed by a run's samples between its seed and an oracle set (SPEC 8).
#[derive(clap::Args)]
#[command(after_help = "Example:
  pairlift eval gap --run salsa-run --ground-truth salsa/ground_truth.json --oracle salsa/oracle.json

gap(S) = (C(G, {s0}) - C(G, S)) / (C(G, {s0}) - C(G, O)), with C the coverage of eq. 13 over the
ground truth G, S the run's first N samples, s0 the run's seed (run.json's seed_pairs: all of
them where the run has several) and O the oracle set, the true 3D pose-pairs behind the
annotations the run was sampled from (`pairlift prepare salsa` writes it as oracle.json).
0: no better than the seed; 1: as good as perfect lifting of every annotation.

The interval is a 95 % percentile bootstrap over G: each replicate draws |G| ground-truth pairs
with replacement and re-averages the per-pair nearest distances to S, s0 and O (each measured
once) at the same draws; the random seed is fixed, so the figures are the same every time.")]
pub struct GapArgs {
    /// The run folder whose samples are scored.
    #[arg(long)]
    run: PathBuf,
    /// Ground-truth pose-pairs G (pairlift.posepairs3d).
    #[arg(long)]
    ground_truth: PathBuf,
    /// The oracle set O (pairlift.posepairs3d): the true 3D pose-pairs behind the annotations.
    #[arg(long)]
    oracle: PathBuf,
    /// Metrics: dc (D_C), di3 (D_I3), ds (D_S), comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "dc,di3")]
    metric: Vec<MetricArg>,
    /// Sample counts N (comma-separated; clamped to the run's samples).
    #[arg(long, value_delimiter = ',', default_value = "1000,10000,100000", value_parser = crate::commands::cli::args::count::<usize>)]
    at: Vec<usize>,
    /// Bootstrap replicates (0: no interval).
    #[arg(long, default_value_t = REPLICATES, value_parser = bootstrap_replicates)]
    bootstrap: usize,
    /// Also write the figures here as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Replace an existing --json file.
    #[arg(long)]
    force: bool,
    /// Also measure plausibility (as `eval salsa` does): the best d_I of this many of the run's
    /// first max(--at) samples, evenly spaced, and as many ground-truth pairs, to the run's
    /// annotations over 32 views drawn from their view density (mean, median, 90th percentile).
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    plausibility: Option<usize>,
}

/// A metric as named on the command line.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum MetricArg {
    Dc,
    Di3,
    Ds,
}

impl MetricArg {
    fn metric(self) -> Metric {
        match self {
            MetricArg::Dc => Metric::Cartesian,
            MetricArg::Di3 => Metric::InteractionCoordinates,
            MetricArg::Ds => Metric::ShapeContext,
        }
    }
}

/// The seed pose-pairs a run started from (run.json's `seed_pairs`).
/// The most bootstrap replicates taken: beyond a million the interval's own Monte Carlo error
/// is far below its width, and each replicate costs memory and time (1e12 aborted).
const MAX_REPLICATES: usize = 1_000_000;

fn bootstrap_replicates(s: &str) -> std::result::Result<usize, String> {
    let n: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a whole number"))?;
    if n > MAX_REPLICATES {
        return Err(format!(
            "{n} replicates would need about {:.1} GB and hours; at most {MAX_REPLICATES} (the \
             default {REPLICATES} already gives the interval to about 1 %)",
            8.0 * n as f64 / 1e9
        ));
    }
    Ok(n)
}

fn run_seeds(dir: &Path) -> Result<Vec<PosePair>> {
    let file = dir.join("run.json");
    let meta = pairlift_io::run::read_meta(dir).with_context(|| {
        format!(
            "--run {}: not a run folder (no readable run.json); give a folder written by `pairlift sample`",
            dir.display()
        )
    })?;
    if meta.seed_pairs.is_empty() {
        bail!(
            "{}: seed_pairs is empty; the gap needs the run's seed",
            file.display()
        );
    }
    Ok(meta.seeds())
}

/// Runs `pairlift eval gap`.
pub fn run(a: GapArgs) -> Result<()> {
    if let Some(p) = &a.json {
        crate::commands::cli::output::check(
            "--json",
            p,
            &[("--ground-truth", &a.ground_truth), ("--oracle", &a.oracle)],
            a.force,
        )?;
    }
    let gt = pairlift_io::json::read_posepairs(&a.ground_truth).context(
        "--ground-truth: give the ground_truth.json that `pairlift prepare salsa` writes",
    )?;
    if gt.is_empty() {
        bail!(
            "{}: no ground-truth pairs; give a pairlift.posepairs3d file with some",
            a.ground_truth.display()
        );
    }
    let oracle = pairlift_io::json::read_posepairs(&a.oracle).context(
        "--oracle: give the oracle.json that `pairlift prepare salsa` writes beside ground_truth.json",
    )?;
    if oracle.is_empty() {
        bail!(
            "{}: no oracle pairs; give the oracle.json that `pairlift prepare salsa` writes",
            a.oracle.display()
        );
    }
    let seeds = run_seeds(&a.run)?;
    // O is the true pose-pair behind each annotation the run was sampled from, one each.
    let ann = pairlift_io::run::read_meta(&a.run)?.inputs.annotations;
    if let Ok(seqs) = pairlift_io::json::read_annotations(&ann) {
        let n: usize = seqs.iter().map(|s| s.frames.len()).sum();
        if oracle.len() != n {
            bail!(
                "{}: {} oracle pairs, but the run was sampled from the {n} annotations of {}: \
                 the oracle set is the true pose-pair behind each of them, one each (the \
                 oracle.json `pairlift prepare salsa` writes beside those annotations)",
                a.oracle.display(),
                oracle.len(),
                ann.display()
            );
        }
    } else {
        eprintln!(
            "note: the run's annotations ({}) cannot be read, so the oracle's size is not \
             checked against them",
            ann.display()
        );
    }
    let max_n = a.at.iter().copied().max().unwrap_or(0);
    let samples = read_samples(&a.run, max_n)?;
    if samples.is_empty() {
        bail!("{}: no samples; has the run started?", a.run.display());
    }
    let mut at: Vec<usize> = a.at.iter().map(|n| (*n).min(samples.len())).collect();
    at.sort_unstable();
    at.dedup();
    let mut metrics: Vec<Metric> = a.metric.iter().map(|m| m.metric()).collect();
    metrics.dedup();
    eprintln!(
        "eval gap: {} ground-truth pairs, {} oracle pairs, {} seed pair(s), {} samples; {:.0} % interval from {} bootstrap replicates over the ground truth",
        gt.len(),
        oracle.len(),
        seeds.len(),
        samples.len(),
        100.0 * LEVEL,
        a.bootstrap
    );
    let mut out = Vec::new();
    for metric in metrics {
        let g = Set::new(metric, &gt);
        let s0 = minima(metric, &g, &Set::new(metric, &seeds), &[seeds.len()]).per_g(0);
        let o = minima(metric, &g, &Set::new(metric, &oracle), &[oracle.len()]).per_g(0);
        let s = minima(metric, &g, &Set::new(metric, &samples), &at);
        let mut figures = Vec::new();
        for (k, n) in at.iter().enumerate() {
            let r = gap_closed(&s0, &s.per_g(k), &o, a.bootstrap);
            println!(
                "{:<4} N = {n:>7}  gap = {:.4} [{:.4}, {:.4}]  C(G,S) = {:.5}  C(G,{{s0}}) = {:.5}  C(G,O) = {:.5}",
                metric.name(),
                r.gap,
                r.lo,
                r.hi,
                r.samples,
                r.seed,
                r.oracle
            );
            figures.push(json!({"n": n, "gap": r.gap, "lo": r.lo, "hi": r.hi,
                "coverage": r.samples, "seed_coverage": r.seed, "oracle_coverage": r.oracle}));
        }
        if o.iter().sum::<f64>() >= s0.iter().sum::<f64>() {
            eprintln!(
                "eval gap: {}: the oracle set covers the ground truth no better than the seed: no gap to close (NaN)",
                metric.name()
            );
        }
        out.push(json!({"metric": metric.name(), "figures": figures}));
    }
    let mut plaus = serde_json::Value::Null;
    if let Some(n) = a.plausibility {
        let meta = pairlift_io::run::read_meta(&a.run)?;
        let ann = &meta.inputs.annotations;
        let seqs = pairlift_io::json::read_annotations(ann)
            .with_context(|| format!("{}: the run's annotations", ann.display()))?;
        let kb = pairlift_core::knowledge::KnowledgeBase::new(&seqs)
            .with_context(|| ann.display().to_string())?;
        let views = super::salsa::plausibility_views(&kb, 32, meta.settings.seed)?;
        let evenly = pairlift_core::math::evenly;
        let (sm, smed, s90) = super::salsa::plausibility(&kb, &evenly(&samples, n), &views);
        let (gm, gmed, g90) = super::salsa::plausibility(&kb, &evenly(&gt, n), &views);
        println!(
            "plausibility (best d_I over 32 views): samples mean {sm:.4} median {smed:.4} p90 \
             {s90:.4}; ground truth mean {gm:.4} median {gmed:.4} p90 {g90:.4}"
        );
        plaus = json!({"samples": {"mean": sm, "median": smed, "p90": s90},
            "ground_truth": {"mean": gm, "median": gmed, "p90": g90}});
    }
    if let Some(p) = &a.json {
        let v = json!({"format": "pairlift.gap", "version": 1, "run": a.run,
            "plausibility": plaus,
            "ground_truth": a.ground_truth, "oracle": a.oracle, "level": LEVEL,
            "bootstrap": a.bootstrap, "ground_truth_pairs": gt.len(),
            "oracle_pairs": oracle.len(), "samples": samples.len(), "metrics": out});
        pairlift_io::json::write_atomic(p, serde_json::to_string_pretty(&v)?.as_bytes())?;
    }
    Ok(())
}
