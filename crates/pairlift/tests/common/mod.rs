//! Shared loaders for the tests that read the real data in place.
#![allow(dead_code)]

use pairlift_core::PosePair;
use pairlift_io::bvh::{JointMapping, load_pair};

/// The 14 salsa takes present in the data (take 08 is missing).
pub const TAKES: [&str; 14] = [
    "01", "02", "03", "04", "05", "06", "07", "09", "10", "11", "12", "13", "14", "15",
];

/// Every salsa take as pose-pairs (lead = A, follow = B), or `None` with a skip message.
pub fn salsa() -> Option<Vec<(String, Vec<PosePair>)>> {
    let dir = pairlift_io::data::test_data("cmu-salsa")?;
    let m = JointMapping::cmu_salsa();
    Some(
        TAKES
            .iter()
            .map(|t| {
                let a = dir.join(format!("60/60_{t}_scaled.bvh"));
                let b = dir.join(format!("61/61_{t}_scaled.bvh"));
                (
                    t.to_string(),
                    load_pair(&a, &b, &m).expect("salsa take loads"),
                )
            })
            .collect(),
    )
}

/// Pelvises closer than 1 m: the salsa experiment's close interaction (SPEC 9).
pub fn close(p: &PosePair) -> bool {
    (p.0[0] - p.0[pairlift_core::NJ]).length() < 1.0
}

/// `n` clips of 20 close frames (every 4th mocap frame), clip c from take `take_of(c)`, each
/// rendered under a random realistic view; also each clip's middle pose-pair.
pub fn salsa_clips(
    takes: &[(String, Vec<PosePair>)],
    n: usize,
    take_of: impl Fn(usize) -> usize,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (Vec<pairlift_core::knowledge::Sequence>, Vec<PosePair>) {
    use pairlift_core::synth::{Pixels, realistic_view, render_clip};
    use rand::RngExt;
    let mut seqs = Vec::with_capacity(n);
    let mut middles = Vec::with_capacity(n);
    for c in 0..n {
        let (_, pairs) = &takes[take_of(c)];
        let s = loop {
            let s = rng.random_range(0..pairs.len() - 80);
            if (0..20).all(|k| close(&pairs[s + 4 * k])) {
                break s;
            }
        };
        let clip: Vec<_> = (0..20).map(|k| pairs[s + 4 * k]).collect();
        middles.push(clip[10]);
        let r = render_clip(&clip, realistic_view(rng), Pixels::default(), 0).unwrap();
        seqs.push(pairlift_core::knowledge::Sequence {
            name: format!("c{c}"),
            frames: r.frames,
        });
    }
    (seqs, middles)
}

/// The built-in demo data as files in `dir`: annotations (one clip set) and a seed (the demo
/// couple), for tests that run `pairlift sample` without a data set.
pub fn demo_inputs(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let (ann, seed) = (dir.join("ann.json"), dir.join("seed.json"));
    std::fs::write(
        &ann,
        pairlift_io::json::annotations_json(&pairlift::demo_annotations(1)),
    )
    .unwrap();
    std::fs::write(
        &seed,
        pairlift_io::json::posepairs_json(&[pairlift_core::demo::couple(4.0)]),
    )
    .unwrap();
    (ann, seed)
}

/// `pairlift sample --annotations ANN --seeds SEED --out OUT` (the test adds the rest).
pub fn sample_cmd(
    ann: &std::path::Path,
    seed: &std::path::Path,
    out: &std::path::Path,
) -> std::process::Command {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_pairlift"));
    c.arg("sample")
        .arg("--annotations")
        .arg(ann)
        .arg("--seeds")
        .arg(seed)
        .arg("--out")
        .arg(out);
    c
}

/// A fresh, empty folder under the temp dir for one test (`prefix`, `name` and the process id).
pub fn fresh_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs pairlift in `dir`: (exit code, stdout, stderr).
pub fn pairlift_in<S: AsRef<std::ffi::OsStr>>(
    dir: &std::path::Path,
    args: &[S],
) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Copies a folder and everything in it.
pub fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}
