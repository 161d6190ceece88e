use super::*;
use proptest::prelude::*;
use serde_json::json;

/// A standing person in COCO-17 order at horizontal offset `x0`, every keypoint confidence `c`.
fn coco_person(x0: f64, c: f64) -> [[f64; 3]; 17] {
    let pts = [
        (0.0, 100.0),  // nose
        (5.0, 95.0),   // left eye
        (-5.0, 95.0),  // right eye
        (10.0, 98.0),  // left ear
        (-10.0, 98.0), // right ear
        (20.0, 130.0), // left shoulder
        (-20.0, 130.0),
        (25.0, 170.0), // left elbow
        (-25.0, 170.0),
        (27.0, 205.0), // left wrist
        (-27.0, 205.0),
        (12.0, 210.0), // left hip
        (-12.0, 210.0),
        (13.0, 260.0), // left knee
        (-13.0, 260.0),
        (14.0, 310.0), // left ankle
        (-14.0, 310.0),
    ];
    pts.map(|(x, y)| [x0 + x, y, c])
}

fn flat(p: &[[f64; 3]; 17]) -> Vec<f64> {
    p.iter().flatten().copied().collect()
}

#[test]
fn coco_rule_by_hand() {
    let (p, seen) = to_h36m(&coco_person(0.0, 1.0), Layout::Coco, 0.3, 0).unwrap();
    assert!(seen.iter().all(|s| *s));
    let v = |x, y| DVec2::new(x, y);
    assert_eq!(p[joint::PELVIS], v(0.0, 210.0));
    assert_eq!(p[joint::THORAX], v(0.0, 130.0));
    assert_eq!(p[joint::SPINE], v(0.0, 170.0));
    assert_eq!(p[joint::HEAD], v(0.0, 95.0), "mid-eyes");
    assert_eq!(p[joint::NECK], v(0.0, 112.5), "mid thorax-head");
    assert_eq!(p[joint::L_WRIST], v(27.0, 205.0));
    assert_eq!(p[joint::R_ANKLE], v(-14.0, 310.0));
    // An eye gone: the nose is the head.
    let mut k = coco_person(0.0, 1.0);
    k[1][2] = 0.0;
    let (p, _) = to_h36m(&k, Layout::Coco, 0.3, 0).unwrap();
    assert_eq!(p[joint::HEAD], v(0.0, 100.0));
    // No usable eye pair and a nose below the threshold: head and neck are hidden, the rest kept.
    k[0][2] = 0.2;
    let (_, seen) = to_h36m(&k, Layout::Coco, 0.3, 1).unwrap();
    let hidden: Vec<usize> = (0..NJ).filter(|&j| !seen[j]).collect();
    assert_eq!(hidden, [joint::NECK, joint::HEAD]);
    // Ears are not used.
    let mut k = coco_person(0.0, 1.0);
    k[3][2] = 0.0;
    k[4][2] = 0.0;
    assert!(to_h36m(&k, Layout::Coco, 0.3, 0).is_ok());
    // A missing elbow hides that joint alone; a missing shoulder (the torso) leaves the frame out.
    k[7] = [0.0, 0.0, 0.0];
    let (_, seen) = to_h36m(&k, Layout::Coco, 0.3, 0).unwrap();
    let hidden: Vec<usize> = (0..NJ).filter(|&j| !seen[j]).collect();
    assert_eq!(hidden, [joint::L_ELBOW]);
    k[5] = [0.0, 0.0, 0.0];
    assert_eq!(
        to_h36m(&k, Layout::Coco, 0.3, 0).unwrap_err().to_string(),
        "person A: left_shoulder is missing"
    );
}

