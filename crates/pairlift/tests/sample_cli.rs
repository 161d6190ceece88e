//! `pairlift sample` end to end: truncation, determinism across threads, resume after an
//! interruption (and after a kill that left partial writes).

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-sample-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A 200-annotation salsa knowledge base, or None (data absent). Built once for all tests of
/// this binary: they run in parallel, and each building its own under one name raced.
fn knowledge() -> Option<(PathBuf, PathBuf)> {
    static KB: std::sync::OnceLock<Option<(PathBuf, PathBuf)>> = std::sync::OnceLock::new();
    KB.get_or_init(|| {
        let data = pairlift_io::data::test_data("cmu-salsa")?;
        let out = tmp("kb");
        let st = bin()
            .args([
                "prepare",
                "salsa",
                "--data",
                data.to_str()?,
                "--out",
                out.to_str()?,
                "--clips",
                "10",
                "--gt",
                "20",
            ])
            .status()
            .unwrap();
        assert!(st.success());
        Some((out.join("annotations.json"), data))
    })
    .clone()
}

fn sample(ann: &Path, data: &Path, out: &Path, extra: &[&str]) -> (bool, String) {
    let (code, err) = sample_status(ann, data, out, extra);
    (code == Some(0), err)
}

/// The exit code of an interrupted run (documented in `pairlift sample --help`).
const INTERRUPTED: Option<i32> = Some(130);

fn sample_status(ann: &Path, data: &Path, out: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let a = data.join("60/60_01_scaled.bvh");
    let b = data.join("61/61_01_scaled.bvh");
    let o = bin()
        .args([
            "sample",
            "--annotations",
            ann.to_str().unwrap(),
            "--bvh",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
        ])
        .args(["--frame", "1200", "--out", out.to_str().unwrap()])
        .args(
            [
                ["--chains", "3"],
                ["--steps", "60"],
                ["--block", "20"],
                ["--views", "8"],
                // Two blocks of warm-up (not recorded), so a resume crosses into sampling.
                ["--warmup", "40"],
            ]
            .iter()
            .filter(|d| !extra.contains(&d[0]))
            .flatten(),
        )
        .args(extra)
        .output()
        .unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into())
}

fn files(dir: &Path) -> (Vec<u8>, String) {
    (
        std::fs::read(dir.join("samples.npy")).unwrap(),
        std::fs::read_to_string(dir.join("samples.csv")).unwrap(),
    )
}

#[test]
fn output_is_identical_for_one_and_two_threads_and_truncated() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let (one, two) = (tmp("t1"), tmp("t2"));
    let (ok, err) = sample(&ann, &data, &one, &["--threads", "1"]);
    assert!(ok, "{err}");
    let (ok, err) = sample(&ann, &data, &two, &["--threads", "2"]);
    assert!(ok, "{err}");
    assert_eq!(
        files(&one),
        files(&two),
        "bit-identical output for 1 and 2 threads"
    );
    let (npy, csv) = files(&one);
    assert_eq!(
        npy.len(),
        128 + 180 * 34 * 3 * 4,
        "3 chains x 60 steps of float32 [34, 3]"
    );
    // Truncation: no recorded state below log f0 - log c.
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["status"], "complete");
    let f0: Vec<f64> = run["chains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["log_f0"].as_f64().unwrap())
        .collect();
    let mut accepted = 0;
    for line in csv.lines().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        let chain: usize = v[0].parse().unwrap();
        let lp: f64 = v[5].parse().unwrap();
        assert!(
            lp >= f0[chain] - 100f64.ln() - 1e-9,
            "chain {chain}: {lp} below f0/c"
        );
        accepted += (v[2] == "1") as usize;
    }
    assert!(accepted > 0, "the chains move");
    let d = &run["diagnostics"]["root_distance"];
    for k in ["rhat", "split_rhat", "bulk_ess", "tail_ess"] {
        assert!(d[k].is_number(), "diagnostics.root_distance.{k}: {d}");
    }
}

