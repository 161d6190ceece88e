//! One writer per run folder (issue 30): an exclusive advisory lock on the folder, taken before
//! anything is written in it and held until the writer is done. The operating system drops it
//! when the process ends, however it ends, so a SIGKILL never leaves a folder locked.
//!
//! std's `File::try_lock` (flock on Unix) on the folder itself, so no lock file can be left
//! behind or removed under a holder; beside it, `writer.json` names the holder (PID, command,
//! start time) for the message a second writer gets. Readers take no lock: they read committed
//! rows only.

use crate::FileError;
use serde::{Deserialize, Serialize};
use std::fs::File;
use std::path::{Path, PathBuf};

/// The file in a locked run folder that names its writer.
pub const HOLDER_FILE: &str = "writer.json";

/// Who holds a run folder's lock, as `writer.json` records it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Holder {
    /// Always "pairlift.writer".
    pub format: String,
    /// The writing process.
    pub pid: u32,
    /// Its command line.
    pub command: Vec<String>,
    /// When it took the lock, ISO 8601 UTC.
    pub started: String,
}

/// The exclusive lock on one run folder; released when dropped (or when the process ends).
#[derive(Debug)]
pub struct WriterLock {
    dir: PathBuf,
    file: File,
    /// Whether taking the lock created the folder (then an unused, empty folder goes again).
    created: bool,
}

/// The time now as ISO 8601 in UTC, to the second.
pub fn utc_now() -> String {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, secs) = ((t / 86_400) as i64, t % 86_400);
    // Howard Hinnant's civil_from_days.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// The folder as a file to lock: the folder itself where the platform can open one (Unix), else
/// a lock file in it.
fn lock_target(dir: &Path) -> std::io::Result<File> {
    #[cfg(unix)]
    {
        File::open(dir)
    }
    #[cfg(not(unix))]
    {
        std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .open(dir.join("writer.lock"))
    }
}

impl WriterLock {
    /// Locks `dir` for writing (creating the folder where it does not exist), or refuses at once
    /// where another process holds it, naming the holder and what to do.
    pub fn acquire(dir: &Path) -> Result<Self, FileError> {
        if dir.exists() && !dir.is_dir() {
            return Err(FileError::invalid(dir, "is a file, not a folder"));
        }
        let created = !dir.exists();
        std::fs::create_dir_all(dir).map_err(FileError::io(dir))?;
        let file = lock_target(dir).map_err(FileError::io(dir))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => {
                let who = read_holder(dir).map_or_else(
                    || "another process".to_string(),
                    |h| {
                        format!(
                            "process {} (`{}`, since {})",
                            h.pid,
                            h.command.join(" "),
                            h.started
                        )
                    },
                );
                return Err(FileError::invalid(
                    dir,
                    format!(
                        "{who} is writing this run folder; one writer at a time: wait until it \
                         ends (its progress is in run.json; `pairlift view` and the other \
                         readers may open the folder meanwhile), or stop it first (Ctrl-C, or \
                         `kill` the PID: a stopped writer releases the folder at once, and \
                         `pairlift sample --resume` continues from its last commit)"
                    ),
                ));
            }
            Err(std::fs::TryLockError::Error(e)) => return Err(FileError::io(dir)(e)),
        }
        let lock = WriterLock {
            dir: dir.into(),
            file,
            created,
        };
        let holder = Holder {
            format: "pairlift.writer".into(),
            pid: std::process::id(),
            command: std::env::args_os()
                .map(|a| a.to_string_lossy().into_owned())
                .collect(),
            started: utc_now(),
        };
        let path = dir.join(HOLDER_FILE);
        let tmp = dir.join(format!(".{HOLDER_FILE}.tmp-{}", std::process::id()));
        let text = serde_json::to_string_pretty(&holder).expect("a holder serialises");
        std::fs::write(&tmp, text + "\n").map_err(FileError::io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(FileError::io(&path))?;
        Ok(lock)
    }

    /// The locked folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for WriterLock {
    fn drop(&mut self) {
        // Still held here: the record goes first, then the folder if taking the lock made it and
        // nothing else was written; the lock itself goes with the file.
        let _ = std::fs::remove_file(self.dir.join(HOLDER_FILE));
        if self.created {
            let _ = std::fs::remove_dir(&self.dir);
        }
        let _ = self.file.unlock();
    }
}

/// Whether `name` is the lock's file in a run folder (its holder record, or that record's
/// temporary), which belongs to the run's files.
pub fn is_lock_file(name: &str) -> bool {
    name == HOLDER_FILE
        || name == "writer.lock"
        || name.starts_with(&format!(".{HOLDER_FILE}.tmp-"))
}

/// The holder record of a folder's writer, where one is there and readable.
pub fn read_holder(dir: &Path) -> Option<Holder> {
    let text = std::fs::read_to_string(dir.join(HOLDER_FILE)).ok()?;
    serde_json::from_str(&text).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pairlift-lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// A second lock on a held folder is refused, naming this process; once the first is dropped
    /// the folder can be locked again, and an unused folder the lock made is gone.
    #[test]
    fn one_writer_at_a_time() {
        let d = tmp("one");
        let first = WriterLock::acquire(&d).unwrap();
        let h = read_holder(&d).unwrap();
        assert_eq!(h.pid, std::process::id());
        let err = WriterLock::acquire(&d).unwrap_err().to_string();
        assert!(
            err.contains(&format!("process {}", std::process::id()))
                && err.contains("one writer at a time"),
            "{err}"
        );
        drop(first);
        assert!(!d.exists(), "the empty folder the lock made is removed");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("kept"), b"x").unwrap();
        let again = WriterLock::acquire(&d).unwrap();
        drop(again);
        assert!(d.join("kept").exists() && !d.join(HOLDER_FILE).exists());
        std::fs::remove_dir_all(&d).unwrap();
    }

    /// A file where the folder should be is refused, and left alone.
    #[test]
    fn a_file_is_not_a_folder() {
        let d = tmp("file");
        std::fs::write(&d, b"x").unwrap();
        assert!(WriterLock::acquire(&d).is_err());
        assert_eq!(std::fs::read(&d).unwrap(), b"x");
        std::fs::remove_file(&d).unwrap();
    }
}
