//! Every row of the second bad-input audit (../shared/audits/bad-input-second-audit.md): each
//! bad input ends as a clear error (non-zero exit, the words that say what is wrong, never a
//! panic or Rust's `Some(..)`/`None`), quickly, and writes nothing; or, where docs/refusals.md
//! says why, it is accepted and its output is sound. The audit's fixtures are remade here from
//! the built-in demo (a 20-sample run stands for its salsa run). The /dev/null and /dev/full rows
//! are tested with a FIFO, as the audit asks; the two-writer row is `tests/two_writers.rs`.
#![cfg(target_os = "linux")]

use pairlift_io::json::{annotations_json, posepairs_json};
use serde_json::{Value, json};
use std::ffi::OsStr;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

mod common;

use common::{copy_dir, pairlift_in as pairlift};

fn tmpdir(name: &str) -> PathBuf {
    common::fresh_dir("bad2", name)
}

fn ok(dir: &Path, args: &[&str]) -> String {
    let (rc, out, err) = pairlift(dir, args);
    assert_eq!(rc, 0, "pairlift {args:?} failed:\n{out}\n{err}");
    out + &err
}

fn write(dir: &Path, name: &str, text: impl AsRef<[u8]>) {
    std::fs::write(dir.join(name), text).unwrap();
}

fn read_json(dir: &Path, name: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join(name)).unwrap()).unwrap()
}

/// Annotations with the first sequence's first three frames only, version 2, where `edit`
/// changes each frame.
fn gapped(d: &Path, name: &str, edit: impl Fn(&mut Value)) {
    let mut v = read_json(d, "ann.json");
    v["version"] = 2.into();
    let seq = &mut v["sequences"][0];
    let frames: Vec<Value> = seq["frames"].as_array().unwrap()[..3].to_vec();
    seq["frames"] = frames.into();
    v["sequences"] = vec![seq.clone()].into();
    for f in v["sequences"][0]["frames"].as_array_mut().unwrap() {
        edit(f);
    }
    write(d, name, v.to_string());
}

