use super::*;
use proptest::prelude::*;

const ASF: &str = "# a comment\n:version 1.10\n:name t\n:units\n  mass 1.0\n  length 1.0\n  angle deg\n\
:documentation\n  free text: here\n:root\n   order TX TY TZ RX RY RZ\n   axis XYZ\n   position 0 0 0\n\
   orientation 0 0 0\n:bonedata\n  begin\n     id 1\n     name a\n     direction 0 1 0\n     length 2\n\
     axis 0 0 90 XYZ\n     dof rx\n     limits (-180 180)\n  end\n  begin\n     id 2\n     name b\n\
     direction 2 0 0\n     length 1\n     axis 0 0 0 XYZ\n     dof rx ry rz\n     limits (-1 1)\n\
            (-1 1)\n            (-1 1)\n  end\n  begin\n     id 3\n     name c\n     direction 0 0 1\n\
     length 1\n     axis 0 0 0 XYZ\n  end\n:hierarchy\n  begin\n    root a\n    a b c\n  end\n";

const AMC: &str = ":FULLY-SPECIFIED\r\n:DEGREES\r\n1\r\nroot 1 2 3 0 0 90\r\na 90\r\nb 0 0 0\r\n\
2\r\nroot 0 0 0 0 0 0\r\na 0\r\nb 0 0 90\r\n";

fn close(a: DVec3, b: DVec3) -> bool {
    (a - b).length() < 1e-12
}

fn mapping() -> JointMapping {
    let mut j: [Vec<String>; NJ] = Default::default();
    for n in j.iter_mut() {
        *n = vec!["root".into()];
    }
    j[10] = vec!["a".into(), "b".into()];
    JointMapping::new(0.5, j).unwrap()
}

#[test]
fn forward_kinematics_by_hand() {
    let asf = parse_asf(ASF).unwrap();
    assert_eq!(asf.bones().len(), 3);
    assert_eq!(asf.channel_count(), 6 + 1 + 3);
    assert_eq!(asf.bones()[1].parent, Some(0));
    assert!(close(asf.bones()[1].direction, DVec3::X), "normalised");
    let amc = parse_amc(AMC, &asf).unwrap();
    assert_eq!(amc.frame_numbers(), [1, 2]);
    // Frame 1: W_root = Rz90; bone a: C = Rz90, M = Rx90, so W_a = Rz90 (Rz90 Rx90 Rz-90) =
    // Rz90 Ry90; a's end = (1,2,3) + 2 Rz90 Ry90 (0,1,0) = (-1,2,3); b's = a's + Rz90 Ry90 (1,0,0)
    // = (-1,2,2); c (no dof) = a's + Rz90 Ry90 (0,0,1) = (-1,2,3) + (0,1,0) = (-1,3,3).
    let (root, ends) = asf.bone_ends(amc.frame(0), false);
    assert!(close(root, DVec3::new(1.0, 2.0, 3.0)));
    assert!(close(ends[0], DVec3::new(-1.0, 2.0, 3.0)), "{:?}", ends[0]);
    assert!(close(ends[1], DVec3::new(-1.0, 2.0, 2.0)), "{:?}", ends[1]);
    assert!(close(ends[2], DVec3::new(-1.0, 3.0, 3.0)), "{:?}", ends[2]);
    // Frame 2: b turns 90 degrees about z: its end is a's end (0,2,0) plus (0,1,0).
    let (_, ends) = asf.bone_ends(amc.frame(1), false);
    assert!(close(ends[1], DVec3::new(0.0, 3.0, 0.0)), "{:?}", ends[1]);
    let ps = asf.persons(&amc, &mapping()).unwrap();
    assert!(close(ps[0][0], DVec3::new(0.5, 1.0, 1.5)));
    assert!(
        close(ps[0][10], DVec3::new(-0.5, 1.0, 1.25)),
        "{:?}",
        ps[0][10]
    );
    let mut m = mapping();
    m = JointMapping::new(
        m.scale(),
        std::array::from_fn(|k| {
            if k == 3 {
                vec!["tail".into()]
            } else {
                m.names(k).to_vec()
            }
        }),
    )
    .unwrap();
    assert_eq!(
        asf.persons(&amc, &m).unwrap_err().to_string(),
        "the mapping puts r_ankle on bone `tail`, which the ASF does not have"
    );
}

