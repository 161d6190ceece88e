//! `pairlift prepare salsa` (paper sec. 6, SPEC 9): the ground truth, the clip knowledge base,
//! its stored true views and its oracle set, checked against the takes themselves; held-out
//! takes; bad inputs.

mod common;

use pairlift_core::PosePair;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::skeleton::NJ;
use pairlift_core::synth::{Pixels, render_clip};
use pairlift_core::view::View;
use pairlift_io::json::{read_annotations, read_posepairs};
use pairlift_io::salsa::load_takes;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn run(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(args)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("pairlift-prepare-{name}-{}", std::process::id()))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn held_out_data_match_their_takes_and_views() {
    let Some(data) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let out = tmp("held-out");
    let (ok, msg) = run(&[
        "prepare",
        "salsa",
        "--data",
        s(&data),
        "--out",
        s(&out),
        "--gt",
        "200",
        "--clips",
        "6",
        "--clip-len",
        "8",
        "--kb-takes",
        "01",
        "--gt-takes",
        "02",
        "--seed",
        "3",
    ]);
    assert!(ok, "{msg}");
    let takes = load_takes(&data, &["01".into(), "02".into()]).unwrap();
    // Ground truth: 200 frames of take 02 only, every one with its pelvises < 1.0 m apart.
    let gt = read_posepairs(&out.join("ground_truth.json")).unwrap();
    assert_eq!(gt.len(), 200);
    for p in &gt {
        assert!((p.0[0] - p.0[NJ]).length() < 1.0);
        assert!(takes[1].pairs.contains(p), "from take 02");
    }
    // Knowledge base: 6 clips of 8 frames from take 01, each the projection of the take's frames
    // under its stored camera view, and its per-frame true views as stored.
    let ann = read_annotations(&out.join("annotations.json")).unwrap();
    assert_eq!(ann.len(), 6);
    KnowledgeBase::new(&ann).unwrap();
    let views: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("views.json")).unwrap()).unwrap();
    let mut behind = Vec::new();
    for (seq, clip) in ann.iter().zip(views["clips"].as_array().unwrap()) {
        assert_eq!(clip["sequence"], seq.name.as_str());
        assert_eq!(clip["take"], "01");
        let (first, stride) = (
            clip["first_mocap_frame"].as_u64().unwrap() as usize,
            clip["stride"].as_u64().unwrap() as usize,
        );
        let pairs: Vec<PosePair> = (0..8).map(|k| takes[0].pairs[first + k * stride]).collect();
        let cam = &clip["camera_view"];
        let v = View::new(cam["psi"].as_f64().unwrap(), cam["phi"].as_f64().unwrap());
        // The documented distribution: phi within 0.35 rad above the pair's horizon.
        assert!(
            (std::f64::consts::FRAC_PI_2 - v.phi) >= 0.0
                && std::f64::consts::FRAC_PI_2 - v.phi < 0.35
        );
        let r = render_clip(&pairs, v, Pixels::default(), 0).unwrap();
        assert_eq!(r.frames, seq.frames);
        behind.extend(pairs);
        for (t, w) in r.views.iter().zip(clip["views"].as_array().unwrap()) {
            assert!((t.psi - w["psi"].as_f64().unwrap()).abs() < 1e-12);
            assert!((t.phi - w["phi"].as_f64().unwrap()).abs() < 1e-12);
        }
    }
    // The oracle set (SPEC 8): exactly the mocap pose-pairs just seen to render the annotations,
    // one an annotation, in their order.
    let oracle = read_posepairs(&out.join("oracle.json")).unwrap();
    assert_eq!(oracle.len(), 6 * 8);
    assert_eq!(oracle, behind);
    let manifest: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("prepare.json")).unwrap()).unwrap();
    assert_eq!(manifest["oracle_pairs"], 48);
    assert!(
        manifest["view_distribution"]
            .as_str()
            .unwrap()
            .contains("U(0, 0.35)")
    );
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn prepare_refuses_bad_inputs_by_name() {
    let Some(data) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let out = tmp("bad");
    let d = s(&data);
    let cases: [(&[&str], &str); 4] = [
        (
            &["--kb-takes", "08"],
            "take \"08\" is not in the salsa data",
        ),
        (
            &["--gt-takes", "01", "--kb-takes", "01", "--gt", "100000"],
            "close frames (pelvises closer than --max-pelvis 1 m) in takes 01; ask for fewer with --gt",
        ),
        (
            &["--clip-len", "0"],
            "invalid value '0' for '--clip-len <CLIP_LEN>': must be at least 1",
        ),
        (
            &[
                "--kb-takes",
                "01",
                "--gt-takes",
                "01",
                "--gt",
                "10",
                "--clip-len",
                "3000",
            ],
            "no clip of 3000 close frames in takes 01",
        ),
    ];
    for (extra, want) in cases {
        let mut args = vec!["prepare", "salsa", "--data", d, "--out", s(&out)];
        args.extend(extra);
        let (ok, msg) = run(&args);
        assert!(!ok && msg.contains(want), "{extra:?}: {msg}");
    }
    let (ok, msg) = run(&[
        "prepare",
        "salsa",
        "--data",
        s(&data.join("60")),
        "--out",
        s(&out),
    ]);
    assert!(!ok && msg.contains("not a cmu-salsa folder"), "{msg}");
    let (ok, msg) = run(&["prepare", "posetrack", "--data", d, "--out", s(&out)]);
    assert!(!ok && msg.contains("unknown data set"), "{msg}");
    assert!(!out.exists(), "nothing written");
}
