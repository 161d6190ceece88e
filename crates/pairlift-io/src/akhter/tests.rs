//! The Akhter & Black model on its own files, read in place (research-only: nothing copied).

use super::*;
use glam::DQuat;
use pairlift_core::prior::JointLimits;
use pairlift_core::prior::akhter::{BONE_NAMES, EDGES};
use pairlift_core::skeleton::{NJ, Person, bones, joint};

fn dir() -> Option<PathBuf> {
    crate::data::test_data("akhter-black-poseprior")
}

fn model(dir: &Path) -> AkhterBlack {
    load_akhter_black(dir.join("jointAngleModel_v2.mat")).unwrap_or_else(|e| panic!("{e}"))
}

fn pose(dir: &Path, file: &str, var: &str) -> [DVec3; MODEL_NJ] {
    let f = mat5::read(dir.join(file)).unwrap_or_else(|e| panic!("{e}"));
    model_pose(&f, var).unwrap_or_else(|e| panic!("{e}"))
}

fn invalid_names(flags: &[bool; 16]) -> Vec<&'static str> {
    (0..16)
        .filter(|&b| !flags[b])
        .map(|b| BONE_NAMES[b])
        .collect()
}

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

fn dir_deg(x: f64, y: f64, z: f64) -> DVec3 {
    DVec3::new(x, y, z).normalize()
}

/// A hand-made standing pose of our skeleton, metres, right-handed: facing +z, y up, its
/// right at -x. Arms hang with the forearms 20 degrees forward, knees bent 10 degrees.
fn standing() -> Person {
    let mut p = [DVec3::ZERO; NJ];
    let (s5, c5) = 5f64.to_radians().sin_cos();
    let (s20, c20) = 20f64.to_radians().sin_cos();
    p[joint::PELVIS] = DVec3::new(0.0, 1.0, 0.0);
    p[joint::R_HIP] = DVec3::new(-0.12, 1.0, 0.0);
    p[joint::L_HIP] = DVec3::new(0.12, 1.0, 0.0);
    for (h, k, a) in [
        (joint::R_HIP, joint::R_KNEE, joint::R_ANKLE),
        (joint::L_HIP, joint::L_KNEE, joint::L_ANKLE),
    ] {
        p[k] = p[h] + DVec3::new(0.0, -c5, s5) * 0.45;
        p[a] = p[k] + DVec3::new(0.0, -c5, -s5) * 0.44;
    }
    p[joint::SPINE] = DVec3::new(0.0, 1.25, 0.0);
    p[joint::THORAX] = DVec3::new(0.0, 1.5, 0.0);
    p[joint::NECK] = DVec3::new(0.0, 1.6, 0.03);
    p[joint::HEAD] = DVec3::new(0.0, 1.72, 0.03);
    p[joint::R_SHOULDER] = DVec3::new(-0.17, 1.5, 0.0);
    p[joint::L_SHOULDER] = DVec3::new(0.17, 1.5, 0.0);
    for (sh, el, wr, side) in [
        (joint::R_SHOULDER, joint::R_ELBOW, joint::R_WRIST, -1.0),
        (joint::L_SHOULDER, joint::L_ELBOW, joint::L_WRIST, 1.0),
    ] {
        p[el] = p[sh] + dir_deg(side * 0.05, -1.0, 0.0) * 0.28;
        p[wr] = p[el] + DVec3::new(0.0, -c20, s20) * 0.25;
    }
    p
}

/// The same pose seen through a mirror (x -> -x), labels kept: what the model would see
/// of `p` if we did not mirror it.
fn mirrored(p: &Person) -> Person {
    p.map(|q| DVec3::new(-q.x, q.y, q.z))
}

fn bad_joints(m: &AkhterBlack, p: &Person) -> Vec<&'static str> {
    let f = m.invalid_joints(p);
    (0..NJ)
        .filter(|&j| f[j])
        .map(|j| pairlift_core::skeleton::NAMES[j])
        .collect()
}

/// A right upper arm (and a forearm in line with it) along `heading` degrees around the
/// vertical from straight ahead (-90 = out to the right side) and `elevation` from horizontal.
fn right_arm(heading: f64, elevation: f64) -> Person {
    let (se, ce) = elevation.to_radians().sin_cos();
    let (sh, ch) = heading.to_radians().sin_cos();
    let d = DVec3::new(sh * ce, se, ch * ce);
    let mut a = standing();
    a[joint::R_ELBOW] = a[joint::R_SHOULDER] + d * 0.28;
    a[joint::R_WRIST] = a[joint::R_ELBOW] + d * 0.25;
    a
}

