//! `pairlift._native`: the Python package's binding of the pairlift library. Each verb runs the
//! library code the command line runs, so it checks and says exactly what `pairlift` says;
//! `pairlift/__init__.py` gives it keyword arguments, numpy arrays and docstrings.
//!
//! Arrays cross as little-endian bytes plus a shape (numpy wraps them without a copy): the
//! extension needs no numpy headers, so one abi3 wheel serves every CPython from 3.11.

use anyhow::Context;
use clap::{Args as ClapArgs, FromArgMatches};
use pairlift::commands::{convert, lift, sample as sample_cmd, score, seed};
use pairlift::run::{Outcome, run_job_with};
use pairlift_core::PosePair;
use pairlift_core::sampler::run::Progress;
use pairlift_core::skeleton::{NJ, NJ2};
use pairlift_io::run::RunMeta;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

pyo3::create_exception!(
    _native,
    PairliftError,
    PyException,
    "What pairlift refuses or cannot do, with the command line's own message."
);

/// The library's error as the command line prints it (after its `error: `).
fn err(e: anyhow::Error) -> PyErr {
    PairliftError::new_err(format!("{e:#}"))
}

/// Parses `argv` (the words after `pairlift COMMAND`) as that command's arguments, with the
/// command line's own checks and messages.
fn parse<A: ClapArgs + FromArgMatches>(command: &'static str, argv: &[String]) -> PyResult<A> {
    let cmd = A::augment_args(clap::Command::new(command).no_binary_name(true));
    let m = cmd.try_get_matches_from(argv).map_err(|e| {
        let text = e.render().to_string();
        // clap's own words, without its pointer to --help (Python users have help()).
        let text = text
            .split("\n\nFor more information")
            .next()
            .unwrap_or(&text);
        let text = text.trim().strip_prefix("error: ").unwrap_or(text.trim());
        PairliftError::new_err(format!("pairlift {command}: {text}"))
    })?;
    A::from_arg_matches(&m).map_err(|e| PairliftError::new_err(e.to_string()))
}

/// Little-endian f64 bytes from numpy as numbers (a trailing partial number is dropped).
fn f64s(bytes: &[u8]) -> Vec<f64> {
    bytes
        .chunks_exact(8)
        .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
        .collect()
}

/// f64s as little-endian bytes for numpy.
fn f64_bytes<'py>(py: Python<'py>, xs: impl Iterator<Item = f64>) -> Bound<'py, PyBytes> {
    let v: Vec<u8> = xs.flat_map(f64::to_le_bytes).collect();
    PyBytes::new(py, &v)
}

/// The pose-pairs' joints, [N, 34, 3] f64 little-endian.
fn pairs_bytes<'py>(py: Python<'py>, pairs: &[PosePair]) -> Bound<'py, PyBytes> {
    f64_bytes(
        py,
        pairs
            .iter()
            .flat_map(|p| p.to_rows())
            .flat_map(|r| r.into_iter()),
    )
}

/// The pairlift version of this extension.
#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

/// Reads a pairlift.annotations2d file: for each sequence its name, frame numbers, points
/// ([F, 2, 17, 2] f64 pixels, NaN where hidden) and seen flags ([F, 2, 17] u8).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn read_annotations<'py>(
    py: Python<'py>,
    path: PathBuf,
) -> PyResult<Vec<(String, Vec<i64>, Bound<'py, PyBytes>, Bound<'py, PyBytes>)>> {
    let seqs = py
        .detach(|| pairlift_io::json::read_annotations(&path))
        .map_err(|e| err(e.into()))?;
    Ok(seqs
        .iter()
        .map(|s| {
            let frames = s.frames.iter().map(|f| f.frame).collect();
            let points = f64_bytes(
                py,
                s.frames.iter().flat_map(|f| {
                    (0..2).flat_map(move |p| {
                        (0..NJ).flat_map(move |j| {
                            let q = f.persons[p][j];
                            let seen = f.seen[p][j];
                            [q.x, q.y].map(|c| if seen { c } else { f64::NAN })
                        })
                    })
                }),
            );
            let seen: Vec<u8> = s
                .frames
                .iter()
                .flat_map(|f| f.seen.iter().flatten().map(|&b| b as u8))
                .collect();
            (s.name.clone(), frames, points, PyBytes::new(py, &seen))
        })
        .collect())
}

