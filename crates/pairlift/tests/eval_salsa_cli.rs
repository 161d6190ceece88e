//! `pairlift eval salsa --quick` end to end on the real salsa data: the report's tables and
//! pictures, the gap closed (the seed alone 0, the oracle set 1, one run's figure the same from
//! `pairlift eval gap`), reproducibility from the seed (and across thread counts), continuing a
//! finished work folder (and one measured before the gap was), and clear errors on bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn eval(out: &Path, data: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(["eval", "salsa", "--quick", "--out"])
        .arg(out)
        .arg("--data")
        .arg(data)
        .args(extra)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-eval-salsa-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn results(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap()
}

/// Every run's gap closed and interval ends, per metric and sample count.
fn gap_numbers(out: &Path) -> Vec<f64> {
    let mut v = Vec::new();
    for p in results(out)["protocols"].as_array().unwrap() {
        for run in p["runs"].as_array().unwrap() {
            for (_, per_n) in run["gap"]
                .as_array()
                .unwrap()
                .iter()
                .map(|g| (&g[0], &g[1]))
            {
                for g in per_n.as_array().unwrap() {
                    v.extend(["gap", "lo", "hi"].map(|k| g[k].as_f64().unwrap()));
                }
            }
        }
    }
    v
}

fn coverage_numbers(out: &Path) -> Vec<f64> {
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    let mut v = Vec::new();
    for p in r["protocols"].as_array().unwrap() {
        for run in p["runs"].as_array().unwrap() {
            for c in run["coverage"].as_array().unwrap() {
                v.extend(c[1].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()));
            }
            v.push(run["plausibility"][0].as_f64().unwrap());
        }
    }
    v
}