/// The audit's fixtures, remade from the demo.
fn fixtures(d: &Path) {
    let seqs = pairlift::demo_annotations(1);
    write(d, "ann.json", annotations_json(&seqs));
    let couple = pairlift_core::demo::couple(4.0);
    write(d, "seed.json", posepairs_json(&[couple]));
    let truth = pairlift_core::demo::animation(1.0);
    write(d, "truth.json", posepairs_json(&truth[..3]));
    write(d, "truth_copy.json", posepairs_json(&truth[..3]));
    write(d, "truth_copy2.json", posepairs_json(&truth[..3]));
    let n_ann: usize = seqs.iter().map(|s| s.frames.len()).sum();
    write(d, "oracle10.json", posepairs_json(&vec![couple; 10]));
    write(
        d,
        "oracle_dbl.json",
        posepairs_json(&vec![couple; 2 * n_ann]),
    );
    write(d, "oracle.json", posepairs_json(&vec![couple; n_ann]));
    ok(
        d,
        &[
            "sample",
            "--annotations",
            "ann.json",
            "--seeds",
            "seed.json",
            "--out",
            "run",
            "--chains",
            "1",
            "--steps",
            "20",
            "--warmup",
            "0",
        ],
    );
    // Hidden joints: limbs (fine), the pelvis, the thorax, B's left hip; a frame member that is
    // not one; a misspelt confidence.
    let hide = |f: &mut Value, p: usize, j: usize| f["persons"][p][j] = Value::Null;
    gapped(d, "gap.json", |f| {
        for j in [3, 6, 13] {
            hide(f, 0, j);
        }
    });
    gapped(d, "gap_torso.json", |f| hide(f, 0, 0));
    gapped(d, "gap_thorax.json", |f| hide(f, 0, 8));
    gapped(d, "gap_lhip_B.json", |f| hide(f, 1, 4));
    gapped(d, "mixed_frame_version.json", |f| f["version"] = 2.into());
    gapped(d, "conf_typo.json", |f| {
        f["confidance"] = json!([vec![1.0; 17], vec![1.0; 17]]);
    });
    gapped(d, "ann_frame1e20.json", |f| f["frame"] = json!(1e20));
    gapped(d, "ann_1e300.json", |f| {
        f["persons"][0][3] = json!([1e300, 5.0])
    });
    let gap = std::fs::read_to_string(d.join("gap.json")).unwrap();
    write(d, "gap_bom.json", format!("\u{feff}{gap}"));
    write(
        d,
        "gap_dupkey.json",
        gap.replacen("\"version\":2", "\"version\":2,\"version\":1", 1),
    );
    // 3D pairs with missing joints (version 2: null), one at 1e308 m, one in centimetres.
    let mut p3 = serde_json::from_str::<Value>(&posepairs_json(&truth[..3])).unwrap();
    p3["version"] = 2.into();
    for p in p3["pairs"].as_array_mut().unwrap() {
        for j in [3, 6] {
            p[j] = Value::Null;
        }
    }
    write(d, "p3_gap.json", p3.to_string());
    let mut big = p3.clone();
    big["pairs"][0][1] = json!([1e308, 0.0, 0.0]);
    write(d, "p3_1e308.json", big.to_string());
    let cm = posepairs_json(
        &truth[..3]
            .iter()
            .map(|p| pairlift_core::PosePair(p.0.map(|x| x * 100.0)))
            .collect::<Vec<_>>(),
    );
    write(d, "p3_x100.json", cm);
    let mut gt_big = serde_json::from_str::<Value>(&posepairs_json(&truth[..3])).unwrap();
    gt_big["pairs"][0][1] = json!([1e308, 0.0, 0.0]);
    write(d, "gt_1e308.json", gt_big.to_string());
    // Skeletons: a child's (x0.2), a misspelt format, none, an array.
    let mut sk = read_json(d, "run/run.json")["skeletons"][0].clone();
    let mut child = sk.clone();
    for p in child["persons"].as_array_mut().unwrap() {
        for (_, len) in p.as_object_mut().unwrap() {
            *len = json!(len.as_f64().unwrap() * 0.2);
        }
    }
    write(d, "sk_x02.json", child.to_string());
    sk["format"] = "pairlift.skelton".into();
    write(d, "sk_badformat.json", sk.to_string());
    sk.as_object_mut().unwrap().remove("format");
    write(d, "sk_noformat.json", sk.to_string());
    write(d, "sk_array.json", "[1, 2]");
    // Run folders: a later format, an earlier one, none committed, a lost commit, a file named
    // run.zarr inside.
    copy_dir(&d.join("run"), &d.join("runV9"));
    let mut v9 = read_json(d, "runV9/run.json");
    v9["version"] = 9.into();
    write(d, "runV9/run.json", v9.to_string());
    copy_dir(&d.join("run"), &d.join("runV2"));
    std::fs::remove_file(d.join("runV2/checkpoint/commit.json")).unwrap();
    write(d, "runV2/checkpoint/chain-000.json", "{}");
    let mut v2 = read_json(d, "runV2/run.json");
    v2["version"] = 2.into();
    write(d, "runV2/run.json", v2.to_string());
    copy_dir(&d.join("run"), &d.join("runNC2"));
    std::fs::remove_file(d.join("runNC2/checkpoint/commit.json")).unwrap();
    std::fs::create_dir_all(d.join("runZ/checkpoint")).unwrap();
    let mut z = read_json(d, "run/run.json");
    z["samples"] = 0.into();
    write(d, "runZ/run.json", z.to_string());
    pairlift_io::npy::write_pairs_npy(&d.join("runZ/samples.npy"), &[]).unwrap();
    let csv = std::fs::read_to_string(d.join("run/samples.csv")).unwrap();
    write(
        d,
        "runZ/samples.csv",
        format!("{}\n", csv.lines().next().unwrap()),
    );
    copy_dir(&d.join("run"), &d.join("runU"));
    write(d, "runU/run.zarr", "a file of the user's");
    // A link to the run folder, a FIFO, a fake cmu-salsa folder, a file that exists.
    std::os::unix::fs::symlink(d.join("run"), d.join("run_link")).unwrap();
    assert!(
        Command::new("mkfifo")
            .arg(d.join("fifo"))
            .status()
            .unwrap()
            .success()
    );
    std::fs::create_dir_all(d.join("salsa/60")).unwrap();
    write(d, "exist.json", "keep me");
}