/// Reads pose-pairs (pairlift.posepairs3d JSON, .npy, .npz): [N, 34, 3] f64 bytes, metres.
#[pyfunction]
fn read_pairs<'py>(py: Python<'py>, path: PathBuf) -> PyResult<(Bound<'py, PyBytes>, usize)> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let pairs = py
        .detach(|| match ext.as_str() {
            "npy" => pairlift_io::npy::read_pairs_npy(&path),
            "npz" => pairlift_io::npy::read_pairs_npz(&path),
            _ => pairlift_io::json::read_posepairs(&path),
        })
        .map_err(|e| err(e.into()))?;
    Ok((pairs_bytes(py, &pairs), pairs.len()))
}

/// The pose-pairs of a BVH pair of takes (person A's file, person B's), read as `pairlift
/// sample --bvh` reads them (`mapping` as its `--mapping`; default: by the files' joint names):
/// [N, 34, 3] f64 bytes, metres.
#[pyfunction]
#[pyo3(signature = (a, b, mapping=None))]
fn read_bvh_pairs<'py>(
    py: Python<'py>,
    a: PathBuf,
    b: PathBuf,
    mapping: Option<&str>,
) -> PyResult<(Bound<'py, PyBytes>, usize)> {
    let m = mapping
        .map(pairlift::commands::cli::mapping::parse)
        .transpose()
        .map_err(|e| PairliftError::new_err(format!("mapping: {e}")))?;
    let pairs = py
        .detach(|| sample_cmd::bvh_seed_pairs(&a, &b, m.as_ref()))
        .map_err(err)?;
    Ok((pairs_bytes(py, &pairs), pairs.len()))
}

/// Pose-pairs from [N, 34, 3] f64 little-endian bytes; refuses what is not finite.
fn pairs_of(data: &[u8]) -> anyhow::Result<Vec<PosePair>> {
    let row = NJ2 * 3 * 8;
    if data.is_empty() || !data.len().is_multiple_of(row) {
        anyhow::bail!(
            "pose-pairs must be an array of shape [N, 34, 3] with N >= 1 ({} bytes given)",
            data.len()
        );
    }
    data.chunks_exact(row)
        .enumerate()
        .map(|(k, c)| {
            let rows: [[f64; 3]; NJ2] = std::array::from_fn(|j| {
                std::array::from_fn(|d| {
                    let o = 8 * (3 * j + d);
                    f64::from_le_bytes(c[o..o + 8].try_into().expect("8 bytes"))
                })
            });
            if let Some(j) = rows.iter().position(|r| r.iter().any(|x| !x.is_finite())) {
                anyhow::bail!("pair #{k}, joint {j}: a coordinate that is not a finite number");
            }
            Ok(PosePair::from_rows(&rows))
        })
        .collect()
}

/// Writes pose-pairs ([N, 34, 3] f64 little-endian bytes, metres) as pairlift.posepairs3d,
/// whole or not at all.
#[pyfunction]
fn write_pairs(py: Python<'_>, path: PathBuf, data: Vec<u8>) -> PyResult<()> {
    py.detach(|| -> anyhow::Result<()> {
        let pairs = pairs_of(&data)?;
        pairlift_io::json::write_atomic(
            &path,
            pairlift_io::json::posepairs_json(&pairs).as_bytes(),
        )?;
        Ok(())
    })
    .map_err(err)
}

/// Runs `pairlift COMMAND ARGV...` for the commands that write files or print JSON: `convert`,
/// `lift`, `seed` (returns its report), `score` (returns its lines and what to warn of).
#[pyfunction]
fn command(py: Python<'_>, name: &str, argv: Vec<String>) -> PyResult<Option<String>> {
    match name {
        "convert" => {
            let a: convert::Args = parse("convert", &argv)?;
            py.detach(|| convert::run(a)).map_err(err)?;
            Ok(None)
        }
        "lift" => {
            let a: lift::Args = parse("lift", &argv)?;
            py.detach(|| lift::run(a)).map_err(err)?;
            Ok(None)
        }
        "seed" => {
            let a: seed::Args = parse("seed", &argv)?;
            let r = py.detach(|| seed::lift_to_file(&a)).map_err(err)?;
            Ok(Some(r.to_string()))
        }
        "score" => {
            let a: score::Args = parse("score", &argv)?;
            let (lines, zero) = py.detach(|| score::score(&a)).map_err(err)?;
            Ok(Some(
                serde_json::json!({"lines": lines, "zero": zero}).to_string(),
            ))
        }
        other => Err(PairliftError::new_err(format!(
            "no command {other:?} here (convert, lift, seed, score; sample has its own call)"
        ))),
    }
}

