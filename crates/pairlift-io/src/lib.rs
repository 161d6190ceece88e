//! pairlift-io: every file format pairlift reads or writes.

pub mod akhter;
pub mod asfamc;
pub mod bvh;
pub mod data;
pub mod index;
pub mod json;
pub mod keypoints;
pub mod lock;
pub mod mat5;
pub mod npy;
pub mod run;
pub mod salsa;
pub mod zarr;

use std::path::{Path, PathBuf};

/// An error about one file, naming it: it could not be read or written, or what it holds is not
/// what the format says. The run folder and the Zarr writer share it.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileError {
    /// The operating system refused (missing, no permission, disk full).
    #[error("{path}: {err}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the operating system said.
        err: std::io::Error,
    },
    /// The file's content is wrong, or a file is where a folder should be.
    #[error("{path}: {what}")]
    Invalid {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong with it.
        what: String,
    },
}

impl FileError {
    /// A closure for `map_err` turning an I/O error on `path` into a [`FileError::Io`].
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> FileError + '_ {
        move |err| FileError::Io {
            path: path.to_path_buf(),
            err,
        }
    }

    /// A [`FileError::Invalid`] on `path`.
    pub fn invalid(path: &Path, what: impl Into<String>) -> FileError {
        FileError::Invalid {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}

/// What `path` is where it exists and is not a plain file (a folder, a symbolic link, a FIFO,
/// a socket, a device): pairlift replaces plain files only, never these, not even with
/// `--force` (renaming over /dev/null would replace the device with a file).
pub fn not_plain(path: &Path) -> Option<&'static str> {
    let t = std::fs::symlink_metadata(path).ok()?.file_type();
    if t.is_file() {
        return None;
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return Some("a FIFO (named pipe)");
        }
        if t.is_socket() {
            return Some("a socket");
        }
        if t.is_block_device() || t.is_char_device() {
            return Some("a device");
        }
    }
    Some(if t.is_dir() {
        "a folder"
    } else if t.is_symlink() {
        "a symbolic link"
    } else {
        "not a plain file"
    })
}

/// [`not_plain`] as an I/O error, for the last check before a rename over `path`.
pub fn replaceable(path: &Path) -> std::io::Result<()> {
    match not_plain(path) {
        None => Ok(()),
        Some(what) => Err(std::io::Error::other(format!(
            "is {what}; pairlift replaces plain files only: choose a file name"
        ))),
    }
}

/// Reads a text file whole. A file that is not UTF-8 text (a .npy, an image, a zip) is an
/// `InvalidData` error saying it is binary and which text format was `expected`, instead of
/// the standard library's "stream did not contain valid UTF-8".
pub(crate) fn read_text(path: &std::path::Path, expected: &str) -> std::io::Result<String> {
    String::from_utf8(std::fs::read(path)?).map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("a binary file, not text: expected {expected}"),
        )
    })
}
