//! Every row of the bad-input audit (../shared/audits/bad-input-not-clear.md) that is not about
//! the run folder under crashes: each bad input ends as a clear error (non-zero exit, the words
//! that say what is wrong, never a panic or Rust's `Some(..)`/`None`), quickly, and writes
//! nothing; docs/refusals.md lists them. The inputs are small hand-made files in a temp dir.
//! Linux: one case writes under /proc (read-only even for root), one through a symlink.
#![cfg(target_os = "linux")]

use pairlift_core::PosePair;
use pairlift_io::json::{annotations_json, posepairs_json};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-bad-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs pairlift in `dir`: (exit code, stdout, stderr).
fn pairlift(dir: &Path, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let (rc, out, err) = pairlift(dir, args);
    assert_eq!(rc, 0, "pairlift {args:?} failed:\n{out}\n{err}");
    out + &err
}

fn write(dir: &Path, name: &str, text: impl AsRef<[u8]>) {
    std::fs::write(dir.join(name), text).unwrap();
}

fn pairs_file(dir: &Path, name: &str, pairs: &[PosePair]) {
    write(dir, name, posepairs_json(pairs));
}

fn scaled(p: &PosePair, k: f64) -> PosePair {
    PosePair(p.0.map(|x| x * k))
}

/// The hand-made inputs: annotations, a seed, ground truth, a small run, and the bad files.
fn fixtures(d: &Path) {
    let seqs = pairlift::demo_annotations(1);
    write(d, "ann.json", annotations_json(&seqs));
    let couple = pairlift_core::demo::couple(4.0);
    pairs_file(d, "seed.json", &[couple]);
    pairs_file(d, "truth.json", &pairlift_core::demo::animation(1.0));
    let run = with(
        &SAMPLE,
        &[
            "--chains", "1", "--steps", "20", "--warmup", "0", "--views", "2",
        ],
    );
    ok(d, &swap(run, "o", "run"));
    // A run folder with no samples (as a run stopped before its first block).
    std::fs::create_dir_all(d.join("emptyrun")).unwrap();
    std::fs::copy(d.join("run/run.json"), d.join("emptyrun/run.json")).unwrap();
    pairlift_io::npy::write_pairs_npy(&d.join("emptyrun/samples.npy"), &[]).unwrap();
    let csv = std::fs::read_to_string(d.join("run/samples.csv")).unwrap();
    write(
        d,
        "emptyrun/samples.csv",
        format!("{}\n", csv.lines().next().unwrap()),
    );

    write(d, "array.json", "[1, 2, 3]");
    write(
        d,
        "wrongformat.json",
        json!({"format": "pairlift.posepairs3d", "version": 1, "skeleton": "h36m17",
               "sequences": []})
        .to_string(),
    );
    let mut same = seqs[..1].to_vec();
    for f in &mut same[0].frames {
        f.persons[1] = f.persons[0];
    }
    write(d, "samepersons.json", annotations_json(&same));
    let mut dup = seqs[..2].to_vec();
    dup[1].name = dup[0].name.clone();
    write(d, "dupseq.json", annotations_json(&dup));
    pairs_file(d, "seed_zero.json", &[PosePair([glam::DVec3::ZERO; 34])]);
    pairs_file(d, "seed_x100.json", &[scaled(&couple, 100.0)]);
    let mut overlap = couple;
    for j in 0..17 {
        overlap.0[17 + j] = overlap.0[j];
    }
    pairs_file(d, "overlap.json", &[overlap]);
    let big = vec![scaled(&couple, 1e19); 3];
    pairlift_io::npy::write_pairs_npy(&d.join("big.npy"), &big).unwrap();
    let zeros = vec![PosePair([glam::DVec3::ZERO; 34]); 5];
    pairlift_io::npy::write_pairs_npy(&d.join("zeros.npy"), &zeros).unwrap();
    write(d, "exist.json", "keep me");
    write(d, "afile", "a file");
    // A link to an input: writing through it would destroy the input all the same.
    std::os::unix::fs::symlink(d.join("ann.json"), d.join("link.json")).unwrap();

    // A folder that is neither a run folder nor an OpenPose folder.
    std::fs::create_dir_all(d.join("plain")).unwrap();
    write(d, "plain/prepare.json", "{}");
    // OpenPose folders: one with no people, one with a frame cut short and one not JSON.
    std::fs::create_dir_all(d.join("opnone")).unwrap();
    write(
        d,
        "opnone/x_000000000000_keypoints.json",
        r#"{"people": []}"#,
    );
    std::fs::create_dir_all(d.join("opbad")).unwrap();
    write(
        d,
        "opbad/x_000000000000_keypoints.json",
        r#"{"people": []}"#,
    );
    write(
        d,
        "opbad/x_000000000001_keypoints.json",
        r#"{"people": [{"pose_keypoints_2d": [1, 2, 3]}]}"#,
    );
    write(
        d,
        "opbad/x_000000000002_keypoints.json",
        r#"{"people": [{"pose_"#,
    );
    // A fake cmu-salsa folder: prepare's checks of its flags and --out come before the takes.
    std::fs::create_dir_all(d.join("salsa/60")).unwrap();
    std::fs::create_dir_all(d.join("salsa/61")).unwrap();
    std::fs::create_dir_all(d.join("prepared")).unwrap();
    write(d, "prepared/annotations.json", "an earlier prepare");
    write(d, "x.asf", "");
    write(d, "x.amc", "");
}

