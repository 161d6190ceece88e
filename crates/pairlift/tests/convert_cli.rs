//! `pairlift convert` end to end: every format in and out, and the messages of bad inputs.

use pairlift_io::json::read_posepairs;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-convert-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pairlift(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn max_err(a: &Path, b: &Path) -> f64 {
    let (a, b) = (read_posepairs(a).unwrap(), read_posepairs(b).unwrap());
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(&b)
        .flat_map(|(p, q)| p.0.iter().zip(&q.0).map(|(x, y)| (*x - *y).length()))
        .fold(0.0, f64::max)
}

#[test]
fn help_shows_examples() {
    let (ok, out) = pairlift(&["convert", "--help"]);
    assert!(ok);
    assert!(
        out.contains("Examples:") && out.contains("pairlift convert samples.json -o samples.bvh"),
        "{out}"
    );
    assert!(out.contains("--min-confidence") && out.contains("--tracks"));
}

/// The demo couple as a pairlift.posepairs3d file, through `pairlift demo`'s library.
fn demo_pairs(dir: &Path) -> PathBuf {
    let p = dir.join("demo.json");
    let pairs = pairlift_core::demo::animation(1.0);
    std::fs::write(&p, pairlift_io::json::posepairs_json(&pairs)).unwrap();
    p
}

#[test]
fn pose_pairs_through_every_format() {
    let d = tmpdir("pairs");
    let src = demo_pairs(&d);
    let j = |n: &str| d.join(n);
    let (ok, out) = pairlift(&["convert", s(&src), "-o", s(&j("a.bvh")), "--fps", "25"]);
    assert!(ok, "{out}");
    assert!(
        out.contains("wrote") && out.contains("30 pose-pairs"),
        "{out}"
    );
    let text = std::fs::read_to_string(j("a.bvh")).unwrap();
    assert!(text.contains("Frame Time: 0.04000000"));
    assert!(pairlift(&["convert", s(&j("a.bvh")), "-o", s(&j("a.json"))]).0);
    assert!(max_err(&src, &j("a.json")) < 1e-4);
    // Two files, metres.
    let (ok, out) = pairlift(&[
        "convert",
        s(&src),
        "-o",
        s(&j("A.bvh")),
        "-o",
        s(&j("B.bvh")),
        "--bvh-unit",
        "m",
    ]);
    assert!(ok, "{out}");
    assert!(
        pairlift(&[
            "convert",
            s(&j("A.bvh")),
            s(&j("B.bvh")),
            "--bvh-unit",
            "m",
            "-o",
            s(&j("b.json"))
        ])
        .0
    );
    assert!(max_err(&src, &j("b.json")) < 1e-4);
    // numpy.
    for f in ["c.npy", "c.npz"] {
        let (ok, out) = pairlift(&["convert", s(&src), "-o", s(&j(f))]);
        assert!(ok, "{out}");
        assert!(pairlift(&["convert", s(&j(f)), "-o", s(&j("c.json")), "--force"]).0);
        assert!(max_err(&src, &j("c.json")) < 1e-6, "{f}");
    }
    // --to where the extension says nothing.
    assert!(pairlift(&["convert", s(&src), "-o", s(&j("x.out")), "--to", "npy"]).0);
    assert!(
        pairlift(&[
            "convert",
            s(&j("x.out")),
            "--from",
            "npy",
            "-o",
            s(&j("x.json"))
        ])
        .0
    );
}

#[test]
fn salsa_and_asf_amc_takes() {
    let Some(data) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let d = tmpdir("salsa");
    let (a, b) = (
        data.join("60/60_01_scaled.bvh"),
        data.join("61/61_01_scaled.bvh"),
    );
    let out = d.join("take.json");
    let (ok, msg) = pairlift(&["convert", s(&a), s(&b), "--mapping", "salsa", "-o", s(&out)]);
    assert!(ok, "{msg}");
    assert!(msg.contains("2242 pose-pairs"), "{msg}");
    let (ok, msg) = pairlift(&[
        "convert",
        s(&out),
        s(&b),
        "--mapping",
        "salsa",
        "-o",
        s(&d.join("x.bvh")),
    ]);
    assert!(
        !ok && msg.contains("give pose-pairs as one file, or two one-person files"),
        "{msg}"
    );
    // A BVH output keeps the take's 120 fps.
    let (ok, msg) = pairlift(&[
        "convert",
        s(&a),
        s(&b),
        "--mapping",
        "salsa",
        "-o",
        s(&d.join("t.bvh")),
    ]);
    assert!(ok, "{msg}");
    assert!(
        std::fs::read_to_string(d.join("t.bvh"))
            .unwrap()
            .contains("Frame Time: 0.00833300")
    );
    // Without --mapping, the salsa joints are not pairlift's.
    let (ok, msg) = pairlift(&["convert", s(&a), s(&b), "-o", s(&d.join("y.json"))]);
    assert!(!ok);
    assert!(
        msg.contains("not a BVH that pairlift wrote") && msg.contains("60_01_scaled.bvh"),
        "{msg}"
    );
    // The ASF/AMC lead with the BVH follow.
    let (asf, amc) = (data.join("asfamc/60.asf"), data.join("asfamc/60_01.amc"));
    let (ok, msg) = pairlift(&[
        "convert",
        s(&asf),
        s(&amc),
        s(&b),
        "--mapping",
        "salsa",
        "-o",
        s(&d.join("m.npz")),
    ]);
    assert!(ok, "{msg}");
    let (ok, msg) = pairlift(&["convert", s(&asf), s(&b), "-o", s(&d.join("none.npz"))]);
    assert!(
        !ok && msg.contains("an .asf input must be followed by its .amc"),
        "{msg}"
    );
    let (ok, msg) = pairlift(&["convert", s(&asf), s(&amc), "-o", s(&d.join("none.npz"))]);
    assert!(!ok && msg.contains("holds one person"), "{msg}");
}

#[test]
fn posetrack_frames_left_out_are_reported() {
    let Some(data) = pairlift_io::data::test_data("posetrack18-mmpose-testdata") else {
        return;
    };
    let d = tmpdir("posetrack");
    let f = data.join("annotations/test_posetrack18_val.json");
    let out = d.join("ann.json");
    // The frame missing a left elbow is kept with that joint hidden (issue 16; 0.2.0 left it
    // out, and with it every frame of the file).
    let (ok, msg) = pairlift(&["convert", s(&f), "-o", s(&out)]);
    assert!(ok, "{msg}");
    assert!(msg.contains("left out 2 (2 wrong person count)"), "{msg}");
    let ann = pairlift_io::json::read_annotations(&out).unwrap();
    assert_eq!(ann[0].name, "009473_mpii_test");
    assert!(!ann[0].frames[0].seen[0][pairlift_core::skeleton::joint::L_ELBOW]);
    std::fs::remove_file(&out).unwrap();
    // A file in which no frame has two persons: nothing is written.
    let kp: Vec<f64> = (0..17)
        .flat_map(|k| [10.0 * k as f64, 5.0 * k as f64, 1.0])
        .collect();
    let one = serde_json::json!({"images": [{"id": 1, "file_name": "a.jpg"}],
        "annotations": [{"image_id": 1, "keypoints": kp}],
        "categories": [{"id": 1, "name": "person", "keypoints": pairlift_io::keypoints::COCO17}]});
    let single = d.join("single.json");
    std::fs::write(&single, one.to_string()).unwrap();
    let (ok, msg) = pairlift(&["convert", s(&single), "-o", s(&out)]);
    assert!(!ok && msg.contains("no frame could be kept"), "{msg}");
    assert!(!out.exists(), "nothing written");
    let report = d.join("r.json");
    let (ok, msg) = pairlift(&[
        "convert",
        s(&f),
        "-o",
        s(&out),
        "--tracks",
        "3,10",
        "--report",
        s(&report),
    ]);
    assert!(ok, "{msg}");
    let ann = pairlift_io::json::read_annotations(&out).unwrap();
    assert_eq!(ann[0].name, "012834_mpii_test");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["kept"], 1);
    assert_eq!(r["left_out"].as_array().unwrap().len(), 2);
    let (ok, msg) = pairlift(&[
        "convert",
        s(&f),
        "-o",
        s(&d.join("t.json")),
        "--tracks",
        "3",
    ]);
    assert!(
        !ok && msg.contains("--tracks takes two different ids"),
        "{msg}"
    );
    let (ok, msg) = pairlift(&[
        "convert",
        s(&f),
        "-o",
        s(&d.join("a.npy")),
        "--tracks",
        "3,10",
    ]);
    assert!(
        !ok && msg.contains("pairlift.annotations2d JSON (.json) only"),
        "{msg}"
    );
}

