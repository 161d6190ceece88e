//! The run folder: `samples.npy` (float32 [N, 34, 3], appended block by block), `samples.csv`
//! (chain, step, accepted, log prior, log likelihood, log posterior), `run.json` and
//! `checkpoint/commit.json` (what the run has committed: the sample count, both sample files'
//! lengths and every chain's resumable position, in one file).
//!
//! Order of writes after each block: sample data, the .npy header's count, both files synced to
//! disk, then the commit (written whole to a temporary, synced, renamed into place), then
//! run.json. So a kill at any moment leaves the last commit intact and the sample files at or
//! beyond it: `--resume` cuts them back to the commit's lengths, and refuses (saying why) files
//! shorter than what was committed. The .npy header never counts rows not yet written.
//! `run.zarr` (`sample --zarr`, crates/pairlift/src/arviz.rs) is written from committed rows only,
//! renamed into place, and removed before a new session's first commit.

use crate::FileError;
use crate::lock::WriterLock;
use pairlift_core::sampler::pair::{Checkpoint, Record};
use pairlift_core::skeleton::NJ2;
use serde::{Deserialize, Serialize};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The run folder format this version writes: 3 (sampler v2's samples, with one commit file
/// for all chains). Folders of formats 1 and 2 can be read (view, lift, eval) but not resumed.
pub const RUN_FORMAT_VERSION: u64 = 3;

/// The format version of a run folder's run.json (1 where it predates the field's meaning).
pub fn run_format_version(meta: &serde_json::Value) -> u64 {
    meta["version"].as_u64().unwrap_or(1)
}

/// Size of the .npy header we write (a multiple of 64, room for any row count).
pub const NPY_HEADER: usize = 128;
/// Bytes of one sample in samples.npy (34 joints x 3 float32).
pub const ROW_BYTES: u64 = (NJ2 * 3 * 4) as u64;
const CSV_HEADER: &str = "chain,step,accepted,log_prior,log_likelihood,log_posterior\n";
/// samples.csv's header in a run of the latent target (SPEC 6b): each draw's annotation (its
/// index in the knowledge base), that annotation's sequence (an index into run.json's
/// `inputs.sequences`) and frame, and the draw's view.
pub const LATENT_CSV_HEADER: &str = "chain,step,accepted,log_prior,log_likelihood,log_posterior,\
annotation,sequence,frame,view_psi,view_phi\n";

/// Whether the samples.csv at `path` is a latent-target run's ([`LATENT_CSV_HEADER`]).
pub fn csv_is_latent(path: &Path) -> Result<bool, FileError> {
    let f = File::open(path).map_err(FileError::io(path))?;
    let mut line = String::new();
    BufReader::new(f)
        .read_line(&mut line)
        .map_err(FileError::io(path))?;
    Ok(line == LATENT_CSV_HEADER)
}
/// The commit file inside `checkpoint/`.
pub const COMMIT_FILE: &str = "commit.json";
const COMMIT_FORMAT: &str = "pairlift.commit";

/// What a run has committed, written as one file after the samples it counts: resuming starts
/// exactly here.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Commit {
    /// Always "pairlift.commit".
    pub format: String,
    /// Rows of samples.npy and of samples.csv (its header not counted).
    pub rows: u64,
    /// Length of samples.npy at the commit, header included.
    pub npy_bytes: u64,
    /// Length of samples.csv at the commit, header included.
    pub csv_bytes: u64,
    /// Every chain's checkpoint, in chain order.
    pub chains: Vec<Checkpoint>,
}

/// What a folder given as a run's `--out` holds.
#[derive(Debug)]
pub enum Found {
    /// No folder, or an empty one.
    Nothing,
    /// A run that never committed a block (killed in its first block, or failed): nothing to
    /// keep, it can be started over.
    Uncommitted,
    /// A run with committed samples.
    Committed(Box<Commit>),
    /// A run folder of an earlier format (per-chain checkpoint files).
    Earlier,
    /// Something else: these files are not a run's.
    Other(String),
}

const RUN_FILES: [&str; 4] = ["samples.npy", "samples.csv", "run.json", "checkpoint"];

/// Looks at what `dir` holds, to decide whether a run may be created or resumed there.
pub fn inspect(dir: &Path) -> Result<Found, FileError> {
    if !dir.exists() {
        return Ok(Found::Nothing);
    }
    if !dir.is_dir() {
        return Ok(Found::Other("is a file, not a folder".into()));
    }
    let names: Vec<String> = std::fs::read_dir(dir)
        .map_err(FileError::io(dir))?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !crate::lock::is_lock_file(n))
        .collect();
    if names.is_empty() {
        return Ok(Found::Nothing);
    }
    if dir.join("checkpoint").join(COMMIT_FILE).exists() {
        return Ok(Found::Committed(Box::new(read_commit(dir)?)));
    }
    if dir.join("checkpoint").join("chain-000.json").exists() {
        return Ok(Found::Earlier);
    }
    if let Some(what) = lost_commit(dir) {
        return Ok(Found::Other(what));
    }
    // A run killed before its first commit holds only our files (run.json may not be written
    // yet, or be a temporary never renamed into place).
    let ours = |n: &str| RUN_FILES.contains(&n) || n.starts_with("run.json.tmp");
    let is_run = !dir.join("run.json").exists()
        || read_run_json(dir).is_ok_and(|m| m["format"] == "pairlift.run");
    if is_run && names.iter().all(|n| ours(n)) {
        return Ok(Found::Uncommitted);
    }
    Ok(Found::Other(if dir.join("run.json").exists() && is_run {
        format!(
            "holds a run with no committed samples beside other files ({})",
            names.join(", ")
        )
    } else {
        format!(
            "is not empty and holds no pairlift run ({} entries)",
            names.len()
        )
    }))
}

