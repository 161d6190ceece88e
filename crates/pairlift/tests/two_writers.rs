//! One writer per run folder (issue 30): a second process that would write a run folder while
//! another writes it is refused at once, and the folder still equals the uninterrupted run byte
//! for byte. 50 seeded schedules: a new run and a resume of it, two resumes of one interrupted
//! run, a resume and a reader (`convert -o run.zarr`), the second started after a random delay.
//! Built-in demo data, so it needs no data set.

#![cfg(unix)]

use rand::{RngExt, SeedableRng};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::copy_dir;

const SCHEDULES: usize = 50;
const SCHEDULE_SEED: u64 = 20261222;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-two-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

struct Inputs {
    ann: PathBuf,
    seed: PathBuf,
}

fn new_run(inp: &Inputs, out: &Path, extra: &[&str]) -> Child {
    bin()
        .arg("sample")
        .arg("--annotations")
        .arg(&inp.ann)
        .arg("--seeds")
        .arg(&inp.seed)
        .arg("--out")
        .arg(out)
        .args([
            "--chains", "2", "--block", "2", "--steps", "300", "--warmup", "10",
        ])
        .args(["--target", "max", "--views", "4", "--seed", "9"])
        .args(extra)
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

fn convert(out: &Path, store: &Path) -> Child {
    bin()
        .arg("convert")
        .arg(out)
        .arg("-o")
        .arg(store)
        .arg("--force")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// What a run folder holds that must not depend on its writers (run.json without its timings,
/// its command, and the lock's holder record, which is not compared).
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for f in ["samples.npy", "samples.csv", "checkpoint/commit.json"] {
        out.push((
            f.to_string(),
            std::fs::read(dir.join(f)).unwrap_or_default(),
        ));
    }
    let run: Option<serde_json::Value> = std::fs::read_to_string(dir.join("run.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let mut run = run.unwrap_or_default();
    if let Some(o) = run.as_object_mut() {
        for k in ["elapsed_s", "steps_per_s", "accepted_per_s", "command"] {
            o.remove(k);
        }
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

fn done(child: Child) -> Output {
    child.wait_with_output().unwrap()
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_second_writer_is_refused_and_the_folder_is_the_uninterrupted_run() {
    let dir = tmp("inputs");
    std::fs::create_dir_all(&dir).unwrap();
    let (ann, seed) = common::demo_inputs(&dir);
    let inp = Inputs { ann, seed };
    // The uninterrupted run, in the folder every schedule uses (run.json names it), and the
    // same run interrupted after 5 blocks, which the resume schedules start from.
    let out = tmp("run");
    let t = Instant::now();
    let o = done(new_run(&inp, &out, &[]));
    assert!(o.status.success(), "{}", text(&o));
    let span = t.elapsed();
    let want = contents(&out);
    let _ = std::fs::remove_dir_all(&out);
    let o = done(new_run(&inp, &out, &["--interrupt-after-blocks", "20"]));
    assert_eq!(o.status.code(), Some(130), "{}", text(&o));
    let cut = tmp("cut");
    copy_dir(&out, &cut);
    let store = std::env::temp_dir().join(format!("pairlift-two-{}.zarr", std::process::id()));

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(SCHEDULE_SEED);
    let mut refused_at_once = 0usize;
    let mut tally = std::collections::BTreeMap::new();
    println!(
        "schedules: ChaCha8 seed {SCHEDULE_SEED}; the uninterrupted run takes {} ms",
        span.as_millis()
    );
    for k in 0..SCHEDULES {
        let kind = ["new + resume", "resume + resume", "resume + convert"][k % 3];
        let delay = span.mul_f64(rng.random_range(0.0..0.7));
        let _ = std::fs::remove_dir_all(&out);
        if kind != "new + resume" {
            copy_dir(&cut, &out);
        }
        let first = if kind == "new + resume" {
            new_run(&inp, &out, &[])
        } else {
            resume(&out)
        };
        std::thread::sleep(delay);
        let t2 = Instant::now();
        let second = if kind == "resume + convert" {
            convert(&out, &store)
        } else {
            resume(&out)
        };
        let o2 = done(second);
        let took = t2.elapsed();
        let o1 = done(first);
        let (e1, e2) = (text(&o1), text(&o2));
        let what = format!(
            "schedule {k} ({kind}, second after {} ms): first {:?} {e1:?}, second {:?} {e2:?}",
            delay.as_millis(),
            o1.status.code(),
            o2.status.code()
        );
        if kind == "resume + convert" {
            // A reader takes no lock and reads committed rows only.
            assert!(o1.status.success() && o2.status.success(), "{what}");
        } else {
            assert!(o1.status.success(), "the first writer finishes: {what}");
            assert_eq!(o2.status.code(), Some(2), "the second is refused: {what}");
            let why = if e2.contains("one writer at a time") {
                refused_at_once += 1;
                assert!(
                    took < Duration::from_secs(2),
                    "refused at once, not after loading: {what}"
                );
                "refused: a writer holds the folder"
            } else if e2.contains("the run is complete") {
                "refused: the run had finished"
            } else if e2.contains("no run here") {
                "refused: no run yet"
            } else {
                panic!("an unexpected refusal: {what}");
            };
            *tally.entry(why).or_insert(0) += 1;
        }
        let got = contents(&out);
        for ((name, a), (_, b)) in want.iter().zip(&got) {
            assert!(a == b, "{name} differs from the uninterrupted run: {what}");
        }
        println!("{what}");
    }
    println!("outcomes: {tally:?}");
    assert!(
        refused_at_once >= SCHEDULES / 4,
        "most second writers should meet a running first one: {tally:?}"
    );
    for d in [&dir, &out, &cut, &store] {
        let _ = std::fs::remove_dir_all(d);
    }
}
