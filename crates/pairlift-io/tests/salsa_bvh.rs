//! The CMU salsa takes (`shared/data/cmu-salsa`, read in place) through the BVH reader, the
//! SPEC 9 forward kinematics and the salsa joint mapping, checked against the facts measured in
//! that folder's SOURCE.md. Each test returns early (with a skip message) where the data are absent.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use pairlift_core::skeleton::{NAMES, Person, bones, joint};
use pairlift_io::bvh::{self, JointMapping};
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;

/// Per take, from SOURCE.md: frames, hip–hip (file units) at 0/25/50/75/100 % of the take, and
/// min–median–max over every 4th frame.
const TAKES: [(&str, usize, [f64; 5], [f64; 3]); 14] = [
    (
        "01",
        2242,
        [1.58, 0.56, 0.49, 0.52, 1.54],
        [0.30, 0.60, 1.70],
    ),
    (
        "02",
        2101,
        [1.78, 0.48, 0.65, 0.52, 0.76],
        [0.27, 0.54, 1.84],
    ),
    (
        "03",
        1830,
        [1.53, 0.62, 0.49, 0.62, 0.79],
        [0.26, 0.63, 1.53],
    ),
    (
        "04",
        1871,
        [1.73, 0.55, 0.39, 0.76, 1.54],
        [0.20, 0.51, 1.73],
    ),
    (
        "05",
        1678,
        [1.76, 0.42, 0.46, 0.42, 0.99],
        [0.31, 0.67, 1.78],
    ),
    (
        "06",
        1772,
        [1.62, 0.47, 0.57, 0.63, 0.87],
        [0.24, 0.60, 1.62],
    ),
    (
        "07",
        2071,
        [1.74, 0.34, 0.45, 0.68, 0.25],
        [0.17, 0.50, 1.74],
    ),
    (
        "09",
        2575,
        [2.12, 0.47, 0.43, 0.44, 1.35],
        [0.27, 0.60, 2.15],
    ),
    (
        "10",
        1197,
        [1.87, 0.86, 0.29, 0.37, 0.53],
        [0.26, 0.60, 1.88],
    ),
    (
        "11",
        2108,
        [1.47, 0.51, 0.51, 0.56, 0.99],
        [0.23, 0.54, 1.49],
    ),
    (
        "12",
        1690,
        [1.23, 0.62, 0.43, 0.50, 1.56],
        [0.27, 0.54, 1.56],
    ),
    (
        "13",
        2271,
        [1.47, 0.52, 0.54, 0.34, 1.40],
        [0.19, 0.53, 1.48],
    ),
    (
        "14",
        1949,
        [1.60, 0.20, 0.60, 0.45, 0.98],
        [0.17, 0.49, 1.60],
    ),
    (
        "15",
        2140,
        [1.71, 0.36, 0.41, 0.26, 1.45],
        [0.15, 0.48, 1.71],
    ),
];

/// SOURCE.md quotes distances to two decimals.
const TABLE_TOL: f64 = 0.0051;

/// Metres per file unit in the salsa files (SPEC 9).
const SCALE: f64 = 1.0 / 0.76;

fn files(dir: &Path, take: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("60/60_{take}_scaled.bvh")),
        dir.join(format!("61/61_{take}_scaled.bvh")),
    )
}

fn load(path: &Path) -> Vec<Person> {
    let b = bvh::read(path).unwrap_or_else(|e| panic!("{e}"));
    b.persons(&JointMapping::cmu_salsa())
        .unwrap_or_else(|e| panic!("{e}"))
}

/// The value at quantile `q` (nearest rank) of `v`.
fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

fn min_max(v: impl Iterator<Item = f64>) -> (f64, f64) {
    v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
        (lo.min(x), hi.max(x))
    })
}

/// Length of the straight chain of BVH offsets from `from` down to its descendant `to`.
fn chain_length(b: &bvh::Bvh, from: &str, to: &str) -> Vec<f64> {
    let top = b.joint_index(from).unwrap();
    let mut j = b.joint_index(to).unwrap();
    let mut out = Vec::new();
    while j != top {
        out.push(b.joints()[j].offset.length() * SCALE);
        j = b.joints()[j].parent.unwrap();
    }
    out
}

/// Bone lengths: 15 of the 16 are rigid in these files; pelvis -> spine is not, because SPEC 9
/// puts spine on BVH `chest`, and the bending `abdomen` joint lies between `hip` and `chest`.
fn check_bones(name: &str, p: &[Person], abdomen_chest: &[f64]) -> Vec<f64> {
    let mut lengths = Vec::new();
    for (a, c) in bones() {
        let (lo, hi) = min_max(p.iter().map(|q| (q[a] - q[c]).length()));
        if c == joint::SPINE {
            // |hip->abdomen + R (abdomen->chest)| lies between the difference and the sum.
            let (l1, l2) = (abdomen_chest[1], abdomen_chest[0]);
            assert!(
                lo >= (l1 - l2).abs() - 1e-9 && hi <= l1 + l2 + 1e-9,
                "{name}: pelvis-spine {lo}..{hi} outside [{}, {}]",
                (l1 - l2).abs(),
                l1 + l2
            );
            eprintln!(
                "{name}: pelvis-spine (through abdomen) {lo:.4}..{hi:.4} m (straight {:.4} m)",
                l1 + l2
            );
        } else {
            assert!(
                hi - lo < 1e-6,
                "{name}: bone {}-{} varies {lo}..{hi} m",
                NAMES[a],
                NAMES[c]
            );
        }
        lengths.push(hi);
    }
    lengths
}