/// The .npy v1.0 header for `rows` samples of 34 x 3 float32: [`NPY_HEADER`] bytes for any
/// count, so that the count can be rewritten in place as the run grows.
pub fn npy_header(rows: u64) -> [u8; NPY_HEADER] {
    crate::npy::header("<f4", &[rows, NJ2 as u64, 3])
        .try_into()
        .expect("a [N, 34, 3] float32 header is 128 bytes for every u64 N (tested)")
}

/// Reads the row count of a .npy file we wrote, and checks that the file holds them all.
pub fn npy_rows(path: &Path) -> Result<u64, FileError> {
    let mut f = File::open(path).map_err(FileError::io(path))?;
    let len = f.metadata().map_err(FileError::io(path))?.len();
    let mut h = [0u8; NPY_HEADER];
    let bad = || {
        FileError::invalid(
            path,
            "not a pairlift samples.npy (float32 [N, 34, 3], 128-byte header)",
        )
    };
    if len < NPY_HEADER as u64 {
        return Err(bad());
    }
    f.read_exact(&mut h).map_err(FileError::io(path))?;
    if &h[..6] != b"\x93NUMPY" {
        return Err(bad());
    }
    let text = std::str::from_utf8(&h[10..]).map_err(|_| bad())?;
    let start = text.find("'shape': (").ok_or_else(bad)? + 10;
    let end = start + text[start..].find(',').ok_or_else(bad)?;
    let rows: u64 = text[start..end].trim().parse().map_err(|_| bad())?;
    let complete = (len - NPY_HEADER as u64) / ROW_BYTES;
    if complete < rows {
        return Err(FileError::invalid(
            path,
            format!(
                "the header counts {rows} samples but the file holds {complete} complete ones: \
                 it was cut after it was written (restore it from a copy)"
            ),
        ));
    }
    Ok(rows)
}

/// An open run folder being written, by the one process that holds its lock.
pub struct RunFolder {
    lock: WriterLock,
    dir: PathBuf,
    npy: File,
    csv: File,
    rows: u64,
    csv_bytes: u64,
    /// Whether samples.csv has the latent target's columns ([`LATENT_CSV_HEADER`]).
    latent: bool,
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

/// Removes a run's files (samples, checkpoint/, temporaries) from `dir`, and its run.json unless
/// `keep_run_json`: a new run over one that committed nothing replaces that whole, so a folder
/// that lists its runs by their run.json, as the viewer does, never sees it vanish.
fn remove_run_files(dir: &Path, keep_run_json: bool) -> Result<(), FileError> {
    for e in std::fs::read_dir(dir)
        .map_err(FileError::io(dir))?
        .flatten()
    {
        let n = e.file_name().to_string_lossy().into_owned();
        let ours = RUN_FILES.contains(&n.as_str()) || n.starts_with("run.json.tmp");
        if n == "checkpoint" {
            std::fs::remove_dir_all(e.path()).map_err(FileError::io(&e.path()))?;
        } else if ours && !(keep_run_json && n == "run.json") {
            std::fs::remove_file(e.path()).map_err(FileError::io(&e.path()))?;
        }
    }
    Ok(())
}

/// Removes what a new run wrote when it failed with no samples recorded, and the folder where
/// that empties it: nothing is left to resume, nor a folder that looks like a run.
pub fn remove_failed_run(dir: &Path) -> Result<(), FileError> {
    remove_run_files(dir, false)?;
    let _ = std::fs::remove_dir(dir);
    Ok(())
}

/// Whether a new run may be made in `dir`: `Ok(true)` where it starts over a run that committed
/// nothing, `Ok(false)` where the folder is new or empty; an error says why not (a run, an
/// earlier pairlift's run, other files).
pub fn check_creatable(dir: &Path) -> Result<bool, FileError> {
    match inspect(dir)? {
        Found::Nothing => Ok(false),
        Found::Uncommitted => Ok(true),
        Found::Committed(c) => Err(FileError::invalid(
            dir,
            format!(
                "holds a run already ({} samples): continue it with `pairlift sample --resume \
                 {}` (add --steps N to extend it), or choose another --out",
                c.rows,
                dir.display()
            ),
        )),
        Found::Earlier => Err(FileError::invalid(
            dir,
            "holds a run of an earlier pairlift: choose another --out",
        )),
        Found::Other(what) => Err(FileError::invalid(
            dir,
            format!("{what}: choose a new or empty folder for --out"),
        )),
    }
}

impl RunFolder {
    /// [`RunFolder::create`] with the run's run.json written first (replacing, whole, that of
    /// a run that committed nothing): a folder is never without the settings of its samples.
    pub fn create_with(lock: WriterLock, meta: &RunMeta) -> Result<Self, FileError> {
        let latent = meta.settings.target == pairlift_core::posterior::Target::Latent
            && !meta.settings.prior_only;
        Self::create_then(lock, latent, |d| write_meta(d, meta))
    }