#[test]
fn posetrack_rule_by_hand() {
    let mut k = coco_person(0.0, 1.0);
    k[1] = [0.0, 115.0, 1.0]; // head_bottom
    k[2] = [0.0, 75.0, 1.0]; // head_top
    k[0][2] = 0.0; // the nose is not used
    let (p, _) = to_h36m(&k, Layout::PoseTrack, 0.3, 0).unwrap();
    assert_eq!(p[joint::NECK], DVec2::new(0.0, 115.0));
    assert_eq!(p[joint::HEAD], DVec2::new(0.0, 95.0));
    k[2][2] = 0.0;
    let (_, seen) = to_h36m(&k, Layout::PoseTrack, 0.3, 0).unwrap();
    assert!(
        seen[joint::NECK] && !seen[joint::HEAD],
        "head_top missing hides the head"
    );
}

fn coco_file(images: Vec<Value>, anns: Vec<Value>) -> Value {
    json!({"images": images, "annotations": anns,
           "categories": [{"id": 1, "name": "person", "keypoints": COCO17}]})
}

fn ann(image: i64, p: &[[f64; 3]; 17]) -> Value {
    json!({"image_id": image, "keypoints": flat(p), "category_id": 1, "iscrowd": 0})
}

fn img(id: i64, file: &str) -> Value {
    json!({"id": id, "file_name": file})
}

#[test]
fn coco_frames_kept_and_left_out_with_reasons() {
    // A torso keypoint below the threshold leaves the frame out; an ankle only hides that joint.
    let mut low = coco_person(300.0, 1.0);
    low[12][2] = 0.1;
    let mut ankle = coco_person(300.0, 1.0);
    ankle[16][2] = 0.1;
    let empty = [[0.0; 3]; 17];
    let v = coco_file(
        vec![
            img(1, "a/x.jpg"),
            img(2, "b.jpg"),
            img(3, "c.jpg"),
            img(4, "d.jpg"),
            img(5, "e.jpg"),
        ],
        vec![
            // Image 1: B listed first but right of A; a crowd and an unlabelled person ignored.
            ann(1, &coco_person(400.0, 2.0)),
            ann(1, &coco_person(100.0, 1.0)),
            json!({"image_id": 1, "keypoints": flat(&coco_person(0.0, 2.0)), "iscrowd": 1}),
            ann(1, &empty),
            ann(2, &coco_person(0.0, 2.0)),
            ann(3, &coco_person(0.0, 2.0)),
            ann(3, &coco_person(100.0, 2.0)),
            ann(3, &coco_person(200.0, 2.0)),
            ann(4, &coco_person(0.0, 2.0)),
            ann(4, &low),
            ann(5, &coco_person(0.0, 2.0)),
            ann(5, &ankle),
        ],
    );
    let c = coco_from_value(&v, Path::new("k.json"), &KeypointOptions::default()).unwrap();
    assert_eq!(c.kept(), 2);
    let e = &c.sequences[1];
    assert_eq!(e.name, "e");
    let hidden: Vec<(usize, usize)> = (0..2)
        .flat_map(|p| (0..NJ).map(move |j| (p, j)))
        .filter(|&(p, j)| !e.frames[0].seen[p][j])
        .collect();
    assert_eq!(hidden, [(1, joint::R_ANKLE)]);
    assert_eq!(c.sequences[0].name, "x");
    assert_eq!(
        c.sequences[0].frames[0].persons[0][joint::PELVIS].x,
        100.0,
        "A is left"
    );
    assert_eq!(c.sequences[0].frames[0].persons[1][joint::PELVIS].x, 400.0);
    let r: Vec<String> = c
        .left_out
        .iter()
        .map(|l| format!("{} {}: {}", l.sequence, l.frame, l.reason))
        .collect();
    assert_eq!(
        r,
        [
            "b 0: 1 person (2 needed)",
            "c 0: 3 persons (2 needed)",
            "d 0: person B: right_hip has confidence 0.100 < 0.3",
        ]
    );
    let rep = c.report();
    assert!(
        rep.starts_with(
            "kept 2 frames in 2 sequences; left out 3 (1 low confidence, 2 wrong person count)"
        ),
        "{rep}"
    );
    assert_eq!(c.report_json()["left_out"][2]["class"], "low confidence");
    // A lower threshold keeps image 4.
    let opts = KeypointOptions {
        min_confidence: 0.05,
        ..Default::default()
    };
    assert_eq!(
        coco_from_value(&v, Path::new("k.json"), &opts)
            .unwrap()
            .kept(),
        3
    );
}

