//! `pairlift score` end to end (SPEC 10) on annotations rendered from salsa frames.

mod common;

use pairlift_core::knowledge::Sequence;
use pairlift_core::synth::{Pixels, render_clip};
use pairlift_core::view::View;
use pairlift_io::json::{annotations_json, posepairs_json};
use serde_json::Value;
use std::path::PathBuf;
use std::process::Command;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-score-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pairlift(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn score_finds_the_annotation_each_pair_was_projected_to() {
    let Some(takes) = common::salsa() else { return };
    let pairs = &takes[0].1;
    // Two clips of 5 frames from take 01, each under its own camera.
    let views = [View::new(0.7, 1.45), View::new(-2.2, 1.35)];
    let mut seqs = Vec::new();
    let mut truth = Vec::new();
    for (c, (start, v)) in [(900usize, views[0]), (1500, views[1])]
        .into_iter()
        .enumerate()
    {
        let clip_pairs: Vec<_> = (0..5).map(|k| pairs[start + 4 * k]).collect();
        let clip = render_clip(&clip_pairs, v, Pixels::default(), 100).unwrap();
        truth.push((clip_pairs[2], clip.views[2], format!("clip-{c}")));
        seqs.push(Sequence {
            name: format!("clip-{c}"),
            frames: clip.frames,
        });
    }
    let dir = tmpdir("e2e");
    let ann = dir.join("ann.json");
    let pp = dir.join("pairs.json");
    std::fs::write(&ann, annotations_json(&seqs)).unwrap();
    std::fs::write(
        &pp,
        posepairs_json(&truth.iter().map(|t| t.0).collect::<Vec<_>>()),
    )
    .unwrap();
    for (k, (_, view, seq)) in truth.iter().enumerate() {
        let v = format!("--view={},{}", view.psi, view.phi);
        let (ok, out, err) = pairlift(&[
            "score",
            "--annotations",
            ann.to_str().unwrap(),
            "--pairs",
            pp.to_str().unwrap(),
            &v,
            "--view=-0.5,1.5",
            "--exact",
        ]);
        assert!(ok, "{err}");
        let lines: Vec<Value> = out
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2, "one line a pair");
        let me = &lines[k];
        let best = &me["views"][0];
        assert!(best["d_I"].as_f64().unwrap() < 1e-9, "{best}");
        assert_eq!(best["sequence"], seq.as_str());
        assert_eq!(best["frame"], 102);
        assert_eq!(me["views"][1]["psi"], -0.5);
        assert_eq!(me["n_invalid_joints"], 0);
        assert!(me["log_prior"].as_f64().unwrap() <= 0.0);
        assert!(me["penetration"].as_f64().unwrap() >= 0.0);
        let ll = me["log_likelihood"].as_f64().unwrap();
        // Two views: logsumexp of l_1 = 0 and l_2 <= 0, minus log 2.
        assert!(ll <= 1e-9 && ll >= -(2f64.ln()) - 1e-6 - 1e-9, "{ll}");
    }
}

#[test]
fn score_refuses_bad_input_clearly() {
    let dir = tmpdir("bad");
    let ann = dir.join("ann.json");
    std::fs::write(
        &ann,
        r#"{"format": "pairlift.annotations2d", "version": 1, "skeleton": "h36m17",
        "sequences": [{"name": "s", "frames": [{"frame": 3, "persons": [[]]}]}]}"#,
    )
    .unwrap();
    let pp = dir.join("pairs.json");
    std::fs::write(&pp, r#"{"format": "pairlift.posepairs3d", "version": 1, "skeleton": "h36m17", "units": "m", "pairs": []}"#).unwrap();
    let (ok, _, err) = pairlift(&[
        "score",
        "--annotations",
        ann.to_str().unwrap(),
        "--pairs",
        pp.to_str().unwrap(),
        "--view",
        "0,1.5",
    ]);
    assert!(!ok);
    assert!(
        err.contains("ann.json")
            && err.contains("sequence \"s\", frame 3")
            && err.contains("exactly two persons"),
        "{err}"
    );
    let (ok, _, err) = pairlift(&[
        "score",
        "--annotations",
        "/nonexistent.json",
        "--pairs",
        pp.to_str().unwrap(),
        "--view",
        "0,1.5",
    ]);
    assert!(!ok && err.contains("/nonexistent.json"), "{err}");
    let (ok, _, err) = pairlift(&[
        "score",
        "--annotations",
        ann.to_str().unwrap(),
        "--pairs",
        pp.to_str().unwrap(),
        "--view",
        "0;1.5",
    ]);
    assert!(!ok && err.contains("PSI,PHI"), "{err}");
    assert!(!err.contains("panicked"));
}