    /// Creates a new run folder in the folder `lock` holds: a new or empty folder, or over a run
    /// that never committed a block; refuses one that holds a run or other files.
    pub fn create(lock: WriterLock) -> Result<Self, FileError> {
        Self::create_then(lock, false, |_| Ok(()))
    }

    /// Gives the folder's lock back (the files closed), for what the writer does after the run
    /// (its Zarr store) under the same lock.
    pub fn into_lock(self) -> WriterLock {
        self.lock
    }

    fn create_then(
        lock: WriterLock,
        latent: bool,
        first: impl FnOnce(&Path) -> Result<(), FileError>,
    ) -> Result<Self, FileError> {
        let dir = &lock.dir().to_path_buf();
        if check_creatable(dir)? {
            remove_run_files(dir, true)?;
        }
        std::fs::create_dir_all(dir.join("checkpoint")).map_err(FileError::io(dir))?;
        first(dir)?;
        let npy_path = dir.join("samples.npy");
        let mut npy = File::create(&npy_path).map_err(FileError::io(&npy_path))?;
        npy.write_all(&npy_header(0))
            .map_err(FileError::io(&npy_path))?;
        let csv_path = dir.join("samples.csv");
        let mut csv = File::create(&csv_path).map_err(FileError::io(&csv_path))?;
        let header = if latent {
            LATENT_CSV_HEADER
        } else {
            CSV_HEADER
        };
        csv.write_all(header.as_bytes())
            .map_err(FileError::io(&csv_path))?;
        Ok(RunFolder {
            lock,
            dir: dir.into(),
            npy,
            csv,
            rows: 0,
            csv_bytes: header.len() as u64,
            latent,
        })
    }

