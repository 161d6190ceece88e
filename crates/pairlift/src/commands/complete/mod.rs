//! `pairlift complete`: hidden joints filled in from a run's samples (issue 16, paper Fig. 12),
//! for 2D annotations (`--annotations`) or 3D pose-pairs with missing joints (`--pairs`);
//! `pairlift complete eval` is the held-out table of docs/results/completion.md.

mod eval;
pub mod pairs;

use crate::completion2d::{CompleteScratch, CompleteSettings, complete_annotation};
use crate::explain::{Opened, open};
use anyhow::{Context, Result, bail};
use pairlift_core::knowledge::{Frame, Sequence, pixels_to_camera};
use pairlift_core::skeleton::NJ;
use pairlift_io::json::{annotations_json, posepairs_json, read_annotations, write_atomic};
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::PathBuf;

/// Fill in hidden joints from a run's samples (2D annotations or 3D pose-pairs).
#[derive(clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "Examples:
  pairlift complete --run run1 --annotations gapped.json --out completed.json --points-out filled.json
  pairlift complete --run run1 --pairs kinect.json --out completed.json
  pairlift complete eval --run run1 --prior-run prior1 --truth ground_truth.json --report docs/results/completion.md

2D: each frame's --nearest nearest distinct samples in d_I over its seen points, each at its
best view of the run's retrieval index (built on first use as by `pairlift lift`), placed in
the annotation's camera;
their median pose-pair, deformed onto the seen points by Gaussian-weighted linear blending.
3D: the samples nearest in D_I3 over the observed joints, aligned rigidly, the same median and
blending. OUT is pairlift.posepairs3d with a \"complete\" section naming each frame's filled
joints and neighbours (docs/formats.md); --points-out writes the 2D points, every joint filled,
as pairlift.annotations2d."
)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    #[command(flatten)]
    job: JobArgs,
}

#[derive(clap::Subcommand)]
enum Action {
    /// The held-out salsa table: completion error on synthetically hidden joints, by method.
    Eval(eval::Args),
}

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").args(["annotations", "pairs"]).required(true)))]
struct JobArgs {
    /// The run folder whose samples complete the input.
    #[arg(long, required = true)]
    run: Option<PathBuf>,
    /// 2D annotations with hidden joints (pairlift.annotations2d, version 2).
    #[arg(long, conflicts_with = "pairs")]
    annotations: Option<PathBuf>,
    /// 3D pose-pairs with missing joints (pairlift.posepairs3d, version 2).
    #[arg(long)]
    pairs: Option<PathBuf>,
    /// Where to write the completed pose-pairs (pairlift.posepairs3d with a "complete" section).
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Also write the completed 2D points (every joint filled), pairlift.annotations2d; 2D only.
    #[arg(long, requires = "annotations")]
    points_out: Option<PathBuf>,
    /// Nearest samples the median is taken over (the paper's 100).
    #[arg(long, default_value_t = pairlift_core::completion::NEAREST, value_parser = crate::commands::cli::args::count::<usize>)]
    nearest: usize,
    /// Width of the blending Gaussian, metres.
    #[arg(long, default_value_t = pairlift_core::completion::BLEND_SIGMA, allow_negative_numbers = true, value_parser = crate::commands::cli::args::positive)]
    blend_sigma: f64,
    /// Replace existing output files.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    match a.action {
        Some(Action::Eval(e)) => eval::run(e),
        None => run_job(a.job),
    }
}