const SAMPLE: [&str; 7] = [
    "sample",
    "--annotations",
    "ann.json",
    "--seeds",
    "seed.json",
    "--out",
    "o",
];
const LIFT: [&str; 7] = [
    "lift",
    "--run",
    "run",
    "--annotations",
    "ann.json",
    "--out",
    "l.json",
];
const COV: [&str; 6] = [
    "eval",
    "coverage",
    "--ground-truth",
    "truth.json",
    "--run",
    "run",
];
const PREP: [&str; 6] = ["prepare", "salsa", "--data", "salsa", "--out", "p"];
const SEED: [&str; 5] = ["seed", "--annotations", "ann.json", "--out", "s.json"];

/// A command line: `base`, then `extra`.
fn with(base: &[&'static str], extra: &[&'static str]) -> Vec<&'static str> {
    base.iter().chain(extra).copied().collect()
}

/// `args` with the argument `from` replaced by `to`.
fn swap(args: Vec<&'static str>, from: &str, to: &'static str) -> Vec<&'static str> {
    args.into_iter()
        .map(|a| if a == from { to } else { a })
        .collect()
}

/// The words every clear error avoids: a panic, a backtrace, Rust's Debug of an Option.
const NEVER: [&str; 4] = ["panicked", "backtrace", "Some(", "None"];

