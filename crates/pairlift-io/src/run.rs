//! The run folder: `samples.npy` (float32 [N, 34, 3], appended block by block), `samples.csv`
//! (chain, step, accepted, log prior, log likelihood, log posterior), `run.json` and
//! `checkpoint/` (each chain's resumable position).
//!
//! Order of writes after each block: sample data, then the .npy header's count, then the
//! checkpoints, then run.json (each JSON written whole to a temporary and renamed). The .npy is
//! valid at any moment (its header never counts rows not yet written); after a kill, `--resume`
//! cuts both sample files back to what the checkpoints recorded.

use pairlift_core::sampler::pair::{Checkpoint, Record};
use pairlift_core::skeleton::NJ2;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The run folder format this version writes: 2 (sampler v2: gauge-fixed samples, fixed
/// skeletons, moving views, per-move statistics). Folders of format 1 can be read (view, lift,
/// eval) but not resumed.
pub const RUN_FORMAT_VERSION: u64 = 2;

/// The format version of a run folder's run.json (1 where it predates the field's meaning).
pub fn run_format_version(meta: &serde_json::Value) -> u64 {
    meta["version"].as_u64().unwrap_or(1)
}

/// Size of the .npy header we write (a multiple of 64, room for any row count).
pub const NPY_HEADER: usize = 128;
const ROW_BYTES: u64 = (NJ2 * 3 * 4) as u64;
const CSV_HEADER: &str = "chain,step,accepted,log_prior,log_likelihood,log_posterior\n";

/// A run-folder error naming the file.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    #[error("{path}: {what}")]
    Invalid { path: PathBuf, what: String },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |e| RunError::Io {
        path: path.to_path_buf(),
        err: e,
    }
}

/// The .npy v1.0 header for `rows` samples of 34 x 3 float32, padded to [`NPY_HEADER`] bytes.
pub fn npy_header(rows: u64) -> [u8; NPY_HEADER] {
    let mut h = [b' '; NPY_HEADER];
    h[..6].copy_from_slice(b"\x93NUMPY");
    h[6] = 1;
    h[7] = 0;
    let len = (NPY_HEADER - 10) as u16;
    h[8..10].copy_from_slice(&len.to_le_bytes());
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {NJ2}, 3), }}");
    h[10..10 + dict.len()].copy_from_slice(dict.as_bytes());
    h[NPY_HEADER - 1] = b'\n';
    h
}

/// Reads the row count of a .npy file we wrote.
pub fn npy_rows(path: &Path) -> Result<u64, RunError> {
    let mut f = File::open(path).map_err(io_err(path))?;
    let mut h = [0u8; NPY_HEADER];
    f.read_exact(&mut h).map_err(io_err(path))?;
    let bad = || RunError::Invalid {
        path: path.into(),
        what: "not a pairlift samples.npy".into(),
    };
    if &h[..6] != b"\x93NUMPY" {
        return Err(bad());
    }
    let text = std::str::from_utf8(&h[10..]).map_err(|_| bad())?;
    let start = text.find("'shape': (").ok_or_else(bad)? + 10;
    let end = start + text[start..].find(',').ok_or_else(bad)?;
    text[start..end].trim().parse().map_err(|_| bad())
}

/// An open run folder being written.
pub struct RunFolder {
    dir: PathBuf,
    npy: File,
    csv: File,
    rows: u64,
}

fn fmt_f(x: f64) -> String {
    if x.is_finite() {
        format!("{x}")
    } else if x > 0.0 {
        "inf".into()
    } else {
        "-inf".into()
    }
}

impl RunFolder {
    /// Creates a new run folder; refuses one that already holds a run.
    pub fn create(dir: &Path) -> Result<Self, RunError> {
        std::fs::create_dir_all(dir.join("checkpoint")).map_err(io_err(dir))?;
        let npy_path = dir.join("samples.npy");
        if npy_path.exists() {
            return Err(RunError::Invalid {
                path: dir.into(),
                what: "holds a run already: continue it with --resume, or choose another --out"
                    .into(),
            });
        }
        let mut npy = File::create(&npy_path).map_err(io_err(&npy_path))?;
        npy.write_all(&npy_header(0)).map_err(io_err(&npy_path))?;
        let csv_path = dir.join("samples.csv");
        let mut csv = File::create(&csv_path).map_err(io_err(&csv_path))?;
        csv.write_all(CSV_HEADER.as_bytes())
            .map_err(io_err(&csv_path))?;
        Ok(RunFolder {
            dir: dir.into(),
            npy,
            csv,
            rows: 0,
        })
    }

