//! Blender reads the BVH pairlift writes as pairlift means it: Debian's Blender, headless, imports
//! each file with its own importer (`tests/blender/bone_heads.py`), and every joint's bone head in
//! world space must be within 1 mm of the pose-pair at several frames. One-file and two-file
//! exports of a run's samples, the salsa round trip (BVH in, BVH out) and `lift --bvh-out`.
//! Skips with a message where Blender is absent; `PAIRLIFT_REQUIRE_BLENDER=1` (`.ci/run`) makes
//! that a failure.

use pairlift_core::skeleton::{NAMES, NJ, PosePair};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The tolerance of the issue: 1 mm.
const TOL_M: f64 = 1e-3;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-blender-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn blender() -> Option<()> {
    let ok = Command::new("blender")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        if std::env::var("PAIRLIFT_REQUIRE_BLENDER").is_ok_and(|v| v == "1") {
            panic!("blender is required (PAIRLIFT_REQUIRE_BLENDER=1): apt-get install blender");
        }
        eprintln!("SKIPPED: blender not found (apt-get install blender)");
        return None;
    }
    Some(())
}

/// Bone heads (file units) of each file at `frames`, as Blender's importer reads them.
fn heads(files: &[&Path], frames: &[usize]) -> Value {
    let out = files[0].with_extension("heads.json");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/blender/bone_heads.py");
    let frames: Vec<String> = frames.iter().map(|f| f.to_string()).collect();
    let o = Command::new("blender")
        .args(["-b", "--factory-startup", "--python-exit-code", "1", "-P"])
        .arg(&script)
        .arg("--")
        .arg(&out)
        .arg(frames.join(","))
        .args(files)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "blender failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
}

/// The largest distance, in metres, between Blender's bone heads of `file` and person `p` of the
/// pose-pairs at `frames`, joints named `prefix` + SPEC 1 name; in a file of `units` a metre.
fn worst(
    h: &Value,
    file: &Path,
    prefix: &str,
    pairs: &[PosePair],
    p: usize,
    frames: &[usize],
) -> f64 {
    let bones = &h[file.to_str().unwrap()];
    let mut worst = 0.0f64;
    for (j, joint) in NAMES.iter().enumerate() {
        let name = format!("{prefix}{joint}");
        let got = bones[&name]
            .as_array()
            .unwrap_or_else(|| panic!("{}: Blender has no bone {name}", file.display()));
        for (k, &f) in frames.iter().enumerate() {
            let v: Vec<f64> = serde_json::from_value(got[k].clone()).unwrap();
            let want = pairs[f].0[p * NJ + j] * 100.0; // centimetres, the export's unit
            let d = ((v[0] - want.x).powi(2) + (v[1] - want.y).powi(2) + (v[2] - want.z).powi(2))
                .sqrt()
                / 100.0;
            worst = worst.max(d);
        }
    }
    worst
}

