//! A run folder as a Zarr store that ArviZ and xarray open (docs/formats.md, "ArviZ / Zarr"):
//! `pairlift convert RUN_DIR -o run.zarr`, and `pairlift sample --zarr` at the end of each
//! session.
//!
//! Groups: `posterior` (the joints as (chain, draw, joint, xyz) in the run's gauge, and the
//! diagnostic summaries of run.json as (chain, draw) variables, computed by
//! [`crate::run::summaries`]) and `sample_stats` (lp, log_prior, log_likelihood,
//! log_posterior, distance_from_seed, accepted as (chain, draw), and the latent target's
//! annotation and view; each move type's totals as (chain, move)).
//! Only committed samples are read, and the store is built beside its place and renamed into
//! it, so it never disagrees with samples.npy's committed rows.

use anyhow::{Context, Result, bail};
use pairlift_core::align::d_c;
use pairlift_core::posterior::Truncation;
use pairlift_core::skeleton::{NAMES, NJ2, PosePair};
use pairlift_io::run::{NPY_HEADER, ROW_BYTES, read_checkpoints, read_meta};
use pairlift_io::zarr::{ArraySpec, Dtype, StoreWriter, encode_strings, publish, temporary_beside};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

/// The store `pairlift sample --zarr` writes in its run folder.
pub const RUN_ZARR: &str = "run.zarr";

/// Draws a chunk at most (about 1.6 MB of joints a chain).
const CHUNK_DRAWS: u64 = 4096;
/// Bytes of joints held in memory while writing: one band of draws of every chain.
const BAND_BYTES: u64 = 32 << 20;

/// What was written.
#[derive(Debug)]
pub struct Export {
    /// The Zarr store written.
    pub store: PathBuf,
    /// Chains in it.
    pub chains: usize,
    /// Draws a chain.
    pub draws: u64,
}

impl std::fmt::Display for Export {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "wrote {}: {} chains x {} draws (ArviZ: posterior, sample_stats)",
            self.store.display(),
            self.chains,
            self.draws
        )
    }
}

/// The 34 joint names of the store's `joint` coordinate: person A's then person B's, prefixed
/// `a_` and `b_`.
pub fn joint_names() -> Vec<String> {
    ["a_", "b_"]
        .iter()
        .flat_map(|p| NAMES.iter().map(move |n| format!("{p}{n}")))
        .collect()
}

/// The time now as ISO 8601 in UTC (ArviZ's `created_at`).
fn utc_now() -> String {
    pairlift_io::lock::utc_now()
}

/// The attributes ArviZ writes on every group.
fn group_attrs(created_at: &str) -> serde_json::Map<String, Value> {
    let mut m = serde_json::Map::new();
    m.insert("created_at".into(), json!(created_at));
    m.insert("inference_library".into(), json!("pairlift"));
    m.insert(
        "inference_library_version".into(),
        json!(env!("CARGO_PKG_VERSION")),
    );
    m
}

/// One (chain, draw) variable being gathered a band of draws at a time.
struct Scalar {
    path: String,
    dtype: Dtype,
    attrs: Value,
    band: Vec<u8>,
}

/// Writes the ArviZ store of the run folder `dir` to `dest` (replacing a store there: the
/// caller checks that it may), from the samples the run has committed.
pub fn write_store(dir: &Path, dest: &Path) -> Result<Export> {
    let meta = read_meta(dir)?;
    let k = meta.settings.chains;
    let rows = pairlift_io::run::committed_rows(dir)?;
    if rows == 0 {
        bail!(
            "{}: the run has committed no samples yet, so there is nothing to export",
            dir.display()
        );
    }
    if k == 0 || !rows.is_multiple_of(k as u64) {
        bail!(
            "{}: {rows} samples are not whole steps of its {k} chains, so they cannot be laid \
             out as (chain, draw)",
            dir.join("samples.npy").display()
        );
    }
    let draws = rows / k as u64;
    let cps = read_checkpoints(dir)?;
    let cp_at = dir.join("checkpoint");
    let truncation: Vec<Truncation> = (0..k)
        .map(|c| {
            cps.iter()
                .find(|cp| cp.chain == c)
                .map(|cp| Truncation::new(cp.log_f0, meta.settings.c))
                .with_context(|| format!("{}: no checkpoint of chain {c}", cp_at.display()))
        })
        .collect::<Result<_>>()?;
    let tmp = temporary_beside(dest);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).with_context(|| format!("removing {}", tmp.display()))?;
    }
    let written = write_into(dir, &tmp, k, draws, &truncation, &cps, &meta);
    match written.and_then(|root| publish(&root, dest).map_err(anyhow::Error::from)) {
        Ok(()) => Ok(Export {
            store: dest.to_path_buf(),
            chains: k,
            draws,
        }),
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            Err(e.context(format!("writing the Zarr store {}", dest.display())))
        }
    }
}