fn run_job(a: JobArgs) -> Result<()> {
    let (run, out) = (
        a.run.expect("clap requires --run"),
        a.out.expect("clap requires --out"),
    );
    let input = a
        .annotations
        .as_ref()
        .or(a.pairs.as_ref())
        .expect("clap requires one");
    crate::commands::cli::output::check(
        "--out",
        &out,
        &[("the input", input.as_path()), ("--run", &run)],
        a.force,
    )?;
    if a.points_out.is_some() && a.annotations.is_none() {
        bail!("--points-out writes 2D points: it needs --annotations, not --pairs");
    }
    if let Some(p) = &a.points_out {
        crate::commands::cli::output::check(
            "--points-out",
            p,
            &[("the input", input.as_path())],
            a.force,
        )?;
        if crate::commands::cli::output::resolved(p) == crate::commands::cli::output::resolved(&out)
        {
            bail!("--points-out and --out are the same file: give them different names");
        }
    }
    if let Some(pairs) = &a.pairs {
        return pairs::run(&pairs::PairsJob {
            run: &run,
            pairs,
            out: &out,
            nearest: a.nearest,
            sigma: a.blend_sigma,
        });
    }
    let ann = a.annotations.expect("one of the two");
    let seqs = read_annotations(&ann)?;
    pairlift_core::knowledge::check_all_persons(&seqs)
        .with_context(|| ann.display().to_string())?;
    let frames: Vec<(&Sequence, &Frame)> = seqs
        .iter()
        .flat_map(|s| s.frames.iter().map(move |f| (s, f)))
        .collect();
    if frames.is_empty() {
        bail!("{}: no annotated frames", ann.display());
    }
    let (db, opened) = open(&run, None)?;
    if let Opened::Built(s) = opened {
        eprintln!(
            "built {} ({} entries) in {s:.1} s",
            pairlift_io::index::index_path(&run).display(),
            db.index.len()
        );
    }
    let distinct = pairlift_core::retrieval::repeats(&db.samples)
        .iter()
        .filter(|r| !**r)
        .count();
    // The median is over distinct samples (each at its best view), so there are at most
    // `distinct` of them to take it over.
    if a.nearest > distinct {
        bail!(
            "{}: --nearest {} is more than the run's {distinct} distinct samples ({} rows; a \
             rejected step repeats an earlier sample and counts once); ask for at most {distinct}",
            run.join("samples.npy").display(),
            a.nearest,
            db.samples.len(),
        );
    }
    let default_views = pairlift_core::retrieval::ViewSetSpec::default();
    if db.index.parts().views != default_views {
        eprintln!(
            "note: {} was built over other views than the default ({:?}); the completion uses \
             it as it is (rebuild it with `pairlift lift index {}` for the default)",
            pairlift_io::index::index_path(&run).display(),
            db.index.parts().views,
            run.display()
        );
    }
    let settings = CompleteSettings {
        nearest: a.nearest,
        sigma: a.blend_sigma,
        ..CompleteSettings::default()
    };
    let t = std::time::Instant::now();
    let done: Vec<_> = frames
        .par_iter()
        .map_init(CompleteScratch::default, |buf, (_, f)| {
            let obs = pixels_to_camera(&f.persons);
            complete_annotation(&db.samples, &db.index, &obs, &f.seen_pair(), &settings, buf)
        })
        .collect();
    let secs = t.elapsed().as_secs_f64();
    let mut pairs = Vec::with_capacity(frames.len());
    let mut records = Vec::with_capacity(frames.len());
    let mut filled_seqs: Vec<Sequence> = Vec::new();
    for ((s, f), c) in frames.iter().zip(&done) {
        let c = c.as_ref().with_context(|| {
            format!(
                "{}: sequence {:?}, frame {}: the seen points coincide, or the run has no sample \
                 to match",
                ann.display(),
                s.name,
                f.frame
            )
        })?;
        let neighbours: Vec<Value> = c
            .hits
            .iter()
            .take(10)
            .map(|h| {
                let v = db.index.views()[h.view];
                json!({"sample": h.sample, "psi": v.psi, "phi": v.phi, "d_I": h.d_i})
            })
            .collect();
        records.push(
            json!({"sequence": s.name, "frame": f.frame, "pair": pairs.len(),
            "filled": pairlift_core::interaction::hidden_joints(&f.seen_pair()), "nearest_d_I": c.hits[0].d_i,
            "median_over": c.hits.len(), "neighbours": neighbours}),
        );
        pairs.push(c.completed.pair);
        let mut g = Frame::new(
            f.frame,
            std::array::from_fn(|p| {
                std::array::from_fn(|j| {
                    let x = c.completed.points[p * NJ + j];
                    glam::DVec2::new(x.x, -x.y)
                })
            }),
        );
        // Seen points are the annotation's own, bit for bit.
        for p in 0..2 {
            for j in 0..NJ {
                if f.seen[p][j] {
                    g.persons[p][j] = f.persons[p][j];
                }
            }
        }
        match filled_seqs.last_mut() {
            Some(last) if last.name == s.name => last.frames.push(g),
            _ => filled_seqs.push(Sequence {
                name: s.name.clone(),
                frames: vec![g],
            }),
        }
    }
    let mut doc: Value = serde_json::from_str(&posepairs_json(&pairs))?;
    doc["complete"] = json!({"format": "pairlift.complete", "version": 1, "mode": "annotations2d",
        "run": run, "nearest": a.nearest, "sigma_m": a.blend_sigma,
        "views": db.index.parts().views, "frames": records});
    write_atomic(&out, doc.to_string().as_bytes())?;
    if let Some(p) = &a.points_out {
        write_atomic(p, annotations_json(&filled_seqs).as_bytes())?;
    }
    let hidden: usize = frames.iter().map(|(_, f)| f.hidden()).sum();
    eprintln!(
        "{}: {} frames, {hidden} hidden joints filled, {:.2} ms a frame",
        out.display(),
        frames.len(),
        1e3 * secs / frames.len() as f64
    );
    Ok(())
}