fn run(args: &[&str]) {
    let o = bin().args(args).output().unwrap();
    assert!(
        o.status.success(),
        "pairlift {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A short run of the built-in demo (a fixed skeleton, sampler v2), and its annotations.
fn demo_run(dir: &Path) -> (PathBuf, PathBuf) {
    let (ann, seed, out) = (dir.join("ann.json"), dir.join("seed.json"), dir.join("run"));
    let clips = pairlift::demo_annotations(1);
    std::fs::write(&ann, pairlift_io::json::annotations_json(&clips)).unwrap();
    std::fs::write(
        &seed,
        pairlift_io::json::posepairs_json(&[pairlift_core::demo::couple(4.0)]),
    )
    .unwrap();
    run(&[
        "sample",
        "--annotations",
        s(&ann),
        "--seeds",
        s(&seed),
        "--out",
        s(&out),
        "--chains",
        "2",
        "--steps",
        "40",
        "--warmup",
        "20",
        "--views",
        "4",
    ]);
    (out, ann)
}

#[test]
fn blender_reads_exported_samples_within_a_millimetre() {
    if blender().is_none() {
        return;
    }
    let dir = tmp("samples");
    let (run_dir, _) = demo_run(&dir);
    let npy = run_dir.join("samples.npy");
    let pairs = pairlift_io::npy::read_pairs_npy(&npy).unwrap();
    let frames = [0, 37, pairs.len() - 1];
    let (one, a, b) = (dir.join("one.bvh"), dir.join("a.bvh"), dir.join("b.bvh"));
    run(&["convert", s(&npy), "-o", s(&one)]);
    run(&["convert", s(&npy), "-o", s(&a), "-o", s(&b)]);
    // Fixed bones: position channels on the roots alone (`pair` and each pelvis; each pelvis
    // of a two-file export).
    let text = std::fs::read_to_string(&one).unwrap();
    assert_eq!(text.matches("Xposition").count(), 3);
    assert_eq!(
        std::fs::read_to_string(&a)
            .unwrap()
            .matches("Xposition")
            .count(),
        1
    );
    let h = heads(&[&one, &a, &b], &frames);
    for (file, prefix, p) in [(&one, "A_", 0), (&one, "B_", 1), (&a, "", 0), (&b, "", 1)] {
        let w = worst(&h, file, prefix, &pairs, p, &frames);
        println!("{}: person {p}: worst joint {:.2e} m", file.display(), w);
        assert!(w < TOL_M, "{}: person {p}: {w} m off", file.display());
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn blender_reads_the_salsa_round_trip_within_a_millimetre() {
    if blender().is_none() {
        return;
    }
    let Some(data) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let dir = tmp("salsa");
    let (la, fb) = (
        data.join("60/60_01_scaled.bvh"),
        data.join("61/61_01_scaled.bvh"),
    );
    let pairs = pairlift_io::bvh::load_pair(&la, &fb, &pairlift_io::bvh::JointMapping::cmu_salsa())
        .unwrap();
    let out = dir.join("rt.bvh");
    run(&[
        "convert",
        s(&la),
        s(&fb),
        "--mapping",
        "salsa",
        "-o",
        s(&out),
    ]);
    let frames = [0, 1200, pairs.len() - 1];
    let h = heads(&[&out], &frames);
    for (prefix, p) in [("A_", 0), ("B_", 1)] {
        let w = worst(&h, &out, prefix, &pairs, p, &frames);
        println!("salsa round trip, person {p}: worst joint {w:.2e} m");
        assert!(w < TOL_M, "salsa round trip: person {p}: {w} m off");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn blender_reads_lift_bvh_out_within_a_millimetre() {
    if blender().is_none() {
        return;
    }
    let dir = tmp("lift");
    let (run_dir, ann) = demo_run(&dir);
    let (one, out, bvh) = (
        dir.join("one.json"),
        dir.join("lifted.json"),
        dir.join("bvh"),
    );
    let clips = pairlift::demo_annotations(2);
    std::fs::write(&one, pairlift_io::json::annotations_json(&clips[..1])).unwrap();
    run(&[
        "lift",
        "--run",
        s(&run_dir),
        "--annotations",
        s(&one),
        "--out",
        s(&out),
        "--views",
        "8",
        "--bvh-out",
        s(&bvh),
    ]);
    let pairs = pairlift_io::json::read_posepairs(&out).unwrap();
    let file = bvh.join(format!("{}.bvh", clips[0].name));
    let frames = [0, pairs.len() / 2, pairs.len() - 1];
    let h = heads(&[&file], &frames);
    for (prefix, p) in [("A_", 0), ("B_", 1)] {
        let w = worst(&h, &file, prefix, &pairs, p, &frames);
        println!("lift --bvh-out, person {p}: worst joint {w:.2e} m");
        assert!(w < TOL_M, "lift --bvh-out: person {p}: {w} m off");
    }
    let _ = (ann, std::fs::remove_dir_all(dir));
}