fn write_into(
    dir: &Path,
    tmp: &Path,
    k: usize,
    draws: u64,
    truncation: &[Truncation],
    cps: &[pairlift_core::sampler::pair::Checkpoint],
    meta: &pairlift_io::run::RunMeta,
) -> Result<PathBuf> {
    let row = ROW_BYTES as usize;
    let kk = k as u64;
    // Chunks: (kc chains, dc draws); a band of dc draws of every chain is held in memory.
    let dc = (BAND_BYTES / (kk * ROW_BYTES)).clamp(1, CHUNK_DRAWS.min(draws));
    let kc = (CHUNK_DRAWS / dc).clamp(1, kk);
    let created = utc_now();
    let mut w = StoreWriter::create(tmp)?;
    w.root_attrs(Value::Object(group_attrs(&created)))?;
    let mut post_attrs = group_attrs(&created);
    post_attrs.insert("gauge".into(), json!(meta.gauge));
    post_attrs.insert("thin".into(), json!(meta.settings.thin));
    w.group("posterior", Value::Object(post_attrs))?;
    w.group("sample_stats", Value::Object(group_attrs(&created)))?;

    let chain_ids: Vec<u8> = (0..kk).flat_map(|c| (c as i64).to_le_bytes()).collect();
    let (jd, jb) = encode_strings(&joint_names());
    let (xd, xb) = encode_strings(&["x".into(), "y".into(), "z".into()]);
    let draw_spec = ArraySpec {
        shape: vec![draws],
        chunks: vec![dc],
        dtype: Dtype::I8,
    };
    for g in ["posterior", "sample_stats"] {
        w.whole(
            &format!("{g}/chain"),
            &[kk],
            Dtype::I8,
            &chain_ids,
            &["chain"],
            json!({}),
        )?;
        w.array(
            &format!("{g}/draw"),
            draw_spec.clone(),
            &["draw"],
            json!({}),
        )?;
    }
    w.whole(
        "posterior/joint",
        &[NJ2 as u64],
        jd,
        &jb,
        &["joint"],
        json!({}),
    )?;
    w.whole("posterior/xyz", &[3], xd, &xb, &["xyz"], json!({}))?;
    // Each move type's totals over the run's sampling (warm-up not counted).
    let moves: Vec<String> = cps
        .first()
        .map(|c| c.moves.iter().map(|m| m.name.clone()).collect())
        .unwrap_or_default();
    if !moves.is_empty() {
        let mut by_chain = Vec::with_capacity(k);
        for c in 0..k {
            let cp = cps
                .iter()
                .find(|cp| cp.chain == c)
                .context("checked above")?;
            let names: Vec<&str> = cp.moves.iter().map(|m| m.name.as_str()).collect();
            if names != moves.iter().map(String::as_str).collect::<Vec<_>>() {
                bail!(
                    "{}: chain {c} counts the moves {names:?}, chain 0 {moves:?}",
                    dir.join("checkpoint").display()
                );
            }
            by_chain.push(cp);
        }
        let (md, mb) = encode_strings(&moves);
        let nm = moves.len() as u64;
        w.whole("sample_stats/move", &[nm], md, &mb, &["move"], json!({}))?;
        for (name, what) in [
            ("move_proposed", "proposals"),
            ("move_accepted", "acceptances"),
            (
                "move_moved_far",
                "acceptances that moved the pose 0.05 m or more (D_C)",
            ),
        ] {
            let b: Vec<u8> = by_chain
                .iter()
                .flat_map(|cp| {
                    cp.moves.iter().flat_map(|m| {
                        let n = match name {
                            "move_proposed" => m.proposed,
                            "move_accepted" => m.accepted,
                            _ => m.moved_far,
                        };
                        (n as i64).to_le_bytes()
                    })
                })
                .collect();
            w.whole(
                &format!("sample_stats/{name}"),
                &[kk, nm],
                Dtype::I8,
                &b,
                &["chain", "move"],
                json!({"description": format!(
                    "{what} of each move type over the chain's sampling steps (warm-up not \
                     counted); no per-draw record is kept"
                )}),
            )?;
        }
    }

    let joints_spec = ArraySpec {
        shape: vec![kk, draws, NJ2 as u64, 3],
        chunks: vec![kc, dc, NJ2 as u64, 3],
        dtype: Dtype::F4,
    };
    w.array(
        "posterior/joints",
        joints_spec,
        &["chain", "draw", "joint", "xyz"],
        json!({"units": "m", "description": "joint positions in the run's gauge (person A's \
               root frame)"}),
    )?;
    let band_cells = k * dc as usize;
    let mut scalars: Vec<Scalar> = Vec::new();
    for (n, u) in crate::run::SUMMARY_NAMES
        .iter()
        .zip(crate::run::SUMMARY_UNITS)
    {
        scalars.push(Scalar {
            path: format!("posterior/{n}"),
            dtype: Dtype::F8,
            attrs: json!({"units": u, "description": "as run.json's diagnostics summary"}),
            band: Vec::new(),
        });
    }
    for (path, dtype, what) in [
        (
            "sample_stats/lp",
            Dtype::F8,
            "log target: log_posterior truncated (eq. 11) to the chain's window about log_f0, \
             as the sampler does",
        ),
        ("sample_stats/log_prior", Dtype::F8, "log prior"),
        (
            "sample_stats/log_likelihood",
            Dtype::F8,
            "log L-hat_V over the chain's view samples",
        ),
        (
            "sample_stats/log_posterior",
            Dtype::F8,
            "log_prior + log_likelihood, untruncated (samples.csv)",
        ),
    ] {
        scalars.push(Scalar {
            path: path.into(),
            dtype,
            attrs: json!({ "description": what }),
            band: Vec::new(),
        });
    }
    scalars.push(Scalar {
        path: "sample_stats/distance_from_seed".into(),
        dtype: Dtype::F8,
        attrs: json!({"units": "m", "description": "D_C (SPEC 8) from the draw to its chain's \
                      seed: how far the chain has travelled"}),
        band: Vec::new(),
    });
    let seeds = meta.seeds();
    if seeds.is_empty() || meta.seed_pairs.iter().any(|s| s.len() != NJ2) {
        bail!(
            "{}: seed_pairs must hold {NJ2} joints a seed",
            dir.join("run.json").display()
        );
    }
    // The latent target's draws (docs/SPEC.md 6b): their annotation and view.
    let latent = pairlift_io::run::csv_is_latent(&dir.join("samples.csv"))?;
    let latent_stats: &[(&str, Dtype, &str)] = if latent {
        &[
            (
                "sample_stats/annotation",
                Dtype::I8,
                "the annotation the draw explains: its index in the knowledge base, in file order",
            ),
            (
                "sample_stats/sequence",
                Dtype::I8,
                "that annotation's sequence: an index into run.json's inputs.sequences",
            ),
            (
                "sample_stats/frame",
                Dtype::I8,
                "that annotation's frame number",
            ),
            (
                "sample_stats/view_psi",
                Dtype::F8,
                "the draw's view psi, radians (SPEC 4)",
            ),
            (
                "sample_stats/view_phi",
                Dtype::F8,
                "the draw's view phi, radians (SPEC 4)",
            ),
        ]
    } else {
        &[]
    };
    for &(path, dtype, what) in latent_stats.iter().chain(&[(
        "sample_stats/accepted",
        Dtype::Bool,
        "whether the step's pose move was accepted",
    )]) {
        scalars.push(Scalar {
            path: path.into(),
            dtype,
            attrs: json!({ "description": what }),
            band: Vec::new(),
        });
    }
    for s in &mut scalars {
        let spec = ArraySpec {
            shape: vec![kk, draws],
            chunks: vec![kc, dc],
            dtype: s.dtype,
        };
        w.array(&s.path, spec, &["chain", "draw"], s.attrs.clone())?;
        s.band = vec![0u8; band_cells * s.dtype.size()];
    }
    let mut joints_band = vec![0u8; band_cells * row];

    let npy_path = dir.join("samples.npy");
    let csv_path = dir.join("samples.csv");
    let mut npy = BufReader::new(
        std::fs::File::open(&npy_path).with_context(|| npy_path.display().to_string())?,
    );
    npy.seek(SeekFrom::Start(NPY_HEADER as u64))
        .with_context(|| npy_path.display().to_string())?;
    let mut csv = BufReader::new(
        std::fs::File::open(&csv_path).with_context(|| csv_path.display().to_string())?,
    )
    .lines();
    csv.next();
    let mut buf = vec![0u8; row];
    let rows = draws * kk;
    let chunk_row = |c: usize, d: u64| c * dc as usize + d as usize;
    for r in 0..rows {
        let (d, c) = (r / kk, (r % kk) as usize);
        let (band, dd) = (d / dc, d % dc);
        npy.read_exact(&mut buf)
            .with_context(|| format!("{}: sample {r}", npy_path.display()))?;
        let line = csv
            .next()
            .with_context(|| format!("{}: row {r} missing", csv_path.display()))?
            .with_context(|| csv_path.display().to_string())?;
        let f: Vec<&str> = line.split(',').collect();
        let bad = || {
            format!(
                "{}: row {r} ({line:?}) is not a sample row",
                csv_path.display()
            )
        };
        if f.len() != if latent { 11 } else { 6 } {
            bail!(bad());
        }
        let chain: usize = f[0].parse().with_context(bad)?;
        if chain != c {
            bail!(
                "{}: row {r} is chain {chain}; rows go chain by chain within a step, so it \
                 should be chain {c}",
                csv_path.display()
            );
        }
        let accepted: u8 = f[2].parse().with_context(bad)?;
        let num = |s: &str| s.parse::<f64>().with_context(bad);
        let (lpr, lli, lpo) = (num(f[3])?, num(f[4])?, num(f[5])?);
        let mut j = [[0f32; 3]; NJ2];
        for (q, b) in buf.chunks_exact(4).enumerate() {
            j[q / 3][q % 3] = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        let at = chunk_row(c, dd);
        joints_band[at * row..(at + 1) * row].copy_from_slice(&buf);
        let values = crate::run::summaries(&j);
        let travelled = d_c(&seeds[c % seeds.len()], &PosePair::from_stored(&j));
        let stats = [truncation[c].apply(lpo), lpr, lli, lpo, travelled];
        let mut cells: Vec<[u8; 8]> = values
            .iter()
            .chain(&stats)
            .map(|v| v.to_le_bytes())
            .collect();
        if latent {
            let int = |s: &str| s.parse::<i64>().with_context(bad);
            for x in [int(f[6])?, int(f[7])?, int(f[8])?] {
                cells.push(x.to_le_bytes());
            }
            for x in [num(f[9])?, num(f[10])?] {
                cells.push(x.to_le_bytes());
            }
        }
        for (s, v) in scalars.iter_mut().zip(&cells) {
            s.band[at * 8..(at + 1) * 8].copy_from_slice(v);
        }
        if let Some(acc) = scalars.last_mut() {
            acc.band[at] = u8::from(accepted != 0);
        }
        if c + 1 == k && (dd + 1 == dc || d + 1 == draws) {
            let valid = dd + 1;
            let draw_ids: Vec<u8> = (0..dc)
                .flat_map(|i| ((band * dc + i) as i64).to_le_bytes())
                .collect();
            for g in ["posterior", "sample_stats"] {
                w.chunk(&format!("{g}/draw"), &[band], &draw_ids)?;
            }
            let grid = Band {
                chains: k,
                kc,
                dc,
                valid,
                index: band,
            };
            flush_band(&w, "posterior/joints", &joints_band, row, &grid, 2)?;
            for s in &scalars {
                flush_band(&w, &s.path, &s.band, s.dtype.size(), &grid, 0)?;
            }
        }
    }
    Ok(w.finish()?)
}

/// One band of draws in the chunk grid: `kc` chains by `dc` draws a chunk, of `chains` chains;
/// band `index` of the draw axis, its first `valid` draws filled.
struct Band {
    chains: usize,
    kc: u64,
    dc: u64,
    valid: u64,
    index: u64,
}

/// Writes one band of draws of an array whose band buffer holds `cell` bytes per (chain, draw),
/// as the chunks of `kc` chains; edge chunks are padded with zeros. `trailing` grid zeros follow
/// (chain, draw).
fn flush_band(
    w: &StoreWriter,
    path: &str,
    band_buf: &[u8],
    cell: usize,
    grid: &Band,
    trailing: usize,
) -> Result<()> {
    let (k, band) = (grid.chains, grid.index);
    let (kc, dc, valid) = (grid.kc as usize, grid.dc as usize, grid.valid as usize);
    let mut chunk = vec![0u8; kc * dc * cell];
    for kb in 0..k.div_ceil(kc) {
        chunk.fill(0);
        for ci in 0..kc {
            let c = kb * kc + ci;
            if c >= k {
                break;
            }
            let from = c * dc * cell;
            let to = ci * dc * cell;
            chunk[to..to + valid * cell].copy_from_slice(&band_buf[from..from + valid * cell]);
        }
        let mut index = vec![kb as u64, band];
        index.resize(2 + trailing, 0);
        w.chunk(path, &index, &chunk)?;
    }
    Ok(())
}