    /// Reopens a run folder at its commit: checks both sample files against it, cuts off
    /// anything written after it, and refuses files shorter than what was committed.
    pub fn reopen(lock: WriterLock, commit: &Commit) -> Result<Self, FileError> {
        let dir = &lock.dir().to_path_buf();
        let rows = commit.rows;
        let npy_path = dir.join("samples.npy");
        let have = npy_rows(&npy_path)?;
        if have < rows || commit.npy_bytes != NPY_HEADER as u64 + rows * ROW_BYTES {
            return Err(FileError::invalid(
                &npy_path,
                format!(
                    "holds {have} samples but the run committed {rows}: the file was changed \
                     after the run wrote it (restore it from a copy, or start a new run)"
                ),
            ));
        }
        let mut npy = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&npy_path)
            .map_err(FileError::io(&npy_path))?;
        npy.set_len(commit.npy_bytes)
            .map_err(FileError::io(&npy_path))?;
        npy.seek(SeekFrom::Start(0))
            .map_err(FileError::io(&npy_path))?;
        npy.write_all(&npy_header(rows))
            .map_err(FileError::io(&npy_path))?;
        npy.seek(SeekFrom::End(0))
            .map_err(FileError::io(&npy_path))?;
        // The CSV's header and first `rows` lines must be exactly the committed bytes.
        let csv_path = dir.join("samples.csv");
        let mut latent = false;
        let keep = {
            let f = File::open(&csv_path).map_err(FileError::io(&csv_path))?;
            let mut r = BufReader::new(f);
            let mut off = 0u64;
            let mut line = String::new();
            for k in 0..=rows {
                line.clear();
                let n = r.read_line(&mut line).map_err(FileError::io(&csv_path))?;
                if k == 0 {
                    latent = line == LATENT_CSV_HEADER;
                }
                if n == 0 || !line.ends_with('\n') {
                    return Err(FileError::invalid(
                        &csv_path,
                        format!(
                            "has fewer than the {rows} complete rows the run committed: the file \
                             was changed after the run wrote it (restore it from a copy)"
                        ),
                    ));
                }
                off += n as u64;
            }
            off
        };
        if keep != commit.csv_bytes {
            return Err(FileError::invalid(
                &csv_path,
                format!(
                    "its first {rows} rows are {keep} bytes, the run committed {}: the file was \
                     changed after the run wrote it",
                    commit.csv_bytes
                ),
            ));
        }
        let mut csv = OpenOptions::new()
            .write(true)
            .open(&csv_path)
            .map_err(FileError::io(&csv_path))?;
        csv.set_len(keep).map_err(FileError::io(&csv_path))?;
        csv.seek(SeekFrom::End(0))
            .map_err(FileError::io(&csv_path))?;
        remove_temporaries(&dir.join("checkpoint"));
        Ok(RunFolder {
            lock,
            dir: dir.into(),
            npy,
            csv,
            rows,
            csv_bytes: keep,
            latent,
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

    /// Appends a block of records (data first, then the header's count); [`RunFolder::commit`]
    /// makes them part of the run.
    pub fn append(&mut self, records: &[Record]) -> Result<(), FileError> {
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
            if self.latent {
                // The newline just written moves behind the latent columns.
                text.pop();
                match &r.latent {
                    Some(l) => text.push_str(&format!(
                        ",{},{},{},{},{}\n",
                        l.annotation,
                        l.sequence,
                        l.frame,
                        fmt_f(l.view.psi),
                        fmt_f(l.view.phi)
                    )),
                    None => text.push_str(",,,,,\n"),
                }
            }
        }
        self.npy
            .write_all(&data)
            .map_err(FileError::io(&npy_path))?;
        self.csv
            .write_all(text.as_bytes())
            .map_err(FileError::io(&csv_path))?;
        self.npy.flush().map_err(FileError::io(&npy_path))?;
        self.csv.flush().map_err(FileError::io(&csv_path))?;
        self.rows += records.len() as u64;
        self.csv_bytes += text.len() as u64;
        self.npy
            .seek(SeekFrom::Start(0))
            .map_err(FileError::io(&npy_path))?;
        self.npy
            .write_all(&npy_header(self.rows))
            .map_err(FileError::io(&npy_path))?;
        self.npy
            .seek(SeekFrom::End(0))
            .map_err(FileError::io(&npy_path))?;
        Ok(())
    }

    /// Commits what has been appended together with every chain's checkpoint: the sample files
    /// are synced to disk first, then the commit file replaces the last one whole.
    pub fn commit(&mut self, cps: &[Checkpoint]) -> Result<(), FileError> {
        let npy_path = self.dir.join("samples.npy");
        let csv_path = self.dir.join("samples.csv");
        self.npy.sync_data().map_err(FileError::io(&npy_path))?;
        self.csv.sync_data().map_err(FileError::io(&csv_path))?;
        let c = Commit {
            format: COMMIT_FORMAT.into(),
            rows: self.rows,
            npy_bytes: NPY_HEADER as u64 + self.rows * ROW_BYTES,
            csv_bytes: self.csv_bytes,
            chains: cps.to_vec(),
        };
        let p = self.dir.join("checkpoint").join(COMMIT_FILE);
        write_json(&p, serde_json::to_string(&c))
    }

    /// Writes run.json whole.
    pub fn write_run_json(&self, v: &serde_json::Value) -> Result<(), FileError> {
        write_json(&self.dir.join("run.json"), serde_json::to_string_pretty(v))
    }

    /// Writes the typed run.json whole.
    pub fn write_meta(&self, m: &RunMeta) -> Result<(), FileError> {
        write_meta(&self.dir, m)
    }
}

/// Removes the temporaries a kill left behind (a commit or run.json never renamed into place).
fn remove_temporaries(dir: &Path) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().contains(".tmp") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// Writes serialised JSON whole or not at all, naming the file in any error.
fn write_json(path: &Path, text: serde_json::Result<String>) -> Result<(), FileError> {
    let text = text.map_err(|e| FileError::invalid(path, e.to_string()))?;
    crate::json::write_atomic(path, text.as_bytes())
        .map_err(|e| FileError::invalid(path, e.to_string()))
}

/// Where a folder's commit is missing but its run.json records committed samples (run.json is
/// written after each commit): what is wrong and how to recover, for a refusal. Starting such a
/// run over would discard its samples.
fn lost_commit(dir: &Path) -> Option<String> {
    if dir.join("checkpoint").join(COMMIT_FILE).exists() {
        return None;
    }
    let recorded = read_run_json(dir).ok()?["samples"].as_u64()?;
    (recorded > 0).then(|| {
        format!(
            "run.json records {recorded} committed samples but checkpoint/commit.json is missing; \
             pairlift will not start this run over, which would discard them. To continue it, \
             restore checkpoint/commit.json from a copy of the folder; the samples still open \
             in view, lift, eval and convert; or start a new run in another folder"
        )
    })
}

/// The rows a reader may take from a run folder: those its commit counts (a writer may be
/// appending a block after them, or a kill may have left one there, which a resume cuts off);
/// without a commit (earlier formats, a lost commit), samples.npy's header count. Readers take
/// no lock, so they read these only.
pub fn committed_rows(dir: &Path) -> Result<u64, FileError> {
    let npy = dir.join("samples.npy");
    let have = npy_rows(&npy)?;
    if !dir.join("checkpoint").join(COMMIT_FILE).exists() {
        return Ok(have);
    }
    let rows = read_commit(dir)?.rows;
    if have < rows {
        return Err(FileError::invalid(
            &npy,
            format!(
                "holds {have} samples but the run committed {rows}: the file was changed after \
                 the run wrote it (restore it from a copy)"
            ),
        ));
    }
    Ok(rows)
}

/// Reads a run folder's commit (see [`Commit`]).
pub fn read_commit(dir: &Path) -> Result<Commit, FileError> {
    let p = dir.join("checkpoint").join(COMMIT_FILE);
    if let Some(what) = lost_commit(dir) {
        return Err(FileError::invalid(dir, what));
    }
    if !p.exists() {
        return Err(FileError::invalid(
            dir,
            if dir.join("run.json").exists() {
                "the run committed no samples yet (killed or failed in its first block): start \
                 it over with `pairlift sample --resume`, which begins it again from its run.json"
            } else {
                "not a pairlift run folder (a run folder holds run.json, samples.npy, samples.csv \
                 and checkpoint/)"
            },
        ));
    }
    let text = std::fs::read_to_string(&p).map_err(FileError::io(&p))?;
    let c: Commit =
        serde_json::from_str(&text).map_err(|e| FileError::invalid(&p, e.to_string()))?;
    if c.format != COMMIT_FORMAT {
        return Err(FileError::invalid(
            &p,
            format!("\"format\" must be \"{COMMIT_FORMAT}\""),
        ));
    }
    Ok(c)
}

/// Reads every chain's checkpoint of a run folder, in chain order: from its commit, or from the
/// per-chain files of the earlier formats (for reading only).
pub fn read_checkpoints(dir: &Path) -> Result<Vec<Checkpoint>, FileError> {
    if dir.join("checkpoint").join(COMMIT_FILE).exists() {
        return Ok(read_commit(dir)?.chains);
    }
    let cdir = dir.join("checkpoint");
    let mut out = Vec::new();
    for k in 0.. {
        let p = cdir.join(format!("chain-{k:03}.json"));
        if !p.exists() {
            break;
        }
        let text = std::fs::read_to_string(&p).map_err(FileError::io(&p))?;
        let cp: Checkpoint =
            serde_json::from_str(&text).map_err(|e| FileError::invalid(&p, e.to_string()))?;
        out.push(cp);
    }
    if out.is_empty() {
        return read_commit(dir).map(|c| c.chains);
    }
    Ok(out)
}

/// A run's state as run.json names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// A session is sampling it now, or one died without saying otherwise.
    Running,
    /// Stopped before its steps (Ctrl-C or a limit); it can be resumed.
    Interrupted,
    /// Every chain reached its steps.
    Complete,
}

/// What a run was made from.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Inputs {
    /// The 2D annotations (absolute path).
    pub annotations: PathBuf,
    /// The annotations' sequence names in knowledge-base order, which samples.csv's `sequence`
    /// column indexes (runs of the latent target).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sequences: Vec<String>,
    /// Where the seeds came from (a file, a BVH pair and frame, a restart's parent, ...).
    #[serde(default)]
    pub seed_source: serde_json::Value,
}

