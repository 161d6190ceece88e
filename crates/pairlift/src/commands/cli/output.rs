//! The one check every command makes of the files and folders it is about to write: an output
//! is never one of the command's inputs, an existing file is replaced only with `--force`, a run
//! folder is never written into, and the place must be writable, all before any work is done.

use anyhow::{Result, bail};
use std::path::{Path, PathBuf};

/// Whether `dir` is a sample run folder (it holds run.json and samples.npy).
pub fn is_run_folder(dir: &Path) -> bool {
    dir.join("run.json").is_file() && dir.join("samples.npy").is_file()
}

/// The path `p` will have once written: its parent resolved through links, then its name.
/// `None` where the parent does not exist (then nothing there can be an input either).
pub fn resolved(p: &Path) -> Option<PathBuf> {
    if let Ok(c) = std::fs::canonicalize(p) {
        return Some(c);
    }
    let parent = match p.parent() {
        Some(q) if !q.as_os_str().is_empty() => q,
        _ => Path::new("."),
    };
    Some(std::fs::canonicalize(parent).ok()?.join(p.file_name()?))
}

/// The run folder `out` would be written in, at any depth and by any path (its folders resolved
/// through links): no command's output goes inside a run folder.
pub fn inside_run(out: &Path) -> Option<PathBuf> {
    let mut up = parent_of(out).to_path_buf();
    // The nearest folder that exists, resolved through links.
    while !up.exists() {
        up = parent_of(&up).to_path_buf();
    }
    let real = std::fs::canonicalize(&up).ok()?;
    real.ancestors()
        .find(|a| is_run_folder(a))
        .map(Path::to_path_buf)
}

/// Whether `a` and `b` are one file by any name (a hard link included): the same device and
/// inode where the platform has them.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    let _ = (a, b);
    false
}

/// The folder an output file goes into.
fn parent_of(p: &Path) -> &Path {
    match p.parent() {
        Some(q) if !q.as_os_str().is_empty() => q,
        _ => Path::new("."),
    }
}

/// Checks an output file `out` before the command reads or computes anything: not one of
/// `inputs` (each `(flag, path)`, compared after resolving links), not inside a run folder,
/// not an existing file unless `force`, not a folder, and in a folder that exists and can be
/// written.
pub fn check(flag: &str, out: &Path, inputs: &[(&str, &Path)], force: bool) -> Result<()> {
    let target = resolved(out);
    for (name, input) in inputs {
        let same_path =
            matches!((&target, std::fs::canonicalize(input)), (Some(t), Ok(i)) if *t == i);
        if same_path || same_file(out, input) {
            bail!(
                "{flag} {}: this is the command's input ({name} {}); writing it would destroy \
                 the input: choose another {flag}",
                out.display(),
                input.display()
            );
        }
    }
    if out.is_dir() {
        bail!("{flag} {}: is a folder; give a file name", out.display());
    }
    plain_only(flag, out)?;
    let dir = parent_of(out);
    if let Some(run) = inside_run(out) {
        bail!(
            "{flag} {}: inside the run folder {}; pairlift does not write into run folders \
             (only the run's own writer does, and `pairlift lift index` its index/): choose a \
             place outside it",
            out.display(),
            run.display()
        );
    }
    if out.exists() && !force {
        bail!(
            "{flag} {}: exists already; pass --force to replace it, or choose another {flag}",
            out.display()
        );
    }
    writable(flag, dir)
}

/// Checks an output Zarr store `out` (a folder: `convert RUN_DIR -o run.zarr`) as [`check`]
/// checks a file: not one of `inputs`, not inside a run folder, an existing store replaced only
/// with `force`, and never a folder that is not a Zarr store (not even with `force`: its files
/// are not pairlift's to remove).
pub fn check_store(flag: &str, out: &Path, inputs: &[(&str, &Path)], force: bool) -> Result<()> {
    let dir = parent_of(out);
    if let Some(run) = inside_run(out) {
        bail!(
            "{flag} {}: inside the run folder {}; pairlift does not write into run folders (a \
             run writes its own run.zarr with `pairlift sample --zarr`): choose a place outside it",
            out.display(),
            run.display()
        );
    }
    let target = resolved(out);
    for (name, input) in inputs {
        if let (Some(t), Ok(i)) = (&target, std::fs::canonicalize(input))
            && (*t == i || t.starts_with(&i))
        {
            bail!(
                "{flag} {}: this is (or is inside) the command's input ({name} {}): choose \
                 another {flag}",
                out.display(),
                input.display()
            );
        }
    }
    if out.exists() {
        if !out.is_dir() || !pairlift_io::zarr::is_store(out) {
            bail!(
                "{flag} {}: exists and is not a Zarr store; pairlift does not replace it, not \
                 even with --force: choose another {flag}",
                out.display()
            );
        }
        if !force {
            bail!(
                "{flag} {}: a Zarr store exists there already; pass --force to replace it, or \
                 choose another {flag}",
                out.display()
            );
        }
    }
    writable(flag, dir)
}

