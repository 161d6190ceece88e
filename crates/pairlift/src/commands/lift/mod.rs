//! `pairlift lift`: every frame of an annotation file explained by the nearest samples of a run
//! (retrieval in d_I over samples x views); `pairlift lift index` builds the run's index.

mod eval;

use crate::explain::{ExplainScratch, ExplainSettings, Opened, build_index, explain, open};
use anyhow::{Context, Result, bail};
use pairlift_core::interaction::{ALL_SEEN, Ic, Seen};
use pairlift_core::knowledge::pixels_to_camera;
use pairlift_core::retrieval::{BuildSettings, SearchSettings, ViewSetSpec};
use pairlift_io::bvh::write::{BvhExport, pairs_bvh};
use pairlift_io::json::{posepairs_json, read_annotations, write_atomic};
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Lift 2D annotations by retrieval from a run's samples (or build the run's index).
#[derive(clap::Args)]
#[command(
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true,
    after_help = "Examples:
  pairlift lift --run run1 --annotations test.json --out lifted.json
  pairlift lift --run run1 --annotations test.json --out lifted.json --top 3 --bvh-out bvh/
  pairlift lift index run1 --views 64          # build RUN/index/index.bin explicitly
  pairlift lift eval --data ../shared/data/cmu-salsa --out eval --report docs/results/lifting.md
  pairlift lift bench --data ../shared/data/cmu-salsa --samples 100000

The index is built on the first `lift` over a run and saved as RUN/index/index.bin; an index
whose run has since changed (more samples, other data, other views) is refused with a message.
OUT is pairlift.posepairs3d (every frame's explanations, frame by frame, best first) with a
\"lift\" section naming each one's frame, sample, view and d_I (docs/formats.md)."
)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    #[command(flatten)]
    lift: LiftArgs,
}

#[derive(clap::Subcommand)]
enum Action {
    /// Build (or rebuild) a run's retrieval index, RUN/index/index.bin.
    Index(IndexArgs),
    /// The held-out salsa evaluation of lifting (docs/results/lifting.md).
    Eval(eval::Args),
    /// Retrieval speed and recall@1 against brute force, on salsa-made databases.
    Bench(eval::BenchArgs),
}

/// The database's views (the index is built over these).
#[derive(clap::Args, Clone, Copy)]
pub struct ViewArgs {
    /// Views a sample is projected under.
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    views: Option<usize>,
    /// Their smallest phi, radians (0 is straight above the pair).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::commands::cli::args::phi)]
    phi_min: Option<f64>,
    /// Their largest phi, radians.
    #[arg(long, allow_hyphen_values = true, value_parser = crate::commands::cli::args::phi)]
    phi_max: Option<f64>,
}

impl ViewArgs {
    /// The view set asked for, `None` if no option was given.
    fn spec(&self) -> Result<Option<ViewSetSpec>> {
        if self.views.is_none() && self.phi_min.is_none() && self.phi_max.is_none() {
            return Ok(None);
        }
        let d = ViewSetSpec::default();
        let s = ViewSetSpec {
            count: self.views.unwrap_or(d.count),
            phi_min: self.phi_min.unwrap_or(d.phi_min),
            phi_max: self.phi_max.unwrap_or(d.phi_max),
        };
        if s.phi_min > s.phi_max {
            bail!(
                "--phi-min {} is above --phi-max {}: need 0 <= --phi-min <= --phi-max <= pi",
                s.phi_min,
                s.phi_max
            );
        }
        Ok(Some(s))
    }
}