/// The words every clear error avoids: a panic, a backtrace, Rust's Debug of an Option.
const NEVER: [&str; 4] = ["panicked", "backtrace", "Some(", "None"];

#[test]
fn every_second_audit_row_is_a_clear_error() {
    let d = tmpdir("rows");
    fixtures(&d);
    let sample = |extra: &[&'static str]| -> Vec<&'static str> {
        [
            "sample",
            "--annotations",
            "ann.json",
            "--seeds",
            "seed.json",
            "--chains",
            "2",
            "--steps",
            "20",
            "--warmup",
            "0",
            "--out",
            "o",
        ]
        .iter()
        .chain(extra)
        .copied()
        .collect()
    };
    let c2d = |ann: &'static str, extra: &[&'static str]| -> Vec<&'static str> {
        let nearest: &[&str] = if extra.contains(&"--nearest") {
            &[]
        } else {
            &["--nearest", "3"]
        };
        [
            "complete",
            "--run",
            "run",
            "--annotations",
            ann,
            "--out",
            "c.json",
        ]
        .iter()
        .chain(nearest)
        .chain(extra)
        .copied()
        .collect()
    };
    let ceval = |extra: &[&'static str]| -> Vec<&'static str> {
        let frames: &[&str] = if extra.contains(&"--frames") {
            &[]
        } else {
            &["--frames", "3"]
        };
        ["complete", "eval", "--run", "run", "--nearest", "5"]
            .iter()
            .chain(frames)
            .chain(extra)
            .copied()
            .collect()
    };
    let gap = |oracle: &'static str, extra: &[&'static str]| -> Vec<&'static str> {
        [
            "eval",
            "gap",
            "--run",
            "run",
            "--ground-truth",
            "truth.json",
            "--oracle",
            oracle,
        ]
        .iter()
        .chain(extra)
        .copied()
        .collect()
    };
    let lift = |ann: &'static str, out: &'static str| {
        vec![
            "lift",
            "--run",
            "run",
            "--annotations",
            ann,
            "--out",
            out,
            "--force",
        ]
    };
    #[rustfmt::skip]
    let cases: Vec<(&str, Vec<&str>, Vec<&str>)> = vec![
        ("c2d-nearest100", c2d("gap.json", &["--nearest", "100"]), vec!["--nearest 100", "distinct samples"]),
        ("c2d-nearest1000", c2d("gap.json", &["--nearest", "1000"]), vec!["--nearest 1000", "distinct samples"]),
        ("c2d-sigmaneg", c2d("gap.json", &["--blend-sigma", "-1"]), vec!["--blend-sigma", "must be above 0"]),
        ("c2d-gap_torso", c2d("gap_torso.json", &[]), vec!["gap_torso.json", "pelvis is hidden", "torso"]),
        ("c2d-gap_thorax", c2d("gap_thorax.json", &[]), vec!["thorax is hidden"]),
        ("c2d-gap_lhip_B", c2d("gap_lhip_B.json", &[]), vec!["person 1's l_hip is hidden"]),
        ("c2d-mixed_frame_version", c2d("mixed_frame_version.json", &[]), vec!["unknown member \"version\"", "frame entry #0"]),
        ("c2d-conf_typo", c2d("conf_typo.json", &[]), vec!["unknown member \"confidance\"", "did you mean \"confidence\""]),
        ("c3d-p3_1e308-n50", vec!["complete", "--run", "run", "--pairs", "p3_1e308.json", "--out", "c3.json", "--nearest", "5"], vec!["p3_1e308.json", "pair #0", "not a pose in metres"]),
        ("c3d-p3_x100-n50", vec!["complete", "--run", "run", "--pairs", "p3_x100.json", "--out", "c3.json", "--nearest", "5"], vec!["centimetres"]),
        ("ceval-frameshuge", ceval(&["--truth", "truth.json", "--frames", "100000"]), vec!["--frames 100000", "3 pose-pairs"]),
        ("ceval-priorrun-same", ceval(&["--truth", "truth.json", "--prior-run", "run"]), vec!["--prior-run run", "--prior-only"]),
        ("ceval-report-inrun", ceval(&["--truth", "truth.json", "--report", "run/r.md"]), vec!["--report", "inside the run folder"]),
        ("ceval-json-eq-truth2", ceval(&["--truth", "truth_copy.json", "--json", "truth_copy.json", "--force"]), vec!["--json", "the command's input"]),
        ("ceval-report-eq-truth2", ceval(&["--truth", "truth_copy2.json", "--report", "truth_copy2.json"]), vec!["--report", "the command's input"]),
        ("ceval-report-exists", ceval(&["--truth", "truth.json", "--json", "exist.json"]), vec!["exist.json", "exists already", "--force"]),
        ("ceval-json-eq-report", ceval(&["--truth", "truth.json", "--json", "same.md", "--report", "same.md"]), vec!["the same file"]),
        ("ceval-truth-1e308", ceval(&["--truth", "gt_1e308.json"]), vec!["gt_1e308.json", "pair #0", "not a pose in metres"]),
        ("ceval-json-inproc", ceval(&["--truth", "truth.json", "--json", "/proc/x.json"]), vec!["--json", "cannot create a file in /proc"]),
        ("zarr-futureformat", vec!["convert", "runV9", "-o", "v9.zarr"], vec!["run format 9", "later pairlift"]),
        ("zarr-fps", vec!["convert", "run", "-o", "fps.zarr", "--fps", "30"], vec!["--fps", "does nothing"]),
        ("s-poolhuge", sample(&["--target", "max", "--lifted-starts", "--jump-pool", "18446744073709551615"]), vec!["--jump-pool 18446744073709551615", "more than the"]),
        ("s-pool-gt-ann", sample(&["--target", "max", "--lifted-starts", "--jump-pool", "100000"]), vec!["--jump-pool 100000", "more than the"]),
        ("s-pool-noflag", sample(&["--jump-pool", "5"]), vec!["--jump-pool", "does nothing"]),
        ("s-ref-margin-huge", sample(&["--reference-margin", "1e308"]), vec!["--reference-margin 1e308", "at most 100"]),
        ("s-sk-x02", sample(&["--skeleton", "sk_x02.json"]), vec!["--skeleton sk_x02.json", "limits"]),
        ("s-sk-badformat", sample(&["--skeleton", "sk_badformat.json"]), vec!["not a pairlift.skeleton file", "found \"pairlift.skelton\""]),
        ("s-sk-ann", sample(&["--skeleton", "ann.json"]), vec!["not a pairlift.skeleton file", "found \"pairlift.annotations2d\""]),
        ("s-sk-runjson", sample(&["--skeleton", "run/run.json"]), vec!["run.json", "\"skeletons\""]),
        ("s-sk-noformat", sample(&["--skeleton", "sk_noformat.json"]), vec!["has no \"format\" member"]),
        ("s-sk-array", sample(&["--skeleton", "sk_array.json"]), vec!["not a JSON object"]),
        ("s-refcv-margin", sample(&["--reference", "chain-views", "--reference-margin", "0.5"]), vec!["--reference-margin", "does nothing"]),
        ("res-zarr-userfile", vec!["sample", "--resume", "runU", "--steps", "40"], vec!["run.zarr", "is not a Zarr store"]),
        ("gap-oracle10", gap("oracle10.json", &[]), vec!["oracle10.json", "10 oracle pairs", "one each"]),
        ("gap-oracle-dbl", gap("oracle_dbl.json", &[]), vec!["oracle_dbl.json", "one each"]),
        ("gap-bootstrap-huge", gap("oracle.json", &["--bootstrap", "1000000000000"]), vec!["--bootstrap", "at most 1000000"]),
        ("bench-scalehuge", vec!["bench", "--data", "salsa", "--scale", "100000000", "--search-only"], vec!["--scale 100000000", "needs about"]),
        ("bench-scale1e4", vec!["bench", "--data", "salsa", "--scale", "10000", "--search-only", "--repeat", "1"], vec!["--scale 10000", "needs about"]),
        ("lb-sampleshuge", vec!["lift", "bench", "--data", "salsa", "--samples", "100000000000", "--queries", "1"], vec!["--samples 100000000000", "needs about"]),
        ("lb-viewshuge", vec!["lift", "bench", "--data", "salsa", "--views", "1000000000", "--samples", "10", "--queries", "1"], vec!["--views 1000000000", "needs about"]),
        ("lift-gap_torso", lift("gap_torso.json", "l.json"), vec!["pelvis is hidden"]),
        ("c-neither", vec!["complete", "--run", "run", "--out", "c.json"], vec!["--annotations", "--pairs"]),
        ("resume-nocommit", vec!["sample", "--resume", "runNC2", "--steps", "40"], vec!["commit.json is missing", "restore"]),
        ("resume-oldformat2", vec!["sample", "--resume", "runV2"], vec!["earlier pairlift", "start a new run"]),
        ("resume-futureformat", vec!["sample", "--resume", "runV9", "--steps", "40"], vec!["run format 9", "later pairlift", "update pairlift"]),
        ("convert-run0-npy", vec!["convert", "runZ", "-o", "z.npy"], vec!["no pose-pairs"]),
        ("lift-conf_typo", lift("conf_typo.json", "l.json"), vec!["unknown member \"confidance\""]),
        ("g-proc-out", c2d("gap.json", &[]).into_iter().map(|a| if a == "c.json" { "/proc/c.json" } else { a }).collect(), vec!["--out", "cannot create a file in /proc", "virtual file system"]),
        ("g-fifo-out-force", c2d("gap.json", &["--force"]).into_iter().map(|a| if a == "c.json" { "fifo" } else { a }).collect(), vec!["fifo", "a FIFO", "plain files only"]),
        ("g-fifo-convert-force", vec!["convert", "truth.json", "-o", "fifo", "--to", "json", "--force"], vec!["fifo", "a FIFO"]),
        ("g-fifo-seed-force", vec!["seed", "--annotations", "gap.json", "--best", "2", "--out", "fifo", "--force"], vec!["fifo", "a FIFO"]),
        ("g-lift-out-link-index", lift("gap.json", "run_link/index/index.bin"), vec!["inside the run folder"]),
        ("g-lift-out-index-direct", lift("gap.json", "run/index/index.bin"), vec!["inside the run folder"]),
        ("g-complete-out-index-direct2", c2d("gap.json", &[]).into_iter().map(|a| if a == "c.json" { "run/index/x.json" } else { a }).collect(), vec!["inside the run folder"]),
        ("g-complete-out-link-index2", c2d("gap.json", &["--force"]).into_iter().map(|a| if a == "c.json" { "run_link/index/index.bin" } else { a }).collect(), vec!["inside the run folder"]),
        ("g-bom", c2d("gap_bom.json", &[]), vec!["gap_bom.json", "byte-order mark"]),
        ("g-dupkey", c2d("gap_dupkey.json", &[]), vec!["gap_dupkey.json", "\"version\" appears twice"]),
        ("j-ann-frame1e20", sample(&[]).into_iter().map(|a| if a == "ann.json" { "ann_frame1e20.json" } else { a }).collect(), vec!["ann_frame1e20.json", "whole number from"]),
        ("j-ann-1e300-score", vec!["score", "--annotations", "ann_1e300.json", "--pairs", "seed.json", "--view", "0.1,1.5"], vec!["ann_1e300.json", "not an image coordinate"]),
        ("j-score-view-1e308", vec!["score", "--annotations", "ann.json", "--pairs", "seed.json", "--view", "1e308,1.5"], vec!["psi", "radians"]),
        ("(not an audit row) demo-chainshuge", vec!["demo", "--out", "dm", "--chains", "100000000", "--steps", "1"], vec!["--chains 100000000", "needs about"]),
        ("(not an audit row) seed-best-huge", vec!["seed", "--annotations", "gap.json", "--best", "100000000", "--out", "s.json"], vec!["--best 100000000", "is more than the 3 annotations"]),
        ("j-bvh-frame-neg", vec!["sample", "--annotations", "ann.json", "--bvh", "a.bvh", "b.bvh", "--frame=-1", "--chains", "1", "--steps", "5", "--out", "o"], vec!["--frame", "negative"]),
    ];
    // Index the run first (complete and lift build it on first use), so that the listings
    // below compare only what the refused commands would have written.
    ok(&d, &["lift", "index", "run"]);
    let listing = |p: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = walk(p);
        v.sort();
        v
    };
    let before = listing(&d);
    let mut failed = Vec::new();
    for (name, args, expect) in &cases {
        let t = Instant::now();
        let (rc, out, err) = pairlift(&d, args);
        let secs = t.elapsed();
        let bad_words: Vec<&&str> = NEVER.iter().filter(|w| err.contains(**w)).collect();
        let missing: Vec<&&str> = expect.iter().filter(|w| !err.contains(**w)).collect();
        if rc == 0
            || rc == 101
            || rc == 134
            || !missing.is_empty()
            || !bad_words.is_empty()
            || secs > Duration::from_secs(10)
        {
            failed.push(format!(
                "{name}: `pairlift {}` exit {rc} in {secs:.1?}; missing {missing:?}, never-words {bad_words:?}\n  stderr: {err}  stdout: {out}",
                args.join(" ")
            ));
        }
    }
    // Arguments that are not UTF-8: refused before anything is read or written.
    let bad = OsStr::from_bytes(b"o_\xff").to_os_string();
    let ann = OsStr::from_bytes(b"gap_\xff\xfe.json").to_os_string();
    for (name, args) in [
        (
            "g-nonutf8-sample-out",
            vec![
                "sample".into(),
                "--annotations".into(),
                "ann.json".into(),
                "--seeds".into(),
                "seed.json".into(),
                "--steps".into(),
                "5".into(),
                "--out".into(),
                bad.clone(),
            ],
        ),
        (
            "g-nonutf8-sample-ann",
            vec![
                "sample".into(),
                "--annotations".into(),
                ann,
                "--seeds".into(),
                "seed.json".into(),
                "--steps".into(),
                "5".into(),
                "--out".into(),
                "o".into(),
            ],
        ),
        (
            "g-nonutf8-demo",
            vec![
                "demo".into(),
                "--out".into(),
                bad,
                "--steps".into(),
                "10".into(),
            ],
        ),
    ] {
        let args: Vec<std::ffi::OsString> = args;
        let (rc, _, err) = pairlift(&d, &args);
        if rc != 2 || !err.contains("is not UTF-8 text") || NEVER.iter().any(|w| err.contains(w)) {
            failed.push(format!("{name}: exit {rc}: {err}"));
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} rows not a clear error:\n{}",
        failed.len(),
        cases.len() + 3,
        failed.join("\n")
    );
    let after = listing(&d);
    let new: Vec<_> = after.iter().filter(|p| !before.contains(p)).collect();
    let gone: Vec<_> = before.iter().filter(|p| !after.contains(p)).collect();
    assert!(
        new.is_empty() && gone.is_empty(),
        "refused commands left {new:?} and removed {gone:?}"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("exist.json")).unwrap(),
        "keep me"
    );
    for f in ["truth_copy.json", "truth_copy2.json"] {
        assert_eq!(
            std::fs::read_to_string(d.join(f)).unwrap(),
            std::fs::read_to_string(d.join("truth.json")).unwrap()
        );
    }
    let meta = std::fs::symlink_metadata(d.join("fifo")).unwrap();
    assert!(std::os::unix::fs::FileTypeExt::is_fifo(&meta.file_type()));
    let _ = std::fs::remove_dir_all(&d);
}

