//! `pairlift complete --pairs`: 3D pose-pairs with missing joints (a depth sensor's), completed
//! from the run's samples nearest in D_I3 over the observed joints (paper Fig. 12).

use crate::completion3d::{Candidates, complete};
use anyhow::{Context, Result, bail};
use pairlift_io::json::{posepairs_json, read_posepairs_seen, write_atomic};
use rayon::prelude::*;
use serde_json::{Value, json};
use std::path::Path;

/// What a 3D completion reads and writes.
pub struct PairsJob<'a> {
    /// The run folder whose samples complete the pairs.
    pub run: &'a Path,
    /// pairlift.posepairs3d, version 2 where joints are missing (null).
    pub pairs: &'a Path,
    /// Where the completed pairs go (pairlift.posepairs3d with a "complete" section).
    pub out: &'a Path,
    /// Nearest samples the consensus is taken over.
    pub nearest: usize,
    /// Width of the blending Gaussian, metres.
    pub sigma: f64,
}

/// Completes every pair of `job.pairs` and writes `job.out`.
pub fn run(job: &PairsJob) -> Result<()> {
    if job.nearest == 0 {
        bail!("--nearest must be at least 1 (the samples the consensus is taken over)");
    }
    if !(job.sigma.is_finite() && job.sigma > 0.0) {
        bail!(
            "--sigma must be a positive number of metres (the blending width), found {}",
            job.sigma
        );
    }
    let observed = read_posepairs_seen(job.pairs)?;
    if observed.is_empty() {
        bail!("{}: no pairs to complete", job.pairs.display());
    }
    for (k, (p, seen)) in observed.iter().enumerate() {
        if let Some(why) = crate::commands::cli::pair_check::problem_seen(p, seen) {
            bail!("{}: pair #{k}: {why}", job.pairs.display());
        }
    }
    let (samples, _) = pairlift_io::index::read_samples(job.run)?;
    let candidates = Candidates::new(&samples);
    let npy = job.run.join("samples.npy");
    if candidates.is_empty() {
        bail!("{}: no samples", npy.display());
    }
    if job.nearest > candidates.len() {
        bail!(
            "{}: --nearest {} is more than the run's {} distinct samples ({} rows; a rejected \
             step repeats an earlier sample and counts once); ask for at most {}",
            npy.display(),
            job.nearest,
            candidates.len(),
            samples.len(),
            candidates.len()
        );
    }
    let done = observed
        .par_iter()
        .enumerate()
        .map(|(k, (obs, seen))| {
            complete(&candidates, obs, seen, job.nearest, job.sigma).with_context(|| {
                format!(
                    "{}: pair #{k}: nothing to complete it from",
                    job.pairs.display()
                )
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let completed: Vec<_> = done.iter().map(|d| d.pair).collect();
    let records: Vec<Value> = done
        .iter()
        .zip(&observed)
        .enumerate()
        .map(|(k, (d, (_, seen)))| {
            json!({"pair": k, "filled": pairlift_core::interaction::hidden_joints(seen), "neighbours": d.neighbours, "d_i3": d.d_i3})
        })
        .collect();
    let mut doc: Value = serde_json::from_str(&posepairs_json(&completed))?;
    doc["complete"] = json!({"format": "pairlift.complete", "version": 1, "mode": "pairs3d",
        "run": job.run.display().to_string(), "nearest": job.nearest, "sigma_m": job.sigma, "pairs": records});
    write_atomic(job.out, doc.to_string().as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DQuat, DVec3};
    use pairlift_core::skeleton::{NJ, NJ2, PosePair, joint};
    use std::path::PathBuf;

    fn moved(p: &PosePair, k: f64) -> PosePair {
        let r = DQuat::from_axis_angle(DVec3::new(0.3 + k, 1.0, -0.2 * k).normalize(), 0.4 * k);
        PosePair(p.0.map(|x| r * x + DVec3::new(0.5 * k, -0.3, 2.0 - k)))
    }

    /// A run folder of 12 rigid copies of `truth` (each repeated, as a rejected step) after 20
    /// other moments of the demo couple.
    fn tiny_run(dir: &Path, truth: &PosePair) -> PathBuf {
        let run = dir.join("run");
        std::fs::create_dir_all(&run).unwrap();
        let mut samples: Vec<PosePair> = (0..20)
            .map(|k| pairlift_core::demo::couple(k as f64 * 0.37 + 0.07))
            .collect();
        for k in 0..12 {
            let m = moved(truth, k as f64 - 5.0);
            samples.extend([m, m]);
        }
        std::fs::write(
            run.join("samples.npy"),
            pairlift_io::npy::pairs_npy(&samples),
        )
        .unwrap();
        run
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pairlift-c3d-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn pairs_are_completed_and_recorded() {
        let d = dir("ok");
        let truth = pairlift_core::demo::couple(3.0);
        let run = tiny_run(&d, &truth);
        // Pair 0 misses A's right elbow and wrist and B's left knee; pair 1 misses nothing.
        let obs = moved(&truth, 0.7);
        let gaps = [joint::R_ELBOW, joint::R_WRIST, NJ + joint::L_KNEE];
        let mut v: Value = serde_json::from_str(&posepairs_json(&[obs, obs])).unwrap();
        v["version"] = 2.into();
        for j in gaps {
            v["pairs"][0][j] = Value::Null;
        }
        let pairs = d.join("obs.json");
        std::fs::write(&pairs, v.to_string()).unwrap();
        let out = d.join("out.json");
        let job = PairsJob {
            run: &run,
            pairs: &pairs,
            out: &out,
            nearest: 5,
            sigma: 0.2,
        };
        run_ok(&job);
        let got = pairlift_io::json::read_posepairs(&out).unwrap();
        assert_eq!(got.len(), 2);
        for p in &got {
            for j in 0..NJ2 {
                assert!((p.0[j] - obs.0[j]).length() < 1e-6, "joint {j}");
            }
        }
        let doc: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let c = &doc["complete"];
        assert_eq!(c["format"], "pairlift.complete");
        assert_eq!(c["mode"], "pairs3d");
        assert_eq!(c["nearest"], 5);
        assert_eq!(c["sigma_m"], 0.2);
        assert_eq!(c["run"], run.to_str().unwrap());
        assert_eq!(c["pairs"][0]["filled"], json!([[0, 15], [0, 16], [1, 5]]));
        assert_eq!(c["pairs"][1]["filled"], json!([]));
        let n = c["pairs"][0]["neighbours"].as_array().unwrap();
        assert_eq!(n.len(), 5);
        // Rows 20, 22, ... hold the truth; the repeats (odd rows) are skipped.
        assert!(n.iter().all(|r| {
            let r = r.as_u64().unwrap();
            r >= 20 && r % 2 == 0
        }));
        assert_eq!(c["pairs"][0]["d_i3"].as_array().unwrap().len(), 5);
        std::fs::remove_dir_all(&d).unwrap();
    }

    fn run_ok(job: &PairsJob) {
        if let Err(e) = run(job) {
            panic!("{e:#}");
        }
    }

    #[test]
    fn bad_input_is_refused_naming_the_file() {
        let d = dir("bad");
        let truth = pairlift_core::demo::couple(3.0);
        let run_dir = tiny_run(&d, &truth);
        let pairs = d.join("obs.json");
        std::fs::write(&pairs, posepairs_json(&[truth])).unwrap();
        let out = d.join("out.json");
        let job = |nearest, pairs: &Path, run_dir: &Path| {
            run(&PairsJob {
                run: run_dir,
                pairs,
                out: &out,
                nearest,
                sigma: 0.2,
            })
            .map(|_| ())
            .unwrap_err()
            .to_string()
        };
        // 20 others and 12 distinct copies: 32 distinct of 44 rows.
        let e = job(33, &pairs, &run_dir);
        assert!(
            e.contains("samples.npy") && e.contains("32 distinct samples"),
            "{e}"
        );
        let e = job(0, &pairs, &run_dir);
        assert!(e.contains("--nearest"), "{e}");
        let bad = d.join("bad.json");
        std::fs::write(&bad, "{\"format\": \"pairlift.posepairs3d\"").unwrap();
        let e = job(5, &bad, &run_dir);
        assert!(e.contains("bad.json"), "{e}");
        let e = job(5, &pairs, &d.join("no-run"));
        assert!(
            e.contains("no-run") && e.contains("not a run folder"),
            "{e}"
        );
        assert!(!out.exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
