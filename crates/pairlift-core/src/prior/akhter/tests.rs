//! Tests on a synthetic model (the real one is research-only; pairlift-io tests it in place).

use super::*;
use crate::skeleton::{NJ, bones};

/// A small deterministic generator (xorshift64*), so the tests need no extra crate.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn unit(&mut self) -> DVec3 {
        loop {
            let v = DVec3::new(self.next(), self.next(), self.next()) * 2.0 - 1.0;
            let n = v.length();
            if n > 0.1 && n <= 1.0 {
                return v / n;
            }
        }
    }
    fn rotation(&mut self) -> DQuat {
        DQuat::from_axis_angle(self.unit(), self.next() * std::f64::consts::TAU)
    }
}

const JMP: f64 = 3.0;
const NAZ: usize = 121;
const NEL: usize = 61;

/// A made-up static pose in the model's skeleton (y up), for `di`.
fn static_pose() -> [DVec3; MODEL_NJ] {
    let v = DVec3::new;
    [
        v(0.0, 0.0, 0.0),
        v(0.0, 0.5, 0.0),
        v(0.0, 0.5, 0.2),
        v(0.0, 0.2, 0.2),
        v(-0.1, 0.0, 0.2),
        v(0.0, 0.5, -0.2),
        v(0.0, 0.2, -0.2),
        v(-0.1, 0.0, -0.2),
        v(0.0, 0.75, 0.0),
        v(0.0, -0.05, 0.1),
        v(0.0, -0.5, 0.1),
        v(0.05, -0.95, 0.1),
        v(-0.1, -1.0, 0.1),
        v(0.0, -0.05, -0.1),
        v(0.0, -0.5, -0.1),
        v(0.05, -0.95, -0.1),
        v(-0.1, -1.0, -0.1),
    ]
}

fn grid(dims: &[usize], f: impl Fn(usize, usize, usize) -> f64) -> Grid {
    let n: usize = dims.iter().product();
    let per = NAZ * NEL;
    let data = (0..n)
        .map(|i| f(i % NAZ, (i % per) / NAZ, i / per))
        .collect();
    Grid {
        dims: dims.to_vec(),
        data,
    }
}