/// Every file and folder under `p`, links not followed.
fn walk(p: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(p) {
        for e in rd.flatten() {
            out.push(e.path());
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                out.extend(walk(&e.path()));
            }
        }
    }
    out
}

/// The rows accepted for a reason docs/refusals.md gives: each runs, and its output is sound.
#[test]
fn accepted_rows_give_sound_output() {
    let d = tmpdir("accepted");
    fixtures(&d);
    // A tiny blending width is the nearest seen joint's displacement: finite, no null.
    for (args, out) in [
        (
            vec![
                "complete",
                "--run",
                "run",
                "--annotations",
                "gap.json",
                "--out",
                "t2.json",
                "--nearest",
                "3",
                "--blend-sigma",
                "1e-300",
            ],
            "t2.json",
        ),
        (
            vec![
                "complete",
                "--run",
                "run",
                "--pairs",
                "p3_gap.json",
                "--out",
                "t3.json",
                "--nearest",
                "3",
                "--blend-sigma",
                "1e-300",
            ],
            "t3.json",
        ),
    ] {
        ok(&d, &args);
        let text = std::fs::read_to_string(d.join(out)).unwrap();
        assert!(!text.contains("null"), "{out}: {text}");
        pairlift_io::json::read_posepairs(&d.join(out)).unwrap();
    }
    let e = ok(
        &d,
        &[
            "complete",
            "eval",
            "--run",
            "run",
            "--truth",
            "truth.json",
            "--frames",
            "3",
            "--nearest",
            "3",
            "--blend-sigma",
            "1e-300",
            "--json",
            "ce.json",
        ],
    );
    let text = std::fs::read_to_string(d.join("ce.json")).unwrap();
    assert!(
        !text.replace("\"prior_run\":null", "").contains("null"),
        "{e}\n{text}"
    );
    // A stale index is used as it is, and said so.
    ok(&d, &["lift", "index", "run", "--views", "8"]);
    let e = ok(
        &d,
        &[
            "complete",
            "--run",
            "run",
            "--annotations",
            "gap.json",
            "--out",
            "st.json",
            "--nearest",
            "3",
        ],
    );
    assert!(e.contains("other views than the default"), "{e}");
    // A clobbered index names the command that rebuilds it.
    write(&d, "run/index/index.bin", "{}");
    let (rc, _, err) = pairlift(
        &d,
        &[
            "lift",
            "--run",
            "run",
            "--annotations",
            "gap.json",
            "--out",
            "l.json",
        ],
    );
    assert!(rc == 2 && err.contains("pairlift lift index run"), "{err}");
    // A resume without --zarr says it removed the run's old store.
    ok(
        &d,
        &[
            "sample",
            "--annotations",
            "ann.json",
            "--seeds",
            "seed.json",
            "--chains",
            "1",
            "--steps",
            "10",
            "--warmup",
            "0",
            "--out",
            "rz",
            "--zarr",
        ],
    );
    assert!(d.join("rz/run.zarr").is_dir());
    let e = ok(&d, &["sample", "--resume", "rz", "--steps", "20"]);
    assert!(e.contains("run.zarr: removed"), "{e}");
    // A 250-character store name: its hidden temporary fits the file system.
    let long = format!("{}.zarr", "z".repeat(245));
    ok(&d, &["convert", "run", "-o", &long]);
    assert!(d.join(&long).is_dir());
    let _ = std::fs::remove_dir_all(&d);
}