/// The likelihood a run sampled.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LikelihoodMeta {
    /// "interaction-coordinates", "cartesian", "shape-context" or "none" (prior only).
    pub dissimilarity: String,
    /// Which annotations competed for a view sample: "exact" (SPEC 6).
    pub candidates: String,
    /// The view KDE's bandwidth sigma_v, radians (eq. 5).
    pub sigma_v: f64,
}

/// The prior a run sampled.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PriorMeta {
    /// "anatomical" or "akhter-black".
    pub limits: String,
    /// Which bone pairs the penetration eta counts: "one-bone-apart" (those sharing no joint).
    pub capsules: String,
    /// alpha of eq. 2, the penetration term's weight.
    pub alpha: f64,
    /// sigma_p of eq. 2.
    pub sigma_p: f64,
    /// Above this many invalid joints the prior is zero (eq. 2).
    pub max_invalid: u64,
    /// The jointAngleModel_v2.mat a run with Akhter & Black's limits read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub akhter_black: Option<PathBuf>,
}

/// One move type's statistics in run.json.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MoveStats {
    /// The move type (JSON key "move").
    #[serde(rename = "move")]
    pub name: String,
    /// Proposals made.
    pub proposed: u64,
    /// Proposals accepted.
    pub accepted: u64,
    /// accepted / proposed (0 before any proposal; null reads as NaN).
    #[serde(deserialize_with = "f64_or_nan")]
    pub acceptance: f64,
    /// Proposals refused on a bound of their log target, without a full evaluation (absent in
    /// run.json files before it: 0).
    #[serde(default)]
    pub settled_by_bound: u64,
    /// Accepted proposals that moved the pose by 0.05 m or more (D_C): counted by the depth
    /// reflections and the jumps between annotations (absent before it: 0).
    #[serde(default)]
    pub moved_far: u64,
}

