//! `pairlift eval salsa --quick` end to end on the real salsa data: the report's tables and
//! pictures, reproducibility from the seed (and across thread counts), continuing a finished
//! work folder, and clear errors on bad input.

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

    // Running again reuses everything and reports the same numbers.
    let o = eval(&out, &data, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("sampling"));
    assert_eq!(coverage_numbers(&out), first);

    // From scratch with one thread: the same bits.
    let one = tmp("b");
    let o = eval(&one, &data, &["--threads", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(coverage_numbers(&one), first);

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
