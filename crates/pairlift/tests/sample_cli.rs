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
        .args([
            "--frame",
            "1200",
            "--out",
            out.to_str().unwrap(),
            "--chains",
            "3",
            "--steps",
            "60",
            "--block",
            "20",
            "--views",
            "8",
        ])
        .args(extra)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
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
    assert!(run["diagnostics"]["root_distance"]["split_rhat"].is_number());
}

#[test]
fn resume_equals_uninterrupted_even_after_a_kill() {
    let Some((ann, data)) = knowledge() else {
        return;
    };
    let (full, cut) = (tmp("full"), tmp("cut"));
    assert!(sample(&ann, &data, &full, &[]).0);
    let (ok, err) = sample(&ann, &data, &cut, &["--interrupt-after-blocks", "1"]);
    assert!(ok, "{err}");
    assert!(err.contains("interrupted"), "{err}");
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
    // Every joint on one spot: more than 8 invalid joints, and no local frame.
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
        !o.status.success()
            && err.contains("density zero")
            && err.contains("joints break their limits"),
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