#[test]
fn openpose_folder_to_annotations() {
    let d = tmpdir("openpose");
    let clip = d.join("clip");
    std::fs::create_dir_all(&clip).unwrap();
    // BODY_25 people: a standing figure at x0 (COCO-17 points placed at their BODY_25 slots).
    let person = |x0: f64| {
        let coco = [
            (0.0, 100.0),
            (5.0, 95.0),
            (-5.0, 95.0),
            (10.0, 98.0),
            (-10.0, 98.0),
            (20.0, 130.0),
            (-20.0, 130.0),
            (25.0, 170.0),
            (-25.0, 170.0),
            (27.0, 205.0),
            (-27.0, 205.0),
            (12.0, 210.0),
            (-12.0, 210.0),
            (13.0, 260.0),
            (-13.0, 260.0),
            (14.0, 310.0),
            (-14.0, 310.0),
        ];
        let mut b = vec![0.0; 75];
        for (k, &i) in pairlift_io::keypoints::BODY25_TO_COCO.iter().enumerate() {
            b[3 * i] = x0 + coco[k].0;
            b[3 * i + 1] = coco[k].1;
            b[3 * i + 2] = 0.9;
        }
        json!({"pose_keypoints_2d": b})
    };
    for n in 0..3 {
        let people = if n == 1 {
            vec![person(0.0)]
        } else {
            vec![person(0.0), person(100.0)]
        };
        std::fs::write(
            clip.join(format!("clip_{n:012}_keypoints.json")),
            json!({"version": 1.3, "people": people}).to_string(),
        )
        .unwrap();
    }
    let out = d.join("ann.json");
    let (ok, msg) = pairlift(&["convert", s(&clip), "-o", s(&out)]);
    assert!(ok, "{msg}");
    assert!(
        msg.contains("kept 2 frames") && msg.contains("clip frame 1: 1 person (2 needed)"),
        "{msg}"
    );
    let ann = pairlift_io::json::read_annotations(&out).unwrap();
    assert_eq!(
        ann[0].frames.iter().map(|f| f.frame).collect::<Vec<_>>(),
        [0, 2]
    );
    // A single OpenPose file is refused with a pointer to its folder.
    let (ok, msg) = pairlift(&[
        "convert",
        s(&clip.join("clip_000000000000_keypoints.json")),
        "-o",
        s(&d.join("single.json")),
    ]);
    assert!(
        !ok && msg.contains("an OpenPose file; convert its folder"),
        "{msg}"
    );
}