#[test]
fn radians_and_axis_orders() {
    let asf = parse_asf(
        &ASF.replace("angle deg", "angle rad")
            .replace("0 0 90 XYZ", "0 0 1.5707963267948966 ZYX"),
    )
    .unwrap();
    let amc = parse_amc(
        &AMC.replace(":DEGREES", ":RADIANS")
            .replace("a 90", "a 1.5707963267948966")
            .replace("0 0 0 0 0 90", "0 0 0 0 0 1.5707963267948966")
            .replace("root 1 2 3 0 0 90", "root 1 2 3 0 0 1.5707963267948966"),
        &asf,
    )
    .unwrap();
    let (_, ends) = asf.bone_ends(amc.frame(0), true);
    assert!(close(ends[1], DVec3::new(-1.0, 2.0, 2.0)), "{:?}", ends[1]);
    assert!(
        (cmu_mapping(&parse_asf(&ASF.replace("length 1.0", "length 0.45")).unwrap()).scale()
            - 0.0254 / 0.45)
            .abs()
            < 1e-15
    );
}

fn asf_err(text: &str) -> String {
    parse_asf(text).unwrap_err().to_string()
}

fn amc_err(text: &str) -> String {
    parse_amc(text, &parse_asf(ASF).unwrap())
        .unwrap_err()
        .to_string()
}

#[test]
fn bad_asf_is_refused_with_its_line() {
    assert_eq!(
        asf_err(&ASF.replace("length 2\n", "length x\n")),
        "line 20: length: `x` is not a finite number"
    );
    assert_eq!(
        asf_err(&ASF.replace("length 2\n", "length -2\n")),
        "line 20: length must not be negative"
    );
    assert_eq!(
        asf_err(&ASF.replace("direction 0 1 0", "direction 0 0 0")),
        "line 16: bone `a`: direction is zero"
    );
    assert_eq!(
        asf_err(&ASF.replace("direction 0 1 0", "direction 0 nan 0")),
        "line 19: direction: `nan` is not a finite number"
    );
    assert_eq!(
        asf_err(&ASF.replace("name b", "name a")),
        "line 25: duplicate bone name `a`"
    );
    assert_eq!(
        asf_err(&ASF.replace("dof rx ry rz", "dof rx tx")),
        "line 31: dof `tx` is not supported (only rx, ry, rz)"
    );
    assert_eq!(
        asf_err(&ASF.replace("dof rx ry rz", "dof rx rx")),
        "line 31: dof `rx` listed twice"
    );
    assert_eq!(
        asf_err(&ASF.replace("0 0 90 XYZ", "0 0 90 XXY")),
        "line 21: axis order `XXY` is not a permutation of XYZ"
    );
    assert_eq!(
        asf_err(&ASF.replace("a b c", "a b c q")),
        "line 46: hierarchy: `q` is not a bone"
    );
    assert_eq!(
        asf_err(&ASF.replace("a b c", "a b c\n    b c")),
        "line 47: hierarchy: bone `c` has two parents"
    );
    assert_eq!(
        asf_err(&ASF.replace("root a\n    a b c", "root a\n    b c\n    c b")),
        "line 48: bone `b` is not reached from the root in the hierarchy"
    );
    assert_eq!(
        asf_err(&ASF[..ASF.find(":hierarchy").unwrap()]),
        "line 42: the file has no :hierarchy section"
    );
    assert_eq!(
        asf_err(&ASF.replace("  end\n  begin\n     id 2", "  begin\n     id 2")),
        "line 24: `begin` inside a bone: `end` is missing"
    );
    assert_eq!(
        asf_err(&ASF.replace("order TX TY TZ RX RY RZ", "order TX TQ")),
        "line 11: root order: `TQ` is not TX..TZ or RX..RZ"
    );
    assert_eq!(
        asf_err(&ASF.replace("angle deg", "angle grad")),
        "line 7: units angle `grad` is not deg or rad"
    );
    assert_eq!(
        asf_err(&ASF.replace("     name a\n", "")),
        "line 16: the bone has no name"
    );
    assert!(asf_err(&"x".repeat(1000).replace("x", ":bonedata\nx ")).len() < 200);
}

