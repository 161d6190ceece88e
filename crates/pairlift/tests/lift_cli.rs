//! `pairlift lift` end to end: explanations of every frame, the index built once and saved, a
//! stale index refused, bad input named; `pairlift lift eval --quick` on salsa and its table.

use pairlift_core::sampler::pair::Record;
use pairlift_io::run::RunFolder;
use std::path::{Path, PathBuf};
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
    (o.status.success(), text)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-lift-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Demo-couple frames as run records, from frame `from` on.
fn records(n: usize, from: usize) -> Vec<Record> {
    let frames = pairlift_core::demo::animation(8.0);
    (from..from + n)
        .map(|k| Record {
            chain: 0,
            step: k as u64,
            accepted: true,
            log_prior: 0.0,
            log_likelihood: 0.0,
            log_posterior: 0.0,
            joints: frames[k % frames.len()]
                .0
                .map(|p| [p.x as f32, p.y as f32, p.z as f32]),
            latent: None,
        })
        .collect()
}

/// A run of the demo couple's frames and the demo's annotations of the same couple.
fn demo_run(dir: &Path) -> (PathBuf, PathBuf) {
    let run_dir = dir.join("run");
    let mut f =
        RunFolder::create(pairlift_io::lock::WriterLock::acquire(&run_dir).unwrap()).unwrap();
    f.append(&records(240, 0)).unwrap();
    f.commit(&[]).unwrap();
    drop(f);
    let ann = dir.join("ann.json");
    let clips = pairlift::demo_annotations(3);
    std::fs::write(&ann, pairlift_io::json::annotations_json(&clips[..2])).unwrap();
    (run_dir, ann)
}

#[test]
fn lift_explains_every_frame_and_keeps_its_index() {
    let dir = tmp("demo");
    let (run_dir, ann) = demo_run(&dir);
    let out = dir.join("lifted.json");
    let bvh = dir.join("bvh");
    let args = [
        "lift",
        "--run",
        s(&run_dir),
        "--annotations",
        s(&ann),
        "--out",
        s(&out),
        "--top",
        "2",
        "--distinct",
        "0.05",
        "--views",
        "16",
        "--bvh-out",
        s(&bvh),
    ];
    let (ok, msg) = run(&args);
    assert!(ok, "{msg}");
    assert!(
        msg.contains("built"),
        "the first lift builds the index: {msg}"
    );
    assert!(run_dir.join("index/index.bin").is_file());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    // The output is a pose-pairs file the existing reader takes.
    let pairs = pairlift_io::json::read_posepairs(&out).unwrap();
    let frames = v["lift"]["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 60, "2 clips x 30 frames");
    let mut n = 0;
    for f in frames {
        let ex = f["explanations"].as_array().unwrap();
        assert!((1..=2).contains(&ex.len()));
        let d: Vec<f64> = ex.iter().map(|e| e["d_I"].as_f64().unwrap()).collect();
        assert!(d.iter().all(|x| x.is_finite() && *x >= 0.0) && d.windows(2).all(|w| w[0] <= w[1]));
        for e in ex {
            assert_eq!(e["pair"].as_u64().unwrap() as usize, n);
            n += 1;
        }
    }
    assert_eq!(n, pairs.len());
    assert_eq!(
        std::fs::read_dir(&bvh).unwrap().count(),
        2,
        "one BVH a sequence"
    );
    // The demo's annotations are of the couple in the run: they are explained closely.
    let best: Vec<f64> = frames
        .iter()
        .map(|f| f["explanations"][0]["d_I"].as_f64().unwrap())
        .collect();
    let mean = best.iter().sum::<f64>() / best.len() as f64;
    assert!(mean < 0.1, "mean best d_I {mean}");

    // Again: the saved index is read, the result is the same.
    let out2 = dir.join("lifted2.json");
    let mut args2 = args;
    args2[6] = s(&out2);
    let (ok, msg) = run(&args2);
    assert!(ok && !msg.contains("built"), "{msg}");
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(&out2).unwrap(),
        "deterministic"
    );

    // Other views than the index's: refused, and named.
    let lift_to = |extra: &[&str]| {
        let mut args = vec!["lift", "--run", s(&run_dir), "--annotations", s(&ann)];
        args.extend_from_slice(&["--out", s(&out2), "--force"]);
        args.extend_from_slice(extra);
        run(&args)
    };
    let (ok, msg) = lift_to(&["--views", "8"]);
    assert!(
        !ok && msg.contains("stale") && msg.contains("asked for 8"),
        "{msg}"
    );
    // More samples in the run: refused until rebuilt.
    let commit = pairlift_io::run::read_commit(&run_dir).unwrap();
    let mut f = RunFolder::reopen(
        pairlift_io::lock::WriterLock::acquire(&run_dir).unwrap(),
        &commit,
    )
    .unwrap();
    f.append(&records(10, 240)).unwrap();
    // Readers see committed rows only: rows appended but not committed change nothing.
    let (ok, msg) = lift_to(&[]);
    assert!(ok, "uncommitted rows are not read: {msg}");
    f.commit(&commit.chains).unwrap();
    drop(f);
    let (ok, msg) = lift_to(&[]);
    assert!(
        !ok && msg.contains("stale") && msg.contains("built over 240 samples, the run has 250"),
        "{msg}"
    );
    let (ok, msg) = run(&["lift", "index", s(&run_dir), "--views", "16"]);
    assert!(ok && msg.contains("\"samples\":250"), "{msg}");
    let (ok, msg) = lift_to(&[]);
    assert!(ok, "{msg}");
}