/// Refuses an output that exists and is not a plain file (a FIFO, socket, device or symbolic
/// link), whatever `--force` says.
fn plain_only(flag: &str, out: &Path) -> Result<()> {
    if let Some(what) = pairlift_io::not_plain(out) {
        bail!(
            "{flag} {}: is {what}; pairlift replaces plain files only, not even with --force: \
             choose a file name",
            out.display()
        );
    }
    Ok(())
}

/// Checks a report or measurement file (`--report` of the evaluations, `bench --json`) before
/// the long computation. These are rewritten in place by design (the README's recipes
/// regenerate docs/results/*.md), so no `--force`; but never inside a run folder, and writable
/// where their folder exists already (the command may create it, as its `--out`).
pub fn check_report(flag: &str, out: &Path) -> Result<()> {
    if out.is_dir() {
        bail!("{flag} {}: is a folder; give a file name", out.display());
    }
    plain_only(flag, out)?;
    let dir = parent_of(out);
    if let Some(run) = inside_run(out) {
        bail!(
            "{flag} {}: inside the run folder {}; choose a place outside it",
            out.display(),
            run.display()
        );
    }
    if dir.is_dir() {
        writable(flag, dir)?;
    }
    Ok(())
}

/// Checks an output folder `out` that a command creates or fills: never a run folder (not even
/// with `force`: its samples would be mixed with other files), and a folder that already holds
/// any of `names` only with `force`.
pub fn check_dir(flag: &str, out: &Path, names: &[&str], force: bool) -> Result<()> {
    if out.exists() && !out.is_dir() {
        bail!("{flag} {}: is a file, not a folder", out.display());
    }
    if is_run_folder(out) {
        bail!(
            "{flag} {}: is a sample run folder (run.json, samples.npy); pairlift does not write \
             into run folders, not even with --force: choose another {flag}",
            out.display()
        );
    }
    if let Some(run) = inside_run(&out.join("_")) {
        bail!(
            "{flag} {}: inside the run folder {}; choose a place outside it",
            out.display(),
            run.display()
        );
    }
    if out.is_dir() {
        let there: Vec<&str> = names
            .iter()
            .copied()
            .filter(|n| out.join(n).exists())
            .collect();
        for n in &there {
            if !out.join(n).is_dir() {
                plain_only(flag, &out.join(n))?;
            }
        }
        if !there.is_empty() && !force {
            bail!(
                "{flag} {}: holds {} already; pass --force to replace them, or choose another {flag}",
                out.display(),
                there.join(", ")
            );
        }
        return writable(flag, out);
    }
    let mut up = parent_of(out);
    while !up.exists() {
        up = parent_of(up);
    }
    writable(flag, up)
}

/// Whether a file can be created in `dir`: tried with a small file, removed at once (a
/// read-only file system or a folder without write permission is found before any work).
fn writable(flag: &str, dir: &Path) -> Result<()> {
    if !dir.is_dir() {
        bail!(
            "{flag}: the folder {} does not exist; create it first",
            dir.display()
        );
    }
    let probe = dir.join(format!(".pairlift-write-test-{}", std::process::id()));
    if let Err(e) = std::fs::write(&probe, b"") {
        // A folder that exists but where creating a file says "not found" is a virtual file
        // system (/proc, /sys) that has no room for new files.
        let why = if e.kind() == std::io::ErrorKind::NotFound {
            "its file system does not allow new files there (a virtual file system such as /proc \
             or /sys)"
                .to_string()
        } else {
            e.to_string()
        };
        bail!(
            "{flag}: cannot create a file in {}: {why}; choose a folder you can write",
            dir.display()
        );
    }
    let _ = std::fs::remove_file(&probe);
    Ok(())
}
