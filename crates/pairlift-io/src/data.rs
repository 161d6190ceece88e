//! Where the real data sets live: one setting, `PAIRLIFT_DATA` (default `../shared/data` from
//! the current folder). The data are read in place, never copied into the repository.
//!
//! The helpers for tests ([`test_data`], [`python`]) are behind the `test-support` feature:
//! they are for this workspace's tests, not for the library's users.

#[cfg(any(test, feature = "test-support"))]
use std::path::Path;
use std::path::PathBuf;

/// The data folder: `$PAIRLIFT_DATA`, else `../shared/data` from the current folder (the layout
/// of a checkout with `shared/` beside it, run from the checkout's root).
pub fn data_dir() -> PathBuf {
    match std::env::var_os("PAIRLIFT_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from("../shared/data"),
    }
}

/// The data folder for this workspace's tests and benchmarks: `$PAIRLIFT_DATA`, else
/// `shared/data` beside the workspace (cargo runs tests in the crate's folder, not the root).
#[cfg(any(test, feature = "test-support"))]
pub fn test_data_dir() -> PathBuf {
    match std::env::var_os("PAIRLIFT_DATA") {
        Some(d) => PathBuf::from(d),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    }
}

#[cfg(any(test, feature = "test-support"))]
/// A data set folder for a test: `Some` where present; where absent, a visible skip message
/// and `None`, unless `PAIRLIFT_REQUIRE_DATA=1` (set by `.ci/run`), which makes it a failure.
pub fn test_data(set: &str) -> Option<PathBuf> {
    let dir = test_data_dir().join(set);
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var("PAIRLIFT_REQUIRE_DATA").is_ok_and(|v| v == "1") {
        panic!(
            "data set {} is required (PAIRLIFT_REQUIRE_DATA=1) but absent; set PAIRLIFT_DATA",
            dir.display()
        );
    }
    eprintln!(
        "SKIPPED: data set {} absent; set PAIRLIFT_DATA to run this test",
        dir.display()
    );
    None
}

#[cfg(any(test, feature = "test-support"))]
/// For tests that check a file with a Python reader: runs `python3 -c script args..` and returns
/// its stdout (a failing script fails the test, with its output); `None` with a visible SKIPPED
/// line where python3 or one of `modules` is missing, unless `PAIRLIFT_REQUIRE_PYTHON=1` (set
/// by `.ci/run`), which makes that a failure.
pub fn python(modules: &str, script: &str, args: &[&Path]) -> Option<String> {
    let probe = std::process::Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output();
    if !probe.as_ref().is_ok_and(|o| o.status.success()) {
        let why = match &probe {
            Ok(o) => String::from_utf8_lossy(&o.stderr).trim().to_string(),
            Err(e) => format!("python3: {e}"),
        };
        if std::env::var("PAIRLIFT_REQUIRE_PYTHON").is_ok_and(|v| v == "1") {
            panic!("python3 with {modules} is required (PAIRLIFT_REQUIRE_PYTHON=1): {why}");
        }
        eprintln!("SKIPPED: python3 with {modules} is not available ({why})");
        return None;
    }
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "python failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(stdout)
}