/// One chain's statistics in run.json.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ChainStats {
    /// The chain's index, 0-based.
    pub chain: usize,
    /// Sampling steps taken (warm-up not counted).
    pub steps: u64,
    /// Steps whose theta move was accepted.
    pub accepted: u64,
    /// accepted / steps (0 before any step).
    #[serde(deserialize_with = "f64_or_nan")]
    pub acceptance: f64,
    /// log f0, the chain seed's log posterior: the centre of the truncation window (eq. 11).
    #[serde(deserialize_with = "f64_or_nan")]
    pub log_f0: f64,
    /// Each move type's statistics.
    #[serde(default)]
    pub moves: Vec<MoveStats>,
}

impl ChainStats {
    /// The statistics of a chain's checkpoint.
    pub fn of(c: &Checkpoint) -> Self {
        ChainStats {
            chain: c.chain,
            steps: c.steps,
            accepted: c.accepted,
            acceptance: if c.steps > 0 {
                c.accepted as f64 / c.steps as f64
            } else {
                0.0
            },
            log_f0: c.log_f0,
            moves: c
                .moves
                .iter()
                .map(|m| MoveStats {
                    name: m.name.clone(),
                    proposed: m.proposed,
                    accepted: m.accepted,
                    acceptance: m.acceptance(),
                    settled_by_bound: m.settled_by_bound,
                    moved_far: m.moved_far,
                })
                .collect(),
        }
    }
}

/// Convergence diagnostics of one summary of the samples (NaN where undefined, null in JSON).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SummaryDiagnostics {
    /// The rank R-hat of Vehtari et al. (2021), ArviZ's default.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub rhat: f64,
    /// Rank-normalised split R-hat without folding, `az.rhat(method="z_scale")`.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub split_rhat: f64,
    /// Bulk effective sample size, `az.ess(method="bulk")`.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub bulk_ess: f64,
    /// Tail effective sample size (5 % and 95 % quantiles), `az.ess(method="tail")`.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub tail_ess: f64,
    /// Bulk ESS a second of sampling.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub ess_per_s: f64,
}

/// A chain's distance from its seed, at its last sample and at most: the mean joint distance
/// in the run's gauge, and D_C (SPEC 8: after the rigid alignment, so a turn of the whole pair
/// does not count).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Travel {
    /// Mean joint distance at the chain's last sample, metres.
    pub last: f64,
    /// The largest mean joint distance over its samples, metres.
    pub max: f64,
    /// D_C at the chain's last sample, metres (absent in runs before it: NaN).
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub d_c_last: f64,
    /// The largest D_C over its samples, metres.
    #[serde(default = "nan", deserialize_with = "f64_or_nan")]
    pub d_c_max: f64,
}

/// What a chain of the latent target visited: distinct annotations and their clips
/// (sequences) over its samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Visits {
    /// Distinct annotations its samples explain.
    pub annotations: usize,
    /// Distinct sequences (clips) those annotations come from.
    pub sequences: usize,
}

/// The diagnostics over a run's samples.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Diagnostics {
    /// With the latent target: what each chain visited (samples.csv's annotation column).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub visited: Vec<Visits>,
    /// Each chain's thinning of the series (1 below the diagnostics' cap).
    #[serde(default)]
    pub thinned_every: Vec<u64>,
    /// Each chain's distance from its seed.
    #[serde(default)]
    pub distance_from_seed_m: Vec<Travel>,
    /// By summary name (root_distance, a_l_knee_angle, ...).
    #[serde(flatten)]
    pub summaries: std::collections::BTreeMap<String, SummaryDiagnostics>,
}

/// run.json: everything a run was asked for, what it has done, and how it went. Formats 1 and 2
/// read with defaults for what they lack.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunMeta {
    /// Always "pairlift.run".
    pub format: String,
    /// The run format ([`RUN_FORMAT_VERSION`] for what this pairlift writes).
    #[serde(default = "format_one")]
    pub version: u64,
    /// The pairlift version that made the run.
    pub pairlift: String,
    /// The command line that started it.
    #[serde(default)]
    pub command: Vec<String>,
    /// What the run was made from.
    pub inputs: Inputs,
    /// The sampler's settings, as asked for.
    pub settings: pairlift_core::sampler::run::SampleSettings,
    /// The likelihood sampled.
    pub likelihood: LikelihoodMeta,
    /// The prior sampled.
    pub prior: PriorMeta,
    /// The seeds in the samples' gauge, 34 joints each.
    pub seed_pairs: Vec<Vec<[f64; 3]>>,
    /// Each seed's skeleton (`pairlift.skeleton` objects).
    #[serde(default)]
    pub skeletons: Vec<serde_json::Value>,
    /// The frame the samples' coordinates are in, in words (person A's root frame).
    #[serde(default)]
    pub gauge: String,
    /// Whether the run is running, interrupted or complete.
    pub status: Status,
    /// Rows in samples.npy.
    pub samples: u64,
    /// Seconds of sampling, earlier sessions of a resumed run included.
    pub elapsed_s: f64,
    /// Each chain's statistics at the last commit.
    #[serde(default)]
    pub chains: Vec<ChainStats>,
    /// Steps a second of all chains together, written when a session ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps_per_s: Option<f64>,
    /// Accepted steps a second of all chains together, written when a session ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accepted_per_s: Option<f64>,
    /// Convergence diagnostics, written when a session ends.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub diagnostics: Option<Diagnostics>,
    /// Each chain's jump-pool size (0 without jumps; with the latent target, its lifts).
    #[serde(default)]
    pub jump_pool: Vec<usize>,
    /// With the latent target: the annotation graph of its walk, as built.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub annotation_graph: Option<pairlift_core::sampler::latent::GraphStats>,
    /// What says the samples are not to be trusted yet.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// The run and sample a viewer restart began from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<serde_json::Value>,
    /// In a shard folder, the chains \[start, end) of the run it holds (a run spread over
    /// processes; merged into the whole run's folder); absent in a whole run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<[usize; 2]>,
}

