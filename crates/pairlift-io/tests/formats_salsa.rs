//! Round trips of a real take (salsa 01, both dancers, all 2242 frames) through every pose-pair
//! format pairlift writes, and mutated real files through every reader. Skips (with a message)
//! where the data are absent.

use pairlift_core::skeleton::PosePair;
use pairlift_io::asfamc::{cmu_mapping, parse_amc, parse_asf};
use pairlift_io::bvh::write::{BvhExport, export_mapping, pairs_bvh, pairs_bvh_split};
use pairlift_io::bvh::{self, JointMapping, pair_takes};
use pairlift_io::json::{posepairs_json, read_posepairs, write_atomic};
use pairlift_io::npy;
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;
use std::path::PathBuf;
use std::sync::OnceLock;

fn take01() -> Option<&'static Vec<PosePair>> {
    static PAIRS: OnceLock<Option<Vec<PosePair>>> = OnceLock::new();
    PAIRS
        .get_or_init(|| {
            let dir = pairlift_io::data::test_data("cmu-salsa")?;
            Some(
                bvh::load_pair(
                    dir.join("60/60_01_scaled.bvh"),
                    dir.join("61/61_01_scaled.bvh"),
                    &JointMapping::cmu_salsa(),
                )
                .unwrap(),
            )
        })
        .as_ref()
}

fn max_err(a: &[PosePair], b: &[PosePair]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| p.0.iter().zip(&q.0).map(|(x, y)| (*x - *y).length()))
        .fold(0.0, f64::max)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-fs-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

#[test]
fn salsa_take_round_trips_through_every_format() {
    let Some(pairs) = take01() else {
        return;
    };
    for (units, label) in [(100.0, "cm"), (1.0, "m")] {
        let opts = BvhExport {
            frame_time: 1.0 / 120.0,
            units_per_metre: units,
        };
        let one = bvh::parse(&pairs_bvh(pairs, &opts).unwrap()).unwrap();
        let a = one.persons(&export_mapping("A_", units).unwrap()).unwrap();
        let b = one.persons(&export_mapping("B_", units).unwrap()).unwrap();
        let e1 = max_err(pairs, &pair_takes(&a, &b).unwrap());
        let [ta, tb] = pairs_bvh_split(pairs, &opts).unwrap();
        let m = export_mapping("", units).unwrap();
        let a = bvh::parse(&ta).unwrap().persons(&m).unwrap();
        let b = bvh::parse(&tb).unwrap().persons(&m).unwrap();
        let e2 = max_err(pairs, &pair_takes(&a, &b).unwrap());
        eprintln!(
            "salsa 01 BVH ({label}) re-read: max error {e1:.2e} m (one file), {e2:.2e} m (two files)"
        );
        assert!(e1 < 1e-4 && e2 < 1e-4);
        assert!((one.frame_time() - 1.0 / 120.0).abs() < 1e-8);
    }
    let j = tmp("t.json");
    write_atomic(&j, posepairs_json(pairs).as_bytes()).unwrap();
    assert_eq!(&read_posepairs(&j).unwrap(), pairs, "JSON is exact");
    let (n, z) = (tmp("t.npy"), tmp("t.npz"));
    npy::write_pairs_npy(&n, pairs).unwrap();
    npy::write_pairs_npz(&z, pairs).unwrap();
    let en = max_err(pairs, &npy::read_pairs_npy(&n).unwrap());
    let ez = max_err(pairs, &npy::read_pairs_npz(&z).unwrap());
    eprintln!("salsa 01 .npy / .npz (float32) re-read: max error {en:.2e} / {ez:.2e} m");
    assert!(en < 1e-6 && ez < 1e-6);
}

/// `text` with byte edits: (position, kind, value) deletes, duplicates a line or overwrites.
fn mutate(text: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut b = text.to_vec();
    for &(pos, kind, v) in edits {
        let at = pos % (b.len() + 1);
        match kind % 3 {
            0 => {
                let end = (at + 1 + v as usize % 32).min(b.len());
                b.drain(at..end);
            }
            1 => {
                let line_end = b[at..]
                    .iter()
                    .position(|&c| c == b'\n')
                    .map_or(b.len(), |i| at + i + 1);
                let line: Vec<u8> = b[at..line_end].to_vec();
                b.splice(at..at, line);
            }
            _ => {
                if at < b.len() {
                    b[at] = v;
                }
            }
        }
    }
    b
}

struct Real {
    asf: String,
    amc: String,
    bvh: String,
}

fn real() -> Option<&'static Real> {
    static R: OnceLock<Option<Real>> = OnceLock::new();
    R.get_or_init(|| {
        let dir = pairlift_io::data::test_data("cmu-salsa")?;
        let amc = std::fs::read_to_string(dir.join("asfamc/60_01.amc")).unwrap();
        // The header and the first three frames (30 lines each after the three header lines).
        let amc: String = amc.split_inclusive('\n').take(3 + 3 * 30).collect();
        let pairs = take01()?;
        Some(Real {
            asf: std::fs::read_to_string(dir.join("asfamc/60.asf")).unwrap(),
            amc,
            bvh: pairs_bvh(&pairs[..3], &BvhExport::default()).unwrap(),
        })
    })
    .as_ref()
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 128,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("regressions"))),
        ..ProptestConfig::default()
    })]

    #[test]
    fn mutated_real_asf_amc_never_panic(
        e1 in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 0..6),
        e2 in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 0..6),
    ) {
        let Some(r) = real() else { return Ok(()) };
        let asf = String::from_utf8_lossy(&mutate(r.asf.as_bytes(), &e1)).into_owned();
        if let Ok(s) = parse_asf(&asf) {
            let amc = String::from_utf8_lossy(&mutate(r.amc.as_bytes(), &e2)).into_owned();
            if let Ok(m) = parse_amc(&amc, &s) {
                let _ = s.persons(&m, &cmu_mapping(&s));
            }
        }
    }

    #[test]
    fn mutated_exported_bvh_never_panics(
        e in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..8),
    ) {
        let Some(r) = real() else { return Ok(()) };
        let text = String::from_utf8_lossy(&mutate(r.bvh.as_bytes(), &e)).into_owned();
        if let Ok(b) = bvh::parse(&text) {
            let _ = b.persons(&export_mapping("A_", 100.0).unwrap());
        }
    }

    #[test]
    fn mutated_npy_npz_never_panic(
        e in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..8),
    ) {
        let Some(pairs) = take01() else { return Ok(()) };
        let p = std::path::Path::new("x");
        let n = mutate(&npy::pairs_npy(&pairs[..4]), &e);
        if let Ok(a) = npy::parse_npy(&n, p) {
            let _ = npy::pairs_from_array(&a, p);
        }
        let _ = npy::parse_npz(&mutate(&npy::pairs_npz(&pairs[..4]).unwrap(), &e), p);
    }
}
