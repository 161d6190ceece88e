//! Runs spread over processes or machines (the Python package's Ray runner, a batch queue):
//! each shard runs some chains of one run into its own run folder, resumable like any run, and
//! [`merge`] interleaves the shards into the folder one `pairlift sample` with the same
//! settings writes. Every chain's random stream derives from the run's seed and the chain's
//! index alone, so the merged samples, checkpoints and run.json are bit-identical to it, timings
//! and the command line apart (on the same binary and platform).

use crate::run::{Job, Outcome, Start, chain_range, diagnostics, warnings};
use anyhow::{Context, Result, bail};
use pairlift_core::knowledge::Sequence;
use pairlift_core::sampler::pair::{Checkpoint, Record};
use pairlift_core::sampler::run::{ChainSummary, Progress};
use pairlift_io::lock::WriterLock;
use pairlift_io::run::{
    ChainStats, Found, NPY_HEADER, ROW_BYTES, RunFolder, RunMeta, Status, inspect, read_commit,
    read_meta,
};
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

/// The run.json of the shard holding chains `chains` of the run `whole` describes.
pub fn shard_meta(whole: &RunMeta, chains: Range<usize>) -> Result<RunMeta> {
    let n = whole.settings.chains;
    if chains.is_empty() || chains.end > n {
        bail!(
            "a shard holds chains {}..{}, the run has chains 0..{n}",
            chains.start,
            chains.end
        );
    }
    if whole.shard.is_some() {
        bail!("a shard's run.json cannot be sharded again: shard the whole run's");
    }
    Ok(RunMeta {
        shard: Some([chains.start, chains.end]),
        ..whole.clone()
    })
}

/// Equal `[start, end)` ranges of chains for `shards` shards of a run of `chains` chains (the
/// first ones a chain longer where they do not divide evenly); never an empty shard.
pub fn split(chains: usize, shards: usize) -> Vec<Range<usize>> {
    let k = shards.clamp(1, chains.max(1));
    (0..k)
        .map(|i| (i * chains / k)..((i + 1) * chains / k))
        .filter(|r| !r.is_empty())
        .collect()
}

/// What must be equal in every shard of one run: all of run.json that says what is sampled
/// (not the annotations' sequence names, which a latent run writes from its annotations).
fn identity(m: &RunMeta) -> serde_json::Value {
    let mut inputs = m.inputs.clone();
    inputs.sequences.clear();
    serde_json::json!({
        "version": m.version, "pairlift": m.pairlift, "inputs": inputs, "settings": m.settings,
        "likelihood": m.likelihood, "prior": m.prior, "seed_pairs": m.seed_pairs,
    })
}