/// What a sampling thread tells the Python thread that waits for it.
enum Event {
    Progress(Progress),
    Done(anyhow::Result<Outcome>),
}

/// How often the waiting thread looks at Python's signals (Ctrl-C) between progress reports.
const SIGNAL_POLL: Duration = Duration::from_millis(100);

/// Runs `work` on a thread of its own with `threads` rayon threads (all cores if `None`),
/// while this (Python's) thread, the GIL released, reports progress to `progress` and checks
/// Python's signals: Ctrl-C (or an exception raised by `progress`) stops the run after its
/// block, leaves its folder consistent, and is raised here. The library installs no handler.
fn drive(
    py: Python<'_>,
    threads: Option<usize>,
    progress: Option<Py<PyAny>>,
    work: impl FnOnce(&AtomicBool, &mut dyn FnMut(&Progress)) -> anyhow::Result<Outcome> + Send,
) -> PyResult<Outcome> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        builder = builder.num_threads(t);
    }
    let pool = builder.build().context("setting up threads").map_err(err)?;
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<Event>();
    let mut raised: Option<PyErr> = None;
    let (stop, raised_at, progress) = (&stop, &mut raised, &progress);
    let result = py.detach(move || {
        let raised = raised_at;
        std::thread::scope(|s| {
            let tx_done = tx.clone();
            s.spawn(move || {
                let r = pool.install(|| {
                    work(stop, &mut |p: &Progress| {
                        let _ = tx.send(Event::Progress(p.clone()));
                    })
                });
                let _ = tx_done.send(Event::Done(r));
            });
            loop {
                match rx.recv_timeout(SIGNAL_POLL) {
                    Ok(Event::Done(r)) => return r,
                    Ok(Event::Progress(p)) => {
                        if let Some(cb) = progress {
                            Python::attach(|py| {
                                let d = PyDict::new(py);
                                let call = d
                                    .set_item("steps", p.steps)
                                    .and_then(|_| d.set_item("total", p.total))
                                    .and_then(|_| d.set_item("accepted", p.accepted))
                                    .and_then(|_| cb.call1(py, (d,)));
                                if let Err(e) = call
                                    && raised.is_none()
                                {
                                    *raised = Some(e);
                                    stop.store(true, Ordering::SeqCst);
                                }
                            });
                        }
                    }
                    Err(mpsc::RecvTimeoutError::Timeout) => {}
                    Err(mpsc::RecvTimeoutError::Disconnected) => {
                        return Err(anyhow::anyhow!(
                            "the sampling thread ended without a result"
                        ));
                    }
                }
                Python::attach(|py| {
                    if let Err(e) = py.check_signals()
                        && raised.is_none()
                    {
                        *raised = Some(e);
                        stop.store(true, Ordering::SeqCst);
                    }
                });
            }
        })
    });
    let outcome = result.map_err(err)?;
    if let Some(e) = raised {
        return Err(e);
    }
    Ok(outcome)
}

/// An outcome as JSON for Python.
fn outcome_json(o: &Outcome) -> String {
    serde_json::json!({
        "dir": o.dir, "warnings": o.warnings, "steps": o.steps, "accepted": o.accepted,
        "samples": o.samples, "elapsed_s": o.elapsed_s, "complete": o.complete,
    })
    .to_string()
}

/// The message of a run stopped early (Ctrl-C): where it is and how to continue it.
fn interrupted(dir: &Path) -> PyErr {
    PyKeyboardInterrupt::new_err(format!(
        "interrupted: {} is consistent; continue it with pairlift.sample(resume={:?}) or \
         `pairlift sample --resume {}`",
        dir.display(),
        dir.display().to_string(),
        dir.display()
    ))
}

