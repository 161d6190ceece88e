//! Embeds the source revision at build time (`PAIRLIFT_REVISION`), so a report says which code
//! made it, wherever the binary is run from. `PAIRLIFT_REVISION` set in the build's environment
//! wins (a packager building from a tarball); without git it is "unknown (not a git checkout)".

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    println!("cargo:rerun-if-env-changed=PAIRLIFT_REVISION");
    let revision = match std::env::var("PAIRLIFT_REVISION") {
        Ok(r) if !r.is_empty() => r,
        _ => match git(&["rev-parse", "--short=12", "HEAD"]) {
            Some(rev) => {
                // Rebuild when HEAD moves or the index or any crate's source changes, so the
                // "-dirty" mark stays true.
                if let Some(dir) = git(&["rev-parse", "--absolute-git-dir"]) {
                    for f in ["HEAD", "index", "refs"] {
                        println!(
                            "cargo:rerun-if-changed={}",
                            Path::new(&dir).join(f).display()
                        );
                    }
                    if let Some(common) = git(&["rev-parse", "--git-common-dir"]) {
                        let common = Path::new(&common);
                        let common = if common.is_absolute() {
                            common.to_path_buf()
                        } else {
                            Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap()).join(common)
                        };
                        println!("cargo:rerun-if-changed={}", common.join("refs").display());
                    }
                }
                println!("cargo:rerun-if-changed=..");
                let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                    .is_some_and(|s| !s.is_empty());
                if dirty { format!("{rev}-dirty") } else { rev }
            }
            None => "unknown (not a git checkout)".into(),
        },
    };
    println!("cargo:rustc-env=PAIRLIFT_REVISION={revision}");
}
