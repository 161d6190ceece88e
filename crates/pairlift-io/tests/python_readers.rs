//! Independent readers: what pairlift writes is opened by numpy (`.npy`, `.npz`) and by the `bvh`
//! package from PyPI with forward kinematics written here in numpy (`.bvh`); what numpy writes is
//! read by pairlift. Where python3, numpy or bvh is missing the tests print SKIPPED, unless
//! `PAIRLIFT_REQUIRE_PYTHON=1` (set by `.ci/run`), which makes that a failure.

use glam::DVec3;
use pairlift_core::demo::animation;
use pairlift_core::skeleton::{NJ2, PosePair};
use pairlift_io::bvh::write::{BvhExport, pairs_bvh, pairs_bvh_split};
use pairlift_io::data::python;
use pairlift_io::json::posepairs_json;
use pairlift_io::npy;
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-py-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// The demo couple (rigid bones), then the same with every joint jittered (stretching bones).
fn test_pairs() -> (Vec<PosePair>, Vec<PosePair>) {
    let rigid = animation(2.0);
    let jitter = rigid
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let mut q = *p;
            for (j, v) in q.0.iter_mut().enumerate() {
                let t = (k * NJ2 + j) as f64;
                *v += DVec3::new((t * 1.3).sin(), (t * 0.7).cos(), (t * 2.1).sin()) * 0.02;
            }
            q
        })
        .collect();
    (rigid, jitter)
}

