//! A run folder survives SIGKILL at any moment: `pairlift sample` is killed at random times
//! (a seeded schedule, printed), resumed (and killed again) until it finishes, and the result
//! must equal the uninterrupted run byte for byte: samples.npy, samples.csv, checkpoint/, and
//! run.json apart from its timings. Built-in demo data, so it needs no data set.

#![cfg(unix)]

use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Kills that must land on a live process over the whole test.
const KILLS: usize = 120;
/// (chains, --block): every block size from 1 to 10, one to three chains.
const CONFIGS: [(usize, u64); 10] = [
    (1, 1),
    (2, 2),
    (3, 3),
    (2, 4),
    (1, 5),
    (3, 6),
    (2, 7),
    (1, 8),
    (3, 9),
    (2, 10),
];
const SCHEDULE_SEED: u64 = 20261216;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-kill-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

struct Inputs {
    ann: PathBuf,
    seed: PathBuf,
}

fn start_run(inp: &Inputs, out: &Path, chains: usize, block: u64) -> Child {
    bin()
        .arg("sample")
        .arg("--annotations")
        .arg(&inp.ann)
        .arg("--seeds")
        .arg(&inp.seed)
        .arg("--out")
        .arg(out)
        .args([
            "--chains",
            &chains.to_string(),
            "--block",
            &block.to_string(),
        ])
        // About 40 blocks whatever the block size (a block costs a sync to disk).
        .args(["--steps", &(40 * block).to_string(), "--warmup", "10"])
        .args(["--views", "4", "--seed", "9"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn resume(out: &Path) -> Child {
    bin()
        .arg("sample")
        .arg("--resume")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Everything a run folder holds that must not depend on kills (run.json without timings).
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for f in ["samples.npy", "samples.csv", "checkpoint/commit.json"] {
        out.push((f.to_string(), std::fs::read(dir.join(f)).unwrap()));
    }
    let mut names: Vec<String> = std::fs::read_dir(dir.join("checkpoint"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    out.push(("checkpoint/ listing".into(), names.join(",").into_bytes()));
    let mut run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    for k in ["elapsed_s", "steps_per_s", "accepted_per_s"] {
        run.as_object_mut().unwrap().remove(k);
    }
    if let Some(d) = run["diagnostics"].as_object_mut() {
        for v in d.values_mut() {
            if let Some(o) = v.as_object_mut() {
                o.remove("ess_per_s");
            }
        }
    }
    out.push(("run.json".into(), run.to_string().into_bytes()));
    out
}

/// Waits until `child` exits or `after` passes; kills it then. Whether it was killed alive.
fn kill_after(child: &mut Child, after: Duration) -> bool {
    let t = Instant::now();
    while t.elapsed() < after {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if child.try_wait().unwrap().is_some() {
        return false;
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    true
}

/// What a kill left behind, for the test's tally.
fn moment(dir: &Path) -> &'static str {
    if !dir.join("run.json").exists() {
        "no run.json yet"
    } else if is_complete(dir) {
        "complete run"
    } else if !dir.join("checkpoint/commit.json").exists() {
        "run.json, no commit"
    } else if std::fs::metadata(dir.join("samples.npy")).map_or(0, |m| m.len())
        > serde_json::from_str::<serde_json::Value>(
            &std::fs::read_to_string(dir.join("checkpoint/commit.json")).unwrap(),
        )
        .unwrap()["npy_bytes"]
            .as_u64()
            .unwrap()
    {
        "samples beyond the commit"
    } else {
        "at a commit"
    }
}

fn is_complete(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|v| v["status"] == "complete")
}

fn finished(child: Child, what: &str) {
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "{what} failed ({:?}): {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn every_kill_resumes_to_the_uninterrupted_run() {
    let dir = tmp("inputs");
    std::fs::create_dir_all(&dir).unwrap();
    let inp = Inputs {
        ann: dir.join("ann.json"),
        seed: dir.join("seed.json"),
    };
    std::fs::write(
        &inp.ann,
        pairlift_io::json::annotations_json(&pairlift::demo_annotations(1)),
    )
    .unwrap();
    std::fs::write(
        &inp.seed,
        pairlift_io::json::posepairs_json(&[pairlift_core::demo::couple(4.0)]),
    )
    .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SCHEDULE_SEED);
    let started = Instant::now();
    let (mut kills, mut trials) = (0usize, 0usize);
    let mut hit = std::collections::BTreeMap::new();
    println!("kill schedule: ChaCha8 seed {SCHEDULE_SEED}, delays in ms after each start");
    for (k, &(chains, block)) in CONFIGS.iter().enumerate() {
        // The uninterrupted run, in the folder the killed ones use (run.json names it).
        let out = tmp(&format!("k{k}"));
        let t = Instant::now();
        finished(start_run(&inp, &out, chains, block), "reference run");
        let span = t.elapsed();
        let want = contents(&out);
        let quota = KILLS.div_ceil(CONFIGS.len()) * (k + 1);
        while kills < quota {
            trials += 1;
            let _ = std::fs::remove_dir_all(&out);
            let mut delays = Vec::new();
            let mut child = start_run(&inp, &out, chains, block);
            loop {
                let d = span.mul_f64(rng.random_range(0.0..1.2));
                if !kill_after(&mut child, d) {
                    finished(child, "a run or resume");
                    break;
                }
                delays.push(d.as_millis());
                kills += 1;
                *hit.entry(moment(&out)).or_insert(0) += 1;
                if is_complete(&out) {
                    break; // killed while exiting, after its last write
                }
                // A run killed before it wrote its run.json is started again as it was first
                // asked for; any other is resumed.
                child = if out.join("run.json").exists() {
                    resume(&out)
                } else {
                    start_run(&inp, &out, chains, block)
                };
            }
            println!("chains {chains}, --block {block}: kills at {delays:?} ms");
            let got = contents(&out);
            for ((name, a), (_, b)) in want.iter().zip(&got) {
                assert!(
                    a == b,
                    "{name} differs from the uninterrupted run after kills at {delays:?} ms \
                     (chains {chains}, --block {block})"
                );
            }
        }
        let _ = std::fs::remove_dir_all(&out);
    }
    println!(
        "{kills} kills over {trials} runs, every one resumed to the uninterrupted result, in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    println!("what the kills left: {hit:?}");
    assert!(kills >= KILLS);
    assert!(
        hit.len() >= 3,
        "the kills should land at different moments of a run: {hit:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
