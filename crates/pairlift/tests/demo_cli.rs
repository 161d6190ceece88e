//! `pairlift demo` end to end: built-in data in, a run folder, a summary and a picture out.

use std::process::Command;

#[test]
fn demo_runs_end_to_end() {
    let out = std::env::temp_dir().join(format!("pairlift-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_pairlift"))
            .args(["demo", "--out", out.to_str().unwrap(), "--steps", "300"])
            .args(extra)
            .output()
            .unwrap()
    };
    let o = run(&[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "annotations.json",
        "seed.json",
        "truth.json",
        "summary.md",
        "samples.png",
        "run/samples.npy",
        "run/samples.csv",
        "run/run.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let png = std::fs::read(out.join("samples.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    assert!(
        png.len() > 10_000,
        "the picture has content ({} bytes)",
        png.len()
    );
    let run_json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run/run.json")).unwrap()).unwrap();
    assert_eq!(run_json["status"], "complete");
    assert_eq!(run_json["samples"], 600);
    let accepted: u64 = run_json["chains"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["accepted"].as_u64().unwrap())
        .sum();
    assert!(accepted > 10, "the chains move: {accepted} accepted");
    let summary = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(summary.contains("acceptance") && summary.contains("samples.png"));
    // A second demo into the same folder is refused unless --force.
    let o = run(&[]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--force"));
    assert!(run(&["--force"]).status.success());
}
