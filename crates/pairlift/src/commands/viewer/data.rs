//! The run folders a viewer serves: the run itself (source 0) and its restarts (source n is
//! `restarts/NNN`), read from disk, checked, and re-read when their sample count grows.

use anyhow::{Context, Result, anyhow, bail};
use pairlift_core::PosePair;
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::{align, d_i};
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{InteractionCoordinates, Likelihood};
use pairlift_core::skeleton::NJ2;
use pairlift_core::view::View;
use pairlift_io::run::{NPY_HEADER, RunMeta, Status, read_checkpoints, read_meta, read_run_json};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Bytes of one sample in samples.npy (34 joints x 3 float32).
const ROW_BYTES: u64 = (NJ2 * 3 * 4) as u64;

/// One row of samples.csv.
#[derive(Clone, Copy, Debug)]
pub struct RowMeta {
    pub chain: usize,
    pub step: u64,
    pub accepted: bool,
    pub log_prior: f64,
    pub log_likelihood: f64,
    pub log_posterior: f64,
}

/// A run folder as read at one moment.
pub struct Source {
    /// 0 for the run, n for `restarts/NNN`.
    pub id: usize,
    pub dir: PathBuf,
    pub meta: RunMeta,
    pub rows: Vec<RowMeta>,
    /// Global row numbers of each chain's samples, in step order.
    pub chains: Vec<Vec<usize>>,
    /// Each chain's view samples (from its checkpoint; empty where there is none yet).
    pub views: Vec<Vec<View>>,
}

fn parse_f(s: &str) -> Option<f64> {
    match s {
        "inf" => Some(f64::INFINITY),
        "-inf" => Some(f64::NEG_INFINITY),
        _ => s.parse().ok(),
    }
}

fn parse_row(line: &str) -> Option<RowMeta> {
    let mut it = line.trim_end().split(',');
    let r = RowMeta {
        chain: it.next()?.parse().ok()?,
        step: it.next()?.parse().ok()?,
        accepted: it.next()? == "1",
        log_prior: parse_f(it.next()?)?,
        log_likelihood: parse_f(it.next()?)?,
        log_posterior: parse_f(it.next()?)?,
    };
    // A run of the latent target adds annotation, sequence, frame, view_psi, view_phi
    // (pairlift_io::run::LATENT_CSV_HEADER): read as numbers, not shown yet.
    let rest: Vec<&str> = it.collect();
    let latent = rest.len() == 5
        && rest[..3].iter().all(|x| x.parse::<i64>().is_ok())
        && rest[3..].iter().all(|x| parse_f(x).is_some());
    (rest.is_empty() || latent).then_some(r)
}

