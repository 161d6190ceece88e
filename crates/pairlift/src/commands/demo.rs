//! `pairlift demo`: the built-in interaction rendered to 2D clips, one seed from it, a short
//! sampling run, and a picture of samples beside the annotations that support them (Fig. 11).

use crate::commands::sample::{Report, run_job};
use crate::run::{Job, Start, new_meta};
use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::sampler::run::SampleSettings;
use pairlift_eval::sheet::{nearest_row, write_sheet};
use pairlift_io::json::{annotations_json, posepairs_json, write_atomic};
use pairlift_io::run::{for_each_sample, read_checkpoints, read_meta};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Run the built-in demo: a procedural couple in dance hold, seen in 8 clips from random views,
/// sampled from one seed; writes a run folder, a summary and a picture.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  pairlift demo --out pairlift-demo\n\nThen look at pairlift-demo/samples.png and pairlift-demo/summary.md."
)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "pairlift-demo")]
    out: PathBuf,
    /// Chains.
    #[arg(long, default_value_t = 2, value_parser = crate::commands::cli::args::count::<usize>)]
    chains: usize,
    /// Steps a chain.
    #[arg(long, default_value_t = 2000, value_parser = crate::commands::cli::args::count::<u64>)]
    steps: u64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace an earlier demo in --out.
    #[arg(long)]
    force: bool,
}

const CLIPS: usize = 8;
const CLIP_LEN: usize = 30;

pub fn run(a: Args) -> Result<()> {
    let t0 = Instant::now();
    // A sample run folder is never a demo's place, not even with --force.
    crate::commands::cli::output::check_dir("--out", &a.out, &[], true)?;
    let probe = SampleSettings::default();
    crate::commands::cli::memory::check(
        &format!("--chains {}", a.chains),
        crate::commands::sample::run_memory(a.chains, probe.views, probe.block),
    )?;
    if a.out.join("run").exists() {
        if !a.force {
            bail!(
                "{} holds a demo already: pass --force to replace it, or choose another --out",
                a.out.display()
            );
        }
        if !a.out.join("demo.json").exists() {
            bail!(
                "{}: not a pairlift demo folder; not replacing it",
                a.out.display()
            );
        }
        std::fs::remove_dir_all(&a.out).with_context(|| format!("removing {}", a.out.display()))?;
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let frames = pairlift_core::demo::animation(8.0);
    let seqs = crate::demo_annotations(a.seed);
    let seed_pair = frames[frames.len() / 2];
    let ann_path = a.out.join("annotations.json");
    write_atomic(&ann_path, annotations_json(&seqs).as_bytes())?;
    write_atomic(
        &a.out.join("seed.json"),
        posepairs_json(&[seed_pair]).as_bytes(),
    )?;
    write_atomic(
        &a.out.join("truth.json"),
        posepairs_json(&frames).as_bytes(),
    )?;
    write_atomic(
        &a.out.join("demo.json"),
        json!({"pairlift": env!("CARGO_PKG_VERSION"), "seed": a.seed})
            .to_string()
            .as_bytes(),
    )?;

    let settings = SampleSettings {
        chains: a.chains,
        steps: a.steps,
        block: 100,
        views: 8,
        seed: a.seed,
        ..SampleSettings::default()
    };
    let ann_abs = std::fs::canonicalize(&ann_path)?;
    let dir = a.out.join("run");
    let seeds = vec![seed_pair];
    let meta = new_meta(
        &ann_abs,
        json!({"demo": "couple at t = 4 s"}),
        &settings,
        &seeds,
    );
    eprintln!(
        "demo: {} annotations in {CLIPS} clips; sampling {} chains x {} steps ...",
        CLIPS * CLIP_LEN,
        settings.chains,
        settings.steps
    );
    let outcome = run_job(
        Job {
            dir: dir.clone(),
            meta,
            settings: settings.clone(),
            start: Start::New,
            seeds,
            annotations: ann_abs,
            interrupt_after_blocks: None,
            lock: None,
        },
        Report::default(),
    )?;
    if !outcome.complete {
        return Err(crate::commands::sample::Interrupted(dir).into());
    }

    // The picture: per chain, samples at a third, two thirds and the end, each beside its three
    // nearest annotations under the chain's own view samples.
    let kb = KnowledgeBase::new(&seqs)?;
    let cps = read_checkpoints(&dir)?;
    // Each chain's samples at a third, two thirds and the end of its run (rows of a run go
    // step by step, chain by chain within a step: count each chain's own).
    let per_chain = settings.steps / settings.thin;
    let picks = [per_chain / 3, 2 * per_chain / 3, per_chain - 1];
    let mut chosen: Vec<(usize, u64, PosePair)> = Vec::new();
    let mut seen = vec![0u64; settings.chains];
    for_each_sample(&dir, |chain, j| {
        if chain < seen.len() {
            if picks.contains(&seen[chain]) {
                let step = (seen[chain] + 1) * settings.thin;
                chosen.push((chain, step, PosePair::from_stored(j)));
            }
            seen[chain] += 1;
        }
    })?;
    chosen.sort_by_key(|(chain, step, _)| (*chain, *step));
    let rows: Vec<_> = chosen
        .iter()
        .filter_map(|(chain, step, pair)| {
            let label = format!("chain {chain}, step {step}");
            nearest_row(&kb, pair, &cps[*chain].views, 3, label)
        })
        .collect();
    let png = a.out.join("samples.png");
    write_sheet(&png, &rows)?;

    let m = read_meta(&dir)?;
    let root = m
        .diagnostics
        .as_ref()
        .and_then(|d| d.summaries.get("root_distance"));
    let summary = format!(
        "# pairlift demo\n\n{} annotations ({CLIPS} clips of {CLIP_LEN} frames, random views) of a procedural couple in dance hold;\n\
         seed: the couple at t = 4 s. {} chains x {} steps, m = {} views, seed {}.\n\n\
         | figure | value |\n|---|---|\n| samples | {} |\n| acceptance | {:.3} |\n| steps/s | {:.1} |\n\
         | R-hat (rank, ArviZ's default), pelvis distance | {:.3} |\n| bulk ESS, pelvis distance | {:.1} |\n| wall time, whole demo | {:.1} s |\n\n\
         ![samples](samples.png)\n\nEach row: a sample (white, person A blue, B red) projected under its best view, then the three\n\
         annotations nearest to it in d_I (grey). Rows: each chain at a third, two thirds and the end of its run.\n",
        CLIPS * CLIP_LEN,
        settings.chains,
        settings.steps,
        settings.views,
        a.seed,
        m.samples,
        outcome.accepted as f64 / outcome.steps.max(1) as f64,
        m.steps_per_s.unwrap_or(0.0),
        root.map_or(f64::NAN, |d| d.rhat),
        root.map_or(f64::NAN, |d| d.bulk_ess),
        t0.elapsed().as_secs_f64()
    );
    write_atomic(&a.out.join("summary.md"), summary.as_bytes())?;
    eprintln!(
        "demo: done in {:.1} s; see {} and {}",
        t0.elapsed().as_secs_f64(),
        a.out.join("summary.md").display(),
        png.display()
    );
    Ok(())
}
