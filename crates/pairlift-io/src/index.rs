//! The retrieval index file, saved beside the samples it indexes: `RUN/index/index.bin`
//! (docs/formats.md). Little-endian; a header names the format, its version and the samples it
//! was built over (their count and a hash of samples.npy's data), so that a stale index is
//! refused, never silently used.

use crate::json::write_atomic;
use crate::run::NPY_HEADER;
use pairlift_core::retrieval::{DIM, Encoder, Index, IndexParts, Sample, ViewSetSpec};
use pairlift_core::skeleton::NJ2;
use std::path::{Path, PathBuf};

/// The first 16 bytes of an index file.
pub const MAGIC: &[u8; 16] = b"pairlift.index\0\0";
/// The version this code writes and reads.
pub const VERSION: u32 = 1;
const FULL: usize = 2 * NJ2;
const ROW_BYTES: usize = NJ2 * 3 * 4;

/// An index-file or samples error that names the file.
#[derive(Debug, thiserror::Error)]
pub enum IndexFileError {
    /// The file could not be read or written, or what it holds is wrong (not a pairlift
    /// index, or not a run's samples).
    #[error(transparent)]
    File(#[from] crate::FileError),
    /// The index was built over other samples or views than those given.
    #[error("{path}: stale index: {what}; {advice}")]
    Stale {
        /// The index file.
        path: PathBuf,
        /// What differs.
        what: String,
        /// What to do: the command that rebuilds it so that the same lift then works.
        advice: String,
    },
}

/// The `pairlift lift index` command line that builds an index over `views`.
fn rebuild(run: &Path, views: Option<&ViewSetSpec>) -> String {
    match views {
        None => format!("rebuild it with `pairlift lift index {}`", run.display()),
        Some(v) => format!(
            "rebuild it over the views asked for with `pairlift lift index {} --views {} \
             --phi-min {} --phi-max {}` (then lift with the same options), or lift without \
             --views, --phi-min and --phi-max to use the index as it was built",
            run.display(),
            v.count,
            v.phi_min,
            v.phi_max
        ),
    }
}

/// Where a run folder's index lives.
pub fn index_path(run: &Path) -> PathBuf {
    run.join("index").join("index.bin")
}

/// FNV-1a, 64 bits: the hash of samples.npy's data an index records.
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}
const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// A run's samples (samples.npy, float32 [N, 34, 3]) and the hash of their bytes.
pub fn read_samples(run: &Path) -> Result<(Vec<Sample>, u64), IndexFileError> {
    let path = run.join("samples.npy");
    let invalid = |what: String| {
        IndexFileError::File(crate::FileError::Invalid {
            path: path.clone(),
            what,
        })
    };
    const RUN: &str = "a run folder, written by `pairlift sample`, holds run.json and samples.npy";
    let not_run = |why: &str| {
        IndexFileError::File(crate::FileError::Invalid {
            path: run.into(),
            what: format!("not a run folder: {why} ({RUN})"),
        })
    };
    if run.is_file() {
        return Err(not_run("a file, not a folder"));
    }
    if !run.is_dir() {
        return Err(not_run("no such folder"));
    }
    if !path.is_file() {
        return Err(not_run("it has no samples.npy"));
    }
    let rows = crate::run::committed_rows(run)? as usize;
    let bytes = std::fs::read(&path).map_err(|err| {
        IndexFileError::File(crate::FileError::Io {
            path: path.clone(),
            err,
        })
    })?;
    let data = bytes
        .get(NPY_HEADER..NPY_HEADER + rows * ROW_BYTES)
        .ok_or_else(|| invalid(format!("shorter than the {rows} rows its header counts")))?;
    let mut out = Vec::with_capacity(rows);
    for row in data.chunks_exact(ROW_BYTES) {
        let mut s = [[0f32; 3]; NJ2];
        for (k, c) in row.chunks_exact(4).enumerate() {
            s[k / 3][k % 3] = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        out.push(s);
    }
    if let Some(r) = out
        .iter()
        .position(|s| s.iter().flatten().any(|v| !v.is_finite()))
    {
        return Err(invalid(format!("sample {r} is not finite")));
    }
    Ok((out, fnv1a(data, FNV_START)))
}

/// What an index was built over, as its header records.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Header {
    /// How many samples the index holds.
    pub n_samples: u64,
    /// FNV-1a hash of the samples' bytes, to tell a stale index.
    pub samples_hash: u64,
    /// The views each sample was projected under.
    pub views: ViewSetSpec,
}