/// Model-skeleton poses: the torso of `Si`, every other bone turned anywhere.
fn random_native(si: &[DVec3; MODEL_NJ], rng: &mut Rng) -> [DVec3; MODEL_NJ] {
    let mut s = *si;
    for (k, &(p, c)) in EDGES.iter().enumerate() {
        let bone = si[p] - si[c];
        s[c] = if [0usize, 1, 4, 8, 12].contains(&k) {
            s[p] - bone
        } else {
            s[p] - rng.unit() * bone.length()
        };
    }
    s
}

/// Our-skeleton poses: a plausible torso, limbs and head anywhere.
fn random_person(rng: &mut Rng) -> Person {
    let mut p = [DVec3::ZERO; NJ];
    let (up, right) = (DVec3::Y, DVec3::NEG_X);
    p[joint::R_HIP] = right * 0.12;
    p[joint::L_HIP] = -right * 0.12;
    p[joint::SPINE] = up * 0.25 + rng.unit() * 0.02;
    p[joint::THORAX] = up * 0.5 + rng.unit() * 0.02;
    p[joint::NECK] = p[joint::THORAX] + up * 0.1;
    p[joint::HEAD] = p[joint::NECK] + rng.unit() * 0.12;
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
    let (q, t) = (rng.rotation(), rng.unit() * 3.0);
    p.map(|x| q * x + t)
}

fn lengths(p: &Person) -> Vec<f64> {
    bones().map(|(a, b)| (p[a] - p[b]).length()).collect()
}

#[test]
fn akhter_loads_both_model_versions() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    assert_eq!(m.name(), "akhter-black");
    let v1 = load_akhter_black(d.join("jointAngleModel.mat")).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(v1.violations(&standing()), 0);
}

#[test]
fn akhter_load_errors_name_the_file() {
    let Some(d) = dir() else { return };
    let e = load_akhter_black(d.join("staticPose.mat"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("staticPose.mat") && e.contains("`jmp` is missing"),
        "{e}"
    );
    let e = load_akhter_black(d.join("no-such.mat"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cannot read") && e.contains("no-such.mat"),
        "{e}"
    );
}

#[test]
fn akhter_static_and_test_poses_pass() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    for (file, var) in [("staticPose.mat", "Si"), ("testPose.mat", "S1")] {
        let s = pose(&d, file, var);
        let flags = m.check_native(&s);
        assert_eq!(invalid_names(&flags), Vec::<&str>::new(), "{var}");
        assert_eq!(m.nearest_valid_native(&s), s, "{var} needs no repair");
    }
}

#[test]
fn akhter_ignores_rotation_translation_and_scale() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    let si = pose(&d, "staticPose.mat", "Si");
    let s1 = pose(&d, "testPose.mat", "S1");
    let mut rng = Rng(17);
    let mut poses = vec![si, s1];
    poses.extend((0..100).map(|_| random_native(&si, &mut rng)));
    let mut invalid = 0;
    for s in &poses {
        let flags = m.check_native(s);
        invalid += flags.iter().filter(|f| !**f).count();
        for _ in 0..10 {
            let (q, t, k) = (rng.rotation(), rng.unit() * 50.0, 0.01 + 10.0 * rng.next());
            assert_eq!(m.check_native(&s.map(|x| q * x * k + t)), flags);
        }
    }
    assert!(
        invalid > 300,
        "random poses should often be invalid: {invalid}"
    );
    // Our skeleton too: the standing pose stays valid however it is turned.
    for _ in 0..1000 {
        let q = rng.rotation();
        assert_eq!(m.violations(&standing().map(|x| q * x)), 0);
    }
}

