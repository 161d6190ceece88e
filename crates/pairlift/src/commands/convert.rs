//! `pairlift convert`: every format pairlift reads to every one it writes (docs/formats.md).

use anyhow::{Context, Result, bail};
use pairlift_core::knowledge::{KnowledgeBase, Sequence};
use pairlift_core::skeleton::{Person, PosePair};
use pairlift_io::asfamc;
use pairlift_io::bvh::write::{BvhExport, pairs_bvh, pairs_bvh_split};
use pairlift_io::bvh::{JointMapping, pair_takes};
use pairlift_io::json::{
    annotations_json, posepairs_json, read_annotations, read_posepairs, write_atomic,
};
use pairlift_io::keypoints::{Conversion, KeypointOptions, Layout, read_coco, read_openpose_dir};
use pairlift_io::npy;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Convert pose-pairs (3D) or 2D keypoints between formats.
///
/// Input formats come from the file extension (or --from): pose-pairs from .json
/// (pairlift.posepairs3d), .npy, .npz, .bvh, or .asf with its .amc; 2D keypoints from .json
/// (COCO, PoseTrack, pairlift.annotations2d) or an OpenPose folder. Outputs: .json, .npy, .npz
/// or .bvh for pose-pairs, .json (pairlift.annotations2d) for keypoints, .zarr (ArviZ) for a
/// run folder; written whole or not at all.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  # pose-pairs to Blender/MotionBuilder: one BVH with both characters, 30 fps, centimetres
  pairlift convert samples.json -o samples.bvh --fps 30
  # ... or one BVH a character
  pairlift convert samples.json -o lead.bvh -o follow.bvh
  # to numpy (float32 [N, 34, 3]; the .npz adds joint_names and parents)
  pairlift convert samples.json -o samples.npz
  # a run folder to a Zarr store for ArviZ / xarray (posterior, sample_stats)
  pairlift convert run1 -o run1.zarr
  # a salsa take (two BVH files, one a dancer) to pose-pairs
  pairlift convert 60_01_scaled.bvh 61_01_scaled.bvh --mapping salsa -o take01.json
  # CMU ASF/AMC (one person) paired with a BVH dancer
  pairlift convert 60.asf 60_01.amc 61_01_scaled.bvh --mapping salsa -o take01.npy
  # 2D keypoints to pairlift.annotations2d (frames left out are listed on stderr)
  pairlift convert person_keypoints_val2017.json -o annotations.json --min-confidence 0.5
  pairlift convert posetrack/val/012834_mpii_test.json -o ann.json --tracks 3,10 --report left_out.json
  pairlift convert openpose_json_folder/ -o annotations.json")]