#[derive(clap::Args)]
struct LiftArgs {
    /// The run folder whose samples explain the annotations.
    #[arg(long, required = true)]
    run: Option<PathBuf>,
    /// The 2D annotations (pairlift.annotations2d).
    #[arg(long, required = true)]
    annotations: Option<PathBuf>,
    /// Where to write the explanations (pairlift.posepairs3d with a "lift" section).
    #[arg(long, required = true)]
    out: Option<PathBuf>,
    /// Explanations a frame, each differing from every better one by at least --distinct.
    #[arg(long, default_value_t = 1, value_parser = crate::commands::cli::args::count::<usize>)]
    top: usize,
    /// How far apart in 3D two explanations must be: D_C (SPEC 8), metres.
    #[arg(long, default_value_t = 0.10, value_parser = crate::commands::cli::args::non_negative)]
    distinct: f64,
    /// Also write each sequence's best explanations as DIR/<sequence>.bvh (both persons).
    #[arg(long)]
    bvh_out: Option<PathBuf>,
    /// Candidates re-ranked by exact d_I.
    #[arg(long, default_value_t = SearchSettings::default().shortlist, value_parser = crate::commands::cli::args::count::<usize>)]
    shortlist: usize,
    /// Coarse lists scanned.
    #[arg(long, default_value_t = SearchSettings::default().probe, value_parser = crate::commands::cli::args::count::<usize>)]
    probe: usize,
    /// Best hits whose view is refined off the grid (a compass search on d_I) before choosing.
    #[arg(long, default_value_t = 4)]
    refine: usize,
    #[command(flatten)]
    views: ViewArgs,
    /// Replace an existing --out file (and BVH files in --bvh-out).
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift lift index run1                     # 64 views in phi [pi/6, 7 pi/12], the defaults
  pairlift lift index run1 --views 128 --phi-min 0.3 --phi-max 1.6

Writes RUN/index/index.bin (the one place in a run folder `lift` writes); `pairlift lift` then
uses it while the run and the views are unchanged.")]
struct IndexArgs {
    /// The run folder.
    run: PathBuf,
    #[command(flatten)]
    views: ViewArgs,
    /// Coarse lists (default: sqrt(entries / 100), 1 to 1024).
    #[arg(long, value_parser = crate::commands::cli::args::count::<usize>)]
    lists: Option<usize>,
}

pub fn run(a: Args) -> Result<()> {
    match a.action {
        Some(Action::Index(i)) => run_index(i),
        Some(Action::Eval(e)) => eval::run(e),
        Some(Action::Bench(b)) => eval::run_bench(b),
        None => run_lift(a.lift),
    }
}

fn run_index(a: IndexArgs) -> Result<()> {
    let settings = BuildSettings {
        views: a.views.spec()?.unwrap_or_default(),
        lists: a.lists,
        ..BuildSettings::default()
    };
    let (db, secs) = build_index(&a.run, &settings)?;
    let report = json!({"index": pairlift_io::index::index_path(&a.run), "samples": db.samples.len(),
        "views": settings.views, "entries": db.index.len(), "lists": db.index.parts().centroids.len(),
        "memory_bytes": db.index.memory_bytes(), "build_seconds": secs});
    println!("{report}");
    Ok(())
}

/// One annotated frame to lift: normalised over its seen points (docs/SPEC.md 5a).
struct Query<'a> {
    sequence: &'a str,
    frame: i64,
    ic: Ic,
    seen: Seen,
}

