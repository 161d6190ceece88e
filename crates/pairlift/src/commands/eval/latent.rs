//! `pairlift eval latent`: how far the latent target (SPEC 6b) is from the max target at a run's
//! own draws: log(sum_a exp l_a) - max_a l_a at each draw's view, untruncated, and how many
//! annotations reach the truncation window's flat top there.

use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::Query;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, Likelihood};
use pairlift_core::math::{evenly, logsumexp};
use pairlift_core::view::View;
use rayon::prelude::*;
use std::path::PathBuf;

/// SPEC 6b's difference between the latent and the max target, at a latent run's draws.
#[derive(clap::Args)]
#[command(after_help = "Example:
  pairlift eval latent --run run1 --draws 1000

For each of --draws draws, evenly spaced over the run (a run of `--target latent`: samples.csv
holds each draw's view), every annotation's l_a = -d_I(a, M theta_v) / (2 sigma_l^2) is scored
at the draw's pose and view. It prints the median, 99th percentile and largest of log(sum_a
exp l_a) - max_a l_a (untruncated: SPEC 6b's difference between the two targets, in nats), and
how many annotations a draw has on the window's flat top (log prior + l_a at or above log f0 +
log c, f0 the draw's chain's): what the truncated latent target counts for each.")]
pub struct LatentArgs {
    /// A run folder of the latent target.
    #[arg(long)]
    run: PathBuf,
    /// Draws measured, evenly spaced over the run.
    #[arg(long, default_value_t = 1000, value_parser = crate::commands::cli::args::count::<usize>)]
    draws: usize,
}

/// One draw of samples.csv: its chain, log prior and view.
struct Draw {
    chain: usize,
    log_prior: f64,
    view: View,
}

fn read_draws(run: &std::path::Path) -> Result<Vec<Draw>> {
    let mut out = Vec::new();
    let latent = crate::shard::for_each_latent_row(run, |r| {
        if let Some(l) = &r.latent {
            out.push(Draw {
                chain: r.chain,
                log_prior: r.log_prior,
                view: l.view,
            });
        }
    })?;
    if !latent {
        bail!(
            "{}: not a run of the latent target (its samples.csv has no view columns); sample \
             with `--target latent`",
            run.join("samples.csv").display()
        );
    }
    Ok(out)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1]
}

/// Runs `pairlift eval latent`.
pub fn run(a: LatentArgs) -> Result<()> {
    let meta = pairlift_io::run::read_meta(&a.run).with_context(|| {
        format!(
            "--run {}: not a run folder (no readable run.json)",
            a.run.display()
        )
    })?;
    let draws = read_draws(&a.run)?;
    let samples = super::coverage::read_samples(&a.run, draws.len())?;
    if samples.len() != draws.len() || samples.is_empty() {
        bail!(
            "{}: {} rows in samples.csv, {} samples in samples.npy",
            a.run.display(),
            draws.len(),
            samples.len()
        );
    }
    let ann = &meta.inputs.annotations;
    let seqs = pairlift_io::json::read_annotations(ann)
        .with_context(|| format!("{}: the run's annotations", ann.display()))?;
    let kb = KnowledgeBase::new(&seqs).with_context(|| ann.display().to_string())?;
    let lik = Likelihood::new(&kb, Candidates::Exact);
    let s2 = 2.0 * meta.settings.sigma_l * meta.settings.sigma_l;
    let ceiling = |chain: usize| {
        meta.chains
            .iter()
            .find(|c| c.chain == chain)
            .map_or(f64::INFINITY, |c| c.log_f0 + meta.settings.c.ln())
    };
    let picks: Vec<usize> = evenly(&(0..draws.len()).collect::<Vec<_>>(), a.draws);
    let measured: Vec<(f64, usize)> = picks
        .par_iter()
        .filter_map(|&i| {
            let (d, pair): (&Draw, &PosePair) = (&draws[i], &samples[i]);
            let frame = LocalFrame::of(pair).ok()?;
            let q = Query::new(Likelihood::<
                pairlift_core::likelihood::InteractionCoordinates,
            >::project(pair, &frame, d.view));
            let l: Vec<f64> = (0..kb.len())
                .map(|k| -lik.dissimilarity_to(k, &q) / s2)
                .collect();
            let max = l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let top = ceiling(d.chain);
            let plateau = l.iter().filter(|x| d.log_prior + **x >= top).count();
            Some((logsumexp(l.iter().copied()) - max, plateau))
        })
        .collect();
    if measured.is_empty() {
        bail!("{}: no draw has a local frame", a.run.display());
    }
    let mut diff: Vec<f64> = measured.iter().map(|m| m.0).collect();
    diff.sort_by(f64::total_cmp);
    let mut plateau: Vec<f64> = measured.iter().map(|m| m.1 as f64).collect();
    plateau.sort_by(f64::total_cmp);
    println!(
        "eval latent: {} draws of {} over {} annotations",
        measured.len(),
        draws.len(),
        kb.len()
    );
    println!(
        "log(sum) - log(max), nats: median {:.3e}, p99 {:.3e}, max {:.3e}",
        percentile(&diff, 0.5),
        percentile(&diff, 0.99),
        diff[diff.len() - 1]
    );
    println!(
        "annotations on the flat top: median {}, p90 {}, max {}; draws with none {}",
        percentile(&plateau, 0.5),
        percentile(&plateau, 0.9),
        plateau[plateau.len() - 1],
        plateau.iter().filter(|p| **p == 0.0).count()
    );
    Ok(())
}