#[test]
fn resume_equals_uninterrupted_even_after_a_kill() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let (full, cut) = (tmp("full"), tmp("cut"));
    assert!(sample(&ann, &data, &full, &[]).0);
    let (code, err) = sample_status(&ann, &data, &cut, &["--interrupt-after-blocks", "3"]);
    assert_eq!(code, INTERRUPTED, "{err}");
    assert!(
        err.contains("interrupted") && err.contains("--resume"),
        "{err}"
    );
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["status"], "interrupted");
    assert_eq!(run["samples"], 60);
    // A kill during the next block would leave rows the checkpoints do not know: add some.
    use std::io::Write;
    std::fs::OpenOptions::new()
        .append(true)
        .open(cut.join("samples.npy"))
        .unwrap()
        .write_all(&[7u8; 1000])
        .unwrap();
    std::fs::OpenOptions::new()
        .append(true)
        .open(cut.join("samples.csv"))
        .unwrap()
        .write_all(b"0,21,1,-3.0,-4.")
        .unwrap();
    let o = bin()
        .args(["sample", "--resume", cut.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        files(&full),
        files(&cut),
        "resumed run equals the uninterrupted one"
    );
    let o = bin()
        .args(["sample", "--resume", cut.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("complete"));
    // A second run into the same folder is refused, not overwritten.
    let (ok, err) = sample(&ann, &data, &full, &[]);
    assert!(!ok && err.contains("--resume"), "{err}");
}

#[test]
fn a_seed_of_density_zero_is_refused_and_leaves_no_folder() {
    let dir = tmp("badseed");
    std::fs::create_dir_all(&dir).unwrap();
    let ann = dir.join("ann.json");
    std::fs::write(
        &ann,
        pairlift::io::json::annotations_json(&pairlift::demo_annotations(1)),
    )
    .unwrap();
    // Every joint on one spot: refused as no pose-pair at all, before any sampling.
    let seed = dir.join("seed.json");
    let zero = pairlift::core::PosePair([glam::DVec3::ZERO; 34]);
    std::fs::write(&seed, pairlift::io::json::posepairs_json(&[zero])).unwrap();
    let out = dir.join("run");
    let o = bin()
        .args([
            "sample",
            "--annotations",
            ann.to_str().unwrap(),
            "--seeds",
            seed.to_str().unwrap(),
        ])
        .args(["--out", out.to_str().unwrap(), "--steps", "10"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("pair #0") && err.contains("all at one point"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    assert!(!out.exists(), "no half-made run folder is left");
}

#[test]
fn each_dissimilarity_samples_deterministically_and_is_recorded() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let mut outputs = Vec::new();
    for d in ["cartesian", "shape-context"] {
        let (a, b) = (tmp(&format!("{d}-1")), tmp(&format!("{d}-2")));
        for (out, threads) in [(&a, "1"), (&b, "2")] {
            let (ok, err) = sample(
                &ann,
                &data,
                out,
                &["--dissimilarity", d, "--threads", threads],
            );
            assert!(ok, "{d}: {err}");
        }
        assert_eq!(
            files(&a),
            files(&b),
            "{d}: bit-identical for 1 and 2 threads"
        );
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(a.join("run.json")).unwrap()).unwrap();
        assert_eq!(run["settings"]["dissimilarity"], d);
        assert_eq!(run["likelihood"]["dissimilarity"], d);
        outputs.push(files(&a).0);
    }
    assert_ne!(
        outputs[0], outputs[1],
        "the dissimilarity changes the chains"
    );
    let (ok, err) = sample(&ann, &data, &tmp("bad-d"), &["--dissimilarity", "euclid"]);
    assert!(
        !ok && err.contains("euclid") && err.contains("shape-context"),
        "{err}"
    );
}

/// Each sample's bone lengths, metres, by person and child joint, from samples.npy.
fn sample_bones(dir: &Path) -> Vec<[[f64; 17]; 2]> {
    let npy = std::fs::read(dir.join("samples.npy")).unwrap();
    let rows = (npy.len() - 128) / (34 * 3 * 4);
    (0..rows)
        .map(|r| {
            let at = |j: usize, c: usize| {
                let o = 128 + ((r * 34 + j) * 3 + c) * 4;
                f32::from_le_bytes(npy[o..o + 4].try_into().unwrap()) as f64
            };
            let mut out = [[0.0; 17]; 2];
            for (p, o) in out.iter_mut().enumerate() {
                for (c, l) in o.iter_mut().enumerate().skip(1) {
                    let par = pairlift_core::skeleton::parent(c);
                    let d: f64 = (0..3)
                        .map(|k| (at(p * 17 + c, k) - at(p * 17 + par, k)).powi(2))
                        .sum();
                    *l = d.sqrt();
                }
            }
            out
        })
        .collect()
}

/// run.json's skeleton of seed 0 (pairlift.skeleton), by person and child joint.
fn run_skeleton(dir: &Path) -> [[f64; 17]; 2] {
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    let sk = pairlift_io::json::skeleton_from_value(&dir.join("run.json"), &run["skeletons"][0])
        .unwrap();
    sk.lengths
}

#[test]
fn bones_stay_the_skeletons_in_every_state_and_sample() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    // The seed's own skeleton by default.
    let dir = tmp("bones");
    let (ok, err) = sample(&ann, &data, &dir, &[]);
    assert!(ok, "{err}");
    let sk = run_skeleton(&dir);
    let bones = sample_bones(&dir);
    assert_eq!(bones.len(), 180);
    let worst = bones
        .iter()
        .flat_map(|b| (0..2).flat_map(move |p| (1..17).map(move |c| (b[p][c] - sk[p][c]).abs())))
        .fold(0.0, f64::max);
    // float32 positions of about a metre: a bone's length is exact to a few 1e-7 m.
    assert!(worst < 1e-6, "bone length off by {worst} m in samples.npy");
    // Every state (the checkpoints' theta, chain coordinates) carries the skeleton to 1e-9 m.
    let commit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint/commit.json")).unwrap())
            .unwrap();
    for cp in commit["chains"].as_array().unwrap() {
        let theta: Vec<f64> = serde_json::from_value(cp["theta"].clone()).unwrap();
        for p in 0..2 {
            for c in 1..17 {
                let l = theta[p * 54 + pairlift_core::pose::bone_offset(c) + 2];
                assert!(
                    (l - sk[p][c]).abs() < 1e-9,
                    "person {p} bone {c}: {l} vs {}",
                    sk[p][c]
                );
            }
        }
    }

    // A skeleton the user gives: the seed is refit to it, and samples keep it.
    let mut given = sk;
    given[1][12] = 0.31; // B's left upper arm
    given[0][2] = 0.47; // A's right thigh
    let file = dir.with_extension("skeleton.json");
    let v = pairlift_io::json::skeleton_value(&pairlift_core::pose::Skeleton { lengths: given });
    std::fs::write(&file, v.to_string()).unwrap();
    let dir2 = tmp("bones-given");
    let (ok, err) = sample(&ann, &data, &dir2, &["--skeleton", file.to_str().unwrap()]);
    assert!(ok, "{err}");
    for b in sample_bones(&dir2) {
        assert!((b[1][12] - 0.31).abs() < 1e-6 && (b[0][2] - 0.47).abs() < 1e-6);
    }

    // The paper's translation along the bone, kept within the stated tolerance.
    let dir3 = tmp("bones-tol");
    let (ok, err) = sample(&ann, &data, &dir3, &["--bone-tolerance", "0.01"]);
    assert!(ok, "{err}");
    let moved = sample_bones(&dir3)
        .iter()
        .flat_map(|b| (0..2).flat_map(move |p| (1..17).map(move |c| (b[p][c] - sk[p][c]).abs())))
        .fold(0.0, f64::max);
    assert!(
        moved > 1e-4 && moved <= 0.01 + 1e-6,
        "bones moved by {moved} m"
    );

    // A bad skeleton file is named with the place.
    let bad = dir.with_extension("bad-skeleton.json");
    std::fs::write(
        &bad,
        r#"{"format": "pairlift.skeleton", "version": 1, "units": "m", "persons": [{}, {}]}"#,
    )
    .unwrap();
    let (ok, err) = sample(
        &ann,
        &data,
        &tmp("bones-bad"),
        &["--skeleton", bad.to_str().unwrap()],
    );
    assert!(
        !ok && err.contains("bad-skeleton.json") && err.contains("persons[0]"),
        "{err}"
    );
    for d in [&dir, &dir2, &dir3] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_format_1_run_folder_is_refused_by_resume_with_the_reason() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let dir = tmp("v1");
    let (code, err) = sample_status(&ann, &data, &dir, &["--interrupt-after-blocks", "3"]);
    assert_eq!(code, INTERRUPTED, "{err}");
    let p = dir.join("run.json");
    let mut run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    run["version"] = serde_json::json!(1);
    std::fs::write(&p, run.to_string()).unwrap();
    let o = bin()
        .args(["sample", "--resume", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("run format 1")
            && err.contains("cannot continue")
            && err.contains("view, lift and eval"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_move_type_runs_reports_and_is_deterministic_across_threads() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let moves = [
        // The max target's moves (sampler v2); the latent target has a test of its own.
        "--target",
        "max",
        "--clip-every",
        "3",
        "--jump-every",
        "7",
        "--jump-pool",
        "8",
        "--lifted-starts",
        "--refine-seed",
        "300",
        "--threads",
    ];
    let (one, two, every) = (tmp("moves1"), tmp("moves2"), tmp("moves-exhaustive"));
    let (ok, err) = sample(&ann, &data, &one, &[&moves[..], &["1"]].concat());
    assert!(ok, "{err}");
    let (ok, err) = sample(&ann, &data, &two, &[&moves[..], &["2"]].concat());
    assert!(ok, "{err}");
    assert_eq!(files(&one), files(&two));
    // Every view searched to its best at every step: the same decisions, the same bytes.
    let (ok, err) = sample(
        &ann,
        &data,
        &every,
        &[&moves[..], &["2", "--exhaustive"]].concat(),
    );
    assert!(ok, "{err}");
    assert_eq!(files(&one), files(&every), "--exhaustive changes no sample");
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("run.json")).unwrap()).unwrap();
    let names: Vec<&str> = run["chains"][0]["moves"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["move"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["velocity", "clip", "jump", "view-kde", "view-local"]
    );
    for m in run["chains"][0]["moves"].as_array().unwrap() {
        assert!(m["proposed"].as_u64().unwrap() > 0, "{m}");
    }
    // The pool holds at least the seed.
    assert!(
        run["jump_pool"][0].as_u64().unwrap() >= 1,
        "{}",
        run["jump_pool"]
    );
    assert_eq!(run["settings"]["jump"]["lifted_starts"], true);
    assert_eq!(run["settings"]["refine_seed"], 300);
    assert_eq!(run["settings"]["velocity"]["d_star"], "contributing");
    assert_eq!(run["settings"]["exhaustive"], false);
    for d in [&one, &two, &every] {
        let _ = std::fs::remove_dir_all(d);
    }
}

fn resume_with(dir: &Path, extra: &[&str]) -> (Option<i32>, String) {
    let o = bin()
        .args(["sample", "--resume", dir.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stderr).into())
}

fn commit_of(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("checkpoint/commit.json")).unwrap()
}

#[test]
fn a_finished_run_extends_to_the_run_asked_for_that_long() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let (short, long) = (tmp("short"), tmp("long"));
    assert!(sample(&ann, &data, &short, &[]).0);
    let (ok, err) = sample(&ann, &data, &long, &["--steps", "100"]);
    assert!(ok, "{err}");
    // Complete: nothing to resume unless asked for more steps, and never fewer.
    let (code, err) = resume_with(&short, &[]);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("complete") && err.contains("--steps N"),
        "{err}"
    );
    let (code, err) = resume_with(&short, &["--steps", "50"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("would drop samples"), "{err}");
    let (code, err) = resume_with(&short, &["--steps", "100"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        files(&short),
        files(&long),
        "extended = asked for from the start"
    );
    assert_eq!(commit_of(&short), commit_of(&long));
    let run = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("run.json")).unwrap()).unwrap()
    };
    assert_eq!(run(&short)["settings"], run(&long)["settings"]);
    assert_eq!(run(&short)["samples"], 300);
    // Options that come from run.json are refused with --resume, not ignored.
    for opt in [["--chains", "5"], ["--views", "3"], ["--seed", "4"]] {
        let (code, err) = resume_with(&short, &opt);
        assert_eq!(code, Some(2), "{opt:?}");
        assert!(
            err.contains(opt[0]) && err.contains("--resume"),
            "{opt:?}: {err}"
        );
    }
    for d in [short, long] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_run_that_committed_nothing_starts_over_and_cut_files_are_refused() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let (full, dead) = (tmp("full2"), tmp("dead"));
    assert!(sample(&ann, &data, &full, &[]).0);
    // As if killed in its first block: run.json and sample headers, no commit.
    let (code, err) = sample_status(&ann, &data, &dead, &["--interrupt-after-blocks", "1"]);
    assert_eq!(code, INTERRUPTED, "{err}");
    std::fs::remove_file(dead.join("checkpoint/commit.json")).unwrap();
    let (code, err) = resume_with(&dead, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("committed no samples"), "{err}");
    assert_eq!(files(&full), files(&dead));
    assert_eq!(commit_of(&full), commit_of(&dead));
    // A new run into such a folder starts over too (nothing in it to lose) ...
    std::fs::remove_file(dead.join("checkpoint/commit.json")).unwrap();
    let mut rj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dead.join("run.json")).unwrap()).unwrap();
    rj["samples"] = 0.into();
    std::fs::write(dead.join("run.json"), rj.to_string()).unwrap();
    // But a run whose commit is lost while run.json records its samples (run.json is written
    // after each commit) is never started over: that would discard them (issue 30).
    let lost = tmp("lost");
    let _ = std::fs::remove_dir_all(&lost);
    std::fs::create_dir_all(lost.join("checkpoint")).unwrap();
    for f in ["run.json", "samples.npy", "samples.csv"] {
        std::fs::copy(full.join(f), lost.join(f)).unwrap();
    }
    let before = files(&lost);
    let (code, err) = resume_with(&lost, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("commit.json is missing") && err.contains("restore"),
        "{err}"
    );
    assert_eq!(files(&lost), before, "a refused resume writes nothing");
    let _ = std::fs::remove_dir_all(&lost);
    let (ok, err) = sample(&ann, &data, &dead, &[]);
    assert!(ok && err.contains("starting over"), "{err}");
    assert_eq!(files(&full), files(&dead));
    // ... but one into a folder holding a run is refused before any work.
    let (ok, err) = sample(&ann, &data, &dead, &[]);
    assert!(
        !ok && err.contains("holds a run already") && err.contains("--resume"),
        "{err}"
    );
    // samples.npy cut by 5,000 bytes after an interruption: refused with the reason, not
    // zero-filled.
    let cut = tmp("npycut");
    let (code, err) = sample_status(&ann, &data, &cut, &["--interrupt-after-blocks", "4"]);
    assert_eq!(code, INTERRUPTED, "{err}");
    let npy = cut.join("samples.npy");
    let bytes = std::fs::read(&npy).unwrap();
    std::fs::write(&npy, &bytes[..bytes.len() - 5000]).unwrap();
    let (code, err) = resume_with(&cut, &[]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("samples.npy") && err.contains("was cut"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(&npy).unwrap().len(),
        bytes.len() - 5000,
        "left as it was"
    );
    for d in [full, dead, cut] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_run_says_when_its_samples_are_not_to_be_trusted() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let dir = tmp("warn");
    let warnings = |extra: &[&str]| {
        let _ = std::fs::remove_dir_all(&dir);
        let (ok, err) = sample(&ann, &data, &dir, extra);
        assert!(ok, "{err}");
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
        let w: Vec<String> = serde_json::from_value(run["warnings"].clone()).unwrap();
        for w in &w {
            assert!(err.contains(&format!("warning: {w}")), "{err}");
        }
        (w, err)
    };
    // 3 chains of 60 steps have not mixed: the rank R-hat says so. Progress lines (stderr is
    // not a terminal here) come at the rate asked for, none at the default 30 s.
    let (w, err) = warnings(&["--progress-every", "0.000001"]);
    assert!(w.iter().any(|w| w.starts_with("R-hat")), "{w:?}");
    let lines = err.lines().filter(|l| l.contains(" steps (")).count();
    assert!(lines >= 5, "one progress line a block: {err}");
    let (_, err) = warnings(&[]);
    assert!(!err.contains(" steps ("), "{err}");
    // Proposals 40 times too wide and no warm-up to shrink them: no pose move is accepted.
    let (w, _) = warnings(&["--width-scale", "40", "--warmup", "0"]);
    assert!(
        w.iter()
            .any(|w| w.starts_with("acceptance 0: chains 0, 1, 2")),
        "{w:?}"
    );
    let _ = std::fs::remove_dir_all(dir);
}