#[test]
fn bad_inputs_fail_cleanly_and_write_nothing() {
    let d = tmpdir("bad");
    let src = demo_pairs(&d);
    let out = d.join("out.json");
    let huge = d.join("huge.bvh");
    std::fs::write(
        &huge,
        "HIERARCHY\nROOT pelvis\n{\nOFFSET 0 0 0\nCHANNELS 1 Xposition\n}\nMOTION\nFrames: 4000000000\nFrame Time: 0.1\n1\n",
    )
    .unwrap();
    let cases: Vec<(Vec<String>, String)> = vec![
        (
            vec![s(&huge).into()],
            format!(
                "{}: line 10: the file ends after 1 frames; `Frames:` (line 8) says 4000000000",
                huge.display()
            ),
        ),
        (
            vec![
                s(&src).into(),
                "--to".into(),
                "npy".into(),
                "-o".into(),
                s(&d.join("x.json")).into(),
                "-o".into(),
                s(&d.join("y.json")).into(),
            ],
            "one output file, or two .bvh files".into(),
        ),
        (
            vec![s(&d.join("a.txt")).into()],
            "cannot tell the format from the extension \"txt\"".into(),
        ),
        (
            vec![s(&src).into(), "--mapping".into(), "nothing.toml".into()],
            "nor a mapping file that exists".into(),
        ),
    ];
    std::fs::write(d.join("a.txt"), "x").unwrap();
    for (mut args, want) in cases {
        if !args.iter().any(|a| a == "-o") {
            args.extend(["-o".into(), s(&out).into()]);
        }
        if want.contains("pose-pairs come from one file") {
            args.insert(1, s(&src).into());
        }
        let mut all = vec!["convert".to_string()];
        all.extend(args);
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let (ok, msg) = pairlift(&refs);
        assert!(!ok, "{refs:?}");
        assert!(msg.contains(&want), "{refs:?}:\n{msg}");
        assert!(msg.starts_with("error: "), "{msg}");
    }
    assert!(!out.exists());
    // A truncated .npy, and 2D with 3D.
    let npy = d.join("p.npy");
    assert!(pairlift(&["convert", s(&src), "-o", s(&npy)]).0);
    let bytes = std::fs::read(&npy).unwrap();
    std::fs::write(&npy, &bytes[..bytes.len() - 5]).unwrap();
    let (ok, msg) = pairlift(&["convert", s(&npy), "-o", s(&out)]);
    assert!(
        !ok && msg.contains("p.npy: data: shape (30, 34, 3) of <f4 needs 12240 bytes"),
        "{msg}"
    );
    let coco = d.join("coco.json");
    std::fs::write(&coco, json!({"images": [], "annotations": []}).to_string()).unwrap();
    let (ok, msg) = pairlift(&["convert", s(&src), s(&coco), "-o", s(&out)]);
    assert!(
        !ok && msg.contains("mix 3D pose-pairs and 2D keypoints"),
        "{msg}"
    );
    assert!(!out.exists());
}