/// `pairlift sample ARGV...`: a new run or a resumed one, the GIL released while it samples,
/// `progress(dict)` called after each block; Ctrl-C stops it after its block (KeyboardInterrupt,
/// the folder consistent and resumable). Returns the outcome as JSON.
#[pyfunction]
#[pyo3(signature = (argv, progress=None, seed_source=None))]
fn sample(
    py: Python<'_>,
    argv: Vec<String>,
    progress: Option<Py<PyAny>>,
    seed_source: Option<&str>,
) -> PyResult<String> {
    let a: sample_cmd::Args = parse("sample", &argv)?;
    let job = job_with_source(py, &a, seed_source)?;
    let dir = job.dir.clone();
    let zarr = sample_cmd::wants_zarr(&a);
    let outcome = drive(py, sample_cmd::threads(&a), progress, move |stop, p| {
        run_job_with(job, stop, p)
    });
    // Interrupted by a signal or by the callback: the folder is consistent; say how to go on.
    let o = match outcome {
        Ok(o) => o,
        Err(e) if e.is_instance_of::<PyKeyboardInterrupt>(py) => return Err(interrupted(&dir)),
        Err(e) => return Err(e),
    };
    if zarr {
        py.detach(|| sample_cmd::export_zarr(&o)).map_err(err)?;
    }
    if !o.complete {
        return Err(interrupted(&dir));
    }
    Ok(outcome_json(&o))
}

/// The job of `pairlift sample` for `a`; a new run's run.json names its seeds' source as
/// `seed_source` (JSON) where given: seeds handed over as an array come through a temporary
/// file whose name would mean nothing later.
fn job_with_source(
    py: Python<'_>,
    a: &sample_cmd::Args,
    seed_source: Option<&str>,
) -> PyResult<pairlift::run::Job> {
    let mut job = py.detach(|| sample_cmd::job_of(a)).map_err(err)?;
    if let Some(src) = seed_source
        && matches!(job.start, pairlift::run::Start::New)
    {
        job.meta.inputs.seed_source = serde_json::from_str(src)
            .context("seed_source is not JSON")
            .map_err(err)?;
    }
    Ok(job)
}

/// For a run spread over workers: the checks and the run.json draft of `pairlift sample
/// ARGV...` (a new run only), as JSON, without starting it.
#[pyfunction]
#[pyo3(signature = (argv, seed_source=None))]
fn plan(py: Python<'_>, argv: Vec<String>, seed_source: Option<&str>) -> PyResult<String> {
    let a: sample_cmd::Args = parse("sample", &argv)?;
    let job = job_with_source(py, &a, seed_source)?;
    if !matches!(job.start, pairlift::run::Start::New) {
        return Err(PairliftError::new_err(
            "a run spread over workers starts anew; resume it by running the same call again \
             (finished shards are kept, unfinished ones continue from their checkpoints)",
        ));
    }
    serde_json::to_string(&job.meta)
        .context("the run's draft")
        .map_err(err)
}

/// Runs (or continues, from its checkpoint) the shard of chains `start..end` of the run `meta`
/// (plan's JSON) into `dir`, on the annotation file's contents where given. Returns the outcome
/// as JSON; Ctrl-C stops it after its block as in `sample`.
#[pyfunction]
#[pyo3(signature = (meta, start, end, dir, annotations=None, threads=Some(1), progress=None))]
#[allow(clippy::too_many_arguments)]
fn run_shard(
    py: Python<'_>,
    meta: &str,
    start: usize,
    end: usize,
    dir: PathBuf,
    annotations: Option<Vec<u8>>,
    threads: Option<usize>,
    progress: Option<Py<PyAny>>,
) -> PyResult<String> {
    let whole: RunMeta = serde_json::from_str(meta)
        .context("the run's draft (from pairlift._native.plan)")
        .map_err(err)?;
    let m = pairlift::shard::shard_meta(&whole, start..end).map_err(err)?;
    let seqs = match annotations {
        Some(bytes) => {
            let path = m.inputs.annotations.clone();
            let seqs = py
                .detach(|| -> anyhow::Result<_> {
                    let text = String::from_utf8(bytes)
                        .with_context(|| format!("{}: not UTF-8 text", path.display()))?;
                    Ok(pairlift_io::json::parse_annotations(&text, &path)?)
                })
                .map_err(err)?;
            Some(seqs)
        }
        None => None,
    };
    let d = dir.clone();
    let o = drive(py, threads, progress, move |stop, p| {
        pairlift::shard::run_shard(m, &d, seqs, stop, p)
    })
    .map_err(|e| {
        if e.is_instance_of::<PyKeyboardInterrupt>(py) {
            interrupted(&dir)
        } else {
            e
        }
    })?;
    Ok(outcome_json(&o))
}