/// A run cut in its warm-up and resumed is the run made in one go, byte for byte (the demo's
/// annotations; the warm-up's adaptation carries any last-bit difference of the resumed state
/// into every later sample: before the view density was summed afresh, this failed).
#[test]
fn a_run_resumed_in_its_warm_up_equals_the_run_in_one_go() {
    let dir = tmp("warm-resume");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ann = dir.join("annotations.json");
    std::fs::write(
        &ann,
        pairlift::io::json::annotations_json(&pairlift::demo_annotations(1)),
    )
    .unwrap();
    let seeds = dir.join("seed.json");
    std::fs::write(
        &seeds,
        pairlift::io::json::posepairs_json(&[pairlift::core::demo::couple(4.0)]),
    )
    .unwrap();
    let run = |out: &Path, extra: &[&str]| {
        bin()
            .args(["sample", "--annotations", ann.to_str().unwrap()])
            .args([
                "--seeds",
                seeds.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .args([
                "--chains", "2", "--steps", "300", "--seed", "3", "--views", "2",
            ])
            .args(["--warmup", "500", "--block", "100"])
            .args(extra)
            .output()
            .unwrap()
    };
    let (whole, cut) = (dir.join("whole"), dir.join("cut"));
    assert!(run(&whole, &[]).status.success());
    for blocks in ["2", "4"] {
        let _ = std::fs::remove_dir_all(&cut);
        let o = run(&cut, &["--interrupt-after-blocks", blocks]);
        assert_eq!(
            o.status.code(),
            INTERRUPTED,
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let (code, err) = resume_with(&cut, &[]);
        assert_eq!(code, Some(0), "{err}");
        // Not assert_eq: a failure would print both folders' bytes.
        assert!(
            files(&whole) == files(&cut),
            "cut after warm-up block {blocks}: the resumed run differs from the one made in one go"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_latent_target_runs_every_move_records_its_annotations_and_resumes_bit_identically() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    // Every move of sampler v3 often, and few lifts (each costs a lift of an annotation).
    let moves = [
        "--target",
        "latent",
        "--reanchor-every",
        "4",
        "--annotation-jump-every",
        "3",
        "--jump-lifts",
        "12",
        "--reflect-every",
        "2",
        "--slide-every",
        "2",
        "--refine-seed",
        "200",
    ];
    let (one, two, cut) = (tmp("latent1"), tmp("latent2"), tmp("latent-cut"));
    let (ok, err) = sample(
        &ann,
        &data,
        &one,
        &[&moves[..], &["--threads", "1"]].concat(),
    );
    assert!(ok, "{err}");
    let (ok, err) = sample(
        &ann,
        &data,
        &two,
        &[&moves[..], &["--threads", "2"]].concat(),
    );
    assert!(ok, "{err}");
    assert_eq!(files(&one), files(&two), "the thread count changes nothing");
    let (code, err) = sample_status(
        &ann,
        &data,
        &cut,
        &[&moves[..], &["--interrupt-after-blocks", "3"]].concat(),
    );
    assert_eq!(code, INTERRUPTED, "{err}");
    let cp = std::fs::read_to_string(cut.join("checkpoint/commit.json")).unwrap();
    assert!(
        cp.contains("\"annotation\""),
        "the checkpoint holds a: {cp}"
    );
    let (code, err) = resume_with(&cut, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(
        files(&one),
        files(&cut),
        "the resumed run equals the whole run"
    );

    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("run.json")).unwrap()).unwrap();
    assert_eq!(run["settings"]["target"], "latent");
    let moves: Vec<(&str, u64)> = run["chains"][0]["moves"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| (m["move"].as_str().unwrap(), m["proposed"].as_u64().unwrap()))
        .collect();
    for name in [
        "velocity",
        "view-local",
        "annotation-local",
        "annotation-reanchor",
        "depth-slide",
    ] {
        assert!(
            moves.iter().any(|m| m.0 == name && m.1 > 0),
            "{name} never proposed: {moves:?}"
        );
    }
    assert!(
        moves.iter().any(|m| m.0.starts_with("reflect-") && m.1 > 0),
        "{moves:?}"
    );
    assert!(moves.iter().any(|m| m.0 == "annotation-jump"), "{moves:?}");
    // Runs say what travelled: moves that moved the pose 0.05 m or more are among the accepted,
    // and each chain's D_C from its seed is in run.json and the end-of-run lines.
    let mut far = 0;
    for c in run["chains"].as_array().unwrap() {
        for m in c["moves"].as_array().unwrap() {
            let (a, f) = (
                m["accepted"].as_u64().unwrap(),
                m["moved_far"].as_u64().unwrap(),
            );
            assert!(f <= a, "{m}");
            let name = m["move"].as_str().unwrap();
            if !(name.starts_with("reflect-") || name == "annotation-jump") {
                assert_eq!(f, 0, "only reflections and jumps count: {m}");
            }
            far += f;
        }
    }
    assert!(far > 0, "no reflection or jump moved the pose 0.05 m");
    let travel = run["diagnostics"]["distance_from_seed_m"]
        .as_array()
        .unwrap();
    for t in travel {
        let (last, max) = (
            t["d_c_last"].as_f64().unwrap(),
            t["d_c_max"].as_f64().unwrap(),
        );
        assert!(last > 0.0 && last <= max, "{t}");
    }
    for c in 0..2 {
        assert!(
            err.contains(&format!("chain {c}: ")) && err.contains("D_C from the seed"),
            "{err}"
        );
    }
    assert!(
        err.contains("reflections ") && err.contains("moved >= 0.05 m"),
        "{err}"
    );
    let names = run["inputs"]["sequences"].as_array().unwrap();
    // samples.csv names each draw's annotation, its sequence and frame, and its view.
    let (_, csv) = files(&one);
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "chain,step,accepted,log_prior,log_likelihood,log_posterior,annotation,sequence,frame,\
         view_psi,view_phi"
    );
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 11, "{line}");
        let seq: usize = f[7].parse().unwrap();
        assert!(seq < names.len(), "{line}");
        let _: i64 = f[8].parse().unwrap();
        let phi: f64 = f[10].parse().unwrap();
        assert!(phi.is_finite(), "{line}");
    }
    // SPEC 6b's difference at the run's draws: the sum over annotations is at least the max.
    let o = bin()
        .args([
            "eval",
            "latent",
            "--run",
            one.to_str().unwrap(),
            "--draws",
            "30",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(text.contains("30 draws of 180"), "{text}");
    let median: f64 = text
        .split("median ")
        .nth(1)
        .and_then(|t| t.split(',').next())
        .and_then(|t| t.parse().ok())
        .unwrap_or(f64::NAN);
    assert!(median >= 0.0, "{text}");
    for d in [&one, &two, &cut] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn moves_of_the_max_target_are_refused_with_the_latent_target() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let out = tmp("latent-clip");
    let (ok, err) = sample(
        &ann,
        &data,
        &out,
        &["--target", "latent", "--clip-every", "3"],
    );
    assert!(
        !ok && err.contains("--clip-every") && err.contains("--target max"),
        "{err}"
    );
    assert!(!out.exists(), "nothing written");
}