fn bin_dir(t: usize, p: usize) -> DVec3 {
    let az = (-180.0 + (t as f64 + 0.5) * JMP).to_radians();
    let el = (-90.0 + (p as f64 + 0.5) * JMP).to_radians();
    DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

/// Synthetic grids: torso children occupy a cap of 70 degrees; other bones must stay within
/// a cap around a direction that turns with the parent's bin; no plane at the lowest row.
fn parts() -> AkhterBlackParts {
    let s = static_pose();
    let mut p = AkhterBlackParts {
        jmp: JMP,
        edges: EDGES.iter().map(|&(a, b)| [a + 1, b + 1]).collect(),
        chlds: CHLDS.iter().map(|b| b + 1).collect(),
        prnts: PRNTS.iter().map(|b| b + 1).collect(),
        a: [0.9, 0.1, 0.2],
        di: EDGES
            .iter()
            .map(|&(a, b)| (s[a] - s[b]).to_array())
            .collect(),
        ..AkhterBlackParts::default()
    };
    for (i, &parent) in PRNTS.iter().enumerate() {
        if [R_SHLDR, L_SHLDR, R_HIP, L_HIP].contains(&parent) {
            let c = DVec3::new(0.3, -0.8, 0.5 - 0.1 * i as f64).normalize();
            p.angle_sprd.push(Some(grid(&[NAZ, NEL], |t, q, _| {
                (bin_dir(t, q).dot(c) > 0.34) as u8 as f64
            })));
            p.sep_plane.push(None);
            p.e2.push(None);
            p.bounds.push(None);
        } else {
            let plane = move |t: usize, q: usize, c: usize| {
                if q == 0 {
                    return f64::NAN;
                }
                let n = (bin_dir(t, q) + DVec3::new(0.5, 0.0, 0.0)).normalize() * 2.0;
                [n.x, n.y, n.z, -0.6][c]
            };
            p.sep_plane.push(Some(grid(&[NAZ, NEL, 4], plane)));
            p.e2.push(Some(grid(&[NAZ, NEL, 3], |_, _, c| [0.0, 1.0, 0.3][c])));
            p.bounds.push(Some(grid(&[NAZ, NEL, 4], |_, _, c| {
                [-0.7, 0.6, -0.5, 0.8][c]
            })));
            // The lower legs get an occupancy grid too, as in the real file.
            let spread =
                (i == 6 || i == 9).then(|| grid(&[NAZ, NEL], |t, _, _| (t % 4 != 0) as u8 as f64));
            p.angle_sprd.push(spread);
        }
    }
    p
}

fn model() -> AkhterBlack {
    AkhterBlack::from_parts(parts()).expect("synthetic model builds")
}

/// A random pose of our skeleton: a proper torso, limbs pointing anywhere.
fn random_person(rng: &mut Rng) -> Person {
    let mut p = [DVec3::ZERO; NJ];
    let up = DVec3::Y;
    let right = DVec3::NEG_X; // right-handed, facing +z
    p[joint::PELVIS] = DVec3::new(rng.next(), rng.next(), rng.next());
    p[joint::R_HIP] = p[joint::PELVIS] + right * 0.12;
    p[joint::L_HIP] = p[joint::PELVIS] - right * 0.12;
    p[joint::SPINE] = p[joint::PELVIS] + up * 0.25 + rng.unit() * 0.02;
    p[joint::THORAX] = p[joint::SPINE] + up * 0.25 + rng.unit() * 0.02;
    p[joint::NECK] = p[joint::THORAX] + (up + rng.unit() * 0.3).normalize() * 0.1;
    p[joint::HEAD] = p[joint::NECK] + (up + rng.unit() * 0.5).normalize() * 0.12;
    p[joint::R_SHOULDER] = p[joint::THORAX] + right * 0.17;
    p[joint::L_SHOULDER] = p[joint::THORAX] - right * 0.17;
    for (a, b, c, l1, l2) in [
        (
            joint::R_SHOULDER,
            joint::R_ELBOW,
            joint::R_WRIST,
            0.28,
            0.25,
        ),
        (
            joint::L_SHOULDER,
            joint::L_ELBOW,
            joint::L_WRIST,
            0.28,
            0.25,
        ),
        (joint::R_HIP, joint::R_KNEE, joint::R_ANKLE, 0.45, 0.44),
        (joint::L_HIP, joint::L_KNEE, joint::L_ANKLE, 0.45, 0.44),
    ] {
        p[b] = p[a] + rng.unit() * l1;
        p[c] = p[b] + rng.unit() * l2;
    }
    p
}

fn lengths(p: &Person) -> Vec<f64> {
    bones().map(|(a, b)| (p[a] - p[b]).length()).collect()
}

#[test]
fn akhter_from_parts_checks_the_layout() {
    assert!(AkhterBlack::from_parts(parts()).is_ok());
    let mut p = parts();
    p.edges.swap(0, 1);
    assert!(
        AkhterBlack::from_parts(p)
            .unwrap_err()
            .to_string()
            .contains("edges")
    );
    let mut p = parts();
    p.prnts[0] = 1;
    assert!(AkhterBlack::from_parts(p).is_err());
    let mut p = parts();
    p.sep_plane[1] = Some(grid(&[NAZ, NEL, 3], |_, _, _| 0.0));
    let e = AkhterBlack::from_parts(p).unwrap_err().to_string();
    assert!(e.contains("sepPlane{2} must be [121, 61, 4]"), "{e}");
    let mut p = parts();
    p.angle_sprd.truncate(3);
    let e = AkhterBlack::from_parts(p).unwrap_err().to_string();
    assert!(e.contains("angleSprd{5} is missing"), "{e}");
    let mut p = parts();
    p.jmp = f64::NAN;
    assert!(AkhterBlack::from_parts(p).is_err());
    let mut p = parts();
    p.di.pop();
    assert!(AkhterBlack::from_parts(p).is_err());
    let mut p = parts();
    p.angle_sprd[0] = Some(grid(&[NAZ, NEL], |_, _, _| 0.0));
    assert!(
        AkhterBlack::from_parts(p)
            .unwrap_err()
            .to_string()
            .contains("no usable bin")
    );
}

#[test]
fn akhter_bins_follow_the_release() {
    let m = model();
    // +x: azimuth 0, elevation 0 -> bins 61, 31 (1-based).
    assert_eq!(m.bin(DVec3::X), Some(60 + NAZ * 30));
    // Just below azimuth 180 is bin 120; -180 is bin 1, and so is +180 exactly, which the
    // release puts in a bin 121 of its own.
    assert_eq!(m.bin(DVec3::new(-1.0, 1e-9, 0.0)), Some(119 + NAZ * 30));
    assert_eq!(m.bin(DVec3::new(-1.0, -0.0, 0.0)), Some(NAZ * 30));
    assert_eq!(m.bin(DVec3::new(-1.0, 0.0, 0.0)), Some(NAZ * 30));
    // Straight up is elevation 90: the release's row 61, here the top row 60.
    assert_eq!(m.bin(DVec3::Z), Some(60 + NAZ * 59));
    assert_eq!(m.bin(DVec3::new(1.0, 0.0, 1e9)), Some(60 + NAZ * 59));
    assert_eq!(m.bin(DVec3::ZERO * f64::NAN), None);
    for (k, c) in m.centres(&vec![true; NAZ * NEL]) {
        assert_eq!(m.bin(c), Some(k));
    }
}

#[test]
fn akhter_frames_are_rotations() {
    let m = model();
    let mut rng = Rng(7);
    for _ in 0..200 {
        let s = AkhterBlack::to_model(&random_person(&mut rng));
        let ev = m.evaluate(&bone_vectors(&s), &[true; 11]);
        for part in &m.parts {
            let r = ev.frames[part.bone];
            assert!(
                (r.transpose() * r - DMat3::IDENTITY)
                    .abs()
                    .to_cols_array()
                    .iter()
                    .all(|x| *x < 1e-12)
            );
            assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn akhter_is_rotation_translation_and_scale_invariant() {
    let m = model();
    let mut rng = Rng(11);
    let mut seen = [0usize; 2];
    for _ in 0..500 {
        let p = random_person(&mut rng);
        let flags = m.invalid_joints(&p);
        let (q, t, k) = (rng.rotation(), rng.unit() * 5.0, 0.1 + 3.0 * rng.next());
        let moved = p.map(|x| q * x * k + t);
        assert_eq!(m.invalid_joints(&moved), flags);
        seen[0] += flags.iter().filter(|f| **f).count();
        seen[1] += flags.iter().filter(|f| !**f).count();
    }
    // The synthetic grids give both outcomes often enough for the check to mean something.
    assert!(seen[0] > 500 && seen[1] > 500, "{seen:?}");
}

#[test]
fn akhter_repair_leaves_no_violation_and_keeps_lengths() {
    let m = model();
    let mut rng = Rng(3);
    let mut before = 0;
    for _ in 0..1000 {
        let p = random_person(&mut rng);
        before += m.violations(&p);
        let v = m.nearest_valid(&p);
        assert_eq!(m.violations(&v), 0, "{:?}", m.invalid_joints(&v));
        for (a, b) in lengths(&p).iter().zip(lengths(&v)) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        // The torso never moves.
        for j in [
            joint::PELVIS,
            joint::R_HIP,
            joint::L_HIP,
            joint::SPINE,
            joint::THORAX,
        ] {
            assert_eq!(v[j], p[j]);
        }
        assert_eq!(v[joint::R_SHOULDER], p[joint::R_SHOULDER]);
        // A valid pose is returned bit for bit.
        assert_eq!(m.nearest_valid(&v), v);
    }
    assert!(
        before > 1000,
        "the random poses should break the synthetic limits: {before}"
    );
}

#[test]
fn akhter_degenerate_poses_do_not_panic() {
    let m = model();
    let zero = [DVec3::ZERO; NJ];
    assert_eq!(m.violations(&zero), 9);
    assert_eq!(m.nearest_valid(&zero), zero);
    let mut rng = Rng(5);
    let mut p = random_person(&mut rng);
    p[joint::R_WRIST] = DVec3::splat(f64::NAN);
    assert!(m.invalid_joints(&p)[joint::R_WRIST]);
    assert_eq!(
        m.nearest_valid(&p).map(|x| x.is_nan()),
        p.map(|x| x.is_nan())
    );
    // A zero-length lower arm is invalid and cannot be turned.
    let mut p = random_person(&mut rng);
    p[joint::L_WRIST] = p[joint::L_ELBOW];
    assert!(m.invalid_joints(&p)[joint::L_WRIST]);
    let _ = m.nearest_valid(&p);
}

#[test]
fn akhter_native_and_mapped_agree() {
    let m = model();
    let mut rng = Rng(9);
    for _ in 0..100 {
        let p = random_person(&mut rng);
        let s = AkhterBlack::to_model(&p);
        let native = m.check_native(&s);
        let ours = m.invalid_joints(&p);
        for (b, &(_, c)) in EDGES.iter().enumerate() {
            if let Some(o) = JOINT_MAP[c] {
                assert_eq!(!native[b], ours[o], "bone {}", BONE_NAMES[b]);
            }
        }
    }
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    fn coord() -> impl Strategy<Value = f64> {
        prop_oneof![
            8 => -2.0..2.0f64,
            1 => Just(0.0),
            1 => prop::num::f64::ANY,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
        #[test]
        fn akhter_any_pose_never_panics(xs in proptest::collection::vec(coord(), 3 * NJ)) {
            let m = model();
            let mut p = [DVec3::ZERO; NJ];
            for (j, q) in p.iter_mut().enumerate() {
                *q = DVec3::new(xs[3 * j], xs[3 * j + 1], xs[3 * j + 2]);
            }
            let n = m.violations(&p);
            prop_assert!(n <= 9);
            let _ = m.nearest_valid(&p);
        }
    }
}