/// Ankles on the floor: where the lower ankle rests, per dancer, and how far it ever dips below.
/// Returns (stance height A, stance height B, lowest ankle A, lowest ankle B), metres.
fn check_floor(take: &str, a: &[Person], b: &[Person]) -> [f64; 4] {
    let lower = |p: &[Person]| -> Vec<f64> {
        p.iter()
            .map(|q| q[joint::R_ANKLE].y.min(q[joint::L_ANKLE].y))
            .collect()
    };
    let (la, lb) = (lower(a), lower(b));
    // "Stance height": the 5th percentile of the lower ankle's height, robust to a few glitches.
    let (sa, sb) = (quantile(&la, 0.05), quantile(&lb, 0.05));
    let common = (sa + sb) / 2.0;
    let (mina, _) = min_max(la.iter().copied());
    let (minb, _) = min_max(lb.iter().copied());
    for (who, s, min) in [("60", sa, mina), ("61", sb, minb)] {
        // The files' floor is y = 0; an ankle joint rests some centimetres above it.
        assert!(
            (0.02..0.15).contains(&s),
            "take {take}: {who}'s ankles rest at {s} m"
        );
        assert!(
            (s - common).abs() < 0.03,
            "take {take}: {who}'s ankles rest at {s} m, the pair's common height is {common} m"
        );
        assert!(
            min > common - 0.10,
            "take {take}: {who}'s ankle goes down to {min} m, far below {common} m"
        );
    }
    [sa, sb, mina, minb]
}

#[test]
fn take_01_one_world_frame() {
    let Some(dir) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let (fa, fb) = files(&dir, "01");
    let pairs = bvh::load_pair(&fa, &fb, &JointMapping::cmu_salsa()).unwrap();
    assert_eq!(pairs.len(), 2242);
    assert!(pairs.iter().all(|p| p.is_finite()));
    let d: Vec<f64> = pairs
        .iter()
        .map(|p| (p.0[joint::PELVIS] - p.0[17 + joint::PELVIS]).length())
        .collect();
    let (lo, hi) = min_max(d.iter().copied());
    eprintln!(
        "take 01 pelvis-pelvis: frame 0 {:.3} m ({:.3} units), min {lo:.3} m, max {hi:.3} m",
        d[0],
        d[0] / SCALE
    );
    assert!((d[0] / SCALE - 1.58).abs() < TABLE_TOL, "{}", d[0]);
    assert!((d[0] - 2.08).abs() < 0.01, "{}", d[0]);
    assert!(lo < 0.5, "the dancers never come within 0.5 m: {lo}");
    // SPEC 9's ground truth: frames with pelvises under 1 m apart.
    let close = d.iter().filter(|&&x| x < 1.0).count();
    eprintln!(
        "take 01: {close} of {} frames have pelvises < 1.0 m apart",
        d.len()
    );
    assert!(close > d.len() / 2);
}

#[test]
fn every_take_matches_source_md() {
    let Some(dir) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let mut reference: Option<Vec<f64>> = None;
    let mut stance = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (take, frames, at, mmm) in TAKES {
        let (fa, fb) = files(&dir, take);
        let hierarchy = bvh::read(&fa).unwrap();
        let chain = chain_length(&hierarchy, "hip", "chest");
        let (a, b) = (load(&fa), load(&fb));
        assert_eq!((a.len(), b.len()), (frames, frames), "take {take}");

        // Both dancers share one generic skeleton, so every file gives the same bones.
        for (who, p) in [("60", &a), ("61", &b)] {
            let lengths = check_bones(&format!("{who}_{take}"), p, &chain);
            match &reference {
                None => reference = Some(lengths),
                Some(r) => {
                    for (k, (x, y)) in r.iter().zip(&lengths).enumerate() {
                        if k + 1 != joint::SPINE {
                            assert!((x - y).abs() < 1e-6, "{who}_{take} bone {k}: {x} vs {y}");
                        }
                    }
                }
            }
        }

        // One world frame: the hip-hip distances SOURCE.md measured, in file units.
        let d: Vec<f64> = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (p[joint::PELVIS] - q[joint::PELVIS]).length() / SCALE)
            .collect();
        for (k, want) in at.iter().enumerate() {
            // SOURCE.md samples frame floor(n k / 4), the last frame for 100 %.
            let f = (frames * k / 4).min(frames - 1);
            assert!(
                (d[f] - want).abs() < TABLE_TOL,
                "take {take} frame {f}: hip-hip {} units, SOURCE.md says {want}",
                d[f]
            );
        }
        let every4: Vec<f64> = d.iter().step_by(4).copied().collect();
        let got = [
            quantile(&every4, 0.0),
            quantile(&every4, 0.5),
            quantile(&every4, 1.0),
        ];
        for (g, w) in got.iter().zip(mmm) {
            assert!(
                (g - w).abs() < 0.011,
                "take {take}: hip-hip min/med/max {got:?}, SOURCE.md {mmm:?}"
            );
        }

        let [sa, sb, mina, minb] = check_floor(take, &a, &b);
        eprintln!(
            "take {take}: pelvis-pelvis frame 0 {:.3} m, min {:.3} m; ankle rest height \
             60 {sa:.3} m, 61 {sb:.3} m; lowest ankle 60 {mina:.3} m, 61 {minb:.3} m",
            d[0] * SCALE,
            got[0] * SCALE
        );
        stance = (
            stance.0.min(sa),
            stance.1.max(sa),
            stance.2.min(sb),
            stance.3.max(sb),
        );
    }
    if let Some(r) = reference {
        for ((p, c), l) in bones().zip(r) {
            let note = if c == joint::SPINE {
                " (max; varies)"
            } else {
                ""
            };
            eprintln!("salsa bone {}-{}: {l:.6} m{note}", NAMES[p], NAMES[c]);
        }
    }
    eprintln!(
        "ankle rest height over the takes: 60 {:.3}..{:.3} m, 61 {:.3}..{:.3} m (floor y = 0)",
        stance.0, stance.1, stance.2, stance.3
    );
}