#[test]
fn lift_refuses_bad_input_by_name() {
    let dir = tmp("bad");
    let (run_dir, ann) = demo_run(&dir);
    let out = dir.join("o.json");
    let lift = |r: &Path, a: &Path, extra: &[&str]| {
        let mut args = vec![
            "lift",
            "--run",
            s(r),
            "--annotations",
            s(a),
            "--out",
            s(&out),
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    let (ok, msg) = lift(&dir.join("nope"), &ann, &[]);
    assert!(
        !ok && msg.contains("nope") && msg.contains("not a run folder"),
        "{msg}"
    );
    let empty_run = dir.join("empty");
    drop(RunFolder::create(pairlift_io::lock::WriterLock::acquire(&empty_run).unwrap()).unwrap());
    let (ok, msg) = lift(&empty_run, &ann, &[]);
    assert!(!ok && msg.contains("no samples"), "{msg}");
    let empty = dir.join("empty.json");
    std::fs::write(&empty, r#"{"format": "pairlift.annotations2d", "version": 1, "skeleton": "h36m17", "sequences": []}"#).unwrap();
    let (ok, msg) = lift(&run_dir, &empty, &[]);
    assert!(!ok && msg.contains("empty.json"), "{msg}");
    // A pose-pairs file given as annotations: the reader names the file and the field.
    let pp = dir.join("pairs.json");
    std::fs::write(
        &pp,
        pairlift_io::json::posepairs_json(&[pairlift_core::demo::couple(1.0)]),
    )
    .unwrap();
    let (ok, msg) = lift(&run_dir, &pp, &[]);
    assert!(
        !ok && msg.contains("pairs.json") && msg.contains("format"),
        "{msg}"
    );
    // A run folder given as the annotations, and annotations as the run.
    let (ok, msg) = lift(&ann, &ann, &[]);
    assert!(!ok && msg.contains("not a run folder"), "{msg}");
    let (ok, msg) = lift(&run_dir, &ann, &["--top", "0"]);
    assert!(!ok && msg.contains("--top"), "{msg}");
    // A corrupt index is named, not used.
    std::fs::create_dir_all(run_dir.join("index")).unwrap();
    std::fs::write(
        run_dir.join("index/index.bin"),
        b"pairlift.index\0\0\x01\x00",
    )
    .unwrap();
    let (ok, msg) = lift(&run_dir, &ann, &[]);
    assert!(
        !ok && msg.contains("index.bin") && msg.contains("truncated"),
        "{msg}"
    );
    assert!(!out.exists(), "nothing written on failure");
}

#[test]
fn quick_held_out_evaluation_writes_its_table() {
    let Some(data) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let dir = tmp("eval");
    let report = dir.join("lifting.md");
    let (ok, msg) = run(&[
        "lift",
        "eval",
        "--data",
        s(&data),
        "--out",
        s(&dir.join("work")),
        "--report",
        s(&report),
        "--quick",
    ]);
    assert!(ok, "{msg}");
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(md.starts_with("# Lifting on salsa, held out"));
    assert!(
        md.contains("Command: `pairlift lift eval")
            && md.contains("Machine:")
            && md.contains("git revision")
    );
    // The revision is the build's (build.rs), whatever folder the binary runs in.
    let head = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    match head {
        Some(h) => assert!(md.contains(&format!("git revision {h}")), "{h}: {md}"),
        None => eprintln!("SKIPPED: the revision check (not a git checkout)"),
    }
    let rows: Vec<&str> = md.lines().filter(|l| l.starts_with("| (")).collect();
    assert_eq!(
        rows.len(),
        6,
        "methods (a), (b), (c), (c*), (d), (d'): {md}"
    );
    for r in &rows {
        let cells: Vec<&str> = r.split('|').map(str::trim).collect();
        assert_eq!(cells.len(), 9, "{r}");
        assert_eq!(cells[2], "20 of 20", "{r}");
        let pair_mean: f64 = cells[3].parse().unwrap();
        assert!((0.0..1.0).contains(&pair_mean), "{r}");
    }
    // The floor: the test pairs themselves are found.
    let floor: Vec<&str> = rows[4].split('|').map(str::trim).collect();
    assert!(floor[4].parse::<f64>().unwrap() < 0.02, "{}", rows[4]);
    let recall: Vec<&str> = md
        .lines()
        .skip_while(|l| !l.starts_with("| shortlist"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert_eq!(recall.len(), 7, "{md}");
    assert!(
        dir.join("work/results.json").is_file() && dir.join("work/run/index/index.bin").is_file()
    );
}