fn format_one() -> u64 {
    1
}

fn nan() -> f64 {
    f64::NAN
}

/// serde_json writes a non-finite f64 as null; read null back as NaN.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl RunMeta {
    /// The seeds as pose-pairs.
    pub fn seeds(&self) -> Vec<pairlift_core::PosePair> {
        self.seed_pairs
            .iter()
            .map(|p| {
                pairlift_core::PosePair::from_rows(&std::array::from_fn(|k| {
                    p.get(k).copied().unwrap_or([f64::NAN; 3])
                }))
            })
            .collect()
    }
}

/// Reads run.json, typed; an error names the file and the field.
pub fn read_meta(dir: &Path) -> Result<RunMeta, FileError> {
    let p = dir.join("run.json");
    let text = std::fs::read_to_string(&p).map_err(FileError::io(&p))?;
    let m: RunMeta =
        serde_json::from_str(&text).map_err(|e| FileError::invalid(&p, e.to_string()))?;
    if m.format != "pairlift.run" {
        return Err(FileError::invalid(
            &p,
            format!("\"format\" is \"{}\", not \"pairlift.run\"", m.format),
        ));
    }
    if let Some(bad) = m.seed_pairs.iter().position(|s| s.len() != NJ2) {
        return Err(FileError::invalid(
            &p,
            format!(
                "seed_pairs[{bad}]: {} joints, {NJ2} expected",
                m.seed_pairs[bad].len()
            ),
        ));
    }
    Ok(m)
}

/// Writes run.json whole.
pub fn write_meta(dir: &Path, m: &RunMeta) -> Result<(), FileError> {
    write_json(&dir.join("run.json"), serde_json::to_string_pretty(m))
}

/// Reads run.json.
pub fn read_run_json(dir: &Path) -> Result<serde_json::Value, FileError> {
    let p = dir.join("run.json");
    let text = std::fs::read_to_string(&p).map_err(FileError::io(&p))?;
    serde_json::from_str(&text).map_err(|e| FileError::invalid(&p, e.to_string()))
}

