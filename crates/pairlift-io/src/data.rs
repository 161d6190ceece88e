//! Where the real data sets live: one setting, `PAIRLIFT_DATA` (default `../shared/data`
//! beside the checkout). The data are read in place, never copied into the repository.

use std::path::PathBuf;

/// The data folder: `$PAIRLIFT_DATA`, else `shared/data` beside the workspace root.
pub fn data_dir() -> PathBuf {
    match std::env::var_os("PAIRLIFT_DATA") {
        Some(d) => PathBuf::from(d),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data"),
    }
}

/// A data set folder for a test: `Some` where present; where absent, a visible skip message
/// and `None`, unless `PAIRLIFT_REQUIRE_DATA=1` (set by `.ci/run`), which makes it a failure.
pub fn test_data(set: &str) -> Option<PathBuf> {
    let dir = data_dir().join(set);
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