#[test]
fn quick_evaluation_reports_reproducibly_and_refuses_bad_input() {
    let Some(data) = pairlift_io::data::test_data("cmu-salsa") else {
        return;
    };
    let out = tmp("a");
    let o = eval(&out, &data, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(out.join("salsa.md")).unwrap();
    for want in [
        "Regenerate with:",
        "pairlift eval salsa --quick",
        "git revision",
        "### paper protocol",
        "### held-out protocol",
        "## Plausibility",
        "## Velocity-biased vs unbiased proposal",
        "salsa-mds.png",
        "salsa-sheet.png",
        "| *the seed alone* |",
        "D_C from the seed",
    ] {
        assert!(md.contains(want), "the report lacks {want:?}");
    }
    // Five densities for the paper protocol (with the ablation), four held out.
    let rows = |label: &str| {
        md.lines()
            .filter(|l| l.starts_with(&format!("| {label} |")))
            .count()
    };
    assert_eq!(rows("interaction coord."), 2);
    assert_eq!(rows("IC, unbiased prop."), 1);
    assert_eq!(rows("prior only"), 2);
    for png in [
        "salsa-coverage-paper.png",
        "salsa-coverage-held-out.png",
        "salsa-mds.png",
        "salsa-sheet.png",
    ] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert_eq!(&bytes[1..4], b"PNG", "{png}");
        assert!(bytes.len() > 5_000, "{png} has content");
    }
    let first = coverage_numbers(&out);
    assert!(
        first.iter().all(|x| x.is_finite() && *x > 0.0 && *x < 2.0),
        "{first:?}"
    );
    check_gap(&out, &md);
    let gaps = gap_numbers(&out);

    // Running again reuses everything and reports the same numbers; also from a work folder
    // measured before the gap closed was (no oracle.json, a coverage cache without the per-g
    // minima): both are made again, the same.
    let oracle = out.join("paper/data/oracle.json");
    let oracle_bytes = std::fs::read(&oracle).unwrap();
    std::fs::remove_file(&oracle).unwrap();
    let cache = out.join("held-out/runs/cartesian/coverage.json");
    let mut c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cache).unwrap()).unwrap();
    let obj = c.as_object_mut().unwrap();
    assert!(obj.remove("nearest").is_some() && obj.remove("nearest_at").is_some());
    std::fs::write(&cache, serde_json::to_string(&c).unwrap()).unwrap();
    let o = eval(&out, &data, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("sampling"), "{err}");
    assert!(
        !err.contains("oracle pairs in"),
        "references are cached: {err}"
    );
    assert!(
        err.contains("oracle.json: writing it from views.json"),
        "{err}"
    );
    assert!(
        err.contains("cartesian: nearest samples for the gap"),
        "{err}"
    );
    assert_eq!(std::fs::read(&oracle).unwrap(), oracle_bytes);
    assert_eq!(coverage_numbers(&out), first);
    assert_eq!(gap_numbers(&out), gaps);

    // From scratch with one thread: the same bits.
    let one = tmp("b");
    let o = eval(&one, &data, &["--threads", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(coverage_numbers(&one), first);
    assert_eq!(gap_numbers(&one), gaps);

    // Bad input: not a salsa folder; a work folder made with other settings.
    let o = eval(&tmp("c"), &std::env::temp_dir(), &[]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a cmu-salsa folder"));
    let o = eval(&out, &data, &["--seed", "2"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("other settings") && err.contains("--out"),
        "{err}"
    );
    let o = eval(&tmp("d"), &data, &["--seed-frame", "99999999"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--seed-frame"));
    for d in [out, one] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The gap table: its columns, the reference rows exactly 0 and 1 (computed by the same function
/// as the runs), every run's figure inside its interval, and `pairlift eval gap` giving one run's
/// figures from its folder.
fn check_gap(out: &Path, md: &str) {
    for want in [
        "## Gap closed (SPEC 8",
        "95 % percentile bootstrap interval over G",
        "1000 replicates",
        "| protocol | density | D_I3 100 | D_I3 1k | D_C 100 | D_C 1k | D_S 100 | D_S 1k |",
        "| *oracle set (perfect lifting)* |",
    ] {
        assert!(md.contains(want), "the report lacks {want:?}");
    }
    for (label, cell) in [
        ("*the seed alone*", "0.000 [0.000, 0.000]"),
        ("*oracle set (perfect lifting)*", "1.000 [1.000, 1.000]"),
    ] {
        for p in ["paper", "held-out"] {
            let row = md
                .lines()
                .find(|l| l.starts_with(&format!("| {p} | {label} |")))
                .unwrap_or_else(|| panic!("no gap row {p} {label}"));
            assert_eq!(row.matches(cell).count(), 6, "{row}");
        }
    }
    // Four densities a protocol (and the ablation) in the gap table.
    let gap_rows = md
        .lines()
        .filter(|l| l.starts_with("| paper | ") || l.starts_with("| held-out | "))
        .filter(|l| l.contains(" [") && l.matches('|').count() == 9)
        .count();
    assert_eq!(gap_rows, 4 + 5 + 4);

    let r = results(out);
    for p in r["protocols"].as_array().unwrap() {
        for (key, want) in [("seed_gap", 0.0), ("oracle_gap", 1.0)] {
            let refs = p[key].as_array().unwrap();
            assert_eq!(refs.len(), 3);
            for g in refs {
                for k in ["gap", "lo", "hi"] {
                    assert_eq!(g[1][k].as_f64(), Some(want), "{} {key} {g}", p["name"]);
                }
            }
        }
        for run in p["runs"].as_array().unwrap() {
            for g in run["gap"].as_array().unwrap() {
                for x in g[1].as_array().unwrap() {
                    let [v, lo, hi] = ["gap", "lo", "hi"].map(|k| x[k].as_f64().unwrap());
                    assert!(lo <= v && v <= hi && lo < hi, "{x}");
                    // Below 0 is possible (samples farther from the truth than the seed: the
                    // warm-up that reached the seed is not recorded), so only finiteness.
                    assert!(v.is_finite(), "{x}");
                }
            }
        }
    }

    // One run's gap by `pairlift eval gap`: the report's figures.
    let d = out.join("held-out");
    let json = out.join("gap.json");
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args([
            "eval",
            "gap",
            "--metric",
            "dc,di3,ds",
            "--at",
            "100,1000",
            "--run",
        ])
        .arg(d.join("runs/interaction-coordinates"))
        .arg("--ground-truth")
        .arg(d.join("data/ground_truth.json"))
        .arg("--oracle")
        .arg(d.join("data/oracle.json"))
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.lines().count(), 6, "{stdout}");
    assert!(
        stdout.contains("gap = ") && stdout.contains("C(G,O) = "),
        "{stdout}"
    );
    let cli: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let run = r["protocols"][1]["runs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|run| run["density"]["key"] == "interaction-coordinates")
        .unwrap();
    let mut compared = 0;
    for m in cli["metrics"].as_array().unwrap() {
        let name = m["metric"].as_str().unwrap();
        let report = run["gap"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g[0] == name)
            .unwrap();
        for (a, b) in m["figures"]
            .as_array()
            .unwrap()
            .iter()
            .zip(report[1].as_array().unwrap())
        {
            for (ka, kb) in [
                ("gap", "gap"),
                ("lo", "lo"),
                ("hi", "hi"),
                ("oracle_coverage", "oracle"),
            ] {
                let (x, y) = (a[ka].as_f64().unwrap(), b[kb].as_f64().unwrap());
                assert!((x - y).abs() < 1e-12, "{name} {ka}: {x} vs {y}");
                compared += 1;
            }
        }
    }
    assert_eq!(compared, 3 * 2 * 4);
    // Not a run folder: the error names the folder and what to give.
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .args(["eval", "gap", "--run"])
        .arg(d.join("data"))
        .arg("--ground-truth")
        .arg(d.join("data/ground_truth.json"))
        .arg("--oracle")
        .arg(d.join("data/oracle.json"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not a run folder"),
        "{err}"
    );
}
