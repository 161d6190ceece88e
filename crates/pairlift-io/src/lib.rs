//! pairlift-io: every file format pairlift reads or writes.

pub mod akhter;
pub mod asfamc;
pub mod bvh;
pub mod data;
pub mod index;
pub mod json;
pub mod keypoints;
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