#[test]
fn degenerate_frames_are_left_out() {
    let same = coco_person(0.0, 1.0).map(|_| [5.0, 5.0, 1.0]);
    let v = coco_file(vec![img(1, "a.jpg")], vec![ann(1, &same), ann(1, &same)]);
    let c = coco_from_value(&v, Path::new("k.json"), &KeypointOptions::default()).unwrap();
    assert_eq!(c.kept(), 0);
    assert_eq!(c.left_out[0].reason.class(), "degenerate");
    assert!(
        c.left_out[0].reason.to_string().contains("coincide"),
        "{}",
        c.left_out[0].reason
    );
}

#[test]
fn tracks_pick_persons_and_videos_give_sequences() {
    let pt = |id: i64, file: &str, labelled: bool| json!({"id": id, "file_name": file, "vid_id": "000007", "frame_id": id, "is_labeled": labelled});
    let tr = |image: i64, t: i64, x: f64| json!({"image_id": image, "track_id": t, "keypoints": flat(&coco_person(x, 1.0))});
    let images = vec![
        pt(12, "images/val/000007_mpii/000002.jpg", true),
        pt(10, "images/val/000007_mpii/000000.jpg", true),
        pt(11, "images/val/000007_mpii/000001.jpg", false),
    ];
    let anns = vec![
        tr(10, 5, 300.0),
        tr(10, 2, 500.0),
        tr(12, 5, 0.0),
        tr(12, 2, 100.0),
        tr(12, 9, 200.0),
    ];
    let v = coco_file(images.clone(), anns.clone());
    let c = coco_from_value(&v, Path::new("p.json"), &KeypointOptions::default()).unwrap();
    assert_eq!(c.kept(), 0);
    assert_eq!(c.unlabelled, 1);
    assert_eq!(
        c.left_out[0].reason.to_string(),
        "3 persons (2 needed); the video has 3 tracks (2, 5, 9); choose two with --tracks A,B"
    );
    assert_eq!(c.left_out[1].frame, 0);
    let opts = KeypointOptions {
        tracks: Some([5, 2]),
        ..Default::default()
    };
    let c = coco_from_value(&v, Path::new("p.json"), &opts).unwrap();
    assert_eq!(c.kept(), 2);
    let s = &c.sequences[0];
    assert_eq!(s.name, "000007_mpii");
    assert_eq!(
        s.frames.iter().map(|f| f.frame).collect::<Vec<_>>(),
        [0, 2],
        "time order"
    );
    // Track 5 is A even where it is right of track 2.
    assert_eq!(s.frames[0].persons[0][joint::PELVIS].x, 300.0);
    let opts = KeypointOptions {
        tracks: Some([5, 7]),
        ..Default::default()
    };
    let c = coco_from_value(&v, Path::new("p.json"), &opts).unwrap();
    assert_eq!(
        c.left_out[0].reason.to_string(),
        "track 7 is not in the frame"
    );
    // Two tracks in the whole video: they are used without --tracks.
    let two = coco_file(images, anns[..4].to_vec());
    let c = coco_from_value(&two, Path::new("p.json"), &KeypointOptions::default()).unwrap();
    assert_eq!(c.kept(), 2);
    assert_eq!(
        c.sequences[0].frames[1].persons[0][joint::PELVIS].x,
        100.0,
        "track 2 is A"
    );
}