/// Runs (or, where `dir` holds its commit, continues) the shard `meta` describes into `dir`,
/// from the annotations already read where given (else from `meta`'s annotations file).
/// A folder holding another run or another shard is refused, naming what differs.
pub fn run_shard(
    meta: RunMeta,
    dir: &Path,
    seqs: Option<Vec<Sequence>>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Outcome> {
    let Some(chains) = meta.shard else {
        bail!("run_shard takes a shard's run.json (see shard_meta)");
    };
    let start = match inspect(dir)? {
        Found::Committed(c) => {
            let had = read_meta(dir)?;
            if had.shard != meta.shard || identity(&had) != identity_of_start(&meta, &had) {
                bail!(
                    "{}: holds {} of another run, not chains {}..{} of this one (give each run \
                     its own shard folders)",
                    dir.display(),
                    had.shard
                        .map_or("a whole run".to_string(), |[a, b]| format!(
                            "chains {a}..{b}"
                        )),
                    chains[0],
                    chains[1]
                );
            }
            let at = c.chains.first().map_or(0, |cp| cp.steps);
            if at > meta.settings.steps {
                bail!(
                    "{}: the shard is at step {at} a chain, beyond the {} asked for (a shard is \
                     extended, never cut back: ask for {at} steps or more)",
                    dir.display(),
                    meta.settings.steps
                );
            }
            Start::Resume(c)
        }
        Found::Nothing | Found::Uncommitted => Start::New,
        Found::Earlier => bail!(
            "{}: a run folder of an earlier pairlift, not a shard",
            dir.display()
        ),
        Found::Other(what) => bail!("{}: {what}", dir.display()),
    };
    let (meta, seeds) = match &start {
        Start::Resume(_) => {
            let had = read_meta(dir)?;
            let mut m = had.clone();
            m.settings = meta.settings.clone();
            let seeds = had.seeds();
            (m, seeds)
        }
        _ => {
            let seeds = meta.seeds();
            (meta, seeds)
        }
    };
    let job = Job {
        dir: dir.to_path_buf(),
        settings: meta.settings.clone(),
        annotations: meta.inputs.annotations.clone(),
        meta,
        start,
        seeds,
        interrupt_after_blocks: None,
        lock: None,
    };
    match seqs {
        Some(s) => crate::run::run_job_on(job, s, stop, progress),
        None => crate::run::run_job_with(job, stop, progress),
    }
}

/// The identity a shard folder must have to be continued as `meta`: a new shard writes its seeds
/// gauge-fixed, so the folder's own seeds stand for `meta`'s (the rest must be equal).
fn identity_of_start(meta: &RunMeta, had: &RunMeta) -> serde_json::Value {
    let mut m = meta.clone();
    m.seed_pairs = had.seed_pairs.clone();
    // Extending a shard (more steps) is a continuation of the same run.
    m.settings.steps = had.settings.steps;
    identity(&m)
}

/// One shard as the merge reads it.
struct Part {
    dir: PathBuf,
    meta: RunMeta,
    chains: Range<usize>,
    cps: Vec<Checkpoint>,
    npy: BufReader<std::fs::File>,
    csv: std::io::Lines<BufReader<std::fs::File>>,
}

/// Calls `f` with each row of a latent-target run's samples.csv, in order (its joints left at
/// 0: they are samples.npy's), streaming; `false` where the run is of the max target.
pub(crate) fn for_each_latent_row(dir: &Path, mut f: impl FnMut(&Record)) -> Result<bool> {
    let path = dir.join("samples.csv");
    if !pairlift_io::run::csv_is_latent(&path)? {
        return Ok(false);
    }
    let file = std::fs::File::open(&path).with_context(|| path.display().to_string())?;
    for (r, line) in BufReader::new(file).lines().enumerate().skip(1) {
        let line = line.with_context(|| path.display().to_string())?;
        let row = parse_row(&line, [[0.0; 3]; pairlift_core::NJ2])
            .filter(|row| row.latent.is_some())
            .with_context(|| format!("{}: row {r} is malformed: {line:?}", path.display()))?;
        f(&row);
    }
    Ok(true)
}

/// Parses one samples.csv row back into its record's numbers (written by `RunFolder::append`,
/// shortest round-trip floats, so they write back to the same bytes).
fn parse_row(line: &str, joints: [[f32; 3]; pairlift_core::NJ2]) -> Option<Record> {
    let mut f = line.split(',');
    let chain = f.next()?.parse().ok()?;
    let step = f.next()?.parse().ok()?;
    let accepted = match f.next()? {
        "1" => true,
        "0" => false,
        _ => return None,
    };
    let mut num = || f.next()?.parse::<f64>().ok();
    let (log_prior, log_likelihood, log_posterior) = (num()?, num()?, num()?);
    // The latent target's columns (pairlift_io::run::LATENT_CSV_HEADER), where there are any.
    let latent = match f.next() {
        None => None,
        Some(a) => {
            let annotation = a.parse().ok()?;
            let sequence = f.next()?.parse().ok()?;
            let frame = f.next()?.parse().ok()?;
            let mut num = || f.next()?.parse::<f64>().ok();
            let view = pairlift_core::view::View::new(num()?, num()?);
            Some(pairlift_core::sampler::pair::LatentDraw {
                annotation,
                sequence,
                frame,
                view,
            })
        }
    };
    Some(Record {
        chain,
        step,
        accepted,
        log_prior,
        log_likelihood,
        log_posterior,
        joints,
        latent,
    })
}

/// Steps merged at a time: bounded memory whatever the run's length.
const MERGE_STEPS: u64 = 4096;

/// Merges complete shards (in any order) into a new run folder at `out`: rows step by step,
/// chain by chain, every chain's checkpoint, run.json with the whole run's diagnostics and
/// warnings. `elapsed_s` is the run's wall time (default: the longest shard's). Refuses shards
/// of different runs, shards that overlap or leave chains out, and shards not yet complete.
pub fn merge(
    shards: &[PathBuf],
    out: &Path,
    command: Vec<String>,
    elapsed_s: Option<f64>,
) -> Result<Outcome> {
    if shards.is_empty() {
        bail!("no shards to merge");
    }
    let mut parts = Vec::with_capacity(shards.len());
    for d in shards {
        let meta = read_meta(d)?;
        let Some(_) = meta.shard else {
            bail!("{}: a whole run, not a shard", d.display());
        };
        let chains = chain_range(&meta);
        if meta.status != Status::Complete {
            bail!(
                "{}: shard of chains {}..{} is {:?} at {} samples: continue it (`pairlift sample \
                 --resume {}`) before merging",
                d.display(),
                chains.start,
                chains.end,
                meta.status,
                meta.samples,
                d.display()
            );
        }
        let commit = read_commit(d)?;
        let npy_path = d.join("samples.npy");
        let csv_path = d.join("samples.csv");
        let mut npy = BufReader::new(
            std::fs::File::open(&npy_path).with_context(|| npy_path.display().to_string())?,
        );
        npy.seek(SeekFrom::Start(NPY_HEADER as u64))?;
        let mut csv = BufReader::new(
            std::fs::File::open(&csv_path).with_context(|| csv_path.display().to_string())?,
        )
        .lines();
        csv.next();
        parts.push(Part {
            dir: d.clone(),
            meta,
            chains,
            cps: commit.chains,
            npy,
            csv,
        });
    }
    parts.sort_by_key(|p| p.chains.start);
    let first = &parts[0];
    let want = identity(&first.meta);
    let n = first.meta.settings.chains;
    let mut next = 0;
    for p in &parts {
        if identity(&p.meta) != want {
            bail!(
                "{} and {} are shards of different runs (their run.json differ in what is \
                 sampled)",
                first.dir.display(),
                p.dir.display()
            );
        }
        if p.chains.start != next {
            bail!(
                "{}: holds chains {}..{}, but chains from {next} are {} (the shards must cover \
                 chains 0..{n} once each)",
                p.dir.display(),
                p.chains.start,
                p.chains.end,
                if p.chains.start < next {
                    "in another shard too"
                } else {
                    "in no shard"
                }
            );
        }
        next = p.chains.end;
    }
    if next != n {
        bail!("chains {next}..{n} are in no shard (the run has {n} chains)");
    }
    // The whole run's folder is locked as any run's, and each shard while it is read, so that
    // a shard still being written (a resume of it) is never merged.
    let _shard_locks = parts
        .iter()
        .map(|p| WriterLock::acquire(&p.dir))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let lock = WriterLock::acquire(out)?;
    crate::run::check_new_dir(out)?;
    let settings = first.meta.settings.clone();
    let seeds = first.meta.seeds();
    let cps: Vec<Checkpoint> = parts.iter().flat_map(|p| p.cps.clone()).collect();
    let rows_per_chain = settings.steps / settings.thin;
    let mut meta = RunMeta {
        shard: None,
        command,
        status: Status::Running,
        samples: 0,
        elapsed_s: 0.0,
        chains: Vec::new(),
        steps_per_s: None,
        accepted_per_s: None,
        diagnostics: None,
        jump_pool: Vec::new(),
        annotation_graph: first.meta.annotation_graph,
        warnings: Vec::new(),
        ..first.meta.clone()
    };
    let mut folder = RunFolder::create_with(lock, &meta)?;
    // Nothing is committed until every row is written: a merge killed half-way leaves a folder
    // that committed nothing, which a new merge (or `sample`) starts over.
    let mut buf = vec![0u8; ROW_BYTES as usize];
    let mut block: Vec<Record> = Vec::new();
    let mut done = 0u64;
    while done < rows_per_chain {
        let steps = MERGE_STEPS.min(rows_per_chain - done);
        block.clear();
        for i in 0..steps {
            for p in parts.iter_mut() {
                for chain in p.chains.clone() {
                    let at = done + i;
                    let bad = |what: &str| {
                        anyhow::anyhow!(
                            "{}: row {} of chain {chain}: {what} (the shard's files were changed \
                             after it was written)",
                            p.dir.display(),
                            at
                        )
                    };
                    p.npy
                        .read_exact(&mut buf)
                        .map_err(|_| bad("samples.npy ends early"))?;
                    let joints = std::array::from_fn(|j| {
                        std::array::from_fn(|c| {
                            let o = 4 * (3 * j + c);
                            f32::from_le_bytes(buf[o..o + 4].try_into().expect("4 bytes"))
                        })
                    });
                    let line = p
                        .csv
                        .next()
                        .ok_or_else(|| bad("samples.csv ends early"))??;
                    let r = parse_row(&line, joints)
                        .ok_or_else(|| bad("unreadable samples.csv row"))?;
                    if r.chain != chain {
                        return Err(bad(&format!("the row is chain {}'s", r.chain)));
                    }
                    block.push(r);
                }
            }
        }
        folder.append(&block)?;
        done += steps;
    }
    folder.commit(&cps)?;
    let elapsed =
        elapsed_s.unwrap_or_else(|| parts.iter().map(|p| p.meta.elapsed_s).fold(0.0, f64::max));
    let summaries: Vec<ChainSummary> = parts
        .iter()
        .flat_map(|p| {
            p.cps
                .iter()
                .zip(p.meta.jump_pool.iter().copied().chain(std::iter::repeat(0)))
        })
        .map(|(cp, pool)| ChainSummary {
            chain: cp.chain,
            steps: cp.steps,
            accepted: cp.accepted,
            acceptance: cp.moves.first().map_or(0.0, |m| m.acceptance()),
            log_f0: cp.log_f0,
            seed_index: cp.chain % seeds.len().max(1),
            moves: cp.moves.clone(),
            jump_pool: pool,
            annotation_graph: None,
        })
        .collect();
    let d = diagnostics(out, n, &seeds, elapsed)?;
    let w = warnings(&summaries, &d);
    let steps: u64 = summaries.iter().map(|s| s.steps).sum();
    let accepted: u64 = summaries.iter().map(|s| s.accepted).sum();
    meta = RunMeta {
        status: Status::Complete,
        samples: folder.rows(),
        elapsed_s: elapsed,
        chains: cps.iter().map(ChainStats::of).collect(),
        steps_per_s: Some(steps as f64 / elapsed.max(1e-9)),
        accepted_per_s: Some(accepted as f64 / elapsed.max(1e-9)),
        diagnostics: Some(d),
        jump_pool: summaries.iter().map(|s| s.jump_pool).collect(),
        warnings: w.clone(),
        ..meta
    };
    folder.write_meta(&meta)?;
    Ok(Outcome {
        dir: out.to_path_buf(),
        warnings: w,
        steps,
        accepted,
        samples: folder.rows(),
        elapsed_s: elapsed,
        complete: true,
        travel: crate::run::travel_lines(&meta),
        lock: Some(folder.into_lock()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::{new_meta, run_job_with};
    use pairlift_core::sampler::run::SampleSettings;
    use std::sync::atomic::Ordering;

    /// A fresh folder for one test.
    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pairlift-shard-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// The demo couple's whole run of 3 chains: its run.json draft and annotations file.
    fn whole(dir: &Path) -> RunMeta {
        let ann = dir.join("annotations.json");
        std::fs::write(
            &ann,
            pairlift_io::json::annotations_json(&crate::demo_annotations(1)),
        )
        .unwrap();
        let settings = SampleSettings {
            chains: 3,
            steps: 12,
            warmup: 4,
            block: 5,
            views: 2,
            seed: 7,
            ..SampleSettings::default()
        };
        let ann = std::fs::canonicalize(ann).unwrap();
        let seeds = [
            pairlift_core::demo::couple(4.0),
            pairlift_core::demo::couple(4.3),
        ];
        new_meta(&ann, serde_json::json!({"test": 1}), &settings, &seeds)
    }

    /// run.json without what may differ between a merged run and a single process's.
    fn comparable(dir: &Path) -> serde_json::Value {
        let mut v = pairlift_io::run::read_run_json(dir).unwrap();
        for k in ["command", "elapsed_s", "steps_per_s", "accepted_per_s"] {
            v.as_object_mut().unwrap().remove(k);
        }
        for s in v["diagnostics"].as_object_mut().unwrap().values_mut() {
            if let Some(o) = s.as_object_mut() {
                o.remove("ess_per_s");
            }
        }
        v
    }

    #[test]
    fn merged_shards_are_the_single_process_run_even_after_an_interruption() {
        let d = scratch("merge");
        let meta = whole(&d);
        let stop = AtomicBool::new(false);
        let one = d.join("one");
        let job = Job {
            dir: one.clone(),
            settings: meta.settings.clone(),
            annotations: meta.inputs.annotations.clone(),
            seeds: meta.seeds(),
            meta: meta.clone(),
            start: Start::New,
            interrupt_after_blocks: None,
            lock: None,
        };
        assert!(run_job_with(job, &stop, &mut |_| {}).unwrap().complete);
        let parts: Vec<PathBuf> = split(3, 2)
            .into_iter()
            .enumerate()
            .map(|(k, r)| {
                let dir = d.join(format!("shard-{k}"));
                let m = shard_meta(&meta, r).unwrap();
                if k == 1 {
                    // Stopped after its second block, as a killed worker's retry finds it.
                    let halt = AtomicBool::new(false);
                    let mut blocks = 0;
                    let o = run_shard(m.clone(), &dir, None, &halt, &mut |_| {
                        blocks += 1;
                        if blocks == 2 {
                            halt.store(true, Ordering::SeqCst);
                        }
                    })
                    .unwrap();
                    assert!(!o.complete, "interrupted");
                    let refused = merge(
                        &[d.join("shard-0"), dir.clone()],
                        &d.join("x"),
                        vec![],
                        None,
                    );
                    assert!(refused.is_err());
                }
                assert!(
                    run_shard(m, &dir, None, &stop, &mut |_| {})
                        .unwrap()
                        .complete
                );
                dir
            })
            .collect();
        let merged = d.join("merged");
        let o = merge(&[parts[1].clone(), parts[0].clone()], &merged, vec![], None).unwrap();
        assert_eq!(o.samples, 36);
        for f in ["samples.npy", "samples.csv", "checkpoint/commit.json"] {
            assert!(
                std::fs::read(one.join(f)).unwrap() == std::fs::read(merged.join(f)).unwrap(),
                "{f} differs"
            );
        }
        assert_eq!(comparable(&one), comparable(&merged));
        // Refused: a shard missing, a shard twice, a folder that exists.
        let e = merge(&parts[..1], &d.join("y"), vec![], None).unwrap_err();
        assert_eq!(
            e.to_string(),
            "chains 1..3 are in no shard (the run has 3 chains)"
        );
        let e = merge(
            &[parts[0].clone(), parts[0].clone()],
            &d.join("y"),
            vec![],
            None,
        );
        assert!(format!("{:#}", e.unwrap_err()).contains("in another shard too"));
        assert!(merge(&parts, &merged, vec![], None).is_err());
        // A shard is extended, never cut back.
        let shorter = RunMeta {
            settings: SampleSettings {
                steps: 6,
                ..meta.settings.clone()
            },
            ..meta.clone()
        };
        let e = run_shard(
            shard_meta(&shorter, 0..1).unwrap(),
            &parts[0],
            None,
            &stop,
            &mut |_| {},
        );
        assert!(
            e.unwrap_err()
                .to_string()
                .contains("beyond the 6 asked for")
        );
        // A shard folder of another run is not continued.
        let other = shard_meta(
            &RunMeta {
                settings: SampleSettings {
                    seed: 8,
                    ..meta.settings.clone()
                },
                ..meta.clone()
            },
            0..1,
        )
        .unwrap();
        let e = run_shard(other, &parts[0], None, &stop, &mut |_| {}).unwrap_err();
        assert!(e.to_string().contains("of another run"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn split_covers_every_chain_once() {
        assert_eq!(split(5, 2), vec![0..2, 2..5]);
        assert_eq!(split(2, 8), vec![0..1, 1..2]);
        assert_eq!(split(3, 0), vec![0..3]);
    }
}
