//! `pairlift demo` end to end: built-in data in; a run folder, a summary and three pictures out;
//! the same bytes from a second demo; the figures it reports.

use std::path::Path;
use std::process::Command;

fn demo(out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(["demo", "--out", out.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap()
}

/// The number in summary.md's row that starts with `row` (its first figure).
fn figure(summary: &str, row: &str) -> f64 {
    let line = summary
        .lines()
        .find(|l| l.starts_with(row))
        .unwrap_or_else(|| panic!("no row {row:?} in\n{summary}"));
    let cell = line.split('|').nth(2).unwrap();
    cell.trim()
        .trim_start_matches("**")
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn the_default_demo_shows_samples_that_travel_and_is_deterministic() {
    let base = std::env::temp_dir().join(format!("pairlift-demo-{}", std::process::id()));
    let (one, two) = (base.join("one"), base.join("two"));
    let _ = std::fs::remove_dir_all(&base);
    let o = demo(&one, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "annotations.json",
        "seed.json",
        "truth.json",
        "summary.md",
        "coverage.png",
        "travel.png",
        "samples.png",
        "run/samples.npy",
        "run/samples.csv",
        "run/run.json",
    ] {
        assert!(one.join(f).is_file(), "{f} missing");
    }
    for png in ["coverage.png", "travel.png", "samples.png"] {
        let b = std::fs::read(one.join(png)).unwrap();
        assert_eq!(&b[1..4], b"PNG", "{png}");
        assert!(b.len() > 10_000, "{png} has content ({} bytes)", b.len());
    }
    let run_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(one.join("run/run.json")).unwrap()).unwrap();
    assert_eq!(run_json["status"], "complete");
    assert_eq!(run_json["samples"], 12_000);
    assert_eq!(run_json["settings"]["target"], "latent");
    // The annotations have what real input has: hidden joints (a version 2 file).
    let ann = std::fs::read_to_string(one.join("annotations.json")).unwrap();
    assert!(ann.contains("null"), "some joints are hidden");

    let summary = std::fs::read_to_string(one.join("summary.md")).unwrap();
    for s in [
        "coverage.png",
        "travel.png",
        "samples.png",
        "pairlift view",
        "pairlift convert",
    ] {
        assert!(summary.contains(s), "summary.md names {s}");
    }
    // The figures of docs/demo.md, with room for the arithmetic of another machine.
    let seed_cov = figure(&summary, "| coverage of the truth");
    let gap = figure(&summary, "| gap closed");
    assert!(
        summary.contains("the seed: 0.13"),
        "the truth lies 0.13 m from the seed"
    );
    assert!(
        seed_cov < 0.09,
        "the samples cover the truth to {seed_cov} m"
    );
    assert!(gap > 0.35, "gap closed {gap}");
    assert!(figure(&summary, "| pictured samples") >= 6.0);

    // A second demo writes the same bytes (run.json apart from its timings and command).
    let o = demo(&two, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "annotations.json",
        "seed.json",
        "truth.json",
        "coverage.png",
        "travel.png",
        "samples.png",
        "run/samples.npy",
        "run/samples.csv",
    ] {
        assert!(
            std::fs::read(one.join(f)).unwrap() == std::fs::read(two.join(f)).unwrap(),
            "{f} differs between two demos"
        );
    }
    for e in std::fs::read_dir(one.join("run/checkpoint")).unwrap() {
        let name = e.unwrap().file_name();
        let (a, b) = (
            std::fs::read(one.join("run/checkpoint").join(&name)).unwrap(),
            std::fs::read(two.join("run/checkpoint").join(&name)).unwrap(),
        );
        assert!(a == b, "checkpoint {name:?} differs between two demos");
    }
    // Timings (and what follows from them) and the command line are all that may differ.
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                for k in ["elapsed_s", "steps_per_s", "accepted_per_s", "ess_per_s"] {
                    m.remove(k);
                }
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    let meta = |p: &Path| {
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p.join("run/run.json")).unwrap())
                .unwrap();
        strip(&mut v);
        let m = v.as_object_mut().unwrap();
        m.remove("command");
        m.remove("inputs");
        v
    };
    let (m1, m2) = (meta(&one), meta(&two));
    for (k, x) in m1.as_object().unwrap() {
        assert!(x == &m2[k], "run.json's {k} differs between two demos");
    }
    // A second demo into the same folder is refused unless --force.
    let small = ["--chains", "3", "--steps", "50"];
    let o = demo(&one, &small);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--force"));
    let o = demo(&one, &[&small[..], &["--force"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let _ = std::fs::remove_dir_all(&base);
}