fn coco_err(v: Value) -> String {
    coco_from_value(&v, Path::new("k.json"), &KeypointOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_keypoint_files_name_the_place() {
    let p = coco_person(0.0, 1.0);
    let mut short = ann(1, &p);
    short["keypoints"] = json!([1, 2, 3]);
    assert_eq!(
        coco_err(coco_file(vec![img(1, "a.jpg")], vec![short])),
        "k.json: annotations[0].keypoints: has 3 numbers, 51 (x, y, confidence for 17 keypoints) are needed"
    );
    let mut null = ann(1, &p);
    null["keypoints"][7] = Value::Null;
    assert_eq!(
        coco_err(coco_file(vec![img(1, "a.jpg")], vec![null])),
        "k.json: annotations[0].keypoints[7]: null is not a finite number"
    );
    assert_eq!(
        coco_err(coco_file(vec![img(1, "a.jpg")], vec![ann(2, &p)])),
        "k.json: annotations[0]: image_id 2 is not an image of the file"
    );
    assert_eq!(
        coco_err(coco_file(vec![img(1, "a.jpg"), img(1, "b.jpg")], vec![])),
        "k.json: images[1]: image id 1 appears twice"
    );
    assert_eq!(
        coco_err(json!({"images": []})),
        "k.json: top level: \"annotations\" must be a list"
    );
    let mut odd = coco_file(vec![], vec![]);
    odd["categories"][0]["keypoints"] = json!(["a", "b"]);
    assert!(coco_err(odd).starts_with("k.json: categories[0].keypoints: unknown keypoint layout"));
}

fn body25(x0: f64, c: f64) -> Vec<f64> {
    let coco = coco_person(x0, c);
    let mut b = vec![0.0; 75];
    for (k, &i) in BODY25_TO_COCO.iter().enumerate() {
        b[3 * i..3 * i + 3].copy_from_slice(&coco[k]);
    }
    b
}

#[test]
fn openpose_folders() {
    let dir = std::env::temp_dir()
        .join(format!("pairlift-op-{}", std::process::id()))
        .join("clip");
    std::fs::create_dir_all(&dir).unwrap();
    let write = |n: usize, people: Vec<Vec<f64>>| {
        let people: Vec<Value> = people
            .into_iter()
            .map(|k| json!({"person_id": [-1], "pose_keypoints_2d": k}))
            .collect();
        std::fs::write(
            dir.join(format!("clip_{n:012}_keypoints.json")),
            json!({"version": 1.3, "people": people}).to_string(),
        )
        .unwrap();
    };
    write(0, vec![body25(400.0, 0.9), body25(100.0, 0.8)]);
    write(
        1,
        vec![body25(100.0, 0.9), body25(400.0, 0.8), body25(700.0, 0.5)],
    );
    write(2, vec![body25(100.0, 0.9), body25(400.0, 0.2)]);
    write(
        10,
        vec![body25(100.0, 0.9), vec![0.0; 75], body25(400.0, 0.9)],
    );
    let c = read_openpose_dir(&dir, &KeypointOptions::default()).unwrap();
    assert_eq!(c.sequences[0].name, "clip");
    assert_eq!(
        c.sequences[0]
            .frames
            .iter()
            .map(|f| f.frame)
            .collect::<Vec<_>>(),
        [0, 10]
    );
    assert_eq!(c.sequences[0].frames[0].persons[0][joint::PELVIS].x, 100.0);
    assert_eq!(
        c.sequences[0].frames[0].persons[1][joint::HEAD],
        DVec2::new(400.0, 95.0)
    );
    let r: Vec<String> = c
        .left_out
        .iter()
        .map(|l| format!("{}: {}", l.frame, l.reason))
        .collect();
    assert_eq!(
        r,
        [
            "1: 3 persons (2 needed)",
            "2: person B: left_shoulder has confidence 0.200 < 0.3"
        ]
    );
    std::fs::write(dir.join("clip_000000000002.json"), "{}").unwrap();
    let e = read_openpose_dir(&dir, &KeypointOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("frame 2 again"), "{e}");
    std::fs::write(
        dir.join("clip_000000000002.json"),
        r#"{"people": [{"pose_keypoints_2d": [1, 2]}]}"#,
    )
    .unwrap();
    std::fs::remove_file(dir.join("clip_000000000002_keypoints.json")).unwrap();
    let e = read_openpose_dir(&dir, &KeypointOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.ends_with("clip_000000000002.json: people[0].pose_keypoints_2d: has 2 numbers: OpenPose writes 75 (BODY_25) or 54 (COCO-18) a person, the ones supported; is this file cut short?"), "{e}");
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
    assert_eq!(
        openpose_frame("video_000000000042_keypoints.json"),
        Some(42)
    );
    assert_eq!(openpose_frame("7.json"), Some(7));
    assert_eq!(openpose_frame("x.json"), None);
}

proptest! {
    #[test]
    fn coco_never_panics_on_json(b in proptest::collection::vec(any::<u8>(), 0..400)) {
        if let Ok(v) = serde_json::from_slice::<Value>(&b) {
            let _ = coco_from_value(&v, Path::new("f.json"), &KeypointOptions::default());
            let _ = openpose_from_value(&v, Path::new("f.json"));
        }
    }

    #[test]
    fn coco_never_panics_on_mutated_files(
        edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..6),
        tracks in proptest::option::of((0i64..4, 0i64..4)),
    ) {
        let mut p = coco_person(0.0, 1.0);
        p[3][2] = 0.0;
        let mut t = ann(1, &p);
        t["track_id"] = json!(0);
        let mut u = ann(1, &coco_person(50.0, 1.0));
        u["track_id"] = json!(1);
        let mut im = img(1, "v/000001.jpg");
        im["vid_id"] = json!(3);
        let mut text = coco_file(vec![im], vec![t, u]).to_string().into_bytes();
        for (at, v) in edits {
            let i = at % text.len();
            text[i] = v;
        }
        if let Ok(v) = serde_json::from_slice::<Value>(&text) {
            let opts = KeypointOptions { tracks: tracks.map(|(a, b)| [a, b]), ..Default::default() };
            let _ = coco_from_value(&v, Path::new("f.json"), &opts);
        }
    }
}

#[test]
fn tracks_missing_or_shared_are_named() {
    let pt = json!({"id": 1, "file_name": "v/000000.jpg", "vid_id": "v", "frame_id": 0});
    let opts = KeypointOptions {
        tracks: Some([3, 10]),
        ..Default::default()
    };
    let reason = |anns: Vec<Value>| {
        let c = coco_from_value(
            &coco_file(vec![pt.clone()], anns),
            Path::new("p.json"),
            &opts,
        )
        .unwrap();
        assert_eq!(c.kept(), 0);
        (c.left_out[0].reason.to_string(), c.report())
    };
    // No track ids at all (pt-notrack).
    let (why, report) = reason(vec![
        ann(1, &coco_person(0.0, 1.0)),
        ann(1, &coco_person(300.0, 1.0)),
    ]);
    assert!(why.contains("no person has a track id"), "{why}");
    assert!(report.contains("(1 track ids)"), "{report}");
    // Two persons share track 10 (pt-dup10, pt-duptrack).
    let tr = |t: i64, x: f64| json!({"image_id": 1, "track_id": t, "keypoints": flat(&coco_person(x, 1.0))});
    let (why, _) = reason(vec![tr(3, 0.0), tr(10, 300.0), tr(10, 600.0)]);
    assert_eq!(
        why,
        "2 persons have track 10: track ids must be unique in a frame"
    );
    // A frame of one person: the class is not "(1 persons)" (op-nopeople).
    let c = coco_from_value(
        &coco_file(vec![pt.clone()], vec![ann(1, &coco_person(0.0, 1.0))]),
        Path::new("p.json"),
        &KeypointOptions::default(),
    )
    .unwrap();
    assert!(
        c.report().contains("(1 wrong person count)"),
        "{}",
        c.report()
    );
}
