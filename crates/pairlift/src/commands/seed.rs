//! `pairlift seed`: lift one annotation (chosen, or the best of several) to a 3D seed pose-pair.

use anyhow::{Context, Result, bail};
use pairlift_core::knowledge::pixels_to_camera;
use pairlift_core::lift::{LiftSettings, lift_seen};
use pairlift_io::json::{posepairs_json, write_atomic};
use serde_json::json;
use std::path::PathBuf;

/// Lift a 2D annotation to a 3D pose-pair for `pairlift sample --seeds` ("lifting + IK").
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift seed --annotations ann.json --sequence clip-07 --frame 41 --out seed.json
  pairlift seed --annotations ann.json --best 40 --out seed.json     # the best of 40 annotations

The seed is written only if it is valid: at most 8 joints outside their limits and the bodies
interpenetrating by no more than --max-penetration.")]
pub struct Args {
    /// The 2D annotations (pairlift.annotations2d).
    #[arg(long)]
    annotations: PathBuf,
    /// The sequence of the annotation to lift.
    #[arg(long, requires = "frame", conflicts_with = "best")]
    sequence: Option<String>,
    /// Its frame number.
    #[arg(long, requires = "sequence")]
    frame: Option<i64>,
    /// Lift this many annotations spread over the file and keep the best fit that is valid.
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    best: Option<usize>,
    /// Where to write the seed (pairlift.posepairs3d).
    #[arg(long)]
    out: PathBuf,
    /// The largest interpenetration a seed may keep, metres.
    #[arg(long, default_value_t = 0.05, value_parser = crate::commands::cli::args::non_negative)]
    max_penetration: f64,
    /// Replace an existing output file.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    let report = lift_to_file(&a)?;
    println!("{report}");
    Ok(())
}

/// Lifts the seed the arguments ask for and writes it to `--out`; returns the report the
/// command prints (sequence, frame, fit, how many annotations were tried).
pub fn lift_to_file(a: &Args) -> Result<serde_json::Value> {
    crate::commands::cli::output::check(
        "--out",
        &a.out,
        &[("--annotations", &a.annotations)],
        a.force,
    )?;
    let seqs = pairlift_io::json::read_annotations(&a.annotations)?;
    let all: Vec<(String, i64, _, _)> = seqs
        .iter()
        .flat_map(|s| {
            s.frames.iter().map(move |f| {
                (
                    s.name.clone(),
                    f.frame,
                    pixels_to_camera(&f.persons),
                    f.seen_pair(),
                )
            })
        })
        .collect();
    if all.is_empty() {
        bail!("{}: no annotations", a.annotations.display());
    }
    let picks: Vec<usize> = match (&a.sequence, a.frame, a.best) {
        (Some(s), Some(f), _) => {
            let k = all
                .iter()
                .position(|x| &x.0 == s && x.1 == f)
                .with_context(|| {
                    format!(
                        "{}: no sequence {s:?} with frame {f}",
                        a.annotations.display()
                    )
                })?;
            vec![k]
        }
        (_, _, Some(n)) if n > all.len() => bail!(
            "--best {n} is more than the {} annotations of {}: give at most {}",
            all.len(),
            a.annotations.display(),
            all.len()
        ),
        (_, _, Some(n)) => (0..n.min(all.len()))
            .map(|k| k * all.len() / n.min(all.len()))
            .collect(),
        _ => bail!("choose the annotation with --sequence S --frame F, or ask for --best N"),
    };
    let prior = crate::default_prior();
    let settings = LiftSettings {
        max_penetration: a.max_penetration,
        ..LiftSettings::default()
    };
    let mut best: Option<(usize, pairlift_core::lift::Lifted)> = None;
    let mut last_err = None;
    for &k in &picks {
        // Hidden joints (docs/SPEC.md 5a) add no reprojection term: the prior places them.
        match lift_seen(&all[k].2, &all[k].3, &prior, &settings, None) {
            Ok(l) => {
                let better = best.as_ref().is_none_or(|(_, b)| l.energy.1 < b.energy.1);
                if better {
                    best = Some((k, l));
                }
            }
            Err(e) => last_err = Some(format!("sequence {:?}, frame {}: {e}", all[k].0, all[k].1)),
        }
    }
    let Some((k, l)) = best else {
        bail!("no valid seed: {}", last_err.unwrap_or_default());
    };
    write_atomic(&a.out, posepairs_json(&[l.pair]).as_bytes())?;
    let report = json!({"sequence": all[k].0, "frame": all[k].1, "reprojection_rms_px": l.reprojection_rms,
        "log_prior": l.prior.log_prior, "n_invalid_joints": l.prior.n_invalid, "penetration": l.prior.penetration,
        "iterations": l.iterations, "tried": picks.len()});
    eprintln!(
        "{}: seed from sequence {:?} frame {} (reprojection {:.1} px, {} invalid joints, penetration {:.3} m)",
        a.out.display(),
        all[k].0,
        all[k].1,
        l.reprojection_rms,
        l.prior.n_invalid,
        l.prior.penetration
    );
    Ok(report)
}
