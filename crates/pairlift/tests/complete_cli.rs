//! `pairlift complete` end to end (issue 16): 2D annotations with hidden joints filled in from
//! a run, on the demo and on the PoseTrack fixture; bad input refused without writing.

mod common;

use pairlift_core::skeleton::NJ;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-complete-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn pairlift(args: &[&std::ffi::OsStr]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(args)
        .output()
        .unwrap();
    let mut msg = String::from_utf8_lossy(&o.stderr).into_owned();
    msg.push_str(&String::from_utf8_lossy(&o.stdout));
    (o.status.success(), msg)
}

/// `pairlift complete --run RUN FLAG INPUT --out OUT EXTRA...`.
fn complete(
    run: &Path,
    flag: &str,
    input: &Path,
    out: &Path,
    extra: &[&std::ffi::OsStr],
) -> (bool, String) {
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "complete".as_ref(),
        "--run".as_ref(),
        run.as_os_str(),
        flag.as_ref(),
        input.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ];
    args.extend_from_slice(extra);
    pairlift(&args)
}

/// A small demo run (2 chains x 100 steps) in `dir`/run.
fn demo_run(dir: &Path) -> PathBuf {
    let (ann, seed) = common::demo_inputs(dir);
    let run = dir.join("run");
    let o = common::sample_cmd(&ann, &seed, &run)
        .args([
            "--chains", "2", "--steps", "100", "--warmup", "10", "--views", "4",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    run
}

/// Runs `complete` on `ann` and checks its outputs against the input.
fn complete_and_check(run: &Path, ann: &Path, d: &Path) -> serde_json::Value {
    let (out, pts) = (d.join("completed.json"), d.join("filled.json"));
    let (ok, msg) = complete(
        run,
        "--annotations",
        ann,
        &out,
        &[
            "--points-out".as_ref(),
            pts.as_os_str(),
            "--nearest".as_ref(),
            "20".as_ref(),
            "--force".as_ref(),
        ],
    );
    assert!(ok, "{msg}");
    let input = pairlift_io::json::read_annotations(ann).unwrap();
    let filled = pairlift_io::json::read_annotations(&pts).unwrap();
    let pairs = pairlift_io::json::read_posepairs(&out).unwrap();
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let frames = doc["complete"]["frames"].as_array().unwrap();
    let n: usize = input.iter().map(|s| s.frames.len()).sum();
    assert_eq!((pairs.len(), frames.len()), (n, n));
    assert!(pairs.iter().all(|p| p.0.iter().all(|x| x.is_finite())));
    for (a, b) in input
        .iter()
        .flat_map(|s| &s.frames)
        .zip(filled.iter().flat_map(|s| &s.frames))
    {
        assert_eq!(a.frame, b.frame);
        assert_eq!(b.hidden(), 0, "every joint filled");
        for p in 0..2 {
            for j in 0..NJ {
                if a.seen[p][j] {
                    assert_eq!(a.persons[p][j], b.persons[p][j], "seen points kept");
                } else {
                    assert!(b.persons[p][j].is_finite());
                }
            }
        }
    }
    let hidden: usize = input
        .iter()
        .flat_map(|s| &s.frames)
        .map(|f| f.hidden())
        .sum();
    let listed: usize = frames
        .iter()
        .map(|f| f["filled"].as_array().unwrap().len())
        .sum();
    assert_eq!(listed, hidden);
    doc
}

#[test]
fn complete_fills_hidden_joints_of_demo_and_posetrack() {
    let d = tmpdir("demo");
    let run = demo_run(&d);
    // Demo annotations with a forearm of person B hidden in every other frame.
    let mut seqs = pairlift::demo_annotations(1);
    for seq in &mut seqs {
        for (f, fr) in seq.frames.iter_mut().enumerate() {
            if f % 2 == 0 {
                fr.seen[1][pairlift_core::skeleton::joint::L_ELBOW] = false;
                fr.seen[1][pairlift_core::skeleton::joint::L_WRIST] = false;
            }
        }
    }
    let ann = d.join("gapped.json");
    std::fs::write(&ann, pairlift_io::json::annotations_json(&seqs)).unwrap();
    let doc = complete_and_check(&run, &ann, &d);
    assert_eq!(doc["complete"]["mode"], "annotations2d");
    assert_eq!(doc["complete"]["nearest"], 20);

    // The PoseTrack fixture: the frame with a missing left elbow, converted, then completed.
    if let Some(data) = pairlift_io::data::test_data("posetrack18-mmpose-testdata") {
        let pt = d.join("pt.json");
        let f = data.join("annotations/test_posetrack18_val.json");
        let (ok, msg) = pairlift(&[
            "convert".as_ref(),
            f.as_os_str(),
            "-o".as_ref(),
            pt.as_os_str(),
        ]);
        assert!(ok, "{msg}");
        let doc = complete_and_check(&run, &pt, &d);
        let filled = &doc["complete"]["frames"][0]["filled"];
        assert_eq!(
            filled,
            &serde_json::json!([[0, pairlift_core::skeleton::joint::L_ELBOW]])
        );
    }

    // 3D input (paper Fig. 12): the seed pair with person B's left forearm missing.
    let pair = pairlift_core::demo::couple(4.0);
    let (elbow, wrist) = (
        NJ + pairlift_core::skeleton::joint::L_ELBOW,
        NJ + pairlift_core::skeleton::joint::L_WRIST,
    );
    let pts: Vec<serde_json::Value> = pair
        .0
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if k == elbow || k == wrist {
                serde_json::Value::Null
            } else {
                serde_json::json!([p.x, p.y, p.z])
            }
        })
        .collect();
    let doc = serde_json::json!({"format": "pairlift.posepairs3d", "version": 2,
        "skeleton": "h36m17", "units": "m", "pairs": [pts]});
    let gapped3 = d.join("gapped3.json");
    std::fs::write(&gapped3, doc.to_string()).unwrap();
    let out3 = d.join("completed3.json");
    let (ok, msg) = complete(
        &run,
        "--pairs",
        &gapped3,
        &out3,
        &["--nearest".as_ref(), "10".as_ref()],
    );
    assert!(ok, "{msg}");
    let back = pairlift_io::json::read_posepairs(&out3).unwrap();
    assert_eq!(back.len(), 1);
    for k in 0..2 * NJ {
        if k == elbow || k == wrist {
            assert!(back[0].0[k].is_finite());
        } else {
            assert!(
                (back[0].0[k] - pair.0[k]).length() < 1e-6,
                "seen joint {k} kept"
            );
        }
    }
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out3).unwrap()).unwrap();
    assert_eq!(doc["complete"]["mode"], "pairs3d");
    assert_eq!(
        doc["complete"]["pairs"][0]["filled"],
        serde_json::json!([
            [1, pairlift_core::skeleton::joint::L_ELBOW],
            [1, pairlift_core::skeleton::joint::L_WRIST]
        ])
    );
    // --points-out is 2D only.
    let (ok, msg) = complete(
        &run,
        "--pairs",
        &gapped3,
        &d.join("x.json"),
        &["--points-out".as_ref(), d.join("y.json").as_os_str()],
    );
    assert!(!ok && msg.contains("--annotations"), "{msg}");

    // Bad input: no output written, the reason named.
    std::fs::remove_file(d.join("completed.json")).unwrap();
    let bad = d.join("bad.json");
    std::fs::write(
        &bad,
        "{\"format\": \"pairlift.annotations2d\", \"version\": 2",
    )
    .unwrap();
    let out = d.join("completed.json");
    let (ok, msg) = complete(&run, "--annotations", &bad, &out, &[]);
    assert!(!ok && msg.contains("bad.json"), "{msg}");
    assert!(!out.exists());
    let (ok, msg) = complete(
        &run,
        "--annotations",
        &ann,
        &out,
        &["--nearest".as_ref(), "100000".as_ref()],
    );
    assert!(
        !ok && msg.contains("--nearest 100000 is more than"),
        "{msg}"
    );
    assert!(!out.exists());
    std::fs::remove_dir_all(&d).unwrap();
}
