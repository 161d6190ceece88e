//! `pairlift eval coverage`: how well a run's samples cover a ground-truth set (eq. 13, SPEC 8).

use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_eval::coverage::{Metric, Set, coverage};
use pairlift_io::run::for_each_sample;
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Coverage of a ground-truth set by a run's samples (eq. 13).
#[derive(clap::Args)]
#[command(after_help = "Example:
  pairlift eval coverage --ground-truth salsa/ground_truth.json --run salsa-run --at 1000,10000 --metrics C,I3,S

Prints, for each metric, C(G, S) over the run's first N samples for each N of --at (exact:
pruned by lower bounds, never approximated), and writes the same as JSON with --json. C is the
mean, over the ground truth, of the distance to the nearest sample: D_C in metres, D_I3 and D_S
unitless; lower is better.")]
pub struct CoverageArgs {
    /// Ground-truth pose-pairs (pairlift.posepairs3d).
    #[arg(long)]
    ground_truth: PathBuf,
    /// The run folder whose samples are scored.
    #[arg(long)]
    run: PathBuf,
    /// Prefix lengths N (comma-separated; default 1000,10000,100000, those the run has, and
    /// the whole run where it is shorter); a length above the run's sample count is refused.
    #[arg(long, value_delimiter = ',', value_parser = crate::commands::cli::args::count::<usize>)]
    at: Vec<usize>,
    /// Metrics: C (Cartesian), I3 (interaction coordinates), S (shape context).
    #[arg(long, value_delimiter = ',', default_value = "C,I3,S")]
    metrics: Vec<String>,
    /// Use only every k-th ground-truth pair.
    #[arg(long, default_value_t = 1, value_parser = crate::commands::cli::args::count::<usize>)]
    gt_stride: usize,
    /// Also write the figures here as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Replace an existing --json file.
    #[arg(long)]
    force: bool,
}

/// The default prefix lengths, of which those a run has are scored.
const DEFAULT_AT: [usize; 3] = [1000, 10_000, 100_000];

/// The prefix lengths to score over a run of `n` samples: `asked` (refused where one is above
/// `n`), or the default lengths up to `n` and `n` itself where the run is shorter than the
/// largest; sorted, without repeats.
fn prefixes(asked: &[usize], n: usize, run: &std::path::Path) -> Result<Vec<usize>> {
    let mut at: Vec<usize> = if asked.is_empty() {
        let mut d: Vec<usize> = DEFAULT_AT.iter().copied().filter(|&k| k <= n).collect();
        if n < DEFAULT_AT[2] {
            d.push(n);
        }
        d
    } else {
        if let Some(big) = asked.iter().find(|&&k| k > n) {
            bail!(
                "--at {big}: the run {} has {n} samples; ask for --at at most {n}",
                run.display()
            );
        }
        asked.to_vec()
    };
    at.sort_unstable();
    at.dedup();
    Ok(at)
}

pub fn run(a: CoverageArgs) -> Result<()> {
    if let Some(p) = &a.json {
        crate::commands::cli::output::check(
            "--json",
            p,
            &[("--ground-truth", &a.ground_truth)],
            a.force,
        )?;
    }
    let all_gt = pairlift_io::json::read_posepairs(&a.ground_truth)?;
    crate::commands::cli::pair_check::check(&a.ground_truth.display().to_string(), &all_gt)?;
    let gt: Vec<PosePair> = all_gt.into_iter().step_by(a.gt_stride).collect();
    if gt.is_empty() {
        bail!("{}: no ground-truth pairs", a.ground_truth.display());
    }
    let max_n = a.at.iter().copied().max().unwrap_or(DEFAULT_AT[2]);
    let samples = read_samples(&a.run, max_n.saturating_add(1))?;
    if samples.is_empty() {
        bail!(
            "{}: the run has no samples (run it longer, or with a smaller --thin)",
            a.run.display()
        );
    }
    let at = prefixes(&a.at, samples.len(), &a.run)?;
    let samples = &samples[..samples.len().min(*at.last().expect("at least one length"))];
    let mut out = Vec::new();
    for m in &a.metrics {
        let metric = match m.as_str() {
            "C" => Metric::Cartesian,
            "I3" => Metric::InteractionCoordinates,
            "S" => Metric::ShapeContext,
            other => bail!("unknown metric {other:?}: use C, I3 or S"),
        };
        let t = Instant::now();
        let (gs, ss) = (Set::new(metric, &gt), Set::new(metric, samples));
        let prep = t.elapsed().as_secs_f64();
        let (c, work) = coverage(metric, &gs, &ss, &at);
        let secs = t.elapsed().as_secs_f64();
        for (n, v) in at.iter().zip(&c) {
            println!(
                "{}  N = {n:>7}  C = {v:.5} ({}; lower is better)",
                metric.name(),
                metric.unit()
            );
        }
        eprintln!(
            "{}: {} x {} pairs ({} distinct samples) in {secs:.1} s ({prep:.1} s preparing), {:.1} % of the distinct pairs scored exactly, {:.2} us a pair",
            metric.name(),
            gt.len(),
            samples.len(),
            ss.distinct(),
            100.0 * work.exact as f64 / work.pairs.max(1) as f64,
            1e6 * (secs - prep) / work.pairs.max(1) as f64
        );
        out.push(json!({"metric": metric.name(), "at": at, "coverage": c, "seconds": secs,
            "pairs": work.pairs, "exact": work.exact, "ground_truth": gt.len(), "samples": samples.len(), "distinct_samples": ss.distinct()}));
    }
    if let Some(p) = &a.json {
        pairlift_io::json::write_atomic(p, serde_json::to_string_pretty(&out)?.as_bytes())?;
    }
    Ok(())
}

/// The first `max` samples of a run folder, in the order they were written.
pub(super) fn read_samples(dir: &std::path::Path, max: usize) -> Result<Vec<PosePair>> {
    let mut samples = Vec::new();
    for_each_sample(dir, |_, j| {
        if samples.len() < max {
            samples.push(PosePair::from_stored(j));
        }
    })
    .with_context(|| format!("reading samples of {}", dir.display()))?;
    Ok(samples)
}