#[test]
fn errors_name_the_files() {
    let Some(dir) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let (fa, _) = files(&dir, "01");
    let (_, fb) = files(&dir, "02");
    let e = bvh::load_pair(&fa, &fb, &JointMapping::cmu_salsa())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("60_01_scaled.bvh and ")
            && e.ends_with("differ in length: 2242 frames and 2101 frames"),
        "{e}"
    );
    let mut names: [Vec<String>; 17] = Default::default();
    for (k, n) in names.iter_mut().enumerate() {
        *n = JointMapping::cmu_salsa().names(k).to_vec();
    }
    names[joint::R_ANKLE] = vec!["rAnkle".into()];
    let m = JointMapping::new(SCALE, names).unwrap();
    let e = bvh::read(&fa).unwrap().persons(&m).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "{}: the mapping puts r_ankle on BVH joint `rAnkle`, which the file does not have",
            fa.display()
        )
    );
}

#[test]
fn parse_time() {
    let Some(dir) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    // 60_09 is the largest file (3.3 MB).
    let path = dir.join("60/60_09_scaled.bvh");
    let text = std::fs::read_to_string(&path).unwrap();
    let t = Instant::now();
    let b = bvh::parse(&text).unwrap();
    let parse = t.elapsed();
    let t = Instant::now();
    let p = b.persons(&JointMapping::cmu_salsa()).unwrap();
    let fk = t.elapsed();
    eprintln!(
        "60_09 ({} bytes, {} frames x {} channels): parse {parse:?}, FK + mapping {fk:?}",
        text.len(),
        p.len(),
        b.channel_count()
    );
    assert_eq!(b.channel_count(), 132);
    assert!(parse.as_secs_f64() < 1.0);
}

/// The first `rows` frames of 60_01, with its full real header.
fn real_header() -> Option<&'static str> {
    static TEXT: OnceLock<Option<String>> = OnceLock::new();
    TEXT.get_or_init(|| {
        let dir = pairlift_io::data::test_data("cmu-salsa")?;
        let text = std::fs::read_to_string(dir.join("60/60_01_scaled.bvh")).ok()?;
        let motion = text.find("MOTION")?;
        let rows: String = text[motion..]
            .lines()
            .take(5)
            .collect::<Vec<_>>()
            .join("\n");
        Some(format!("{}{rows}\n", &text[..motion]).replace("Frames: 2242", "Frames: 2"))
    })
    .as_deref()
}

const SPICE: &[&str] = &[
    "{",
    "}",
    "\n",
    " ",
    "JOINT x {",
    "End Site",
    "OFFSET",
    "CHANNELS 6",
    "Zrotation",
    "MOTION",
    "Frames: 4000000000",
    "nan",
    "inf",
    "1e999",
    "ROOT",
    "hip",
];

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 200,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("regressions"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_real_headers_never_panic(
        edits in proptest::collection::vec((any::<usize>(), 0usize..4, any::<usize>()), 1..8)
    ) {
        let Some(base) = real_header() else { return Ok(()) };
        prop_assert!(bvh::parse(base).is_ok());
        let mut b = base.as_bytes().to_vec();
        for (pos, kind, pick) in edits {
            let at = pos % (b.len() + 1);
            match kind {
                0 => b.truncate(at),
                1 => {
                    let end = (at + 1 + pick % 64).min(b.len());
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
        if let Ok(parsed) = bvh::parse(&String::from_utf8_lossy(&b)) {
            let _ = parsed.persons(&JointMapping::cmu_salsa());
        }
    }
}