impl Source {
    /// Reads and checks a run folder; the error names the file and what is wrong with it.
    pub fn load(id: usize, dir: &Path) -> Result<Source> {
        if !dir.is_dir() {
            bail!(
                "{}: no such folder (a run folder holds run.json, samples.npy and samples.csv)",
                dir.display()
            );
        }
        if !dir.join("run.json").exists() && dir.join("run").join("run.json").is_file() {
            bail!(
                "{}: no run.json here, but run/run.json is: this is a demo folder; view {}",
                dir.display(),
                dir.join("run").display()
            );
        }
        let raw = read_run_json(dir)?;
        if raw["format"] != "pairlift.run" {
            bail!(
                "{}: not a pairlift run (format is {}, not \"pairlift.run\")",
                dir.join("run.json").display(),
                raw["format"]
            );
        }
        let meta = read_meta(dir)?;
        let npy = dir.join("samples.npy");
        // Committed rows only: the run may be writing its next block after them.
        let n = pairlift_io::run::committed_rows(dir)?;
        let len = std::fs::metadata(&npy)
            .with_context(|| npy.display().to_string())?
            .len();
        if len < NPY_HEADER as u64 + n * ROW_BYTES {
            bail!(
                "{}: its header counts {n} samples but the file holds {}",
                npy.display(),
                len.saturating_sub(NPY_HEADER as u64) / ROW_BYTES
            );
        }
        let csv = dir.join("samples.csv");
        let f = File::open(&csv).with_context(|| csv.display().to_string())?;
        let mut lines = BufReader::new(f).lines();
        match lines.next() {
            Some(Ok(h)) if h.starts_with("chain,step,accepted") => {}
            _ => bail!("{}: not a pairlift samples.csv (bad header)", csv.display()),
        }
        let mut rows = Vec::with_capacity(n as usize);
        for r in 0..n {
            let line = match lines.next() {
                Some(l) => l.with_context(|| csv.display().to_string())?,
                None => bail!(
                    "{}: {r} rows, but samples.npy holds {n} samples",
                    csv.display()
                ),
            };
            let row = parse_row(&line).ok_or_else(|| {
                anyhow!("{}: row {} is malformed: {line:?}", csv.display(), r + 1)
            })?;
            rows.push(row);
        }
        let declared = meta.settings.chains;
        let nchains = rows
            .iter()
            .map(|r| r.chain + 1)
            .max()
            .unwrap_or(0)
            .max(declared);
        if nchains > 10_000 {
            bail!("{}: {nchains} chains is not plausible", csv.display());
        }
        let mut chains = vec![Vec::new(); nchains];
        for (k, r) in rows.iter().enumerate() {
            chains[r.chain].push(k);
        }
        let mut views = vec![Vec::new(); nchains];
        if let Ok(cps) = read_checkpoints(dir) {
            for cp in cps {
                if cp.chain < nchains {
                    views[cp.chain] = cp.views;
                }
            }
        }
        Ok(Source {
            id,
            dir: dir.to_path_buf(),
            meta,
            rows,
            chains,
            views,
        })
    }

    /// The joints of global rows `rows`, read from samples.npy.
    pub fn joints(&self, rows: &[usize]) -> Result<Vec<[[f32; 3]; NJ2]>> {
        let p = self.dir.join("samples.npy");
        let mut f = BufReader::new(File::open(&p).with_context(|| p.display().to_string())?);
        let mut buf = vec![0u8; ROW_BYTES as usize];
        let mut out = Vec::with_capacity(rows.len());
        let mut at = u64::MAX;
        for &r in rows {
            let off = NPY_HEADER as u64 + r as u64 * ROW_BYTES;
            if off != at {
                f.seek(SeekFrom::Start(off))
                    .with_context(|| p.display().to_string())?;
            }
            f.read_exact(&mut buf)
                .with_context(|| p.display().to_string())?;
            at = off + ROW_BYTES;
            let mut j = [[0f32; 3]; NJ2];
            for (k, c) in buf.chunks_exact(4).enumerate() {
                j[k / 3][k % 3] = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            }
            out.push(j);
        }
        Ok(out)
    }

    /// The run's status as run.json says it ("running", "complete", "interrupted").
    pub fn status(&self) -> &str {
        status_name(self.meta.status)
    }

    /// A summary for the page: chains with their sample counts and acceptance.
    pub fn summary(&self) -> Value {
        let chains: Vec<Value> = self
            .chains
            .iter()
            .enumerate()
            .map(|(c, rows)| {
                let acc = rows.iter().filter(|&&r| self.rows[r].accepted).count();
                json!({"chain": c, "samples": rows.len(),
                       "acceptance": if rows.is_empty() { 0.0 } else { acc as f64 / rows.len() as f64 }})
            })
            .collect();
        json!({
            "id": self.id,
            "label": if self.id == 0 { "run".to_string() } else { format!("restart {:03}", self.id) },
            "dir": self.dir,
            "status": self.status(),
            "samples": self.rows.len(),
            "steps": self.meta.settings.steps,
            "thin": self.meta.settings.thin,
            "parent": self.meta.parent.clone().unwrap_or(Value::Null),
            "chains": chains,
        })
    }
}

