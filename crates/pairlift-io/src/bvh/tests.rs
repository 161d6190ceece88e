use super::*;
use proptest::prelude::*;

/// A root with the given channels and one child at OFFSET 1 2 3; one frame `row`.
fn two_joints(root_channels: &str, row: &str) -> String {
    let n = root_channels.split_whitespace().count();
    format!(
        "HIERARCHY\nROOT hip\n{{\n  OFFSET 0 0 0\n  CHANNELS {n} {root_channels}\n  \
         JOINT a\n  {{\n    OFFSET 1 2 3\n    End Site\n    {{\n      OFFSET 0 1 0\n    }}\n  \
         }}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n{row}\n"
    )
}

fn close(a: DVec3, b: DVec3) -> bool {
    (a - b).length() < 1e-12
}

fn parse_err(text: &str) -> String {
    match parse(text) {
        Ok(_) => panic!("parsed, but should not have:\n{text}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn channel_order_zxy_is_rz_rx_ry() {
    // By hand, rotations of 90 degrees: Ry(1,2,3) = (3,2,-1); Rx(3,2,-1) = (3,1,2);
    // Rz(3,1,2) = (-1,3,2). Plus the root translation (10,20,30): (9,23,32).
    let text = two_joints(
        "Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "10 20 30 90 90 90",
    );
    let b = parse(&text).unwrap();
    let p = b.world_positions(0);
    assert!(close(p[0], DVec3::new(10.0, 20.0, 30.0)), "{:?}", p[0]);
    assert!(close(p[1], DVec3::new(9.0, 23.0, 32.0)), "{:?}", p[1]);
    // Listed X Y Z instead: Rx Ry Rz (1,2,3) = Rx Ry (-2,1,3) = Rx (3,1,2) = (3,-2,1).
    let text = two_joints(
        "Xposition Yposition Zposition Xrotation Yrotation Zrotation",
        "10 20 30 90 90 90",
    );
    let p = parse(&text).unwrap().world_positions(0);
    assert!(close(p[1], DVec3::new(13.0, 18.0, 31.0)), "{:?}", p[1]);
}

#[test]
fn degrees_and_position_channels_after_rotations() {
    // Position channels translate before R wherever they are listed (SPEC 9).
    let text = two_joints("Zrotation Xposition", "30 5");
    let p = parse(&text).unwrap().world_positions(0);
    let (s, c) = 30f64.to_radians().sin_cos();
    let want = DVec3::new(5.0, 0.0, 0.0) + DVec3::new(c - 2.0 * s, s + 2.0 * c, 3.0);
    assert!(close(p[1], want), "{:?} vs {want:?}", p[1]);
}

#[test]
fn parent_rotations_compose_and_non_root_positions_count() {
    let text = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Zrotation\n\
        JOINT a\n{\nOFFSET 1 0 0\nCHANNELS 4 Zrotation Xposition Yposition Zposition\n\
        JOINT b\n{\nOFFSET 1 0 0\n}\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n\
        90 90 0 0 0\n90 0 0 5 0\n";
    let b = parse(text).unwrap();
    assert_eq!(b.frame_count(), 2);
    assert_eq!(b.channel_count(), 5);
    assert_eq!(b.joints()[1].first_channel, 1);
    // Frame 0: a at Rz90(1,0,0) = (0,1,0); b at a + Rz180(1,0,0) = (-1,1,0).
    let p = b.world_positions(0);
    assert!(close(p[1], DVec3::new(0.0, 1.0, 0.0)), "{:?}", p[1]);
    assert!(close(p[2], DVec3::new(-1.0, 1.0, 0.0)), "{:?}", p[2]);
    // Frame 1: a's own translation (0,5,0) is added to its OFFSET in r's frame.
    let p = b.world_positions(1);
    assert!(close(p[1], DVec3::new(-5.0, 1.0, 0.0)), "{:?}", p[1]);
    assert!(close(p[2], DVec3::new(-5.0, 2.0, 0.0)), "{:?}", p[2]);
}

#[test]
fn header_fields_and_quirks() {
    // Leading-dot numbers, CRLF, blank lines between rows, a BOM, `{` on the name's line.
    let text = "\u{feff}HIERARCHY\r\nROOT r {\r\nOFFSET .5 0 0\r\nCHANNELS 1 Yrotation\r\n\
                }\r\nMOTION\r\nFrames: 2\r\nFrame Time: .0083333\r\n1\r\n\r\n2\r\n\r\n";
    let b = parse(text).unwrap();
    assert_eq!(b.frame_count(), 2);
    assert_eq!(b.frame(1), Some(&[2.0][..]));
    assert_eq!(b.frame(2), None);
    assert_eq!(b.frame_time(), 0.0083333);
    assert_eq!(b.joints()[0].offset, DVec3::new(0.5, 0.0, 0.0));
    assert_eq!(b.joint_index("r"), Some(0));
    assert_eq!(b.path(), None);
    // Zero frames is a valid (empty) take.
    let b = parse(
        "HIERARCHY ROOT r { OFFSET 0 0 0 CHANNELS 1 Xrotation } MOTION Frames: 0 Frame Time: 1",
    )
    .unwrap();
    assert_eq!(b.frame_count(), 0);
}

#[test]
fn truncated_and_overlong_rows_are_refused_with_their_line() {
    let text = two_joints("Xposition Yposition Zposition", "1 2");
    assert_eq!(
        parse_err(&text),
        "line 18: expected 3 numbers in frame 0, found 2"
    );
    let text = two_joints("Xposition Yposition Zposition", "1 2 3 4");
    assert_eq!(
        parse_err(&text),
        "line 18: expected 3 numbers in frame 0, found 4"
    );
    let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: 3");
    let e = parse_err(&format!("{text}2\n\n"));
    assert_eq!(
        e,
        "line 20: the file ends after 2 frames; `Frames:` (line 16) says 3"
    );
    let e = parse_err(&format!("{}2\n", two_joints("Xposition", "1")));
    assert_eq!(
        e,
        "line 19: more frames than the 1 that `Frames:` (line 16) announces"
    );
}

#[test]
fn non_finite_numbers_are_refused() {
    let e = parse_err(&two_joints("Xposition Zrotation", "1 NaN"));
    assert_eq!(
        e,
        "line 18: frame 0, number 2 (hip Zrotation): `NaN` is NaN, not a finite number"
    );
    let e = parse_err(&two_joints("Xposition", "-inf"));
    assert!(e.starts_with("line 18: ") && e.contains("infinite"), "{e}");
    let e = parse_err(&two_joints("Xposition", "1e999"));
    assert!(e.starts_with("line 18: ") && e.contains("infinite"), "{e}");
    let e = parse_err(&two_joints("Xposition", "1,5"));
    assert!(e.contains("`1,5` is not a number"), "{e}");
    let e = parse_err(&two_joints("Xposition", "1").replace("OFFSET 1 2 3", "OFFSET 1 nan 3"));
    assert_eq!(
        e,
        "line 8: OFFSET y of joint `a`: `nan` is NaN, not a finite number"
    );
    let e = parse_err(&two_joints("Xposition", "1").replace("Time: 0.1", "Time: inf"));
    assert!(e.starts_with("line 17: Frame Time:"), "{e}");
}

#[test]
fn huge_frame_counts_fail_cleanly() {
    let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: 4000000000");
    let e = parse_err(&text);
    assert_eq!(
        e,
        "line 18: the file ends after 1 frames; `Frames:` (line 16) says 4000000000"
    );
    let text =
        two_joints("Xposition", "1").replace("Frames: 1", &format!("Frames: {}", usize::MAX));
    assert!(parse_err(&text).contains("the file ends after 1 frames"));
    let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: 99999999999999999999999");
    assert_eq!(
        parse_err(&text),
        "line 16: Frames: `99999999999999999999999` is not a frame count"
    );
    let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: -1");
    assert!(parse_err(&text).starts_with("line 16: "));
}

#[test]
fn structural_errors_name_their_line() {
    let ok = two_joints("Xposition", "1");
    let motion_at = ok.find("MOTION").unwrap();
    assert_eq!(
        parse_err(&ok[..motion_at]),
        "line 14: the file ends after the hierarchy: MOTION is missing"
    );
    let e = parse_err(&two_joints("Xposition Zrot", "1 2"));
    assert!(
        e.starts_with("line 5: joint `hip`: `Zrot` is not a channel name"),
        "{e}"
    );
    let e = parse_err(&two_joints("Xposition Xposition", "1 2"));
    assert_eq!(e, "line 5: joint `hip`: channel Xposition listed twice");
    let e = parse_err(&ok.replace("CHANNELS 1", "CHANNELS 7"));
    assert!(e.starts_with("line 5: CHANNELS of joint `hip`: `7`"), "{e}");
    let e = parse_err(&ok.replace("JOINT a", "JOINT hip"));
    assert_eq!(e, "line 6: duplicate joint name `hip`");
    assert_eq!(
        parse_err(""),
        "line 1: the file ends where `HIERARCHY` at the start of the file was expected"
    );
    assert!(parse_err("HIERARCHY\nROOT").starts_with("line 2: the file ends where a joint name"));
    let e = parse_err(&ok[..ok.find("End Site").unwrap()]);
    assert_eq!(e, "line 9: the file ends inside joint `a`; expected `}`");
    let e = parse_err(&ok.replace("MOTION", "ROOT b { OFFSET 0 0 0 }\nMOTION"));
    assert_eq!(e, "line 15: a second ROOT: only one is supported");
    let e = parse_err(&ok.replace("End Site", "Bone"));
    assert_eq!(
        e,
        "line 9: expected JOINT, End Site or `}` in joint `a`, found `Bone`"
    );
    let e = parse_err(&ok.replace("CHANNELS 1 Xposition", ""));
    assert_eq!(e, "line 15: the hierarchy declares no channels");
    let e = parse_err(&ok.replace("Time: 0.1", "Time: 0.1 7"));
    assert_eq!(e, "line 17: unexpected `7` after the frame time");
    let long = "x".repeat(1000);
    let e = parse_err(&ok.replace("End Site", &long));
    assert!(e.len() < 200, "{e}");
}

#[test]
fn nesting_is_limited() {
    let nest = |depth: usize| {
        let mut s = String::from("HIERARCHY\nROOT j0 { OFFSET 0 0 0 CHANNELS 1 Xrotation\n");
        for d in 1..depth {
            s += &format!("JOINT j{d} {{ OFFSET 0 1 0\n");
        }
        s += &"}\n".repeat(depth);
        s + "MOTION\nFrames: 1\nFrame Time: 1\n0\n"
    };
    let b = parse(&nest(MAX_DEPTH)).unwrap();
    assert_eq!(b.joints().len(), MAX_DEPTH);
    let last = b.world_positions(0)[MAX_DEPTH - 1];
    assert!(close(last, DVec3::new(0.0, (MAX_DEPTH - 1) as f64, 0.0)));
    let e = parse_err(&nest(MAX_DEPTH + 1));
    assert_eq!(
        e,
        format!("line {}: joints nest deeper than 256", MAX_DEPTH + 2)
    );
    // Far deeper input is refused at the limit, not by running out of stack.
    assert!(parse_err(&nest(100_000)).contains("deeper than 256"));
}

#[test]
fn read_names_the_file() {
    let dir = std::env::temp_dir().join(format!("pairlift-bvh-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.bvh");
    std::fs::write(&bad, two_joints("Xposition", "oops")).unwrap();
    let e = read(&bad).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}: line 18: ", bad.display())),
        "{e}"
    );
    let good = dir.join("good.bvh");
    std::fs::write(&good, two_joints("Xposition", "1")).unwrap();
    assert_eq!(read(&good).unwrap().path(), Some(good.as_path()));
    let e = read(dir.join("absent.bvh")).unwrap_err().to_string();
    assert!(
        e.starts_with("cannot read ") && e.contains("absent.bvh"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

const SALSA_TOML: &str = r#"
    scale = 1.3157894736842106
    [joints]
    pelvis = ["hip"]
    r_hip = ["rThigh"]
    r_knee = ["rShin"]
    r_ankle = ["rFoot"]
    l_hip = ["lThigh"]
    l_knee = ["lShin"]
    l_ankle = ["lFoot"]
    spine = ["chest"]
    thorax = ["neck"]
    neck = ["head"]
    head = ["leftEye", "rightEye"]
    l_shoulder = ["lShldr"]
    l_elbow = ["lForeArm"]
    l_wrist = ["lHand"]
    r_shoulder = ["rShldr"]
    r_elbow = ["rForeArm"]
    r_wrist = ["rHand"]
"#;

#[test]
fn mapping_files_round_trip() {
    let m = JointMapping::from_toml_str(SALSA_TOML).unwrap();
    assert_eq!(m, JointMapping::cmu_salsa());
    assert_eq!(m.scale(), 1.3157894736842106);
    assert_eq!(m.names(10), ["leftEye", "rightEye"]);
    let json = serde_json::to_string(&m).unwrap();
    assert_eq!(JointMapping::from_json_str(&json).unwrap(), m);
    let toml_text = toml::to_string(&m).unwrap();
    assert_eq!(JointMapping::from_toml_str(&toml_text).unwrap(), m);
}

#[test]
fn mapping_validation() {
    let e = JointMapping::from_toml_str(&SALSA_TOML.replace("r_ankle = [\"rFoot\"]", ""))
        .unwrap_err()
        .to_string();
    assert!(e.contains("joint r_ankle is not mapped"), "{e}");
    let e =
        JointMapping::from_toml_str(&SALSA_TOML.replace("r_ankle = [\"rFoot\"]", "r_ankle = []"))
            .unwrap_err()
            .to_string();
    assert!(e.contains("joint r_ankle is not mapped"), "{e}");
    let e = JointMapping::from_toml_str(&SALSA_TOML.replace("r_hip =", "tail ="))
        .unwrap_err()
        .to_string();
    assert!(e.contains("`tail` is not one of the 17 joints"), "{e}");
    let e = JointMapping::from_toml_str(&SALSA_TOML.replace("1.3157894736842106", "-1"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("scale -1 is not a positive finite number"),
        "{e}"
    );
    let e = JointMapping::from_json_str("{\"scale\": 1}")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("joint mapping: "), "{e}");
}

/// A 17-joint mapping onto a two-joint take: everything on `hip` except head = mean(hip, a).
fn tiny_mapping(scale: f64) -> JointMapping {
    let mut joints: [Vec<String>; NJ] = Default::default();
    for j in joints.iter_mut() {
        *j = vec!["hip".to_owned()];
    }
    joints[10] = vec!["hip".to_owned(), "a".to_owned()];
    JointMapping::new(scale, joints).unwrap()
}

#[test]
fn persons_map_average_and_scale() {
    let b = parse(&two_joints("Xposition Yposition Zposition", "2 0 0")).unwrap();
    let ps = b.persons(&tiny_mapping(0.5)).unwrap();
    assert_eq!(ps.len(), 1);
    assert!(close(ps[0][0], DVec3::new(1.0, 0.0, 0.0)));
    // head = mean((2,0,0), (3,2,3)) * 0.5
    assert!(
        close(ps[0][10], DVec3::new(1.25, 0.5, 0.75)),
        "{:?}",
        ps[0][10]
    );
    let e = b
        .persons(&JointMapping::cmu_salsa())
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "BVH text: the mapping puts r_hip on BVH joint `rThigh`, which the file does not have"
    );
    let huge = parse(
        &two_joints("Xposition", "1")
            .replace("OFFSET 1 2 3", "OFFSET 1e308 0 0")
            .replace("\n1\n", "\n1e308\n"),
    )
    .unwrap();
    let e = huge.persons(&tiny_mapping(1.0)).unwrap_err().to_string();
    assert_eq!(e, "BVH text: frame 0: joint positions are not finite");
}

#[test]
fn pairing_requires_equal_lengths() {
    let b = parse(&two_joints("Xposition", "1")).unwrap();
    let p = b.persons(&tiny_mapping(1.0)).unwrap();
    let pairs = pair_takes(&p, &p).unwrap();
    assert_eq!(pairs.len(), 1);
    assert_eq!(pairs[0].person(1), p[0]);
    let e = pair_takes(&p, &[]).unwrap_err().to_string();
    assert_eq!(e, "the two takes differ in length: 1 frames and 0 frames");
}

/// Interesting fragments for mutating headers.
const SPICE: &[&str] = &[
    "{",
    "}",
    "\n",
    " ",
    "JOINT x {",
    "End Site",
    "OFFSET",
    "CHANNELS 6",
    "CHANNELS 4000000000",
    "Xrotation",
    "MOTION",
    "Frames: 4000000000",
    "Frame Time:",
    "nan",
    "inf",
    "-1",
    "1e999",
    "ROOT",
    "\r\n",
    "\u{feff}",
    "é",
    "0",
];

fn mutate(base: &str, edits: &[(usize, usize, usize)]) -> String {
    let mut b = base.as_bytes().to_vec();
    for &(pos, kind, pick) in edits {
        let at = if b.is_empty() { 0 } else { pos % (b.len() + 1) };
        match kind % 4 {
            0 => b.truncate(at),
            1 => {
                let end = (at + 1 + pick % 8).min(b.len());
                b.drain(at..end);
            }
            2 => {
                let s = SPICE[pick % SPICE.len()].as_bytes();
                b.splice(at..at, s.iter().copied());
            }
            _ => {
                if at < b.len() {
                    b[at] = pick as u8;
                }
            }
        }
    }
    String::from_utf8_lossy(&b).into_owned()
}

proptest! {
    #[test]
    fn parse_never_panics_on_strings(s in any::<String>()) {
        let _ = parse(&s);
    }

    #[test]
    fn parse_never_panics_on_bytes(b in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse(&String::from_utf8_lossy(&b));
    }

    #[test]
    fn parse_never_panics_on_mutated_headers(
        edits in proptest::collection::vec((any::<usize>(), any::<usize>(), any::<usize>()), 1..6)
    ) {
        let base = "HIERARCHY\nROOT hip\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition \
            Zposition Zrotation Xrotation Yrotation\n JOINT a\n {\n  OFFSET 1 2 3\n  CHANNELS 3 \
            Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\n\
            Frames: 2\nFrame Time: 0.008333\n1 2 3 4 5 6 7 8 9\n9 8 7 6 5 4 3 2 1\n";
        let text = mutate(base, &edits);
        if let Ok(b) = parse(&text) {
            for f in 0..b.frame_count() {
                let _ = b.world_positions(f);
            }
            let _ = b.persons(&tiny_mapping(1.0));
        }
    }
}