struct W(Vec<u8>);
impl W {
    fn u32(&mut self, x: u32) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn u64(&mut self, x: u64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn f64(&mut self, x: f64) {
        self.0.extend_from_slice(&x.to_le_bytes());
    }
    fn f32s(&mut self, xs: &[f32]) {
        for x in xs {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
}

/// The bytes of an index file for `index`, built over samples whose data hash is `samples_hash`.
pub fn index_bytes(index: &Index, samples_hash: u64) -> Vec<u8> {
    let p = index.parts();
    let mut w = W(Vec::with_capacity(256 + index.memory_bytes()));
    w.0.extend_from_slice(MAGIC);
    w.u32(VERSION);
    w.u32(DIM as u32);
    w.u64(p.n_samples as u64);
    w.u64(samples_hash);
    w.u64(p.views.count as u64);
    w.f64(p.views.phi_min);
    w.f64(p.views.phi_max);
    for x in &p.encoder.reference {
        w.f64(x.x);
        w.f64(x.y);
    }
    for x in &p.encoder.mean {
        w.f64(*x);
    }
    for axis in &p.encoder.basis {
        for x in axis {
            w.f64(*x);
        }
    }
    w.u64(p.centroids.len() as u64);
    w.f32s(p.centroids.as_flattened());
    for o in &p.offsets {
        w.u32(*o);
    }
    w.u64(p.ids.len() as u64);
    for id in &p.ids {
        w.u32(*id);
    }
    w.f32s(p.codes.as_flattened());
    w.0
}

struct R<'a> {
    b: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl R<'_> {
    fn take(&mut self, n: usize, field: &str) -> Result<&[u8], IndexFileError> {
        let s = self
            .at
            .checked_add(n)
            .and_then(|end| self.b.get(self.at..end))
            .ok_or_else(|| {
                IndexFileError::File(crate::FileError::Invalid {
                    path: self.path.into(),
                    what: format!("truncated at byte {} (field `{field}`)", self.at),
                })
            })?;
        self.at += n;
        Ok(s)
    }
    fn u32(&mut self, f: &str) -> Result<u32, IndexFileError> {
        Ok(u32::from_le_bytes(
            self.take(4, f)?.try_into().expect("4 bytes"),
        ))
    }
    fn u64(&mut self, f: &str) -> Result<u64, IndexFileError> {
        Ok(u64::from_le_bytes(
            self.take(8, f)?.try_into().expect("8 bytes"),
        ))
    }
    fn f64(&mut self, f: &str) -> Result<f64, IndexFileError> {
        Ok(f64::from_le_bytes(
            self.take(8, f)?.try_into().expect("8 bytes"),
        ))
    }
    /// A count that must fit the bytes left at `each` bytes an item.
    fn count(&mut self, each: usize, f: &str) -> Result<usize, IndexFileError> {
        let n = self.u64(f)?;
        let left = (self.b.len() - self.at) as u64;
        if n.saturating_mul(each as u64) > left {
            return Err(IndexFileError::File(crate::FileError::Invalid {
                path: self.path.into(),
                what: format!("field `{f}` counts {n} items, more than the file holds"),
            }));
        }
        Ok(n as usize)
    }
    fn codes(&mut self, n: usize, f: &str) -> Result<Vec<[f32; DIM]>, IndexFileError> {
        let bytes = self.take(n * 4 * DIM, f)?;
        Ok(bytes
            .chunks_exact(4 * DIM)
            .map(|c| {
                std::array::from_fn(|k| {
                    f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().expect("4"))
                })
            })
            .collect())
    }
}

/// Parses index-file bytes (read from `path`, for messages): its header and the index.
pub fn parse_index(path: &Path, b: &[u8]) -> Result<(Header, Index), IndexFileError> {
    let invalid = |what: String| {
        IndexFileError::File(crate::FileError::Invalid {
            path: path.into(),
            what,
        })
    };
    let mut r = R { b, at: 0, path };
    if b.len() < MAGIC.len() || r.take(16, "magic")? != MAGIC {
        let run = path
            .parent()
            .and_then(Path::parent)
            .map_or_else(|| "RUN".into(), |p| p.display().to_string());
        return Err(invalid(format!(
            "not a pairlift index file (something else was written over it): rebuild it with \
             `pairlift lift index {run}`"
        )));
    }
    let version = r.u32("version")?;
    if version != VERSION {
        return Err(invalid(format!(
            "index version {version}; this pairlift reads version {VERSION}"
        )));
    }
    let dim = r.u32("dim")?;
    if dim as usize != DIM {
        return Err(invalid(format!(
            "descriptor of {dim} dimensions; this pairlift uses {DIM}"
        )));
    }
    let n_samples = r.u64("samples")?;
    let samples_hash = r.u64("samples_hash")?;
    let views = ViewSetSpec {
        count: r.u64("views")? as usize,
        phi_min: r.f64("phi_min")?,
        phi_max: r.f64("phi_max")?,
    };
    let mut encoder = Encoder {
        reference: [glam::DVec2::ZERO; NJ2],
        mean: [0.0; FULL],
        basis: [[0.0; FULL]; DIM],
    };
    for x in encoder.reference.iter_mut() {
        *x = glam::DVec2::new(r.f64("reference")?, r.f64("reference")?);
    }
    for x in encoder.mean.iter_mut() {
        *x = r.f64("mean")?;
    }
    for x in encoder.basis.as_flattened_mut() {
        *x = r.f64("basis")?;
    }
    let k = r.count(4 * DIM + 4, "lists")?;
    let centroids = r.codes(k, "centroids")?;
    let offsets = (0..=k)
        .map(|_| r.u32("offsets"))
        .collect::<Result<Vec<_>, _>>()?;
    let n = r.count(4 + 4 * DIM, "entries")?;
    let ids = (0..n)
        .map(|_| r.u32("ids"))
        .collect::<Result<Vec<_>, _>>()?;
    let codes = r.codes(n, "codes")?;
    if r.at != b.len() {
        return Err(invalid(format!(
            "{} bytes after the last field",
            b.len() - r.at
        )));
    }
    let all_finite = encoder
        .mean
        .iter()
        .chain(encoder.basis.as_flattened())
        .all(|x| x.is_finite())
        && encoder.reference.iter().all(|x| x.is_finite());
    if !(all_finite && views.phi_min.is_finite() && views.phi_max.is_finite()) {
        return Err(invalid(
            "a descriptor parameter or view bound is not finite".into(),
        ));
    }
    let parts = IndexParts {
        n_samples: n_samples as usize,
        views,
        encoder,
        centroids,
        offsets,
        ids,
        codes,
    };
    let index = Index::from_parts(parts).map_err(|e| invalid(e.to_string()))?;
    Ok((
        Header {
            n_samples,
            samples_hash,
            views,
        },
        index,
    ))
}

/// Writes a run's index to [`index_path`] (atomically; creates `RUN/index/`).
pub fn write_index(
    run: &Path,
    index: &Index,
    samples_hash: u64,
) -> Result<PathBuf, IndexFileError> {
    let path = index_path(run);
    let dir = path.parent().expect("index/ has a parent");
    std::fs::create_dir_all(dir).map_err(|err| {
        IndexFileError::File(crate::FileError::Io {
            path: dir.into(),
            err,
        })
    })?;
    write_atomic(&path, &index_bytes(index, samples_hash)).map_err(|e| {
        IndexFileError::File(crate::FileError::Invalid {
            path: path.clone(),
            what: e.to_string(),
        })
    })?;
    Ok(path)
}

/// Reads a run's index and checks it against the run's samples (their count and hash) and, if
/// given, the views asked for; a mismatch is [`IndexFileError::Stale`].
pub fn read_index(
    run: &Path,
    n_samples: usize,
    samples_hash: u64,
    views: Option<&ViewSetSpec>,
) -> Result<Index, IndexFileError> {
    let path = index_path(run);
    let bytes = std::fs::read(&path).map_err(|err| {
        IndexFileError::File(crate::FileError::Io {
            path: path.clone(),
            err,
        })
    })?;
    let (h, index) = parse_index(&path, &bytes)?;
    let stale = |what: String| IndexFileError::Stale {
        path: path.clone(),
        what,
        advice: rebuild(run, None),
    };
    if h.n_samples != n_samples as u64 {
        return Err(stale(format!(
            "built over {} samples, the run has {n_samples}",
            h.n_samples
        )));
    }
    if h.samples_hash != samples_hash {
        return Err(stale(
            "the run's samples.npy has changed since it was built".into(),
        ));
    }
    if let Some(v) = views.filter(|v| **v != h.views) {
        return Err(IndexFileError::Stale {
            path: path.clone(),
            what: format!(
                "built over {} views in phi [{}, {}], asked for {} in [{}, {}]",
                h.views.count, h.views.phi_min, h.views.phi_max, v.count, v.phi_min, v.phi_max
            ),
            advice: rebuild(run, Some(v)),
        });
    }
    Ok(index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::RunFolder;
    use pairlift_core::retrieval::BuildSettings;
    use pairlift_core::sampler::pair::Record;

    fn run_with(dir: &Path, n: usize) -> Vec<Sample> {
        let _ = std::fs::remove_dir_all(dir);
        let frames = pairlift_core::demo::animation(8.0);
        let samples: Vec<Sample> = (0..n)
            .map(|k| frames[k * frames.len() / n].to_stored())
            .collect();
        let mut f = RunFolder::create(crate::lock::WriterLock::acquire(dir).unwrap()).unwrap();
        let recs: Vec<Record> = samples
            .iter()
            .enumerate()
            .map(|(k, j)| Record {
                chain: 0,
                step: k as u64,
                accepted: true,
                log_prior: 0.0,
                log_likelihood: 0.0,
                log_posterior: 0.0,
                joints: *j,
                latent: None,
            })
            .collect();
        f.append(&recs).unwrap();
        samples
    }

    #[test]
    fn round_trip_and_stale_refused() {
        let dir = std::env::temp_dir().join(format!("pairlift-index-{}", std::process::id()));
        run_with(&dir, 30);
        let (samples, hash) = read_samples(&dir).unwrap();
        assert_eq!(samples.len(), 30);
        let settings = BuildSettings::default();
        let index = Index::build(&samples, &settings).unwrap();
        let path = write_index(&dir, &index, hash).unwrap();
        let back = read_index(&dir, samples.len(), hash, Some(&settings.views)).unwrap();
        assert_eq!(back, index);
        let msg = read_index(&dir, 31, hash, None).unwrap_err().to_string();
        assert!(
            msg.contains("stale") && msg.contains("built over 30 samples"),
            "{msg}"
        );
        let msg = read_index(&dir, 30, hash ^ 1, None)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("changed"), "{msg}");
        let other = ViewSetSpec {
            count: 32,
            ..settings.views
        };
        let msg = read_index(&dir, 30, hash, Some(&other))
            .unwrap_err()
            .to_string();
        assert!(msg.contains("asked for 32"), "{msg}");
        // Truncation and garbage name the file and the place.
        let bytes = std::fs::read(&path).unwrap();
        for cut in [0, 10, 40, bytes.len() / 2, bytes.len() - 1] {
            let e = parse_index(&path, &bytes[..cut]).unwrap_err().to_string();
            assert!(
                e.contains("index.bin")
                    && (e.contains("truncated")
                        || e.contains("not a pairlift")
                        || e.contains("more than the file holds")),
                "{e}"
            );
        }
        let mut bad = bytes.clone();
        bad[16] = 9;
        assert!(
            parse_index(&path, &bad)
                .unwrap_err()
                .to_string()
                .contains("version 9")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_run_is_named() {
        let e = read_samples(Path::new("/nonexistent/run"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/nonexistent/run") && e.contains("not a run folder"),
            "{e}"
        );
    }
}