/// run.json's name of a status.
pub fn status_name(s: Status) -> &'static str {
    match s {
        Status::Running => "running",
        Status::Interrupted => "interrupted",
        Status::Complete => "complete",
    }
}

fn num(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

fn round4(x: f32) -> f64 {
    (x as f64 * 1e4).round() / 1e4
}

/// A sample for the page: its row, step, figures and joints (metres, 0.1 mm).
pub fn sample_json(i: usize, row: usize, m: &RowMeta, j: &[[f32; 3]; NJ2]) -> Value {
    json!({
        "i": i, "row": row, "step": m.step, "accepted": m.accepted,
        "log_prior": num(m.log_prior), "log_likelihood": num(m.log_likelihood),
        "log_posterior": num(m.log_posterior),
        "joints": j.iter().map(|p| [round4(p[0]), round4(p[1]), round4(p[2])]).collect::<Vec<_>>(),
    })
}

fn pts_json(p: &[glam::DVec2; NJ2]) -> Vec<[f64; 2]> {
    p.iter()
        .map(|q| [(q.x * 1e4).round() / 1e4, (q.y * 1e4).round() / 1e4])
        .collect()
}

/// The three annotations nearest to a sample in d_I over its chain's views (the paper's
/// Fig. 11), each with the sample's projection aligned onto it.
pub fn nearest(kb: &KnowledgeBase, pair: &PosePair, views: &[View]) -> Result<Value> {
    if views.is_empty() {
        bail!("this chain has no view samples yet (no checkpoint), so no nearest annotations");
    }
    let frame = LocalFrame::of(pair).map_err(|e| anyhow!("the sample has no local frame: {e}"))?;
    let projections: Vec<_> = views
        .iter()
        .map(|v| Likelihood::<InteractionCoordinates>::project(pair, &frame, *v))
        .collect();
    // Each annotation's best view; then the three best annotations.
    let mut best: Vec<(f64, usize, usize)> = kb
        .entries()
        .iter()
        .enumerate()
        .map(|(k, e)| {
            let (d, vi) = projections
                .iter()
                .enumerate()
                .map(|(vi, q)| (d_i(&e.ic, q), vi))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("views is not empty");
            (d, k, vi)
        })
        .collect();
    best.sort_by(|a, b| a.0.total_cmp(&b.0));
    best.truncate(3);
    let list: Vec<Value> = best
        .iter()
        .map(|&(d, k, vi)| {
            let e = &kb.entries()[k];
            let q = &projections[vi];
            let m = align(&e.ic.pts, &q.pts);
            let aligned = q.pts.map(|x| m.rotate(x));
            json!({
                "sequence": kb.sequence_name(e.sequence), "frame": e.frame, "d_i": num(d),
                "view": {"psi": views[vi].psi, "phi": views[vi].phi},
                "points": pts_json(&e.ic.pts), "projection": pts_json(&aligned),
            })
        })
        .collect();
    Ok(json!({"annotations": list, "views": views.len(), "candidates": kb.len()}))
}

/// Restarts kept read in memory besides the run (the least recently used go first), so that
/// memory does not grow with the number of restarts.
pub const CACHED_RESTARTS: usize = 8;

#[derive(Default)]
struct Cache {
    /// Source id -> (source, when last used).
    map: BTreeMap<usize, (Arc<Source>, u64)>,
    clock: u64,
}

/// The sources of one viewer: the run folder, its restarts, and the run's knowledge base.
pub struct Sources {
    root: PathBuf,
    cache: Mutex<Cache>,
    kb: Mutex<Option<Arc<KnowledgeBase>>>,
}

/// The folder of restart `id` under a run folder.
pub fn restart_dir(root: &Path, id: usize) -> PathBuf {
    root.join("restarts").join(format!("{id:03}"))
}

impl Sources {
    /// Sources rooted at a run folder (nothing is read yet).
    pub fn new(root: PathBuf) -> Self {
        Sources {
            root,
            cache: Mutex::new(Cache::default()),
            kb: Mutex::new(None),
        }
    }

    /// The run folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The folder of source `id`.
    pub fn dir(&self, id: usize) -> PathBuf {
        if id == 0 {
            self.root.clone()
        } else {
            restart_dir(&self.root, id)
        }
    }

    /// Source `id`, re-read where its sample count or status changed since last read.
    pub fn get(&self, id: usize) -> Result<Arc<Source>> {
        let dir = self.dir(id);
        let mut cache = self.cache.lock().expect("cache lock");
        cache.clock += 1;
        let now = cache.clock;
        if let Some((s, used)) = cache.map.get_mut(&id) {
            let rows = pairlift_io::run::committed_rows(&dir).ok();
            let fresh = rows == Some(s.rows.len() as u64)
                && (s.status() == "complete"
                    || read_meta(&dir).is_ok_and(|m| m.status == s.meta.status));
            if fresh {
                *used = now;
                return Ok(s.clone());
            }
        }
        match Source::load(id, &dir) {
            Ok(s) => {
                let s = Arc::new(s);
                cache.map.insert(id, (s.clone(), now));
                if cache.map.len() > CACHED_RESTARTS + 1 {
                    let oldest = cache
                        .map
                        .iter()
                        .filter(|(k, _)| **k != 0)
                        .min_by_key(|(_, (_, used))| *used)
                        .map(|(k, _)| *k);
                    if let Some(k) = oldest {
                        cache.map.remove(&k);
                    }
                }
                Ok(s)
            }
            Err(e) => {
                cache.map.remove(&id);
                Err(e)
            }
        }
    }

    /// The ids of the restarts on disk, in order.
    pub fn restart_ids(&self) -> Vec<usize> {
        let mut ids: Vec<usize> = std::fs::read_dir(self.root.join("restarts"))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.file_name().to_str()?.parse().ok())
            .filter(|&id| id > 0 && restart_dir(&self.root, id).join("run.json").is_file())
            .collect();
        ids.sort_unstable();
        ids
    }

    /// The run's 2D annotations as a knowledge base (read once, from run.json's inputs).
    pub fn knowledge(&self) -> Result<Arc<KnowledgeBase>> {
        let mut kb = self.kb.lock().expect("kb lock");
        if let Some(k) = kb.as_ref() {
            return Ok(k.clone());
        }
        let run = self.get(0)?;
        let path = &run.meta.inputs.annotations;
        let seqs = pairlift_io::json::read_annotations(path)?;
        let k = Arc::new(KnowledgeBase::new(&seqs).with_context(|| path.display().to_string())?);
        *kb = Some(k.clone());
        Ok(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_rows_parse_and_refuse_garbage() {
        let r = parse_row("1,40,1,-1.5,-inf,-3.25\n").unwrap();
        assert_eq!((r.chain, r.step, r.accepted), (1, 40, true));
        assert_eq!(r.log_likelihood, f64::NEG_INFINITY);
        assert!(parse_row("1,40,1,-1.5,-inf").is_none());
        assert!(parse_row("1,40,1,-1.5,-inf,-3,9").is_none());
        assert!(parse_row("x,40,1,-1.5,-inf,-3").is_none());
        // The latent target's five more columns.
        let r = parse_row("0,3,0,-1.5,-40.25,-41.75,17,2,117,-0.5,1.25\n").unwrap();
        assert_eq!((r.chain, r.step), (0, 3));
        assert!(parse_row("0,3,0,-1.5,-40.25,-41.75,17,2,117,-0.5").is_none());
        assert!(parse_row("0,3,0,-1.5,-40.25,-41.75,x,2,117,-0.5,1.25").is_none());
    }

    #[test]
    fn a_missing_folder_is_named() {
        let e = Source::load(0, Path::new("/nonexistent/pairlift-run"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("/nonexistent/pairlift-run") && e.contains("no such folder"));
    }
}