/// Merges complete shards into the run folder `out`, bit-identical to one `pairlift sample`
/// (timings and the command line apart). Returns the outcome as JSON.
#[pyfunction]
#[pyo3(signature = (shards, out, command, elapsed_s=None))]
fn merge(
    py: Python<'_>,
    shards: Vec<PathBuf>,
    out: PathBuf,
    command: Vec<String>,
    elapsed_s: Option<f64>,
) -> PyResult<String> {
    let o = py
        .detach(|| pairlift::shard::merge(&shards, &out, command, elapsed_s))
        .map_err(err)?;
    Ok(outcome_json(&o))
}

/// Writes the built-in demo's 2D annotations (the demo couple's routine in 10 clips of 30
/// frames, from random views with a detector's noise, drawn from `seed`) to `path`; returns the
/// demo seed pose-pair's [34, 3] f64 bytes (the couple at t = 1 s), the seed `pairlift demo`
/// samples from.
#[pyfunction]
fn demo_data<'py>(py: Python<'py>, path: PathBuf, seed: u64) -> PyResult<Bound<'py, PyBytes>> {
    py.detach(|| {
        let clips = pairlift::demo_annotations(seed);
        pairlift_io::json::write_atomic(
            &path,
            pairlift_io::json::annotations_json(&clips).as_bytes(),
        )
    })
    .map_err(|e| err(e.into()))?;
    Ok(pairs_bytes(py, &[pairlift_core::demo::seed()]))
}

/// Writes 2D annotations given as arrays to `path` (pairlift.annotations2d, whole or not at
/// all), with the reader's checks: for each clip its name, frame numbers, points ([F, 2, 17, 2]
/// f64 pixels, x right, y down) and seen flags ([F, 2, 17] u8; a point not seen is not read, a
/// seen one must be finite). Errors name the clip, frame, person and joint.
#[pyfunction]
#[allow(clippy::type_complexity)]
fn write_annotations(
    py: Python<'_>,
    path: PathBuf,
    clips: Vec<(String, Vec<i64>, Vec<u8>, Vec<u8>)>,
) -> PyResult<()> {
    py.detach(|| -> anyhow::Result<()> {
        let mut seqs = Vec::with_capacity(clips.len());
        for (name, frames, points, seen) in clips {
            let f = frames.len();
            anyhow::ensure!(
                points.len() == f * 2 * NJ * 2 * 8 && seen.len() == f * 2 * NJ,
                "clip {name:?}: {f} frames, but points or seen flags of another size"
            );
            let pts = f64s(&points);
            let mut out = Vec::with_capacity(f);
            for (k, &frame) in frames.iter().enumerate() {
                let mut fr =
                    pairlift_core::knowledge::Frame::new(frame, [[Default::default(); NJ]; 2]);
                for p in 0..2 {
                    for j in 0..NJ {
                        let at = ((k * 2 + p) * NJ + j) * 2;
                        let is_seen = seen[(k * 2 + p) * NJ + j] != 0;
                        fr.seen[p][j] = is_seen;
                        if is_seen {
                            let (x, y) = (pts[at], pts[at + 1]);
                            anyhow::ensure!(
                                x.is_finite() && y.is_finite(),
                                "clip {name:?}, frame {frame}, person {}, joint {}: the point \
                                 ({x}, {y}) is not finite (give NaN only where a joint is hidden, \
                                 or seen=False)",
                                ["A", "B"][p],
                                pairlift_core::skeleton::NAMES[j]
                            );
                            fr.persons[p][j] = glam::DVec2::new(x, y);
                        }
                    }
                }
                out.push(fr);
            }
            seqs.push(pairlift_core::knowledge::Sequence { name, frames: out });
        }
        pairlift_core::knowledge::check_all_persons(&seqs)?;
        pairlift_core::knowledge::KnowledgeBase::new(&seqs)?;
        pairlift_io::json::write_atomic(
            &path,
            pairlift_io::json::annotations_json(&seqs).as_bytes(),
        )?;
        Ok(())
    })
    .map_err(err)
}

