//! The PoseTrack18 sample (`posetrack18-mmpose-testdata`, read in place) through the COCO-style
//! keypoint reader: which frames are kept, which are left out and why. Skips (with a message)
//! where the data are absent.

use pairlift_core::skeleton::joint;
use pairlift_io::json::{annotations_json, read_annotations, write_atomic};
use pairlift_io::keypoints::{KeypointOptions, Layout, coco_from_value, read_coco};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use std::path::Path;

fn reasons(c: &pairlift_io::keypoints::Conversion) -> Vec<String> {
    c.left_out
        .iter()
        .map(|l| format!("{} {}: {}", l.sequence, l.frame, l.reason))
        .collect()
}

#[test]
fn posetrack_sample_frames_are_accounted_for() {
    let Some(dir) = pairlift_io::data::test_data("posetrack18-mmpose-testdata") else {
        return;
    };
    let all = dir.join("annotations/test_posetrack18_val.json");
    let c = read_coco(&all, &KeypointOptions::default()).unwrap();
    eprintln!("{}", c.report());
    // The frame with a missing left elbow is kept, that joint hidden (it was left out whole
    // before hidden joints, issue 16).
    assert_eq!(c.kept(), 1);
    assert_eq!(c.sequences[0].name, "009473_mpii_test");
    let f = &c.sequences[0].frames[0];
    assert!(!f.seen[0][joint::L_ELBOW], "A's left elbow is hidden");
    eprintln!("009473: {} hidden joints", f.hidden());
    assert_eq!(
        reasons(&c),
        [
            "012834_mpii_test 0: 11 persons (2 needed); the video has 11 tracks (0, 1, 2, 3, 4, 5, \
             6, 7, 8, 9, 10); choose two with --tracks A,B",
            "003418_mpii_test 0: 1 person (2 needed)",
        ]
    );

    // Tracks 3 and 10 of video 012834 have every keypoint the PoseTrack rule uses (track 10
    // lacks only the nose, which it does not use).
    let opts = KeypointOptions {
        tracks: Some([3, 10]),
        ..Default::default()
    };
    let c = read_coco(&all, &opts).unwrap();
    eprintln!("--tracks 3,10: {}", c.report());
    assert_eq!(c.kept(), 1);
    assert_eq!(c.sequences[0].name, "012834_mpii_test");
    let a = &c.sequences[0].frames[0].persons[0];
    // Track 3's keypoints from the file, by hand: hips (x 11/12), head_bottom (neck).
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&all).unwrap()).unwrap();
    let t3 = v["annotations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|a| a["track_id"] == 3 && a["image_id"] == 10128340000i64)
        .unwrap();
    let k = |i: usize, c: usize| t3["keypoints"][3 * i + c].as_f64().unwrap();
    assert_eq!(a[joint::PELVIS].x, (k(11, 0) + k(12, 0)) / 2.0);
    assert_eq!(a[joint::NECK].y, k(1, 1));
    assert_eq!(a[joint::HEAD].y, (k(1, 1) + k(2, 1)) / 2.0);
    assert_eq!(a[joint::R_WRIST].x, k(10, 0));
    assert_eq!(
        reasons(&c),
        [
            "009473_mpii_test 0: track 3 is not in the frame",
            "003418_mpii_test 0: track 3 is not in the frame",
        ]
    );
    let opts = KeypointOptions {
        tracks: Some([1, 3]),
        ..Default::default()
    };
    let c = read_coco(&all, &opts).unwrap();
    // Track 1 lacks its right ankle: kept, that joint hidden.
    let f = &c.sequences[0].frames[0];
    assert_eq!(c.sequences[0].name, "012834_mpii_test");
    assert!(!f.seen[0][joint::R_ANKLE], "A's right ankle is hidden");
    let hidden = c.sequences[0].clone();
    let out = std::env::temp_dir().join(format!("pairlift-pt-h-{}.json", std::process::id()));
    write_atomic(
        &out,
        annotations_json(std::slice::from_ref(&hidden)).as_bytes(),
    )
    .unwrap();
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        text.contains("\"version\":2") && text.contains("null"),
        "{text}"
    );
    assert_eq!(
        read_annotations(&out).unwrap(),
        [hidden],
        "hidden joints read back"
    );
    std::fs::remove_file(&out).unwrap();

    // Forced to the COCO layout, head_bottom/head_top are read as eyes and the neck moves to
    // mid thorax-head: the layout comes from the file's keypoint names unless asked.
    let forced = KeypointOptions {
        layout: Some(Layout::Coco),
        tracks: Some([3, 10]),
        ..Default::default()
    };
    let c = read_coco(&all, &forced).unwrap();
    let f = &c.sequences[0].frames[0].persons[0];
    assert_eq!(f[joint::HEAD], a[joint::HEAD]);
    assert_ne!(f[joint::NECK], a[joint::NECK]);

    // The kept frame as pairlift.annotations2d reads back unchanged.
    let c = read_coco(&all, &opts_3_10()).unwrap();
    let out = std::env::temp_dir().join(format!("pairlift-pt-{}.json", std::process::id()));
    write_atomic(&out, annotations_json(&c.sequences).as_bytes()).unwrap();
    assert_eq!(read_annotations(&out).unwrap(), c.sequences);
    std::fs::remove_file(&out).unwrap();

    // The per-video files: the same three frames, one file each.
    let mut n = 0;
    for f in ["003418", "009473", "012834"] {
        let c = read_coco(
            &dir.join(format!("annotations/val/{f}_mpii_test.json")),
            &KeypointOptions::default(),
        )
        .unwrap();
        n += c.left_out.len() + c.kept() + c.unlabelled;
        // Only 009473's frame has two persons (one with a hidden elbow).
        assert_eq!(c.kept(), usize::from(f == "009473"), "{f}");
    }
    assert!(n >= 3);
}

fn opts_3_10() -> KeypointOptions {
    KeypointOptions {
        tracks: Some([3, 10]),
        ..Default::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 64,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("regressions"))),
        ..ProptestConfig::default()
    })]
    /// The two-person video file, mutated byte by byte, never panics the reader.
    #[test]
    fn mutated_posetrack_file_never_panics(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..10),
    ) {
        let Some(dir) = pairlift_io::data::test_data("posetrack18-mmpose-testdata") else {
            return Ok(());
        };
        let mut b = std::fs::read(dir.join("annotations/val/009473_mpii_test.json")).unwrap();
        for (at, v) in edits {
            let i = at % b.len();
            b[i] = v;
        }
        if let Ok(v) = serde_json::from_slice(&b) {
            let _ = coco_from_value(&v, Path::new("009473_mpii_test.json"), &opts_3_10());
            let _ = coco_from_value(&v, Path::new("009473_mpii_test.json"), &KeypointOptions::default());
        }
    }
}