#[test]
fn every_audit_row_is_a_clear_error() {
    let d = tmpdir("rows");
    fixtures(&d);
    let sample = |extra: &[&'static str]| with(&SAMPLE, extra);
    let ann_sample = |ann: &'static str| swap(sample(&[]), "ann.json", ann);
    let seed_sample = |seed: &'static str| swap(sample(&[]), "seed.json", seed);
    let lift = |extra: &[&'static str]| with(&LIFT, extra);
    let cov = |extra: &[&'static str]| with(&COV, extra);
    let prep = |extra: &[&'static str]| with(&PREP, extra);
    let seed = |extra: &[&'static str]| with(&SEED, extra);
    let score = |pairs: &'static str, view: &'static str| {
        with(
            &["score", "--annotations", "ann.json"],
            &["--pairs", pairs, "--view", view],
        )
    };
    #[rustfmt::skip]
    let cases: Vec<(&str, Vec<&str>, Vec<&str>)> = vec![
        ("ann-array", ann_sample("array.json"), vec!["not a pairlift.annotations2d file", "has no \"format\" member"]),
        ("ann-wrongformat", ann_sample("wrongformat.json"), vec!["not a pairlift.annotations2d file", "found \"pairlift.posepairs3d\""]),
        ("ann-samepersons", ann_sample("samepersons.json"), vec!["persons A and B have the same 17 points"]),
        ("ann-dupseq", ann_sample("dupseq.json"), vec!["sequence names must be unique"]),
        ("bin-as-json", ann_sample("run/samples.npy"), vec!["a binary file, not text", "pairlift.annotations2d"]),
        ("seed-seed_zero", seed_sample("seed_zero.json"), vec!["pair #0", "all at one point"]),
        ("seed-seed_x100", seed_sample("seed_x100.json"), vec!["centimetres", "metres"]),
        ("seed-wrongformat", seed_sample("wrongformat.json"), vec!["not pose-pairs", "annotations2d"]),
        ("chainshuge", sample(&["--chains", "100000000", "--steps", "1"]), vec!["--chains 100000000", "needs about", "available"]),
        ("views0", sample(&["--views", "0"]), vec!["--views", "at least 1"]),
        ("viewshuge", sample(&["--views", "100000000", "--steps", "1", "--chains", "1"]), vec!["--views 100000000", "needs about", "available"]),
        ("block0", sample(&["--block", "0"]), vec!["--block", "at least 1"]),
        ("thin0", sample(&["--thin", "0"]), vec!["--thin", "at least 1"]),
        ("thinbig", sample(&["--thin", "1000", "--steps", "10"]), vec!["--thin 1000", "no sample would be written"]),
        ("vsnan", sample(&["--velocity-scale", "nan"]), vec!["--velocity-scale", "finite"]),
        ("vsneg", sample(&["--velocity-scale=-1"]), vec!["--velocity-scale", "0 or more"]),
        ("wsinf", sample(&["--width-scale", "inf"]), vec!["--width-scale", "finite"]),
        ("c-nan", sample(&["--c", "nan"]), vec!["--c", "above 1"]),
        ("sigma-l0", sample(&["--sigma-l", "0"]), vec!["--sigma-l", "above 0"]),
        ("sbvh-frame-only", sample(&["--frame", "3"]), vec!["without --bvh they do nothing"]),
        ("sbvh-mapping-only", sample(&["--mapping", "salsa"]), vec!["without --bvh they do nothing"]),
        ("sbvh-mapping-typo", sample(&["--bvh", "a.bvh", "b.bvh", "--frame", "0", "--mapping", "Salsa"]), vec!["did you mean salsa", "pairlift, salsa"]),
        ("covrofs", cov(&["--at", "10", "--json", "/proc/pairlift-cov.json"]), vec!["--json", "cannot create a file in /proc"]),
        ("cov-json-exists", cov(&["--at", "10", "--json", "exist.json"]), vec!["exists already", "--force"]),
        ("cov-at[0]", cov(&["--at", "0"]), vec!["--at", "at least 1"]),
        ("cov-at[5000]", cov(&["--at", "5000"]), vec!["--at 5000", "has 20 samples"]),
        ("cov-stride0", cov(&["--gt-stride", "0"]), vec!["--gt-stride", "at least 1"]),
        ("cov-gt-zero", vec!["eval", "coverage", "--ground-truth", "seed_zero.json", "--run", "run"], vec!["seed_zero.json", "all at one point"]),
        ("cov-run-zero", vec!["eval", "coverage", "--ground-truth", "truth.json", "--run", "emptyrun"], vec!["emptyrun", "no samples"]),
        ("convexist", vec!["convert", "seed.json", "-o", "exist.json"], vec!["exist.json", "exists already", "--force"]),
        ("convself", vec!["convert", "seed.json", "-o", "seed.json", "--force"], vec!["the command's input"]),
        ("convert-into-run", vec!["convert", "seed.json", "-o", "run/x.json"], vec!["inside the run folder"]),
        ("npy-big", vec!["convert", "big.npy", "-o", "x.bvh"], vec!["pair #0", "not a pose in metres"]),
        ("npy-zeros", vec!["convert", "zeros.npy", "-o", "x.bvh"], vec!["pair #0", "all at one point"]),
        ("fps-1e300", vec!["convert", "seed.json", "-o", "x.bvh", "--fps", "1e300"], vec!["--fps", "Frame Time", "would be 0"]),
        ("from-mismatch", vec!["convert", "run/samples.npy", "--from", "bvh", "-o", "x.json"], vec!["a binary file, not text", "BVH"]),
        ("in-dir", vec!["convert", "plain", "-o", "x.json"], vec!["neither a run folder", "OpenPose folder"]),
        ("op-nopeople", vec!["convert", "opnone", "-o", "x.json"], vec!["1 wrong person count", "nothing was written"]),
        ("op-trunc", vec!["convert", "opbad", "-o", "x.json"], vec!["2 files cannot be read", "x_000000000001_keypoints.json", "cut short", "x_000000000002_keypoints.json", "not valid JSON"]),
        ("map-typo", vec!["convert", "a.bvh", "b.bvh", "--mapping", "Salsa", "-o", "x.json"], vec!["did you mean salsa"]),
        ("asf-swapped", vec!["convert", "x.amc", "x.asf", "-o", "x.json"], vec!["comes after its .asf"]),
        ("seedexist", swap(seed(&["--best", "2"]), "s.json", "exist.json"), vec!["exist.json", "exists already", "--force"]),
        ("seedself", vec!["seed", "--annotations", "ann.json", "--best", "2", "--out", "ann.json", "--force"], vec!["the command's input", "--annotations"]),
        ("seedself-link", swap(seed(&["--best", "2", "--force"]), "s.json", "link.json"), vec!["the command's input", "--annotations"]),
        ("seed-best0", seed(&["--best", "0"]), vec!["--best", "at least 1"]),
        ("seed-pen-neg", seed(&["--best", "2", "--max-penetration=-1"]), vec!["--max-penetration", "0 or more"]),
        ("seed-pen-nan", seed(&["--best", "2", "--max-penetration", "nan"]), vec!["--max-penetration", "finite"]),
        ("score-view[0.1,-5]", score("seed.json", "0.1,-5"), vec!["phi -5 is outside [0, pi]"]),
        ("score-view[0.1,100]", score("seed.json", "0.1,100"), vec!["phi 100 is outside [0, pi]"]),
        ("score-zero", score("seed_zero.json", "0.1,1.5"), vec!["pair #0", "all at one point"]),
        ("score-overlap", score("overlap.json", "0.1,1.5"), vec!["pair #0", "same points"]),
        ("liftself", swap(lift(&["--force"]), "l.json", "ann.json"), vec!["the command's input", "--annotations"]),
        ("liftexist", swap(lift(&[]), "l.json", "exist.json"), vec!["exists already", "--force"]),
        ("lift-runfile", vec!["lift", "--run", "seed.json", "--annotations", "ann.json", "--out", "l.json"], vec!["not a run folder", "a file, not a folder"]),
        ("lift-runempty", vec!["lift", "--run", "plain", "--annotations", "ann.json", "--out", "l.json"], vec!["not a run folder", "no samples.npy"]),
        ("lift-top1000000000", lift(&["--top", "1000000000"]), vec!["--top 1000000000", "needs about", "available"]),
        ("lift-shortlist0", lift(&["--shortlist", "0"]), vec!["--shortlist", "at least 1"]),
        ("lift-probe0", lift(&["--probe", "0"]), vec!["--probe", "at least 1"]),
        ("lift-phi", lift(&["--phi-min", "4"]), vec!["--phi-min", "outside [0, pi]"]),
        ("lift-dupseq-bvh", vec!["lift", "--run", "run", "--annotations", "dupseq.json", "--out", "l.json", "--bvh-out", "bvh"], vec!["sequence names must be unique"]),
        ("lift-bvhout-file", lift(&["--bvh-out", "afile"]), vec!["--bvh-out afile", "is a file, not a folder"]),
        ("prep-clips0", prep(&["--clips", "0"]), vec!["--clips", "at least 1"]),
        ("prep-gt0", prep(&["--gt", "0", "--clips", "2"]), vec!["--gt", "at least 1"]),
        ("prep-maxpel0", prep(&["--max-pelvis", "0", "--clips", "2"]), vec!["--max-pelvis", "above 0"]),
        ("prep-maxpelneg", prep(&["--max-pelvis=-1", "--clips", "2"]), vec!["--max-pelvis", "above 0"]),
        ("prep-maxpelnan", prep(&["--max-pelvis", "nan", "--clips", "2"]), vec!["--max-pelvis", "finite"]),
        ("prep-clipshuge", prep(&["--clips", "100000000"]), vec!["--clips 100000000", "needs about", "available"]),
        ("prepexist", swap(prep(&[]), "p", "prepared"), vec!["holds annotations.json already", "--force"]),
        ("prepexist2", swap(prep(&["--force"]), "p", "run"), vec!["sample run folder", "not even with --force"]),
        ("demo-steps0", vec!["demo", "--out", "dm", "--steps", "0"], vec!["--steps", "at least 1"]),
        ("demo-chains0", vec!["demo", "--out", "dm", "--chains", "0"], vec!["--chains", "at least 1"]),
        ("demo-force-run", vec!["demo", "--out", "run", "--force", "--steps", "10"], vec!["sample run folder", "not even with --force"]),
        ("demo-into-run", vec!["demo", "--out", "run", "--steps", "10"], vec!["sample run folder"]),
        ("report-into-run", vec!["bench", "--json", "run/bench.json"], vec!["inside the run folder"]),
        ("lift-report-into-run", vec!["lift", "bench", "--data", "salsa", "--report", "run/r.md"], vec!["inside the run folder"]),
        ("view-norun", vec!["view", "nosuch", "--port", "0"], vec!["nosuch", "no such folder"]),
        ("view-notrun", vec!["view", "plain", "--port", "0"], vec!["plain", "not a run folder"]),
    ];
    let before: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let mut failed = Vec::new();
    for (name, args, expect) in &cases {
        let t = Instant::now();
        let (rc, out, err) = pairlift(&d, args);
        let secs = t.elapsed();
        let bad_words: Vec<&&str> = NEVER.iter().filter(|w| err.contains(**w)).collect();
        let missing: Vec<&&str> = expect.iter().filter(|w| !err.contains(**w)).collect();
        if rc == 0
            || rc == 101
            || !missing.is_empty()
            || !bad_words.is_empty()
            || secs > Duration::from_secs(5)
        {
            failed.push(format!(
                "{name}: `pairlift {}` exit {rc} in {secs:.1?}; missing {missing:?}, never-words {bad_words:?}\n  stderr: {err}  stdout: {out}",
                args.join(" ")
            ));
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} rows not a clear error:\n{}",
        failed.len(),
        cases.len(),
        failed.join("\n")
    );
    // Refused means nothing written: no new file or folder beside the inputs (a new folder
    // of a refused demo or prepare would be a half-made output).
    let after: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    let new: Vec<_> = after.iter().filter(|p| !before.contains(p)).collect();
    assert!(new.is_empty(), "refused commands left {new:?}");
    assert_eq!(
        std::fs::read_to_string(d.join("exist.json")).unwrap(),
        "keep me"
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// `convert` writes a run's samples as two one-character BVH files; `sample --bvh` reads them
/// back (detected as pairlift's joint names, or with `--mapping pairlift`), and `--force`
/// replaces an existing output where without it the output is refused.
#[test]
fn sample_reads_the_bvh_pair_convert_writes() {
    let d = tmpdir("bvh");
    fixtures(&d);
    ok(&d, &["convert", "run", "-o", "a.bvh", "-o", "b.bvh"]);
    for (out, extra) in [("r1", None), ("r2", Some("pairlift"))] {
        let mut args = vec![
            "sample",
            "--annotations",
            "ann.json",
            "--bvh",
            "a.bvh",
            "b.bvh",
            "--frame",
            "3",
            "--out",
            out,
            "--chains",
            "1",
            "--steps",
            "5",
            "--warmup",
            "0",
            "--views",
            "2",
        ];
        if let Some(m) = extra {
            args.extend(["--mapping", m]);
        }
        ok(&d, &args);
        let seed = pairlift_io::run::read_run_json(&d.join(out)).unwrap()["seed_pairs"][0].clone();
        let want = pairlift_io::npy::read_pairs_npy(&d.join("run/samples.npy")).unwrap()[3];
        let got: Vec<[f64; 3]> = serde_json::from_value(seed).unwrap();
        let err = got
            .iter()
            .zip(&want.0)
            .map(|(g, w)| (glam::DVec3::from_array(*g) - (*w - want.0[0])).length())
            .fold(0.0, f64::max);
        assert!(err < 1e-3, "the seed read back differs by {err} m");
    }
    let (rc, _, err) = pairlift(&d, &["convert", "run", "-o", "a.bvh", "-o", "b.bvh"]);
    assert!(rc != 0 && err.contains("exists already"), "{err}");
    ok(
        &d,
        &["convert", "run", "-o", "a.bvh", "-o", "b.bvh", "--force"],
    );
    let _ = std::fs::remove_dir_all(&d);
}

/// Coverage says nothing twice: the default sizes a 20-sample run does not have are left out,
/// and the whole run is scored once a metric.
#[test]
fn coverage_default_sizes_follow_the_run() {
    let d = tmpdir("cov");
    fixtures(&d);
    let out = ok(&d, &with(&COV, &["--metrics", "C"]));
    let lines: Vec<&str> = out.lines().filter(|l| l.contains("N =")).collect();
    assert_eq!(lines.len(), 1, "{out}");
    assert!(lines[0].contains("N =      20"), "{out}");
    let _ = std::fs::remove_dir_all(&d);
}

/// The stale-index advice works: following it (rebuilding over the views asked for) makes the
/// same lift succeed instead of failing again.
#[test]
fn stale_index_advice_does_not_loop() {
    let d = tmpdir("stale");
    fixtures(&d);
    ok(&d, &["lift", "index", "run", "--views", "16"]);
    let lift = with(&LIFT, &["--views", "8"]);
    let (rc, _, err) = pairlift(&d, &lift);
    assert!(
        rc != 0 && err.contains("stale index") && err.contains("--views 8"),
        "{err}"
    );
    let advice = err.split('`').nth(1).expect("a quoted command");
    let args: Vec<&str> = advice.split_whitespace().skip(1).collect();
    ok(&d, &args);
    ok(&d, &lift);
    let _ = std::fs::remove_dir_all(&d);
}