fn file_name(sequence: &str) -> String {
    sequence
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn run_lift(a: LiftArgs) -> Result<()> {
    let (run, ann, out) = (
        a.run.expect("clap requires --run"),
        a.annotations.expect("clap requires --annotations"),
        a.out.expect("clap requires --out"),
    );
    let search = SearchSettings {
        probe: a.probe,
        shortlist: a.shortlist,
        exact: 1,
    };
    crate::commands::cli::output::check(
        "--out",
        &out,
        &[("--annotations", &ann), ("--run", &run)],
        a.force,
    )?;
    if let Some(dir) = &a.bvh_out {
        crate::commands::cli::output::check_dir("--bvh-out", dir, &[], a.force)?;
    }
    let seqs = read_annotations(&ann)?;
    pairlift_core::knowledge::check_all_persons(&seqs)
        .with_context(|| ann.display().to_string())?;
    let frames: Vec<Query> =
        seqs.iter()
            .flat_map(|s| s.frames.iter().map(move |f| (s, f)))
            .map(|(s, f)| {
                let seen = f.seen_pair();
                let ic = Ic::from_raw_seen(&pixels_to_camera(&f.persons), &seen).with_context(|| {
                format!(
                    "{}: sequence {:?}, frame {}: the seen points coincide (nothing to match)",
                    ann.display(),
                    s.name,
                    f.frame
                )
            })?;
                Ok(Query {
                    sequence: s.name.as_str(),
                    frame: f.frame,
                    ic,
                    seen,
                })
            })
            .collect::<Result<_>>()?;
    if frames.is_empty() {
        bail!("{}: no annotated frames", ann.display());
    }
    // Every frame keeps room for --top explanations until all are written.
    crate::commands::cli::memory::check(
        &format!("--top {} over {} frames", a.top, frames.len()),
        (frames.len() * std::mem::size_of::<crate::explain::Explanation>()) as f64 * a.top as f64,
    )?;
    let (db, opened) = open(&run, a.views.spec()?)?;
    if let Opened::Built(s) = opened {
        eprintln!(
            "built {} ({} entries) in {s:.1} s",
            pairlift_io::index::index_path(&run).display(),
            db.index.len()
        );
    }
    let wanted = ExplainSettings {
        top: a.top,
        min_dc: a.distinct,
        search,
        refine: a.refine,
    };
    let t = std::time::Instant::now();
    let explained: Vec<_> = frames
        .par_iter()
        .map_init(ExplainScratch::default, |buf, q| {
            explain(&db.samples, &db.index, &q.ic, &q.seen, &wanted, buf)
        })
        .collect();
    let secs = t.elapsed().as_secs_f64();
    let mut pairs = Vec::new();
    let mut records = Vec::with_capacity(frames.len());
    for (q, ex) in frames.iter().zip(&explained) {
        let list: Vec<Value> = ex
            .iter()
            .map(|e| {
                pairs.push(e.pair);
                json!({"pair": pairs.len() - 1, "sample": e.sample, "psi": e.view.psi,
                       "phi": e.view.phi, "d_I": e.d_i})
            })
            .collect();
        let mut rec = json!({"sequence": q.sequence, "frame": q.frame, "explanations": list});
        if q.seen != ALL_SEEN {
            rec["hidden"] = json!(pairlift_core::interaction::hidden_joints(&q.seen));
        }
        records.push(rec);
    }
    let mut doc: Value = serde_json::from_str(&posepairs_json(&pairs))?;
    doc["lift"] = json!({"format": "pairlift.lift", "version": 1, "run": run,
        "views": db.index.parts().views, "top": a.top, "distinct_m": a.distinct,
        "search": search, "refine": a.refine, "frames": records});
    write_atomic(&out, doc.to_string().as_bytes())?;
    if let Some(dir) = &a.bvh_out {
        write_bvh(dir, &frames, &explained)?;
    }
    let d: Vec<f64> = explained
        .iter()
        .filter_map(|e| e.first().map(|x| x.d_i))
        .collect();
    let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
    eprintln!(
        "{}: {} frames, {} explanations, mean best d_I {mean:.4}, {:.2} ms a frame",
        out.display(),
        frames.len(),
        pairs.len(),
        1e3 * secs / frames.len() as f64
    );
    Ok(())
}

/// Each sequence's best explanations, frame by frame, as DIR/<sequence>.bvh.
fn write_bvh(
    dir: &Path,
    frames: &[Query],
    explained: &[Vec<crate::explain::Explanation>],
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut k = 0;
    while k < frames.len() {
        let name = frames[k].sequence;
        let end = k + frames[k..]
            .iter()
            .take_while(|f| f.sequence == name)
            .count();
        let pairs: Vec<_> = explained[k..end]
            .iter()
            .filter_map(|e| e.first().map(|x| x.pair))
            .collect();
        if !pairs.is_empty() {
            let path = dir.join(format!("{}.bvh", file_name(name)));
            let text = pairs_bvh(&pairs, &BvhExport::default())
                .with_context(|| format!("{}: writing BVH", path.display()))?;
            write_atomic(&path, text.as_bytes())?;
        }
        k = end;
    }
    Ok(())
}