#[test]
fn akhter_flags_impossible_poses() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    assert_eq!(bad_joints(&m, &standing()), Vec::<&str>::new());
    let (s60, c60) = 60f64.to_radians().sin_cos();
    // The right knee bent 60 degrees backwards (the ankle ahead of the knee).
    let mut knee = standing();
    knee[joint::R_ANKLE] = knee[joint::R_KNEE] + DVec3::new(0.0, -c60, s60) * 0.44;
    assert_eq!(bad_joints(&m, &knee), ["r_ankle"]);
    // The left elbow bent 60 degrees backwards.
    let mut elbow = standing();
    elbow[joint::L_WRIST] = elbow[joint::L_ELBOW] + DVec3::new(0.0, -c60, -s60) * 0.25;
    assert_eq!(bad_joints(&m, &elbow), ["l_wrist"]);
    // The right upper arm through the chest, out to the left.
    assert!(bad_joints(&m, &right_arm(90.0, 0.0)).contains(&"r_elbow"));
    // The T-pose arm passes, exactly horizontal too (the release's empty bin 121 is wrapped).
    let mut t = standing();
    t[joint::R_ELBOW] = t[joint::R_SHOULDER] + DVec3::NEG_X * 0.28;
    t[joint::R_WRIST] = t[joint::R_ELBOW] + DVec3::NEG_X * 0.25;
    for p in [
        t,
        right_arm(-90.0, 0.0),
        right_arm(-90.0, 1.0),
        right_arm(-90.0, -1.0),
    ] {
        assert!(!m.invalid_joints(&p)[joint::R_ELBOW]);
    }
    // Each is repaired to a pose the model accepts, bone lengths kept.
    for p in [knee, elbow, right_arm(90.0, 0.0)] {
        let v = m.nearest_valid(&p);
        assert_eq!(m.violations(&v), 0);
        for (a, b) in lengths(&p).iter().zip(lengths(&v)) {
            assert!((a - b).abs() < 1e-9);
        }
    }
}

#[test]
fn akhter_needs_the_mirror_for_right_handed_poses() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    // Without the mirror a standing pose faces backwards to the model: the forearms, bent
    // forwards, read as elbows bent backwards.
    assert_eq!(bad_joints(&m, &standing()), Vec::<&str>::new());
    assert_eq!(
        bad_joints(&m, &mirrored(&standing())),
        ["l_wrist", "r_wrist"]
    );
    // Reaching forwards: accepted with the mirror, refused without it.
    for (h, e) in [(0.0, 20.0), (-20.0, 20.0), (20.0, 20.0), (-20.0, -20.0)] {
        let p = right_arm(h, e);
        assert!(
            !m.invalid_joints(&p)[joint::R_ELBOW],
            "heading {h} elevation {e}"
        );
        assert!(
            m.invalid_joints(&mirrored(&p))[joint::R_ELBOW],
            "heading {h} elevation {e}"
        );
    }
}

#[test]
fn akhter_repair_leaves_no_violation() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    let mut rng = Rng(23);
    let (mut before, mut moved) = (0, 0.0f64);
    for _ in 0..2000 {
        let p = random_person(&mut rng);
        before += m.violations(&p);
        let v = m.nearest_valid(&p);
        assert_eq!(
            m.violations(&v),
            0,
            "left invalid: {:?}",
            bad_joints(&m, &v)
        );
        for (a, b) in lengths(&p).iter().zip(lengths(&v)) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        for j in [
            joint::PELVIS,
            joint::R_HIP,
            joint::L_HIP,
            joint::SPINE,
            joint::THORAX,
        ] {
            assert_eq!(v[j], p[j]);
        }
        assert_eq!(m.nearest_valid(&v), v, "a valid pose is kept");
        moved = moved.max((v[joint::R_WRIST] - p[joint::R_WRIST]).length());
    }
    assert!(before > 5000 && moved > 0.1, "{before} {moved}");
}

#[test]
fn akhter_native_repair_leaves_only_feet() {
    let Some(d) = dir() else { return };
    let m = model(&d);
    let si = pose(&d, "staticPose.mat", "Si");
    let mut rng = Rng(29);
    let mut left = [0usize; 16];
    for _ in 0..500 {
        let r = m.nearest_valid_native(&random_native(&si, &mut rng));
        for (b, ok) in m.check_native(&r).iter().enumerate() {
            left[b] += !*ok as usize;
        }
    }
    eprintln!("bones left invalid after native repair of 500 random poses: {left:?}");
    // Feet can stay invalid: when a lower leg's bin has no foot plane, only moving the
    // lower leg would help, and the repair turns only torso children for that.
    for (b, n) in left.iter().enumerate() {
        assert!(*n == 0 || b == 11 || b == 15, "{}: {n}", BONE_NAMES[b]);
    }
}