    /// Reopens a run folder at `rows` samples, cutting off anything written after that.
    pub fn reopen(dir: &Path, rows: u64) -> Result<Self, RunError> {
        let npy_path = dir.join("samples.npy");
        let have = npy_rows(&npy_path)?;
        if have < rows {
            return Err(RunError::Invalid {
                path: npy_path,
                what: format!("holds {have} samples but the checkpoints record {rows}"),
            });
        }
        let mut npy = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&npy_path)
            .map_err(io_err(&npy_path))?;
        npy.set_len(NPY_HEADER as u64 + rows * ROW_BYTES)
            .map_err(io_err(&npy_path))?;
        npy.seek(SeekFrom::Start(0)).map_err(io_err(&npy_path))?;
        npy.write_all(&npy_header(rows))
            .map_err(io_err(&npy_path))?;
        npy.seek(SeekFrom::End(0)).map_err(io_err(&npy_path))?;
        // Keep the CSV's header and its first `rows` lines.
        let csv_path = dir.join("samples.csv");
        let keep = {
            let f = File::open(&csv_path).map_err(io_err(&csv_path))?;
            let mut r = BufReader::new(f);
            let mut off = 0u64;
            let mut line = String::new();
            for _ in 0..=rows {
                line.clear();
                let n = r.read_line(&mut line).map_err(io_err(&csv_path))?;
                if n == 0 || !line.ends_with('\n') {
                    return Err(RunError::Invalid {
                        path: csv_path,
                        what: format!("has fewer than {rows} complete rows"),
                    });
                }
                off += n as u64;
            }
            off
        };
        let mut csv = OpenOptions::new()
            .write(true)
            .open(&csv_path)
            .map_err(io_err(&csv_path))?;
        csv.set_len(keep).map_err(io_err(&csv_path))?;
        csv.seek(SeekFrom::End(0)).map_err(io_err(&csv_path))?;
        Ok(RunFolder {
            dir: dir.into(),
            npy,
            csv,
            rows,
        })
    }

    /// The folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Samples written.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Appends a block of records (data first, then the header's count).
    pub fn append(&mut self, records: &[Record]) -> Result<(), RunError> {
        let npy_path = self.dir.join("samples.npy");
        let csv_path = self.dir.join("samples.csv");
        let mut data = Vec::with_capacity(records.len() * ROW_BYTES as usize);
        let mut text = String::with_capacity(records.len() * 64);
        for r in records {
            for p in &r.joints {
                for c in p {
                    data.extend_from_slice(&c.to_le_bytes());
                }
            }
            text.push_str(&format!(
                "{},{},{},{},{},{}\n",
                r.chain,
                r.step,
                r.accepted as u8,
                fmt_f(r.log_prior),
                fmt_f(r.log_likelihood),
                fmt_f(r.log_posterior)
            ));
        }
        self.npy.write_all(&data).map_err(io_err(&npy_path))?;
        self.csv
            .write_all(text.as_bytes())
            .map_err(io_err(&csv_path))?;
        self.npy.flush().map_err(io_err(&npy_path))?;
        self.csv.flush().map_err(io_err(&csv_path))?;
        self.rows += records.len() as u64;
        self.npy
            .seek(SeekFrom::Start(0))
            .map_err(io_err(&npy_path))?;
        self.npy
            .write_all(&npy_header(self.rows))
            .map_err(io_err(&npy_path))?;
        self.npy.seek(SeekFrom::End(0)).map_err(io_err(&npy_path))?;
        Ok(())
    }

    /// Writes every chain's checkpoint (each whole or not at all).
    pub fn checkpoint(&self, cps: &[Checkpoint]) -> Result<(), RunError> {
        for cp in cps {
            let p = self
                .dir
                .join("checkpoint")
                .join(format!("chain-{:03}.json", cp.chain));
            write_json(&p, serde_json::to_string(cp))?;
        }
        Ok(())
    }

    /// Writes run.json whole.
    pub fn write_run_json(&self, v: &serde_json::Value) -> Result<(), RunError> {
        write_json(&self.dir.join("run.json"), serde_json::to_string_pretty(v))
    }
}

/// Writes serialised JSON whole or not at all, naming the file in any error.
fn write_json(path: &Path, text: serde_json::Result<String>) -> Result<(), RunError> {
    let invalid = |what: String| RunError::Invalid {
        path: path.to_path_buf(),
        what,
    };
    let text = text.map_err(|e| invalid(e.to_string()))?;
    crate::json::write_atomic(path, text.as_bytes()).map_err(|e| invalid(e.to_string()))
}