#[test]
fn bad_amc_is_refused_with_its_line() {
    assert_eq!(
        amc_err(&AMC.replace("a 90", "a 90 1")),
        "line 5: bone `a` needs 1 values, found 2"
    );
    assert_eq!(
        amc_err(&AMC.replace("a 90", "q 90")),
        "line 5: `q` is not a bone of the skeleton"
    );
    assert_eq!(
        amc_err(&AMC.replace("a 90\r\n", "")),
        "line 3: frame 1: bone `a` is missing"
    );
    assert_eq!(
        amc_err(&AMC.replace("b 0 0 90\r\n", "")),
        "line 7: frame 2: bone `b` is missing"
    );
    assert_eq!(
        amc_err(&AMC.replace("a 90", "a 90\r\na 90")),
        "line 6: bone `a` appears twice in the frame"
    );
    assert_eq!(
        amc_err(&AMC.replace("2\r\n", "1\r\n")),
        "line 7: frame 1 follows frame 1"
    );
    assert_eq!(
        amc_err(&AMC.replace("a 90", "a inf")),
        "line 5: bone `a`: `inf` is not a finite number"
    );
    assert_eq!(
        amc_err(&AMC.replace("1\r\nroot", "root")),
        "line 3: expected a frame number, found `root`"
    );
    // An empty motion is valid (no frames).
    assert_eq!(
        parse_amc(":DEGREES\n", &parse_asf(ASF).unwrap())
            .unwrap()
            .frame_count(),
        0
    );
}

#[test]
fn files_are_named_in_errors() {
    let dir = std::env::temp_dir().join(format!("pairlift-asf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let asf = dir.join("t.asf");
    let amc = dir.join("t.amc");
    std::fs::write(&asf, ASF).unwrap();
    std::fs::write(&amc, AMC.replace("a 90", "a x")).unwrap();
    let e = load_persons(&asf, &amc, Some(&mapping()))
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        format!(
            "{}: line 5: bone `a`: `x` is not a finite number",
            amc.display()
        )
    );
    std::fs::write(&amc, AMC).unwrap();
    assert_eq!(load_persons(&asf, &amc, Some(&mapping())).unwrap().len(), 2);
    let e = read_asf(dir.join("none.asf")).unwrap_err().to_string();
    assert!(
        e.starts_with("cannot read ") && e.contains("none.asf"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Fragments that matter to the grammar, for mutations.
const SPICE: &[&str] = &[
    "\n",
    " ",
    ":bonedata",
    ":hierarchy",
    "begin",
    "end",
    "root",
    "dof rx ry rz",
    "axis 0 0 0 XYZ",
    "a b",
    "b a",
    "1",
    "nan",
    "1e999",
    "-",
    "#",
    ":RADIANS",
    "\r\n",
    "2\n",
    "name a",
];

fn mutate(base: &str, edits: &[(usize, usize, usize)]) -> String {
    let mut b = base.as_bytes().to_vec();
    for &(pos, kind, pick) in edits {
        let at = pos % (b.len() + 1);
        match kind % 3 {
            0 => {
                let end = (at + 1 + pick % 16).min(b.len());
                b.drain(at..end);
            }
            1 => {
                b.splice(at..at, SPICE[pick % SPICE.len()].bytes());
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
    fn asf_never_panics_on_bytes(b in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_asf(&String::from_utf8_lossy(&b));
    }

    #[test]
    fn amc_never_panics_on_bytes(b in proptest::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_amc(&String::from_utf8_lossy(&b), &parse_asf(ASF).unwrap());
    }

    #[test]
    fn never_panics_on_mutated_files(
        e1 in proptest::collection::vec((any::<usize>(), any::<usize>(), any::<usize>()), 1..6),
        e2 in proptest::collection::vec((any::<usize>(), any::<usize>(), any::<usize>()), 0..6),
    ) {
        if let Ok(asf) = parse_asf(&mutate(ASF, &e1))
            && let Ok(amc) = parse_amc(&mutate(AMC, &e2), &asf)
        {
            let _ = asf.persons(&amc, &mapping());
            let _ = asf.persons(&amc, &cmu_mapping(&asf));
        }
    }
}
