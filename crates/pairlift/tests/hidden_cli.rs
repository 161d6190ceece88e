//! Annotations with hidden joints (issue 16, docs/SPEC.md 5a): sampled and scored end to end,
//! and the bad cases refused with a clear message.

mod common;

use pairlift_core::knowledge::TORSO;
use pairlift_core::skeleton::NJ;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-hidden-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The demo annotations with limb and head joints hidden in two of every three frames.
fn hidden_annotations(dir: &Path) -> (PathBuf, PathBuf, usize) {
    let (_, seed) = common::demo_inputs(dir);
    let mut seqs = pairlift::demo_annotations(1);
    let mut hidden = 0;
    for (s, seq) in seqs.iter_mut().enumerate() {
        for (f, fr) in seq.frames.iter_mut().enumerate() {
            if (s + f) % 3 != 0 {
                for j in [(s + f) % NJ, (3 * f + 5) % NJ] {
                    if !TORSO.contains(&j) {
                        fr.seen[f % 2][j] = false;
                        hidden += 1;
                    }
                }
            }
        }
    }
    assert!(hidden > 100, "{hidden} hidden here");
    // The demo's own missed joints count too.
    let hidden = seqs
        .iter()
        .flat_map(|s| &s.frames)
        .map(|f| f.hidden())
        .sum();
    let ann = dir.join("hidden.json");
    std::fs::write(&ann, pairlift_io::json::annotations_json(&seqs)).unwrap();
    (ann, seed, hidden)
}

#[test]
fn sample_and_score_take_hidden_joints() {
    let d = tmpdir("sample");
    let (ann, seed, hidden) = hidden_annotations(&d);
    assert!(hidden > 100, "{hidden}");
    let text = std::fs::read_to_string(&ann).unwrap();
    assert!(text.contains("\"version\":2") && text.contains("null"));
    let back = pairlift_io::json::read_annotations(&ann).unwrap();
    let n: usize = back
        .iter()
        .flat_map(|s| &s.frames)
        .map(|f| f.hidden())
        .sum();
    assert!(n > 0 && n <= hidden, "hidden joints read back: {n}");

    let out = d.join("run");
    let o = common::sample_cmd(&ann, &seed, &out)
        .args([
            "--chains", "2", "--steps", "60", "--warmup", "10", "--views", "4",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(out.join("samples.npy")).unwrap();
    let floats: Vec<f32> = bytes[128..]
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    assert_eq!(floats.len(), 120 * 34 * 3);
    assert!(floats.iter().all(|x| x.is_finite()));
    let csv = std::fs::read_to_string(out.join("samples.csv")).unwrap();
    let ll: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(4).unwrap().parse().unwrap())
        .collect();
    assert!(ll.iter().all(|x| x.is_finite()), "log L finite");

    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(["score", "--annotations"])
        .arg(&ann)
        .arg("--pairs")
        .arg(&seed)
        .args(["--view", "0.1,1.5", "--exact"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    assert!(v["log_likelihood"].as_f64().unwrap().is_finite(), "{v}");

    // `seed` lifts an annotation with hidden joints (the prior places them).
    let hidden_frame = back
        .iter()
        .flat_map(|s| s.frames.iter().map(move |f| (s, f)))
        .find(|(_, f)| f.hidden() > 0)
        .unwrap();
    let seed_out = d.join("seed-out.json");
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(["seed", "--annotations"])
        .arg(&ann)
        .args(["--sequence", &hidden_frame.0.name, "--frame"])
        .arg(hidden_frame.1.frame.to_string())
        .arg("--out")
        .arg(&seed_out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lifted = pairlift_io::json::read_posepairs(&seed_out).unwrap();
    assert!(lifted[0].0.iter().all(|p| p.is_finite()));

    // `lift` explains them by retrieval over what is seen, and names the hidden joints.
    let lifted = d.join("lifted.json");
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(["lift", "--run"])
        .arg(&out)
        .arg("--annotations")
        .arg(&ann)
        .arg("--out")
        .arg(&lifted)
        .args(["--views", "8"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&lifted).unwrap()).unwrap();
    let frames = doc["lift"]["frames"].as_array().unwrap();
    let total: usize = back.iter().map(|s| s.frames.len()).sum();
    assert_eq!(frames.len(), total);
    let with_hidden: Vec<_> = frames
        .iter()
        .filter(|f| f.get("hidden").is_some())
        .collect();
    assert_eq!(
        with_hidden.len(),
        back.iter()
            .flat_map(|s| &s.frames)
            .filter(|f| f.hidden() > 0)
            .count()
    );
    assert!(with_hidden.iter().all(|f| {
        f["explanations"][0]["d_I"].as_f64().unwrap().is_finite()
            && !f["hidden"].as_array().unwrap().is_empty()
    }));

    // Dissimilarities defined over all 34 points refuse such annotations.
    let o = common::sample_cmd(&ann, &seed, &d.join("cart"))
        .args(["--steps", "5", "--dissimilarity", "cartesian"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("hidden joints"),
        "{err}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// One frame's JSON with `persons` and optional extra members, in a version-`v` file.
fn file(v: u32, persons: &str, extra: &str) -> String {
    format!(
        r#"{{"format":"pairlift.annotations2d","version":{v},"skeleton":"h36m17","sequences":[{{"name":"c","frames":[{{"frame":3,"persons":{persons}{extra}}}]}}]}}"#
    )
}

fn person(dx: f64, hide: &[usize]) -> String {
    let pts: Vec<String> = (0..NJ)
        .map(|k| {
            if hide.contains(&k) {
                "null".to_string()
            } else {
                format!("[{},{}]", dx + (k % 5) as f64 * 7.0, 100.0 + k as f64 * 9.0)
            }
        })
        .collect();
    format!("[{}]", pts.join(","))
}

#[test]
fn bad_hidden_joints_are_clear_errors() {
    let d = tmpdir("bad");
    let all: Vec<usize> = (0..NJ).collect();
    let two = |a: &str, b: &str| format!("[{a},{b}]");
    let conf = |x: f64| {
        let l: Vec<String> = (0..NJ).map(|_| format!("{x}")).collect();
        format!(r#","confidence":[[{0}],[{0}]]"#, l.join(","))
    };
    let cases = [
        (
            file(2, &two(&person(0.0, &all), &person(40.0, &all)), ""),
            "every joint is hidden",
        ),
        (
            file(2, &two(&person(0.0, &[]), &person(40.0, &all)), ""),
            "person 1 is hidden whole",
        ),
        (
            file(2, &two(&person(0.0, &[]), &person(40.0, &[])), &conf(1.5)),
            "confidence 1.5 is outside [0, 1]",
        ),
        (
            file(1, &two(&person(0.0, &[7]), &person(40.0, &[])), ""),
            "a hidden joint (null) needs \"version\": 2",
        ),
        (
            file(2, &two(&person(0.0, &[1]), &person(40.0, &[])), ""),
            "person 0's r_hip is hidden: the torso",
        ),
    ];
    for (k, (text, want)) in cases.iter().enumerate() {
        let p = d.join(format!("bad{k}.json"));
        std::fs::write(&p, text).unwrap();
        let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
            .args(["score", "--annotations"])
            .arg(&p)
            .arg("--pairs")
            .arg(d.join("none.json"))
            .args(["--view", "0.1,1.5"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "case {k} accepted");
        assert!(
            err.contains(want) && err.contains(&format!("bad{k}.json")),
            "case {k}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    std::fs::remove_dir_all(&d).unwrap();
}
