//! The original CMU ASF/AMC of take 60_01 (`cmu-salsa/asfamc`) through the ASF/AMC reader and the
//! SPEC 9 mapping, checked against the same take's BVH (`60/60_01_scaled.bvh`, salsa mapping) as
//! SOURCE.md describes: one similarity transform over all frames, then per-joint mean distances in
//! the ASF's real metres. Skips (with a message) where the data are absent.

use glam::DVec3;
use nalgebra::{Matrix3, Vector3};
use pairlift_core::skeleton::{NAMES, NJ, Person, joint};
use pairlift_io::asfamc::{self, cmu_mapping};
use pairlift_io::bvh::{self, JointMapping};
use pairlift_io::data::test_data;

/// The similarity (s, R, t) minimising sum |s R x + t - y|^2 (Umeyama 1991).
fn umeyama(x: &[DVec3], y: &[DVec3]) -> (f64, Matrix3<f64>, Vector3<f64>) {
    let v = |p: &DVec3| Vector3::new(p.x, p.y, p.z);
    let n = x.len() as f64;
    let mx = x.iter().map(v).sum::<Vector3<f64>>() / n;
    let my = y.iter().map(v).sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var = 0.0;
    for (a, b) in x.iter().zip(y) {
        let (a, b) = (v(a) - mx, v(b) - my);
        cov += b * a.transpose();
        var += a.norm_squared();
    }
    cov /= n;
    var /= n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var;
    (s, r, my - s * r * mx)
}

#[test]
fn asf_amc_matches_the_bvh_of_the_same_take() {
    let Some(dir) = test_data("cmu-salsa") else {
        return;
    };
    let asf = asfamc::read_asf(dir.join("asfamc/60.asf")).unwrap();
    assert_eq!(asf.length_unit(), 0.45);
    assert_eq!(asf.bones().len(), 30);
    let amc = asfamc::read_amc(dir.join("asfamc/60_01.amc"), &asf).unwrap();
    assert_eq!(amc.frame_count(), 2242, "SOURCE.md: 2242 frames");
    assert_eq!(amc.frame_numbers()[0], 1);
    let a: Vec<Person> = asf.persons(&amc, &cmu_mapping(&asf)).unwrap();
    let b: Vec<Person> = bvh::read(dir.join("60/60_01_scaled.bvh"))
        .unwrap()
        .persons(&JointMapping::cmu_salsa())
        .unwrap();
    assert_eq!(a.len(), b.len());

    // The ASF skeleton in metres: a plausible adult (SOURCE.md: the offsets match 60.asf).
    let leg = (a[0][joint::L_HIP] - a[0][joint::L_KNEE]).length()
        + (a[0][joint::L_KNEE] - a[0][joint::L_ANKLE]).length();
    assert!((0.75..1.0).contains(&leg), "leg {leg} m");

    // One similarity of the BVH joints onto the ASF joints, every frame, every joint.
    let xs: Vec<DVec3> = b.iter().flatten().copied().collect();
    let ys: Vec<DVec3> = a.iter().flatten().copied().collect();
    let (s, r, t) = umeyama(&xs, &ys);
    let mut mean = [0.0; NJ];
    for (pb, pa) in b.iter().zip(&a) {
        for j in 0..NJ {
            let q = s * r * Vector3::new(pb[j].x, pb[j].y, pb[j].z) + t;
            mean[j] += (q - Vector3::new(pa[j].x, pa[j].y, pa[j].z)).norm() / a.len() as f64;
        }
    }
    eprintln!("60_01 ASF/AMC vs BVH: similarity scale {s:.4} (BVH metres -> ASF metres)");
    for j in 0..NJ {
        eprintln!("  {:<11} {:.3} m", NAMES[j], mean[j]);
    }
    // SOURCE.md: knees and ankles 3-5 cm, neck 2.5 cm, elbows 10-11 cm, wrists 12-16 cm, and the
    // BVH hip about 13 cm from CMU's root. The bounds leave room around those.
    assert!((0.9..1.1).contains(&s), "scale {s}");
    for j in [joint::R_KNEE, joint::L_KNEE, joint::R_ANKLE, joint::L_ANKLE] {
        assert!(mean[j] < 0.07, "{} {}", NAMES[j], mean[j]);
    }
    assert!(mean[joint::NECK] < 0.06, "neck {}", mean[joint::NECK]);
    for j in [joint::R_ELBOW, joint::L_ELBOW] {
        assert!(mean[j] < 0.14, "{} {}", NAMES[j], mean[j]);
    }
    for j in [joint::R_WRIST, joint::L_WRIST] {
        assert!(mean[j] < 0.2, "{} {}", NAMES[j], mean[j]);
    }
    assert!(
        mean[joint::PELVIS] > 0.05 && mean[joint::PELVIS] < 0.2,
        "pelvis {}",
        mean[0]
    );
    let avg = mean.iter().sum::<f64>() / NJ as f64;
    assert!(avg < 0.1, "mean over joints {avg}");
}