/// Reads every chain's checkpoint of a run folder, in chain order.
pub fn read_checkpoints(dir: &Path) -> Result<Vec<Checkpoint>, RunError> {
    let cdir = dir.join("checkpoint");
    let mut out = Vec::new();
    for k in 0.. {
        let p = cdir.join(format!("chain-{k:03}.json"));
        if !p.exists() {
            break;
        }
        let text = std::fs::read_to_string(&p).map_err(io_err(&p))?;
        let cp: Checkpoint = serde_json::from_str(&text).map_err(|e| RunError::Invalid {
            path: p.clone(),
            what: e.to_string(),
        })?;
        out.push(cp);
    }
    if out.is_empty() {
        return Err(RunError::Invalid {
            path: cdir,
            what: "no checkpoints: not a pairlift run folder".into(),
        });
    }
    Ok(out)
}

/// Reads run.json.
pub fn read_run_json(dir: &Path) -> Result<serde_json::Value, RunError> {
    let p = dir.join("run.json");
    let text = std::fs::read_to_string(&p).map_err(io_err(&p))?;
    serde_json::from_str(&text).map_err(|e| RunError::Invalid {
        path: p,
        what: e.to_string(),
    })
}

/// Streams the samples of a run folder: (chain, joints) for each row, in file order.
pub fn for_each_sample(
    dir: &Path,
    mut f: impl FnMut(usize, &[[f32; 3]; NJ2]),
) -> Result<u64, RunError> {
    let npy_path = dir.join("samples.npy");
    let rows = npy_rows(&npy_path)?;
    let mut npy = BufReader::new(File::open(&npy_path).map_err(io_err(&npy_path))?);
    npy.seek(SeekFrom::Start(NPY_HEADER as u64))
        .map_err(io_err(&npy_path))?;
    let csv_path = dir.join("samples.csv");
    let mut csv = BufReader::new(File::open(&csv_path).map_err(io_err(&csv_path))?).lines();
    csv.next();
    let mut buf = vec![0u8; ROW_BYTES as usize];
    for r in 0..rows {
        npy.read_exact(&mut buf).map_err(io_err(&npy_path))?;
        let line = csv
            .next()
            .ok_or_else(|| RunError::Invalid {
                path: csv_path.clone(),
                what: format!("row {r} missing"),
            })?
            .map_err(io_err(&csv_path))?;
        let chain: usize = line
            .split(',')
            .next()
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| RunError::Invalid {
                path: csv_path.clone(),
                what: format!("row {r}: bad chain"),
            })?;
        let mut j = [[0f32; 3]; NJ2];
        for (k, c) in buf.chunks_exact(4).enumerate() {
            j[k / 3][k % 3] = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        f(chain, &j);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(chain: usize, step: u64) -> Record {
        Record {
            chain,
            step,
            accepted: step.is_multiple_of(2),
            log_prior: -1.5,
            log_likelihood: f64::NEG_INFINITY,
            log_posterior: -3.25,
            joints: [[step as f32, 1.0, -2.0]; NJ2],
        }
    }

    #[test]
    fn header_is_aligned_and_parses() {
        let h = npy_header(123456789);
        assert_eq!(h.len() % 64, 0);
        assert!(
            std::str::from_utf8(&h[10..])
                .unwrap()
                .contains("'shape': (123456789, 34, 3)")
        );
    }

    #[test]
    fn append_reopen_cuts_back() {
        let dir = std::env::temp_dir().join(format!("pairlift-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut f = RunFolder::create(&dir).unwrap();
        f.append(&[rec(0, 1), rec(1, 1)]).unwrap();
        f.append(&[rec(0, 2), rec(1, 2)]).unwrap();
        drop(f);
        assert!(
            RunFolder::create(&dir).is_err(),
            "a run folder is not overwritten"
        );
        assert_eq!(npy_rows(&dir.join("samples.npy")).unwrap(), 4);
        let f = RunFolder::reopen(&dir, 2).unwrap();
        assert_eq!(f.rows(), 2);
        drop(f);
        let mut seen = vec![];
        assert_eq!(
            for_each_sample(&dir, |c, j| seen.push((c, j[0][0]))).unwrap(),
            2
        );
        assert_eq!(seen, vec![(0, 1.0), (1, 1.0)]);
        let csv = std::fs::read_to_string(dir.join("samples.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3);
        assert!(csv.contains("0,1,0,-1.5,-inf,-3.25"));
        assert!(RunFolder::reopen(&dir, 5).is_err());
    }
}