pub struct Args {
    /// Input files (an OpenPose folder for --from openpose; .asf followed by its .amc).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output file; two .bvh outputs write one character each (A, then B).
    #[arg(short, long = "out", required = true)]
    out: Vec<PathBuf>,
    /// Input format, where the extension does not say it.
    #[arg(long, value_enum)]
    from: Option<InFormat>,
    /// Output format, where the extension does not say it.
    #[arg(long, value_enum)]
    to: Option<OutFormat>,
    /// BVH input joints: `pairlift` (the names this program writes), `salsa` (SPEC 9), or a
    /// mapping file (.toml or .json: scale, and the BVH joint(s) of each of the 17 joints).
    #[arg(long, default_value = "pairlift", value_parser = crate::commands::cli::mapping::parse)]
    mapping: crate::commands::cli::mapping::Mapping,
    /// ASF/AMC bones: a mapping file (bone ends, `root` for the root); default SPEC 9's CMU one.
    #[arg(long)]
    asf_mapping: Option<PathBuf>,
    /// Unit of pairlift BVH files, written and read: m, cm, mm or in.
    #[arg(long, default_value = "cm")]
    bvh_unit: String,
    /// Frames a second of a BVH output (default: the input BVH's, else 30).
    #[arg(long, value_parser = crate::commands::cli::args::fps)]
    fps: Option<f64>,
    /// Keypoints: least confidence (COCO visibility, detector score) of a usable keypoint.
    #[arg(long, default_value_t = 0.3, value_parser = crate::commands::cli::args::non_negative)]
    min_confidence: f64,
    /// Keypoints: the track ids of persons A and B (PoseTrack track_id, OpenPose person_id).
    #[arg(long, value_delimiter = ',', num_args = 1)]
    tracks: Vec<i64>,
    /// Keypoints: read the file as this layout instead of the one its keypoint names say.
    #[arg(long, value_enum)]
    layout: Option<LayoutArg>,
    /// Keypoints: write the frames left out, and why, to this JSON file.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    force: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
enum InFormat {
    /// pairlift.posepairs3d JSON.
    Posepairs,
    /// pairlift.annotations2d JSON.
    Annotations,
    /// NumPy .npy, float [N, 34, 3].
    Npy,
    /// NumPy .npz with a `pairs` member.
    Npz,
    /// BVH.
    Bvh,
    /// ASF, followed by its AMC.
    Asf,
    /// COCO keypoint JSON.
    Coco,
    /// PoseTrack JSON (COCO style with track ids).
    Posetrack,
    /// An OpenPose --write_json folder.
    Openpose,
    /// A `pairlift sample` run folder: its samples.npy.
    Run,
}

#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
enum OutFormat {
    /// pairlift JSON (posepairs3d or annotations2d).
    Json,
    /// NumPy .npy.
    Npy,
    /// NumPy .npz.
    Npz,
    /// BVH.
    Bvh,
    /// A Zarr store for ArviZ / xarray (from a run folder).
    Zarr,
}

#[derive(Clone, Copy, Debug, PartialEq, clap::ValueEnum)]
enum LayoutArg {
    /// COCO-17.
    Coco,
    /// PoseTrack (head_bottom, head_top).
    Posetrack,
}

/// What the inputs hold.
enum Data {
    Pairs {
        pairs: Vec<PosePair>,
        frame_time: Option<f64>,
    },
    Keypoints(Conversion),
    Annotations(Vec<Sequence>),
}

fn ext(p: &Path) -> String {
    p.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

/// The kind of a JSON input, from its top-level keys.
fn sniff_json(path: &Path) -> Result<InFormat> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let v: Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", path.display()))?;
    Ok(match v.get("format").and_then(Value::as_str) {
        Some("pairlift.posepairs3d") => InFormat::Posepairs,
        Some("pairlift.annotations2d") => InFormat::Annotations,
        _ if v.get("people").is_some() => bail!(
            "{}: an OpenPose file; convert its folder (one file a frame) instead",
            path.display()
        ),
        _ if v.get("annotations").is_some() => InFormat::Coco,
        _ => bail!(
            "{}: not a format pairlift knows (pairlift.posepairs3d, pairlift.annotations2d, \
             COCO or PoseTrack keypoints); say which with --from",
            path.display()
        ),
    })
}

/// What a folder given to `convert` is, by what it holds (docs/formats.md): a run folder
/// (run.json and samples.npy: its samples are read), an OpenPose folder (`*_keypoints.json`
/// files), or neither, refused.
fn folder_kind(p: &Path) -> Result<InFormat> {
    if crate::commands::cli::output::is_run_folder(p) {
        return Ok(InFormat::Run);
    }
    let entries = std::fs::read_dir(p).with_context(|| format!("cannot read {}", p.display()))?;
    let openpose = entries.filter_map(|e| e.ok()).any(|e| {
        e.file_name()
            .to_str()
            .is_some_and(|n| n.ends_with("_keypoints.json"))
    });
    if openpose {
        return Ok(InFormat::Openpose);
    }
    bail!(
        "{}: a folder that is neither a run folder (run.json and samples.npy) nor an OpenPose \
         folder (*_keypoints.json files); give a file, or say --from openpose",
        p.display()
    )
}

fn kind_of(p: &Path, from: Option<InFormat>) -> Result<InFormat> {
    if let Some(f) = from {
        return Ok(f);
    }
    if p.is_dir() {
        return folder_kind(p);
    }
    Ok(match ext(p).as_str() {
        "npy" => InFormat::Npy,
        "npz" => InFormat::Npz,
        "bvh" => InFormat::Bvh,
        "asf" => InFormat::Asf,
        "amc" => bail!(
            "{}: an .amc file (motion) comes after its .asf (skeleton): give `SKELETON.asf {}`",
            p.display(),
            p.display()
        ),
        "json" => sniff_json(p)?,
        e => bail!(
            "{}: cannot tell the format from the extension {e:?}; say it with --from",
            p.display()
        ),
    })
}

fn units_per_metre(unit: &str) -> Result<f64> {
    Ok(match unit {
        "m" => 1.0,
        "cm" => 100.0,
        "mm" => 1000.0,
        "in" => 1.0 / 0.0254,
        u => bail!("--bvh-unit {u:?}: one of m, cm, mm, in"),
    })
}

fn keypoint_options(a: &Args) -> Result<KeypointOptions> {
    let tracks = match a.tracks.as_slice() {
        [] => None,
        &[x, y] if x != y => Some([x, y]),
        t => bail!("--tracks takes two different ids A,B; found {t:?}"),
    };
    Ok(KeypointOptions {
        min_confidence: a.min_confidence,
        tracks,
        layout: a.layout.map(|l| match l {
            LayoutArg::Coco => Layout::Coco,
            LayoutArg::Posetrack => Layout::PoseTrack,
        }),
    })
}

fn load(a: &Args) -> Result<Data> {
    let mut persons: Vec<(String, Vec<Person>)> = Vec::new();
    let mut pairs: Option<(String, Vec<PosePair>)> = None;
    let mut frame_time = None;
    let mut keypoints: Option<Conversion> = None;
    let mut annotations: Option<Vec<Sequence>> = None;
    let mut it = a.inputs.iter().peekable();
    while let Some(p) = it.next() {
        let name = p.display().to_string();
        let kind = kind_of(p, a.from)?;
        let mut add_pairs = |v: Vec<PosePair>| {
            if pairs.replace((name.clone(), v)).is_some() {
                bail!("{name}: pose-pairs come from one file (or two one-person files)");
            }
            Ok(())
        };
        match kind {
            InFormat::Posepairs => add_pairs(read_posepairs(p)?)?,
            InFormat::Npy => add_pairs(npy::read_pairs_npy(p)?)?,
            InFormat::Run => {
                // Committed rows only: the run may be writing its next block after them.
                let mut v = npy::read_pairs_npy(&p.join("samples.npy"))?;
                v.truncate(pairlift_io::run::committed_rows(p)? as usize);
                add_pairs(v)?
            }
            InFormat::Npz => add_pairs(npy::read_pairs_npz(p)?)?,
            InFormat::Bvh => {
                let (ps, ft) = crate::commands::cli::mapping::bvh_persons(
                    p,
                    Some(&a.mapping),
                    units_per_metre(&a.bvh_unit)?,
                )?;
                frame_time.get_or_insert(ft);
                if let [pa, pb] = ps.as_slice() {
                    add_pairs(pair_takes(pa, pb)?)?;
                } else {
                    persons.extend(ps.into_iter().map(|q| (name.clone(), q)));
                }
            }
            InFormat::Asf => {
                let amc = it.next().filter(|q| ext(q) == "amc").with_context(|| {
                    format!("{name}: an .asf input must be followed by its .amc")
                })?;
                let m = a.asf_mapping.as_ref().map(JointMapping::read).transpose()?;
                persons.push((name.clone(), asfamc::load_persons(p, amc, m.as_ref())?));
            }
            InFormat::Coco | InFormat::Posetrack | InFormat::Openpose => {
                let mut opts = keypoint_options(a)?;
                if kind == InFormat::Posetrack && opts.layout.is_none() {
                    opts.layout = Some(Layout::PoseTrack);
                }
                let c = if kind == InFormat::Openpose {
                    read_openpose_dir(p, &opts)?
                } else {
                    read_coco(p, &opts)?
                };
                let all = keypoints.get_or_insert_with(Conversion::default);
                all.sequences.extend(c.sequences);
                all.left_out.extend(c.left_out);
                all.unlabelled += c.unlabelled;
            }
            InFormat::Annotations => annotations
                .get_or_insert_with(Vec::new)
                .extend(read_annotations(p)?),
        }
    }
    let three_d = pairs.is_some() || !persons.is_empty();
    if three_d && (keypoints.is_some() || annotations.is_some()) {
        bail!("the inputs mix 3D pose-pairs and 2D keypoints; convert them separately");
    }
    if let Some(mut c) = keypoints {
        if let Some(extra) = annotations {
            c.sequences.extend(extra);
        }
        return Ok(Data::Keypoints(c));
    }
    if let Some(s) = annotations {
        return Ok(Data::Annotations(s));
    }
    let pairs = match (pairs, persons.as_slice()) {
        (Some((_, p)), []) => p,
        (None, [(na, a), (nb, b)]) => pair_takes(a, b)
            .with_context(|| format!("pairing {na} (person A) with {nb} (person B)"))?,
        (None, [(n, _)]) => {
            bail!("{n} holds one person; a pose-pair needs a second input for person B")
        }
        _ => {
            bail!("give pose-pairs as one file, or two one-person files (person A, then person B)")
        }
    };
    Ok(Data::Pairs { pairs, frame_time })
}

fn out_kind(p: &Path, to: Option<OutFormat>) -> Result<OutFormat> {
    if let Some(t) = to {
        return Ok(t);
    }
    Ok(match ext(p).as_str() {
        "json" => OutFormat::Json,
        "npy" => OutFormat::Npy,
        "npz" => OutFormat::Npz,
        "bvh" => OutFormat::Bvh,
        "zarr" => OutFormat::Zarr,
        e => bail!(
            "{}: cannot tell the output format from the extension {e:?}; say it with --to",
            p.display()
        ),
    })
}

pub fn run(a: Args) -> Result<()> {
    let kind = out_kind(&a.out[0], a.to)?;
    if a.out.len() > 2 || (a.out.len() == 2 && kind != OutFormat::Bvh) {
        bail!("one output file, or two .bvh files (one character each)");
    }
    let inputs: Vec<(&str, &Path)> = a.inputs.iter().map(|p| ("input", p.as_path())).collect();
    if kind == OutFormat::Zarr {
        return zarr(&a, &inputs);
    }
    for o in a.out.iter().chain(&a.report) {
        crate::commands::cli::output::check("-o", o, &inputs, a.force)?;
    }
    if let [oa, ob] = a.out.as_slice()
        && oa == ob
    {
        bail!(
            "-o {}: given twice; the two characters need two files",
            oa.display()
        );
    }
    match load(&a)? {
        Data::Pairs { pairs, frame_time } => {
            if pairs.is_empty() {
                bail!(
                    "{}: no pose-pairs to convert (a run that has committed no samples yet?), so \
                     nothing was written",
                    a.inputs[0].display()
                );
            }
            crate::commands::cli::pair_check::check("the input pose-pairs", &pairs)?;
            let out = &a.out[0];
            match kind {
                OutFormat::Json => write_atomic(out, posepairs_json(&pairs).as_bytes())?,
                OutFormat::Npy => npy::write_pairs_npy(out, &pairs)?,
                OutFormat::Npz => npy::write_pairs_npz(out, &pairs)?,
                OutFormat::Zarr => bail!(
                    "{}: a Zarr store is written from a run folder only: convert RUN_DIR -o {}",
                    out.display(),
                    out.display()
                ),
                OutFormat::Bvh => {
                    let frame_time = match a.fps {
                        Some(f) => 1.0 / f,
                        None => frame_time.filter(|t| *t > 0.0).unwrap_or(1.0 / 30.0),
                    };
                    let opts = BvhExport {
                        frame_time,
                        units_per_metre: units_per_metre(&a.bvh_unit)?,
                    };
                    if let [oa, ob] = a.out.as_slice() {
                        let [ta, tb] = pairs_bvh_split(&pairs, &opts)?;
                        write_atomic(oa, ta.as_bytes())?;
                        write_atomic(ob, tb.as_bytes())?;
                    } else {
                        write_atomic(out, pairs_bvh(&pairs, &opts)?.as_bytes())?;
                    }
                }
            }
            let outs: Vec<String> = a.out.iter().map(|p| p.display().to_string()).collect();
            eprintln!("wrote {}: {} pose-pairs", outs.join(" and "), pairs.len());
        }
        Data::Keypoints(c) => {
            eprintln!("{}", c.report());
            if let Some(r) = &a.report {
                write_atomic(
                    r,
                    serde_json::to_string_pretty(&c.report_json())?.as_bytes(),
                )?;
            }
            write_sequences(&a, kind, &c.sequences)?;
        }
        Data::Annotations(s) => {
            KnowledgeBase::new(&s).context("the annotations cannot be used")?;
            write_sequences(&a, kind, &s)?;
        }
    }
    Ok(())
}

/// `convert RUN_DIR -o run.zarr`: the run's committed samples as a store ArviZ opens.
fn zarr(a: &Args, inputs: &[(&str, &Path)]) -> Result<()> {
    let ([run], [out]) = (a.inputs.as_slice(), a.out.as_slice()) else {
        bail!("a Zarr store is written from one run folder to one -o: convert RUN_DIR -o run.zarr");
    };
    if !matches!(kind_of(run, a.from)?, InFormat::Run) {
        bail!(
            "{}: a Zarr store (ArviZ) is written from a run folder (run.json and samples.npy), \
             the samples of `pairlift sample`; give its folder",
            run.display()
        );
    }
    if a.fps.is_some() {
        bail!("--fps sets a BVH file's frame time; a Zarr store has none, so it does nothing here");
    }
    let version = pairlift_io::run::run_format_version(&pairlift_io::run::read_run_json(run)?);
    if version > pairlift_io::run::RUN_FORMAT_VERSION {
        bail!(
            "{}: run format {version}, written by a later pairlift; this pairlift ({}) reads \
             formats up to {}: update pairlift to export it",
            run.join("run.json").display(),
            env!("CARGO_PKG_VERSION"),
            pairlift_io::run::RUN_FORMAT_VERSION
        );
    }
    crate::commands::cli::output::check_store("-o", out, inputs, a.force)?;
    let e = crate::arviz::write_store(run, out)?;
    eprintln!("{e}");
    Ok(())
}

fn write_sequences(a: &Args, kind: OutFormat, seqs: &[Sequence]) -> Result<()> {
    if kind != OutFormat::Json {
        bail!("2D keypoints are written as pairlift.annotations2d JSON (.json) only");
    }
    let n: usize = seqs.iter().map(|s| s.frames.len()).sum();
    if n == 0 {
        bail!("no frame could be kept, so nothing was written (the reasons are listed above)");
    }
    write_atomic(&a.out[0], annotations_json(seqs).as_bytes())?;
    eprintln!(
        "wrote {}: {n} frames in {} sequences (pairlift.annotations2d)",
        a.out[0].display(),
        seqs.len()
    );
    Ok(())
}
