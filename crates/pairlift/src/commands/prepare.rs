//! `pairlift prepare salsa`: the salsa experiment's data (paper sec. 6, SPEC 9).

use crate::reference::{ClipSettings, close, salsa_clips};
use anyhow::{Context, Result, bail};
use pairlift_core::skeleton::PosePair;
use pairlift_io::json::{annotations_json, posepairs_json, write_atomic};
use pairlift_io::salsa::{TAKES, Take, load_takes};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Build the salsa experiment's data: ground truth and a 2D "video" knowledge base.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift prepare salsa --data ../shared/data/cmu-salsa --out salsa
  # held out: knowledge base from takes 01-07, ground truth from 09-15
  pairlift prepare salsa --data ../shared/data/cmu-salsa --out salsa-held-out \\
      --kb-takes 01,02,03,04,05,06,07 --gt-takes 09,10,11,12,13,14,15

Writes ground_truth.json (pairlift.posepairs3d), annotations.json (pairlift.annotations2d),
views.json (each clip's take, mocap frames and true view of every frame), oracle.json
(pairlift.posepairs3d: the mocap pose-pair behind every annotation, in the annotations' order;
the oracle set O of the gap closed, SPEC 8, for evaluation only: never give it to the sampler)
and prepare.json.

Views: each clip has one camera, fixed in the world, set in its first frame's local frame
(SPEC 3-4) by psi uniform in [-pi, pi) and phi = pi/2 - U(0, 0.35) rad: all round the pair, at
about eye height, looking level to 20 degrees down. Orthographic, 400 pixels a metre, the first
frame's pelvis midpoint at the centre of a 1920 x 1080 image. views.json keeps the camera view
and each frame's true view in that frame's own local frame (the pair turns, the camera does not).")]
pub struct Args {
    /// What to prepare (only `salsa`).
    pub(crate) what: String,
    /// The cmu-salsa folder.
    #[arg(long)]
    pub(crate) data: PathBuf,
    /// Output folder (created).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Ground-truth pose-pairs, uniformly subsampled.
    #[arg(long, default_value_t = 6000, value_parser = crate::commands::cli::args::count::<usize>)]
    pub(crate) gt: usize,
    /// Knowledge-base clips.
    #[arg(long, default_value_t = 300, value_parser = crate::commands::cli::args::count::<usize>)]
    pub(crate) clips: usize,
    /// Frames a clip.
    #[arg(long, default_value_t = 20, value_parser = crate::commands::cli::args::count::<usize>)]
    pub(crate) clip_len: usize,
    /// Mocap frames between video frames (120 fps / 4 = 30 fps).
    #[arg(long, default_value_t = 4, value_parser = crate::commands::cli::args::count::<usize>)]
    pub(crate) stride: usize,
    /// Close interaction: pelvises closer than this, metres.
    #[arg(long, default_value_t = 1.0, value_parser = crate::commands::cli::args::positive)]
    pub(crate) max_pelvis: f64,
    /// Takes for the knowledge base (comma-separated; default all).
    #[arg(long, value_delimiter = ',')]
    pub(crate) kb_takes: Vec<String>,
    /// Takes for the ground truth (comma-separated; default all).
    #[arg(long, value_delimiter = ',')]
    pub(crate) gt_takes: Vec<String>,
    /// Random seed for clip starts and views.
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
    /// Replace the files of an earlier `prepare` in --out.
    #[arg(long)]
    pub(crate) force: bool,
}

/// The files `prepare salsa` writes into --out.
const OUTPUTS: [&str; 5] = [
    "ground_truth.json",
    "annotations.json",
    "oracle.json",
    "views.json",
    "prepare.json",
];

/// Bytes an annotated frame of the knowledge base takes while it is made (its 2D points,
/// its view record, its oracle pair and their JSON text), measured as the slope of the peak
/// resident memory of `prepare salsa --clips 300` and `--clips 3000` (13.7 kB a frame at
/// --clip-len 20), rounded up; the takes themselves take about 0.1 GB.
const FRAME_BYTES: f64 = 15_000.0;
const TAKES_BYTES: f64 = 0.2e9;

fn takes_or_all(t: &[String]) -> Result<Vec<String>> {
    if t.is_empty() {
        return Ok(TAKES.iter().map(|s| s.to_string()).collect());
    }
    for x in t {
        if !TAKES.contains(&x.as_str()) {
            bail!(
                "take {x:?} is not in the salsa data; takes are {}",
                TAKES.join(",")
            );
        }
    }
    Ok(t.to_vec())
}

pub fn run(a: Args) -> Result<()> {
    if a.what != "salsa" {
        bail!(
            "unknown data set {:?}: `pairlift prepare salsa` is the one there is",
            a.what
        );
    }
    if !a.data.join("60").is_dir() || !a.data.join("61").is_dir() {
        bail!(
            "{}: not a cmu-salsa folder (it needs 60/ and 61/ with the BVH takes)",
            a.data.display()
        );
    }
    crate::commands::cli::output::check_dir("--out", &a.out, &OUTPUTS, a.force)?;
    crate::commands::cli::memory::check(
        &format!("--clips {} x --clip-len {}", a.clips, a.clip_len),
        TAKES_BYTES + a.clips as f64 * a.clip_len as f64 * FRAME_BYTES,
    )?;
    let kb_takes = takes_or_all(&a.kb_takes)?;
    let gt_takes = takes_or_all(&a.gt_takes)?;
    let mut all: Vec<String> = kb_takes.iter().chain(&gt_takes).cloned().collect();
    all.sort();
    all.dedup();
    let takes = load_takes(&a.data, &all)?;
    let take = |n: &str| takes.iter().find(|t| t.name == n).expect("loaded");

    // Ground truth: close frames of the ground-truth takes, evenly subsampled.
    let eligible: Vec<&PosePair> = gt_takes
        .iter()
        .flat_map(|t| take(t).pairs.iter())
        .filter(|p| close(p, a.max_pelvis))
        .collect();
    if eligible.is_empty() {
        bail!(
            "no frame of takes {} has the pelvises closer than --max-pelvis {} m; the dancers' \
             pelvises are about 0.3 to 1 m apart: ask for a larger --max-pelvis (default 1)",
            gt_takes.join(","),
            a.max_pelvis
        );
    }
    if eligible.len() < a.gt {
        bail!(
            "only {} close frames (pelvises closer than --max-pelvis {} m) in takes {}; ask for \
             fewer with --gt, or a larger --max-pelvis",
            eligible.len(),
            a.max_pelvis,
            gt_takes.join(",")
        );
    }
    let gt: Vec<PosePair> = (0..a.gt)
        .map(|i| *eligible[i * eligible.len() / a.gt])
        .collect();

    // Knowledge base: clips whose every frame is close, each under one world-fixed random camera.
    let settings = ClipSettings {
        clips: a.clips,
        clip_len: a.clip_len,
        stride: a.stride,
        max_pelvis: a.max_pelvis,
        seed: a.seed,
    };
    let (seqs, views, n_starts) = salsa_clips(&takes, &kb_takes, &settings)?;
    let oracle = oracle_pairs(&takes, &views)?;

    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    write_atomic(
        &a.out.join("ground_truth.json"),
        posepairs_json(&gt).as_bytes(),
    )?;
    write_atomic(
        &a.out.join("annotations.json"),
        annotations_json(&seqs).as_bytes(),
    )?;
    write_atomic(
        &a.out.join("oracle.json"),
        posepairs_json(&oracle).as_bytes(),
    )?;
    let views = json!({"format": "pairlift.salsa-views", "version": 1, "clips": views});
    write_atomic(&a.out.join("views.json"), views.to_string().as_bytes())?;
    let manifest = json!({
        "pairlift": env!("CARGO_PKG_VERSION"), "data": a.data, "gt": a.gt, "clips": a.clips,
        "clip_len": a.clip_len, "stride": a.stride, "max_pelvis": a.max_pelvis, "seed": a.seed,
        "kb_takes": kb_takes, "gt_takes": gt_takes, "close_frames": eligible.len(),
        "clip_starts": n_starts, "oracle_pairs": oracle.len(),
        "view_distribution": "psi uniform in [-pi, pi), phi = pi/2 - U(0, 0.35) (pairlift_core::synth::realistic_view)",
    });
    write_atomic(
        &a.out.join("prepare.json"),
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    eprintln!(
        "wrote {}: {} ground-truth pairs (of {} close frames), {} clips x {} frames = {} annotations",
        a.out.display(),
        gt.len(),
        eligible.len(),
        seqs.len(),
        a.clip_len,
        seqs.len() * a.clip_len
    );
    Ok(())
}

/// The oracle set: the mocap pose-pair behind every annotation, clip after clip, from each
/// clip's record in views.json (its take, first mocap frame, stride, and one view a frame).
fn oracle_pairs(takes: &[Take], clips: &[Value]) -> Result<Vec<PosePair>> {
    let mut out = Vec::new();
    for (c, clip) in clips.iter().enumerate() {
        let take = clip["take"].as_str();
        let first = clip["first_mocap_frame"].as_u64();
        let stride = clip["stride"].as_u64();
        let frames = clip["views"].as_array().map(Vec::len);
        let (Some(take), Some(first), Some(stride), Some(frames)) = (take, first, stride, frames)
        else {
            bail!(
                "views.json: clip #{c} lacks take, first_mocap_frame, stride or views; prepare the data again"
            );
        };
        let pairs = &takes
            .iter()
            .find(|t| t.name == take)
            .with_context(|| format!("views.json: clip #{c} is from take {take}, not loaded"))?
            .pairs;
        for k in 0..frames {
            let f = first as usize + k * stride as usize;
            out.push(*pairs.get(f).with_context(|| {
                format!(
                    "views.json: clip #{c} needs frame {f} of take {take}, which has {}; prepare the data again",
                    pairs.len()
                )
            })?);
        }
    }
    Ok(out)
}

/// Writes `DIR/oracle.json` for a folder prepared before `prepare salsa` wrote it, from its
/// views.json and the takes in `data`; checks it has one pair an annotation (`annotations`).
pub(crate) fn backfill_oracle(data: &Path, dir: &Path, annotations: usize) -> Result<()> {
    let path = dir.join("views.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not JSON; prepare the data again", path.display()))?;
    let clips = v["clips"].as_array().with_context(|| {
        format!(
            "{}: no \"clips\" list; prepare the data again",
            path.display()
        )
    })?;
    let mut names: Vec<String> = clips
        .iter()
        .filter_map(|c| c["take"].as_str().map(str::to_string))
        .collect();
    names.sort();
    names.dedup();
    let takes = load_takes(data, &names)?;
    let oracle = oracle_pairs(&takes, clips).with_context(|| path.display().to_string())?;
    if oracle.len() != annotations {
        bail!(
            "{}: {} frames in its clips but {} annotations beside it; prepare the data again",
            path.display(),
            oracle.len(),
            annotations
        );
    }
    write_atomic(&dir.join("oracle.json"), posepairs_json(&oracle).as_bytes())?;
    Ok(())
}