const NUMPY_CHECK: &str = r#"
import json, sys
import numpy as np
want = np.array(json.load(open(sys.argv[1]))["pairs"])
a = np.load(sys.argv[2])
assert a.dtype == np.float32 and a.shape == want.shape, (a.dtype, a.shape)
z = np.load(sys.argv[3])
assert sorted(z.files) == ["joint_names", "pairs", "parents"], z.files
assert z["pairs"].dtype == np.float32 and z["pairs"].shape == want.shape
assert list(z["joint_names"])[:3] == ["pelvis", "r_hip", "r_knee"], z["joint_names"]
assert z["parents"].tolist() == [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
print(abs(a - want).max(), abs(z["pairs"] - want).max())
# numpy's own files, for pairlift to read: compressed, float64, big-endian.
np.savez_compressed(sys.argv[4], pairs=want, other=np.arange(3))
np.save(sys.argv[5], want.astype(">f8"))
"#;

#[test]
fn numpy_reads_npy_and_npz_and_pairlift_reads_numpy() {
    let (pairs, _) = test_pairs();
    let (j, a, z, zc, be) = (
        tmp("want.json"),
        tmp("p.npy"),
        tmp("p.npz"),
        tmp("numpy.npz"),
        tmp("numpy_be.npy"),
    );
    std::fs::write(&j, posepairs_json(&pairs)).unwrap();
    npy::write_pairs_npy(&a, &pairs).unwrap();
    npy::write_pairs_npz(&z, &pairs).unwrap();
    let Some(out) = python("numpy", NUMPY_CHECK, &[&j, &a, &z, &zc, &be]) else {
        return;
    };
    let errs: Vec<f64> = out.split_whitespace().map(|w| w.parse().unwrap()).collect();
    eprintln!("numpy reads pairlift .npy / .npz: max |error| {errs:?} m (float32)");
    assert!(errs.iter().all(|e| *e < 1e-6), "{errs:?}");
    // numpy.savez_compressed (deflated members) and a big-endian float64 .npy, read back exactly.
    assert_eq!(npy::read_pairs_npz(&zc).unwrap(), pairs);
    assert_eq!(npy::read_pairs_npy(&be).unwrap(), pairs);
}

/// Parses each BVH with the `bvh` package and does SPEC 9 forward kinematics in numpy; prints
/// the largest distance to the expected joints (metres) of each file.
const BVH_CHECK: &str = r#"
import json, sys
import numpy as np
from bvh import Bvh

def rot(axis, deg):
    a = np.radians(deg); c, s = np.cos(a), np.sin(a)
    m = np.zeros(a.shape + (3, 3)); m[..., 0, 0] = m[..., 1, 1] = m[..., 2, 2] = 1
    i, j = {"X": (1, 2), "Y": (2, 0), "Z": (0, 1)}[axis]
    m[..., i, i] = c; m[..., j, j] = c; m[..., i, j] = -s; m[..., j, i] = s
    return m

def positions(path):
    with open(path) as f:
        mocap = Bvh(f.read())
    rows = np.array(mocap.frames, dtype=float)
    assert rows.shape == (mocap.nframes, sum(len(mocap.joint_channels(n)) for n in mocap.get_joints_names()))
    out, world, col = {}, {}, 0
    for joint in mocap.get_joints():
        name = joint.name
        chans = mocap.joint_channels(name)
        t = np.tile(np.array(mocap.joint_offset(name)), (len(rows), 1))
        r = np.tile(np.eye(3), (len(rows), 1, 1))
        for c in chans:
            v = rows[:, col]; col += 1
            if c.endswith("position"):
                t[:, "XYZ".index(c[0])] += v
            else:
                r = r @ rot(c[0], v)
        p = mocap.joint_parent(name)
        if p is None:
            world[name] = (r, t)
        else:
            pr, pt = world[p.name]
            world[name] = (pr @ r, pt + np.einsum("fij,fj->fi", pr, t))
        out[name] = world[name][1]
    return out, mocap.frame_time

want = np.array(json.load(open(sys.argv[1]))["pairs"])
names = ["pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine", "thorax",
         "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder", "r_elbow", "r_wrist"]
one, ft = positions(sys.argv[2])
got = np.stack([one[p + n] for p in ("A_", "B_") for n in names], axis=1) / 100.0
print(abs(np.linalg.norm(got - want, axis=2)).max(), ft)
a, _ = positions(sys.argv[3]); b, _ = positions(sys.argv[4])
got = np.stack([a[n] for n in names] + [b[n] for n in names], axis=1) / 100.0
print(abs(np.linalg.norm(got - want, axis=2)).max())
"#;

fn check_bvh_with_python(pairs: &[PosePair], label: &str) {
    let (j, one, a, b) = (
        tmp(&format!("{label}.json")),
        tmp(&format!("{label}.bvh")),
        tmp(&format!("{label}_a.bvh")),
        tmp(&format!("{label}_b.bvh")),
    );
    std::fs::write(&j, posepairs_json(pairs)).unwrap();
    let opts = BvhExport {
        frame_time: 1.0 / 25.0,
        units_per_metre: 100.0,
    };
    std::fs::write(&one, pairs_bvh(pairs, &opts).unwrap()).unwrap();
    let [ta, tb] = pairs_bvh_split(pairs, &opts).unwrap();
    std::fs::write(&a, ta).unwrap();
    std::fs::write(&b, tb).unwrap();
    let Some(out) = python("numpy, bvh", BVH_CHECK, &[&j, &one, &a, &b]) else {
        return;
    };
    let v: Vec<f64> = out.split_whitespace().map(|w| w.parse().unwrap()).collect();
    eprintln!(
        "{label}: the bvh package + numpy FK: max joint error {:.2e} m (one file), {:.2e} m (two files); frame time {}",
        v[0], v[2], v[1]
    );
    assert!(v[0] < 1e-4 && v[2] < 1e-4, "{v:?}");
    assert!((v[1] - 0.04).abs() < 1e-8);
}

#[test]
fn the_bvh_package_reads_exported_bvh() {
    let (rigid, jitter) = test_pairs();
    check_bvh_with_python(&rigid, "demo");
    check_bvh_with_python(&jitter, "jitter");
}

#[test]
fn the_bvh_package_reads_an_exported_salsa_take() {
    let Some(dir) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let m = pairlift_io::bvh::JointMapping::cmu_salsa();
    let pairs = pairlift_io::bvh::load_pair(
        dir.join("60/60_01_scaled.bvh"),
        dir.join("61/61_01_scaled.bvh"),
        &m,
    )
    .unwrap();
    let every_8th: Vec<PosePair> = pairs.iter().step_by(8).copied().collect();
    check_bvh_with_python(&every_8th, "salsa01");
}