/// Streams the samples of a run folder: (chain, joints) for each row, in file order.
pub fn for_each_sample(
    dir: &Path,
    mut f: impl FnMut(usize, &[[f32; 3]; NJ2]),
) -> Result<u64, FileError> {
    let npy_path = dir.join("samples.npy");
    let rows = committed_rows(dir)?;
    let mut npy = BufReader::new(File::open(&npy_path).map_err(FileError::io(&npy_path))?);
    npy.seek(SeekFrom::Start(NPY_HEADER as u64))
        .map_err(FileError::io(&npy_path))?;
    let csv_path = dir.join("samples.csv");
    let mut csv = BufReader::new(File::open(&csv_path).map_err(FileError::io(&csv_path))?).lines();
    csv.next();
    let mut buf = vec![0u8; ROW_BYTES as usize];
    for r in 0..rows {
        npy.read_exact(&mut buf).map_err(FileError::io(&npy_path))?;
        let line = csv
            .next()
            .ok_or_else(|| FileError::invalid(&csv_path, format!("row {r} missing")))?
            .map_err(FileError::io(&csv_path))?;
        let chain: usize = line
            .split(',')
            .next()
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| FileError::invalid(&csv_path, format!("row {r}: bad chain")))?;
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
            latent: None,
        }
    }

    #[test]
    fn header_is_128_bytes_for_any_count() {
        for n in [0, 1, 123456789, u64::MAX] {
            assert_eq!(npy_header(n).len(), NPY_HEADER);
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

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("pairlift-run-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn reopen_cuts_back_to_the_commit() {
        let dir = temp("cut");
        let mut f = RunFolder::create(crate::lock::WriterLock::acquire(&dir).unwrap()).unwrap();
        f.append(&[rec(0, 1), rec(1, 1)]).unwrap();
        f.commit(&[]).unwrap();
        // A block appended but never committed (the process was killed before its commit).
        f.append(&[rec(0, 2), rec(1, 2)]).unwrap();
        drop(f);
        assert!(
            RunFolder::create(crate::lock::WriterLock::acquire(&dir).unwrap()).is_err(),
            "a run folder is not overwritten"
        );
        assert_eq!(npy_rows(&dir.join("samples.npy")).unwrap(), 4);
        let c = read_commit(&dir).unwrap();
        assert_eq!(
            (c.rows, c.npy_bytes),
            (2, NPY_HEADER as u64 + 2 * ROW_BYTES)
        );
        let f = RunFolder::reopen(crate::lock::WriterLock::acquire(&dir).unwrap(), &c).unwrap();
        assert_eq!(f.rows(), 2);
        drop(f);
        let mut seen = vec![];
        assert_eq!(
            for_each_sample(&dir, |c, j| seen.push((c, j[0][0]))).unwrap(),
            2
        );
        assert_eq!(seen, vec![(0, 1.0), (1, 1.0)]);
        let csv = std::fs::read_to_string(dir.join("samples.csv")).unwrap();
        assert_eq!(csv.len() as u64, c.csv_bytes);
        assert_eq!(csv.lines().count(), 3);
        assert!(csv.contains("0,1,0,-1.5,-inf,-3.25"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Readers take the committed rows only: a block appended after the commit (a writer at
    /// work, or killed mid-block) is not read.
    #[test]
    fn readers_read_committed_rows_only() {
        let dir = temp("readers");
        let mut f = RunFolder::create(crate::lock::WriterLock::acquire(&dir).unwrap()).unwrap();
        f.append(&[rec(0, 1), rec(1, 1)]).unwrap();
        f.commit(&[]).unwrap();
        f.append(&[rec(0, 2), rec(1, 2)]).unwrap();
        drop(f);
        assert_eq!(npy_rows(&dir.join("samples.npy")).unwrap(), 4);
        assert_eq!(committed_rows(&dir).unwrap(), 2);
        assert_eq!(for_each_sample(&dir, |_, _| {}).unwrap(), 2);
        let (samples, _) = crate::index::read_samples(&dir).unwrap();
        assert_eq!(samples.len(), 2);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn files_shorter_than_the_commit_are_refused() {
        let dir = temp("short");
        let mut f = RunFolder::create(crate::lock::WriterLock::acquire(&dir).unwrap()).unwrap();
        f.append(&[rec(0, 1), rec(1, 1), rec(0, 2), rec(1, 2)])
            .unwrap();
        f.commit(&[]).unwrap();
        drop(f);
        let c = read_commit(&dir).unwrap();
        // samples.npy cut inside its data: the header's count is no longer trusted.
        let npy = dir.join("samples.npy");
        let full = std::fs::read(&npy).unwrap();
        std::fs::write(&npy, &full[..full.len() - 100]).unwrap();
        let e = RunFolder::reopen(crate::lock::WriterLock::acquire(&dir).unwrap(), &c)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("holds 3 complete ones"), "{e}");
        assert!(npy_rows(&npy).is_err());
        std::fs::write(&npy, &full).unwrap();
        // samples.csv cut: fewer rows than committed.
        let csv = dir.join("samples.csv");
        let text = std::fs::read_to_string(&csv).unwrap();
        std::fs::write(&csv, &text[..text.len() - 10]).unwrap();
        let e = RunFolder::reopen(crate::lock::WriterLock::acquire(&dir).unwrap(), &c)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("fewer than the 4 complete rows"), "{e}");
        std::fs::write(&csv, &text).unwrap();
        assert_eq!(
            RunFolder::reopen(crate::lock::WriterLock::acquire(&dir).unwrap(), &c)
                .unwrap()
                .rows(),
            4
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn inspect_tells_what_a_folder_holds() {
        let dir = temp("inspect");
        assert!(matches!(inspect(&dir).unwrap(), Found::Nothing));
        std::fs::create_dir_all(&dir).unwrap();
        assert!(matches!(inspect(&dir).unwrap(), Found::Nothing));
        // A run that wrote its run.json and died before its first commit.
        let f = RunFolder::create(crate::lock::WriterLock::acquire(&dir).unwrap()).unwrap();
        f.write_run_json(&serde_json::json!({"format": "pairlift.run"}))
            .unwrap();
        drop(f);
        assert!(matches!(inspect(&dir).unwrap(), Found::Uncommitted));
        let e = read_commit(&dir).err().unwrap().to_string();
        assert!(e.contains("committed no samples yet"), "{e}");
        // It can be started over.
        let mut f = RunFolder::create(crate::lock::WriterLock::acquire(&dir).unwrap()).unwrap();
        f.append(&[rec(0, 1)]).unwrap();
        f.commit(&[]).unwrap();
        drop(f);
        assert!(matches!(inspect(&dir).unwrap(), Found::Committed(c) if c.rows == 1));
        // Other files beside it, or a folder of someone else's files: not ours to write into.
        let other = temp("other");
        std::fs::create_dir_all(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        assert!(matches!(inspect(&other).unwrap(), Found::Other(_)));
        let e = RunFolder::create(crate::lock::WriterLock::acquire(&other).unwrap())
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("not empty"), "{e}");
        assert_eq!(
            std::fs::read_to_string(other.join("notes.txt")).unwrap(),
            "mine"
        );
        for d in [dir, other] {
            let _ = std::fs::remove_dir_all(&d);
        }
    }
}