/// COCO-17 keypoints ([N, 2, 17, 3] f64: x, y, confidence, pixels) mapped to pairlift's 17
/// joints as `pairlift convert` maps them: points [N, 2, 17, 2] f64 bytes (NaN where hidden) and
/// seen flags [N, 2, 17] u8. A keypoint below `min_confidence` (or of confidence 0) is not
/// usable; a torso keypoint that is not usable is an error naming the frame and person.
#[pyfunction]
fn coco_to_joints<'py>(
    py: Python<'py>,
    keypoints: Vec<u8>,
    min_confidence: f64,
) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyBytes>)> {
    let kp = f64s(&keypoints);
    let per = 17 * 3;
    if !kp.len().is_multiple_of(2 * per) {
        return Err(PairliftError::new_err(format!(
            "COCO keypoints must have shape [N, 2, 17, 3], got {} numbers",
            kp.len()
        )));
    }
    let (mut pts, mut seen) = (Vec::new(), Vec::new());
    for (k, person) in kp.chunks_exact(per).enumerate() {
        let arr: [[f64; 3]; 17] =
            std::array::from_fn(|i| [person[3 * i], person[3 * i + 1], person[3 * i + 2]]);
        let (p, s) = pairlift_io::keypoints::to_h36m(
            &arr,
            pairlift_io::keypoints::Layout::Coco,
            min_confidence,
            k % 2,
        )
        .map_err(|r| {
            PairliftError::new_err(format!(
                "frame {}, person {}: {r}",
                k / 2,
                ["A", "B"][k % 2]
            ))
        })?;
        for j in 0..NJ {
            pts.extend([p[j].x, p[j].y].map(|c| if s[j] { c } else { f64::NAN }));
            seen.push(s[j] as u8);
        }
    }
    Ok((f64_bytes(py, pts.into_iter()), PyBytes::new(py, &seen)))
}

/// One option: its flag without `--`, help, default, whether it takes a value.
type OptionInfo = (String, String, Option<String>, bool);

/// Each option of a command as the command line has it: (flag without `--`, help text, default
/// or `None`, whether it takes a value). What Python checks keywords against and documents.
#[pyfunction]
fn options(name: &str) -> PyResult<Vec<OptionInfo>> {
    let cmd = match name {
        "sample" => sample_cmd::Args::augment_args(clap::Command::new("sample")),
        "lift" => lift::Args::augment_args(clap::Command::new("lift")),
        "convert" => convert::Args::augment_args(clap::Command::new("convert")),
        "score" => score::Args::augment_args(clap::Command::new("score")),
        "seed" => seed::Args::augment_args(clap::Command::new("seed")),
        other => {
            return Err(PairliftError::new_err(format!(
                "no command {other:?} here (sample, lift, convert, score, seed)"
            )));
        }
    };
    Ok(cmd
        .get_arguments()
        .filter_map(|a| {
            let long = a.get_long()?.to_string();
            let help = a.get_help().map(|h| h.to_string()).unwrap_or_default();
            let default = a
                .get_default_values()
                .first()
                .map(|v| v.to_string_lossy().into_owned());
            let takes = a.get_action().takes_values();
            Some((long, help, default, takes))
        })
        .collect())
}

/// Writes RUN/run.zarr, the run's committed samples as a Zarr store for ArviZ (what `pairlift
/// sample --zarr` writes at the end of a session; built beside it and renamed into place).
#[pyfunction]
fn write_run_zarr(py: Python<'_>, dir: PathBuf) -> PyResult<String> {
    py.detach(|| -> anyhow::Result<String> {
        let dest = dir.join(pairlift::arviz::RUN_ZARR);
        Ok(pairlift::arviz::write_store(&dir, &dest)?.to_string())
    })
    .map_err(err)
}

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PairliftError", m.py().get_type::<PairliftError>())?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_function(wrap_pyfunction!(read_annotations, m)?)?;
    m.add_function(wrap_pyfunction!(read_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(read_bvh_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(write_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(command, m)?)?;
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    m.add_function(wrap_pyfunction!(plan, m)?)?;
    m.add_function(wrap_pyfunction!(run_shard, m)?)?;
    m.add_function(wrap_pyfunction!(merge, m)?)?;
    m.add_function(wrap_pyfunction!(demo_data, m)?)?;
    m.add_function(wrap_pyfunction!(write_run_zarr, m)?)?;
    m.add_function(wrap_pyfunction!(write_annotations, m)?)?;
    m.add_function(wrap_pyfunction!(coco_to_joints, m)?)?;
    m.add_function(wrap_pyfunction!(options, m)?)?;
    Ok(())
}
