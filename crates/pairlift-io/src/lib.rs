//! pairlift-io: every file format pairlift reads or writes.

pub mod akhter;
pub mod asfamc;
pub mod bvh;
pub mod bvh_write;
pub mod data;
pub mod index;
pub mod json;
pub mod keypoints;
pub mod mat5;
pub mod npy;
pub mod run;
pub mod salsa;
pub mod zarr;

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
