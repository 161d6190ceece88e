//! A sampling run into a run folder (library code: the CLI's `sample`, the demo, the salsa
//! evaluation and the viewer's restarts all call [`run_job_with`]): the sink that writes the run
//! folder, run.json, the diagnostics over the samples, and the closing figures.

use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{
    Candidates, Cartesian, Dissimilarity, DissimilarityKind, InteractionCoordinates, Likelihood,
    ShapeContext2d,
};
use pairlift_core::pose::{Params, Skeleton, fk, gauge_params};
use pairlift_core::sampler::diagnostics::{bulk_ess, rank_rhat, split_rhat, tail_ess};
use pairlift_core::sampler::pair::{Checkpoint, Record};
use pairlift_core::sampler::run::{
    ChainSummary, Density, Progress, SampleSettings, Session, Sink, SinkError, run_chains,
};
use pairlift_core::skeleton::{NJ, joint};
use pairlift_core::view::{SIGMA_V, ViewKde};
use pairlift_io::lock::WriterLock;
use pairlift_io::run::{
    ChainStats, Commit, Diagnostics, Found, Inputs, LikelihoodMeta, PriorMeta, RUN_FORMAT_VERSION,
    RunFolder, RunMeta, Status, SummaryDiagnostics, Travel, check_creatable, for_each_sample,
    inspect, read_checkpoints, remove_failed_run,
};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Writes each block to the run folder and keeps run.json current.
struct FolderSink {
    folder: RunFolder,
    meta: RunMeta,
    started: Instant,
}

impl FolderSink {
    fn meta_with(&self, status: Status, cps: &[Checkpoint]) -> RunMeta {
        RunMeta {
            status,
            samples: self.folder.rows(),
            elapsed_s: self.meta.elapsed_s + self.started.elapsed().as_secs_f64(),
            chains: cps.iter().map(ChainStats::of).collect(),
            ..self.meta.clone()
        }
    }
}

impl Sink for FolderSink {
    fn block(
        &mut self,
        records: &[Record],
        cps: &[Checkpoint],
    ) -> std::result::Result<(), SinkError> {
        self.folder.append(records)?;
        self.folder.commit(cps)?;
        let m = self.meta_with(Status::Running, cps);
        Ok(self.folder.write_meta(&m)?)
    }
}

fn angle_at(j: &[[f32; 3]], a: usize, b: usize, c: usize) -> f64 {
    let v = |k: usize| glam::DVec3::new(j[k][0] as f64, j[k][1] as f64, j[k][2] as f64);
    (v(a) - v(b)).angle_between(v(c) - v(b))
}

/// The summaries of a sample the diagnostics follow (run.json's `diagnostics`, the ArviZ
/// export's posterior variables), in the order of [`summaries`].
pub const SUMMARY_NAMES: [&str; 4] = [
    "root_distance",
    "a_l_knee_angle",
    "b_r_elbow_angle",
    "a_b_head_distance",
];

/// Each summary's unit, in the order of [`SUMMARY_NAMES`].
pub const SUMMARY_UNITS: [&str; 4] = ["m", "rad", "rad", "m"];

/// A sample's summaries: the distance between the two pelvises (m), A's left knee angle and
/// B's right elbow angle (rad), the distance between the two heads (m).
pub fn summaries(j: &[[f32; 3]; 2 * NJ]) -> [f64; 4] {
    let d = |a: usize, b: usize| {
        ((j[a][0] - j[b][0]).powi(2) + (j[a][1] - j[b][1]).powi(2) + (j[a][2] - j[b][2]).powi(2))
            .sqrt() as f64
    };
    [
        d(joint::PELVIS, NJ + joint::PELVIS),
        angle_at(j, joint::L_HIP, joint::L_KNEE, joint::L_ANKLE),
        angle_at(
            j,
            NJ + joint::R_SHOULDER,
            NJ + joint::R_ELBOW,
            NJ + joint::R_WRIST,
        ),
        d(joint::HEAD, NJ + joint::HEAD),
    ]
}

/// Samples a chain the diagnostics keep at least (at most twice as many, evenly spaced).
pub const DIAGNOSTIC_CAP: usize = 65_536;

/// R-hat, ESS and distance from the seed over the run folder's samples (evenly thinned past
/// [`DIAGNOSTIC_CAP`] samples a chain, so that memory does not grow with the run).
pub fn diagnostics(
    dir: &Path,
    chains: usize,
    seeds: &[PosePair],
    elapsed: f64,
) -> Result<Diagnostics> {
    let names = SUMMARY_NAMES;
    let mut series: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); chains]; names.len()];
    let mut travel = vec![[0.0f64; 4]; chains];
    // Memory flat in the number of samples: past 2 x DIAGNOSTIC_CAP samples a chain the series
    // keep every other one and the stride doubles (evenly spaced; unchanged below the cap).
    let mut seen = vec![0u64; chains];
    let mut stride = vec![1u64; chains];
    for_each_sample(dir, |c, j| {
        if c >= chains {
            return;
        }
        let s = &seeds[c % seeds.len()];
        let p = PosePair::from_stored(j);
        let mean: f64 =
            (0..2 * NJ).map(|k| (p.0[k] - s.0[k]).length()).sum::<f64>() / (2 * NJ) as f64;
        let dc = pairlift_core::align::d_c(s, &p);
        travel[c] = [mean, travel[c][1].max(mean), dc, travel[c][3].max(dc)];
        let i = seen[c];
        seen[c] += 1;
        if !i.is_multiple_of(stride[c]) {
            return;
        }
        if series[0][c].len() >= 2 * DIAGNOSTIC_CAP {
            for sr in series.iter_mut() {
                let kept: Vec<f64> = sr[c].iter().copied().step_by(2).collect();
                sr[c] = kept;
            }
            stride[c] *= 2;
            if !i.is_multiple_of(stride[c]) {
                return;
            }
        }
        for (sr, v) in series.iter_mut().zip(summaries(j)) {
            sr[c].push(v);
        }
    })?;
    let summaries = names
        .iter()
        .zip(&series)
        .map(|(n, s)| {
            let ess = bulk_ess(s);
            let d = SummaryDiagnostics {
                rhat: rank_rhat(s),
                split_rhat: split_rhat(s),
                bulk_ess: ess,
                tail_ess: tail_ess(s),
                ess_per_s: ess / elapsed.max(1e-9),
            };
            (n.to_string(), d)
        })
        .collect();
    Ok(Diagnostics {
        visited: latent_visits(dir, chains)?,
        thinned_every: stride,
        distance_from_seed_m: travel
            .iter()
            .map(|&[last, max, d_c_last, d_c_max]| Travel {
                last,
                max,
                d_c_last,
                d_c_max,
            })
            .collect(),
        summaries,
    })
}

/// Each chain's distinct annotations and sequences, from a latent run's samples.csv (empty for
/// a run of the max target).
fn latent_visits(dir: &Path, chains: usize) -> Result<Vec<pairlift_io::run::Visits>> {
    use std::collections::BTreeSet;
    let mut seen: Vec<(BTreeSet<usize>, BTreeSet<usize>)> = vec![Default::default(); chains];
    let latent = crate::shard::for_each_latent_row(dir, |r| {
        if let (Some(l), Some(s)) = (&r.latent, seen.get_mut(r.chain)) {
            s.0.insert(l.annotation);
            s.1.insert(l.sequence);
        }
    })?;
    if !latent {
        return Ok(Vec::new());
    }
    Ok(seen
        .iter()
        .map(|(a, q)| pairlift_io::run::Visits {
            annotations: a.len(),
            sequences: q.len(),
        })
        .collect())
}

/// How a job begins.
pub enum Start {
    /// A new run from the user's seeds (gauge-fixed and written to run.json here).
    New,
    /// A run that committed nothing, begun again from its run.json (seeds already gauge-fixed).
    Again,
    /// A run continued from its commit.
    Resume(Box<Commit>),
}

/// How to continue the run in `dir`: from its commit, or from the start where it committed
/// nothing; an error says why neither can be done.
pub fn continuation(dir: &Path) -> Result<Start> {
    Ok(match inspect(dir)? {
        Found::Committed(c) => Start::Resume(c),
        Found::Uncommitted if !dir.join("run.json").exists() => anyhow::bail!(
            "{}: the run stopped before it wrote its run.json, so there is nothing to continue: \
             run the command that started it again (it starts over in this folder)",
            dir.display()
        ),
        Found::Uncommitted => Start::Again,
        Found::Nothing => anyhow::bail!(
            "{}: no run here (a run folder holds run.json, samples.npy, samples.csv and \
             checkpoint/)",
            dir.display()
        ),
        Found::Earlier => anyhow::bail!(
            "{}: a run folder of an earlier pairlift, which this version cannot continue; its \
             samples still open in view, lift and eval: start a new run to sample further",
            dir.display()
        ),
        Found::Other(what) => anyhow::bail!("{}: {what}", dir.display()),
    })
}

/// How a job begins, decided again under the folder's lock: a resume takes the commit there now.
fn reread(dir: &Path, start: Start) -> Result<Start> {
    Ok(match start {
        Start::Resume(_) => match inspect(dir)? {
            Found::Committed(c) => Start::Resume(c),
            _ => bail!(
                "{}: the run's commit (checkpoint/commit.json) went while this resume started",
                dir.display()
            ),
        },
        s => s,
    })
}

/// A sampling run to start or continue, however it was asked for (CLI, demo).
pub struct Job {
    /// The run folder.
    pub dir: PathBuf,
    /// Its run.json as it is to be written at the start.
    pub meta: RunMeta,
    /// The sampler's settings.
    pub settings: SampleSettings,
    /// New, begun again, or resumed.
    pub start: Start,
    /// The seed pose-pairs, one a chain (metres).
    pub seeds: Vec<PosePair>,
    /// The 2D annotations file, read into the knowledge base.
    pub annotations: PathBuf,
    /// Stop after this many blocks as Ctrl-C would (for tests of interruption).
    pub interrupt_after_blocks: Option<u64>,
    /// The run folder's writer lock where the job's maker took it before deciding how the job
    /// begins (`pairlift sample`); else the run takes it before it writes anything.
    pub lock: Option<WriterLock>,
}

/// The run.json skeleton of a new run.
pub fn new_meta(
    annotations: &Path,
    seed_source: Value,
    settings: &SampleSettings,
    seeds: &[PosePair],
) -> RunMeta {
    RunMeta {
        format: "pairlift.run".into(),
        version: RUN_FORMAT_VERSION,
        pairlift: env!("CARGO_PKG_VERSION").into(),
        command: std::env::args_os()
            .map(|a| a.to_string_lossy().into_owned())
            .collect(),
        inputs: Inputs {
            annotations: annotations.to_path_buf(),
            sequences: Vec::new(),
            seed_source,
        },
        settings: settings.clone(),
        likelihood: LikelihoodMeta {
            dissimilarity: if settings.prior_only {
                "none".into()
            } else {
                settings.dissimilarity.name().into()
            },
            candidates: "exact".into(),
            sigma_v: SIGMA_V,
        },
        prior: PriorMeta {
            limits: "anatomical".into(),
            capsules: "one-bone-apart".into(),
            alpha: 10.0,
            sigma_p: 0.05,
            max_invalid: 8,
            akhter_black: None,
        },
        seed_pairs: seeds.iter().map(|p| p.to_rows().to_vec()).collect(),
        skeletons: Vec::new(),
        gauge: "person A's root frame: A's pelvis at the origin, A's left/up/forward along \
                +x/+y/+z"
            .into(),
        status: Status::Running,
        samples: 0,
        elapsed_s: 0.0,
        chains: Vec::new(),
        steps_per_s: None,
        accepted_per_s: None,
        diagnostics: None,
        jump_pool: Vec::new(),
        annotation_graph: None,
        warnings: Vec::new(),
        parent: None,
        shard: None,
    }
}

/// R-hat above this on a diagnostic summary gets a warning (Vehtari et al. 2021).
pub const RHAT_WARN: f64 = 1.1;

/// What a user should know before trusting a run's samples: chains that never moved, chains
/// that disagree (rank R-hat above [`RHAT_WARN`]), fewer effective draws than chains.
pub fn warnings(summaries: &[ChainSummary], diagnostics: &Diagnostics) -> Vec<String> {
    let mut out = Vec::new();
    let stuck: Vec<String> = summaries
        .iter()
        .filter(|s| s.steps > 0 && s.accepted == 0)
        .map(|s| s.chain.to_string())
        .collect();
    if !stuck.is_empty() {
        out.push(format!(
            "acceptance 0: {} {} accepted none of {} pose moves, so {} samples all repeat the \
             seed (check that the seed matches the annotations and is in metres, or try a \
             smaller --width-scale)",
            if stuck.len() > 1 { "chains" } else { "chain" },
            stuck.join(", "),
            if stuck.len() > 1 { "their" } else { "its" },
            if stuck.len() > 1 { "their" } else { "its" },
        ));
    }
    let chains = summaries.len();
    let worst = |key: fn(&SummaryDiagnostics) -> f64, max: bool| {
        diagnostics
            .summaries
            .iter()
            .map(|(n, d)| (n.clone(), key(d)))
            .filter(|(_, v)| v.is_finite())
            .max_by(|a, b| {
                let o = a.1.total_cmp(&b.1);
                if max { o } else { o.reverse() }
            })
    };
    if chains >= 2
        && let Some((n, r)) = worst(|d| d.rhat, true)
        && r > RHAT_WARN
    {
        out.push(format!(
            "R-hat {r:.3} on {n} (above {RHAT_WARN}): the chains have not mixed; run them longer \
             (--resume --steps N) before trusting the samples"
        ));
    }
    if let Some((n, e)) = worst(|d| d.bulk_ess, false)
        && e < chains as f64
    {
        out.push(format!(
            "bulk ESS {e:.1} on {n}, fewer effective draws than the {chains} chains: the samples \
             are close to one draw a chain; run longer"
        ));
    }
    out
}

/// Refuses, before any work, an --out that holds a run or other files; says when it will start
/// over a run that committed nothing.
pub fn check_new_dir(dir: &Path) -> Result<()> {
    if check_creatable(dir)? {
        eprintln!(
            "{}: a run that committed no samples: starting over in it",
            dir.display()
        );
    }
    Ok(())
}

/// The chains a run folder's run.json says it holds: all of them, or a shard's.
pub fn chain_range(meta: &RunMeta) -> std::ops::Range<usize> {
    meta.shard
        .map_or(0..meta.settings.chains, |[start, end]| start..end)
}

/// Checks a commit against the run's settings: every chain of `chains` there, all at one step,
/// and the sample count they imply.
fn check_commit(
    dir: &Path,
    c: &Commit,
    settings: &SampleSettings,
    chains: &std::ops::Range<usize>,
) -> Result<()> {
    let at = || dir.join("checkpoint").join(pairlift_io::run::COMMIT_FILE);
    if c.chains.len() != chains.len()
        || c.chains
            .iter()
            .zip(chains.clone())
            .any(|(cp, k)| cp.chain != k)
    {
        anyhow::bail!(
            "{}: holds {} chains' checkpoints, run.json asks for chains {}..{}",
            at().display(),
            c.chains.len(),
            chains.start,
            chains.end
        );
    }
    let steps = c.chains[0].steps;
    let rows = chains.len() as u64 * (steps / settings.thin);
    if c.rows != rows {
        anyhow::bail!(
            "{}: counts {} samples, but {} chains at step {steps} with --thin {} make {rows}",
            at().display(),
            c.rows,
            chains.len(),
            settings.thin
        );
    }
    Ok(())
}

/// What a finished (or interrupted) run did.
#[derive(Debug)]
pub struct Outcome {
    /// The run folder.
    pub dir: PathBuf,
    /// What says the samples are not to be trusted yet (also in run.json's "warnings").
    pub warnings: Vec<String>,
    /// Steps of every chain together (warm-up not counted).
    pub steps: u64,
    /// Steps of every chain whose theta move was accepted.
    pub accepted: u64,
    /// Rows in samples.npy.
    pub samples: u64,
    /// Seconds of sampling, earlier sessions of a resumed run included.
    pub elapsed_s: f64,
    /// Whether every chain reached its steps (else it was interrupted).
    pub complete: bool,
    /// What each chain travelled, a line each ([`travel_lines`]).
    pub travel: Vec<String>,
    /// The run folder's writer lock, still held for what follows the run (its Zarr store);
    /// dropping it releases the folder.
    pub lock: Option<WriterLock>,
}

/// Chains the end-of-run summary describes one by one; the rest are in run.json.
const TRAVEL_LINES: usize = 8;

/// What each chain of a run travelled, in words, from its run.json: the clips and annotations
/// it visited, its depth reflections and jumps (proposed, accepted, and how many moved the pose
/// 0.05 m or more in D_C), and its D_C distance from the seed (issue 29).
pub fn travel_lines(m: &RunMeta) -> Vec<String> {
    let Some(d) = &m.diagnostics else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for c in m.chains.iter().take(TRAVEL_LINES) {
        let mut parts = Vec::new();
        if let Some(v) = d.visited.get(c.chain) {
            parts.push(format!(
                "{} clip{}, {} annotation{}",
                v.sequences,
                if v.sequences == 1 { "" } else { "s" },
                v.annotations,
                if v.annotations == 1 { "" } else { "s" }
            ));
        }
        for (what, pick) in [
            (
                "reflections",
                &(|n: &str| n.starts_with("reflect-")) as &dyn Fn(&str) -> bool,
            ),
            ("jumps", &|n: &str| n == "annotation-jump" || n == "jump"),
        ] {
            let ms: Vec<_> = c.moves.iter().filter(|x| pick(&x.name)).collect();
            if ms.is_empty() {
                continue;
            }
            let (p, a, f) = ms.iter().fold((0, 0, 0), |t, x| {
                (t.0 + x.proposed, t.1 + x.accepted, t.2 + x.moved_far)
            });
            parts.push(if p == 0 {
                format!("{what} off")
            } else {
                format!("{what} {a}/{p} accepted ({f} moved >= 0.05 m)")
            });
        }
        if let Some(t) = d.distance_from_seed_m.get(c.chain) {
            parts.push(format!(
                "D_C from the seed {:.3} m at the end, {:.3} m at most",
                t.d_c_last, t.d_c_max
            ));
        }
        out.push(format!("chain {}: {}", c.chain, parts.join("; ")));
    }
    if m.chains.len() > TRAVEL_LINES {
        out.push(format!(
            "... and {} more chains (run.json: chains, diagnostics)",
            m.chains.len() - TRAVEL_LINES
        ));
    }
    out
}

/// Runs a job until it ends or `stop` is set (checked after each block), without touching the
/// process's signal handlers: for runs started inside a long-lived process (`pairlift view`).
pub fn run_job_with(
    job: Job,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Outcome> {
    let seqs = pairlift_io::json::read_annotations(&job.annotations)?;
    run_job_on(job, seqs, stop, progress)
}

/// [`run_job_with`] on annotations already read (a worker handed the file's contents; the job's
/// `annotations` path names them in run.json and in errors).
pub fn run_job_on(
    job: Job,
    seqs: Vec<pairlift_core::knowledge::Sequence>,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Outcome> {
    let kb = KnowledgeBase::new(&seqs).with_context(|| job.annotations.display().to_string())?;
    drop(seqs);
    let kde = ViewKde::new(kb.views(), SIGMA_V).context("no views")?;
    let (sigma_l, exact) = (job.settings.sigma_l, Candidates::Exact);
    let kind = job.settings.dissimilarity;
    if kb.hidden_count() > 0 && kind != DissimilarityKind::InteractionCoordinates {
        bail!(
            "{}: {} annotations have hidden joints; --dissimilarity {} is defined over all 34 \
             points, only interaction-coordinates (d_I) over what is seen (docs/SPEC.md 5a)",
            job.annotations.display(),
            kb.hidden_count(),
            kind.name()
        );
    }
    match kind {
        DissimilarityKind::InteractionCoordinates => {
            let lik = Likelihood::with(&kb, InteractionCoordinates, sigma_l, exact);
            run_loaded(job, &lik, &kde, stop, progress)
        }
        DissimilarityKind::Cartesian => {
            let lik = Likelihood::with(&kb, Cartesian, sigma_l, exact);
            run_loaded(job, &lik, &kde, stop, progress)
        }
        DissimilarityKind::ShapeContext => {
            let lik = Likelihood::with(&kb, ShapeContext2d, sigma_l, exact);
            run_loaded(job, &lik, &kde, stop, progress)
        }
    }
}

/// [`run_job_with`] once the knowledge base is loaded and the likelihood built.
fn run_loaded<D: Dissimilarity>(
    job: Job,
    lik: &Likelihood<'_, D>,
    kde: &ViewKde,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Outcome> {
    let Job {
        dir,
        meta,
        settings,
        start,
        seeds,
        annotations: _,
        interrupt_after_blocks,
        lock,
    } = job;
    // A new run writes its seeds in the gauge of its samples (person A's root frame), with the
    // skeleton each keeps; a resumed run reads them back and takes the same path to theta.
    let mut meta = meta;
    let seeds: Vec<PosePair> = if matches!(start, Start::New) {
        let fixed: Vec<PosePair> = seeds.iter().map(|p| fk(&gauge_params(p))).collect();
        meta.seed_pairs = fixed.iter().map(|p| p.to_rows().to_vec()).collect();
        meta.skeletons = fixed
            .iter()
            .map(|p| pairlift_io::json::skeleton_value(&Skeleton::of(&gauge_params(p))))
            .collect();
        fixed
    } else {
        seeds
    };
    let akhter = meta.prior.akhter_black.clone();
    let prior = crate::prior_with(akhter.as_deref())?;
    let range = chain_range(&meta);
    let n_ann = lik.knowledge().len();
    if matches!(start, Start::New)
        && (settings.jump.lifted_starts || settings.jump.every > 0)
        && settings.jump.pool > n_ann
    {
        bail!(
            "--jump-pool {} is more than the {n_ann} annotations of {}: give at most {n_ann}",
            settings.jump.pool,
            meta.inputs.annotations.display()
        );
    }
    // Where the job's maker decided how it begins without the lock, the commit is read again
    // under it: another writer may have committed since (a new run's folder is checked again
    // as it is created).
    let (lock, start) = match (lock, start) {
        (Some(l), s) => (l, s),
        (None, s) => (WriterLock::acquire(&dir)?, reread(&dir, s)?),
    };
    let store = dir.join(crate::arviz::RUN_ZARR);
    pairlift_io::zarr::check_removable(&store)?;
    let resume: Option<Vec<Checkpoint>> = match &start {
        Start::Resume(c) => {
            check_commit(&dir, c, &settings, &range)?;
            Some(c.chains.clone())
        }
        _ => None,
    };
    meta.settings = settings.clone();
    if settings.target == pairlift_core::posterior::Target::Latent && !settings.prior_only {
        meta.inputs.sequences = lik.knowledge().sequence_names().to_vec();
    }
    let folder = match &start {
        Start::Resume(c) => RunFolder::reopen(lock, c)?,
        _ => RunFolder::create_with(lock, &meta)?,
    };
    // A store exported at the end of an earlier session would disagree with samples.npy from
    // this session's first commit on: it goes now (renamed aside, then removed), with what
    // killed writers left beside it; `sample --zarr` writes it afresh when this session ends.
    if store.exists() {
        eprintln!(
            "{}: removed, as its draws would disagree with this session's samples (--zarr \
             writes it again when the session ends)",
            store.display()
        );
    }
    pairlift_io::zarr::remove(&store)?;
    let mut sink = FolderSink {
        folder,
        meta,
        started: Instant::now(),
    };
    // run.json exists from the start, so a folder is never without its settings.
    let start_meta = sink.meta_with(Status::Running, resume.as_deref().unwrap_or(&[]));
    sink.folder.write_meta(&start_meta)?;
    let thetas: Vec<Params> = seeds.iter().map(gauge_params).collect();
    let interrupt_after = interrupt_after_blocks;
    let mut blocks_done = 0u64;
    let result = run_chains(
        &Density {
            prior: &prior,
            likelihood: lik,
            kde,
        },
        &thetas,
        &settings,
        range.clone(),
        Session {
            resume: resume.as_deref(),
            sink: &mut sink,
            stop,
            progress: &mut |p| {
                blocks_done += 1;
                if interrupt_after.is_some_and(|k| blocks_done >= k) {
                    stop.store(true, Ordering::SeqCst);
                }
                progress(p);
            },
        },
    );
    let summaries = match result {
        Ok(s) => s,
        Err(e) => {
            // A new run that failed before its first block leaves nothing behind.
            if resume.is_none() && sink.folder.rows() == 0 {
                let _ = remove_failed_run(&dir);
            }
            return Err(e.into());
        }
    };
    let steps_done: u64 = summaries.iter().map(|s| s.steps).sum();
    let complete = summaries.iter().all(|s| s.steps >= settings.steps);
    let elapsed = sink.meta.elapsed_s + sink.started.elapsed().as_secs_f64();
    let cps = read_checkpoints(&dir)?;
    let status = if complete {
        Status::Complete
    } else {
        Status::Interrupted
    };
    let accepted: u64 = summaries.iter().map(|s| s.accepted).sum();
    // A shard's diagnostics and warnings are the merged run's to compute, over every chain.
    let (diagnostics, warnings) = if sink.meta.shard.is_some() {
        (None, Vec::new())
    } else {
        let d = diagnostics(&dir, settings.chains, &seeds, elapsed)?;
        let w = warnings(&summaries, &d);
        (Some(d), w)
    };
    let m = RunMeta {
        steps_per_s: Some(steps_done as f64 / elapsed.max(1e-9)),
        accepted_per_s: Some(accepted as f64 / elapsed.max(1e-9)),
        diagnostics,
        jump_pool: summaries.iter().map(|s| s.jump_pool).collect(),
        annotation_graph: summaries.first().and_then(|s| s.annotation_graph),
        warnings: warnings.clone(),
        ..sink.meta_with(status, &cps)
    };
    sink.folder.write_meta(&m)?;
    let samples = sink.folder.rows();
    Ok(Outcome {
        dir,
        warnings,
        steps: steps_done,
        accepted,
        samples,
        elapsed_s: elapsed,
        complete,
        travel: travel_lines(&m),
        lock: Some(sink.folder.into_lock()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use pairlift_core::likelihood::{Candidates, Resolve};
    use pairlift_core::sampler::run::run;
    use pairlift_core::view::ViewKde;

    /// A sink whose disk is full.
    struct Full;

    impl Sink for Full {
        fn block(&mut self, _: &[Record], _: &[Checkpoint]) -> std::result::Result<(), SinkError> {
            Err(std::io::Error::other("no space left on the test's disk").into())
        }
    }

    /// Runs the demo couple for `settings`, from `resume` where given, into `sink`.
    fn demo_run(
        settings: &SampleSettings,
        resume: Option<&[Checkpoint]>,
        sink: &mut dyn Sink,
    ) -> std::result::Result<Vec<ChainSummary>, pairlift_core::sampler::run::RunError> {
        demo_run_until(settings, resume, sink, None)
    }

    /// [`demo_run`], stopped as Ctrl-C would stop it after `blocks` blocks where given.
    fn demo_run_until(
        settings: &SampleSettings,
        resume: Option<&[Checkpoint]>,
        sink: &mut dyn Sink,
        blocks: Option<usize>,
    ) -> std::result::Result<Vec<ChainSummary>, pairlift_core::sampler::run::RunError> {
        let kb = KnowledgeBase::new(&crate::demo_annotations(1)).unwrap();
        let kde = ViewKde::new(kb.views(), SIGMA_V).unwrap();
        let lik = Likelihood::new(&kb, Candidates::Exact);
        let seed = gauge_params(&pairlift_core::demo::couple(4.0));
        let stop = AtomicBool::new(false);
        let mut done = 0;
        run(
            &Density {
                prior: &crate::default_prior(),
                likelihood: &lik,
                kde: &kde,
            },
            &[seed],
            settings,
            Session {
                resume,
                sink,
                stop: &stop,
                progress: &mut |_| {
                    done += 1;
                    if Some(done) == blocks {
                        stop.store(true, Ordering::SeqCst);
                    }
                },
            },
        )
    }

    fn small(chains: usize) -> SampleSettings {
        SampleSettings {
            chains,
            steps: 5,
            warmup: 0,
            views: 2,
            ..SampleSettings::default()
        }
    }

    /// The warm-up adapts step sizes from every acceptance probability, so a resumed state
    /// whose log target differs from the carried one in the last bit changes every later
    /// sample: this caught the view density updated by difference (now summed afresh).
    #[test]
    fn a_run_resumed_in_its_warm_up_is_the_run_in_one_go() {
        let settings = SampleSettings {
            chains: 2,
            steps: 50,
            warmup: 300,
            block: 100,
            views: 2,
            ..SampleSettings::default()
        };
        let mut whole = pairlift_core::sampler::run::VecSink::default();
        demo_run(&settings, None, &mut whole).unwrap();
        for cut in [1usize, 2] {
            // The first `cut` blocks, then a resume from their checkpoints.
            let mut first = pairlift_core::sampler::run::VecSink::default();
            demo_run_until(&settings, None, &mut first, Some(cut)).unwrap();
            assert_eq!(first.checkpoints[0].warmup, 100 * cut as u64);
            let mut rest = pairlift_core::sampler::run::VecSink::default();
            demo_run(&settings, Some(&first.checkpoints), &mut rest).unwrap();
            for (a, b) in whole.records.iter().zip(&rest.records) {
                assert_eq!(
                    (a.log_posterior, a.joints),
                    (b.log_posterior, b.joints),
                    "cut after warm-up block {cut}: step {} of chain {} differs",
                    a.step,
                    a.chain
                );
            }
            assert_eq!(whole.records.len(), rest.records.len());
        }
    }

    /// Searching only the views that count in L-hat makes the decisions of searching every
    /// view: the same records bit for bit, with every move type, for m = 1, 4 and 11 (full
    /// blocks of lanes and part of another), from the seed and from lifted starts; the view
    /// moves' searches ahead and refusals by a bound included.
    #[test]
    fn the_contributing_views_shortcut_makes_the_exhaustive_decisions() {
        for (views, lifted) in [(1, false), (4, false), (11, true)] {
            let mut settings = SampleSettings {
                chains: 2,
                steps: 60,
                warmup: 30,
                block: 30,
                views,
                ..SampleSettings::default()
            };
            settings.clip.every = 3;
            settings.jump.every = 5;
            settings.jump.pool = 6;
            settings.jump.lifted_starts = lifted;
            settings.view_moves.every = 2;
            let mut lazy = pairlift_core::sampler::run::VecSink::default();
            let summaries = demo_run(&settings, None, &mut lazy).unwrap();
            assert_eq!(settings.resolve(), Resolve::Contributing);
            let every = SampleSettings {
                exhaustive: true,
                ..settings.clone()
            };
            assert_eq!(every.resolve(), Resolve::Every);
            let mut full = pairlift_core::sampler::run::VecSink::default();
            let full_summaries = demo_run(&every, None, &mut full).unwrap();
            assert_eq!(lazy.records.len(), full.records.len());
            for (a, b) in lazy.records.iter().zip(&full.records) {
                assert_eq!(
                    (a.accepted, a.log_posterior.to_bits(), a.joints),
                    (b.accepted, b.log_posterior.to_bits(), b.joints),
                    "m = {views}: step {} of chain {} differs",
                    a.step,
                    a.chain
                );
            }
            // The same proposals and acceptances; only the lazy run refuses some on a bound.
            let mut settled = 0;
            for (a, b) in summaries.iter().zip(&full_summaries) {
                for (x, y) in a.moves.iter().zip(&b.moves) {
                    assert_eq!(
                        (&x.name, x.proposed, x.accepted, x.log_scale.to_bits()),
                        (&y.name, y.proposed, y.accepted, y.log_scale.to_bits()),
                        "m = {views}"
                    );
                    assert_eq!(y.settled_by_bound, 0);
                    settled += x.settled_by_bound;
                }
            }
            assert_eq!(
                settled > 0,
                views > 1,
                "m = {views}: {settled} settled on a bound"
            );
            assert!(lazy.records.iter().any(|r| r.accepted), "m = {views}");
        }
        // D* as eq. 12 writes it reads every view's best annotation: every view is searched.
        let mut written = SampleSettings::default();
        written.velocity.d_star = pairlift_core::sampler::velocity::DStar::EveryView;
        assert_eq!(written.resolve(), Resolve::Every);
    }

    /// The best view found with the views of a lattice and of each compass step scored
    /// together is the one found one view at a time, bit for bit (the old way, written out).
    #[test]
    fn best_view_scored_in_batches_is_best_view_one_view_at_a_time() {
        use pairlift_core::posterior::{best_view, refine_view, sphere_views};
        use pairlift_core::view::View;
        let kb = KnowledgeBase::new(&crate::demo_annotations(1)).unwrap();
        let lik = Likelihood::new(&kb, Candidates::Exact);
        let l_of = |pair: &PosePair, v: View| {
            let f = pairlift_core::frame::LocalFrame::of(pair).unwrap();
            lik.best_match(
                &Likelihood::<pairlift_core::likelihood::InteractionCoordinates>::project(
                    pair, &f, v,
                ),
                v,
            )
            .l
        };
        let compass = |pair: &PosePair, start: (View, f64), tol: f64| {
            let (mut cur, mut step) = (start, 0.05);
            while step >= tol {
                let c = cur.0;
                let found = [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)]
                    .iter()
                    .map(|(dp, dq)| View::new(c.psi + dp, c.phi + dq))
                    .map(|v| (v, l_of(pair, v)))
                    .filter(|(_, l)| *l > cur.1)
                    .max_by(|a, b| a.1.total_cmp(&b.1));
                match found {
                    Some(b) => cur = b,
                    None => step *= 0.5,
                }
            }
            cur
        };
        for (k, pair) in pairlift_core::demo::animation(3.0)
            .iter()
            .step_by(20)
            .enumerate()
        {
            let mut scored: Vec<(View, f64)> = sphere_views(48)
                .into_iter()
                .map(|v| (v, l_of(pair, v)))
                .collect();
            scored.sort_by(|a, b| b.1.total_cmp(&a.1));
            let mut want: Option<(View, f64)> = None;
            for &s0 in scored.iter().take(4) {
                let cur = compass(pair, s0, 1e-3);
                if want.is_none_or(|b| cur.1 > b.1) {
                    want = Some(cur);
                }
            }
            let want = want.map(|(v, l)| (View::from_local_direction(v.local_direction()), l));
            assert_eq!(best_view(&lik, pair, 48, 1e-3), want, "pair {k}");
            let start = View::new(0.3, 1.4);
            let (v, l) = compass(pair, (start, l_of(pair, start)), 1e-3);
            assert_eq!(
                refine_view(&lik, pair, start, 1e-3),
                Some((View::from_local_direction(v.local_direction()), l)),
                "pair {k}"
            );
        }
    }

    /// The demo's jump pool as the run builds it for `settings` (the seed is entry 0), as pairs.
    fn demo_pool(settings: &SampleSettings) -> Vec<PosePair> {
        use pairlift_core::sampler::jump::{PoolSeed, PoolSize, lifted_pool};
        let kb = KnowledgeBase::new(&crate::demo_annotations(1)).unwrap();
        let lik = Likelihood::new(&kb, Candidates::Exact);
        let seed = gauge_params(&pairlift_core::demo::couple(4.0));
        let prior = crate::default_prior();
        let (f0, v) = pairlift_core::posterior::reference_level(
            &prior,
            Some(&lik),
            &seed,
            settings.views,
            settings.reference_margin,
        )
        .unwrap();
        let (chart, start) = pairlift_core::pose::Chart::start(&seed);
        let pool = lifted_pool(
            &prior,
            &lik,
            &PoolSeed {
                skeleton: &Skeleton::of(&seed),
                chart: &chart,
                theta: start,
                view: v.unwrap(),
            },
            &PoolSize {
                lifts: settings.jump.pool,
                views: settings.views,
                floor: f0 - settings.c.ln(),
            },
        );
        pool.iter()
            .map(|e| fk(&chart.to_params(&e.theta)))
            .collect()
    }

    fn distance(a: &[[f32; 3]], b: &PosePair) -> f64 {
        a.iter()
            .zip(&b.0)
            .map(|(p, q)| (glam::DVec3::new(p[0].into(), p[1].into(), p[2].into()) - *q).length())
            .sum::<f64>()
            / a.len() as f64
    }

    #[test]
    fn lifted_starts_put_chain_c_at_pool_entry_c_and_resume_bit_identically() {
        let mut settings = SampleSettings {
            chains: 4,
            steps: 20,
            warmup: 0,
            block: 10,
            views: 2,
            ..SampleSettings::default()
        };
        settings.jump.lifted_starts = true;
        settings.jump.pool = 12;
        let pool = demo_pool(&settings);
        assert!(pool.len() >= settings.chains, "{} pool entries", pool.len());
        let mut whole = pairlift_core::sampler::run::VecSink::default();
        let summaries = demo_run(&settings, None, &mut whole).unwrap();
        assert_eq!(summaries[1].jump_pool, pool.len());
        // After one step each chain is still nearest the entry it started at (entry 0: the
        // seed), the four spread over the pool.
        let k = pool.len();
        for c in 0..settings.chains {
            let first = whole.records.iter().find(|r| r.chain == c).unwrap();
            let d: Vec<f64> = pool.iter().map(|p| distance(&first.joints, p)).collect();
            let nearest = (0..d.len()).min_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap();
            assert_eq!(nearest, c * k / 4, "chain {c}: distances to the pool {d:?}");
        }
        // Stopped after one block and resumed: the same records.
        let mut first = pairlift_core::sampler::run::VecSink::default();
        demo_run_until(&settings, None, &mut first, Some(1)).unwrap();
        let mut rest = pairlift_core::sampler::run::VecSink::default();
        demo_run(&settings, Some(&first.checkpoints), &mut rest).unwrap();
        let tail = &whole.records[first.records.len()..];
        assert_eq!(tail.len(), rest.records.len());
        for (a, b) in tail.iter().zip(&rest.records) {
            assert_eq!((a.log_posterior, a.joints), (b.log_posterior, b.joints));
        }
    }

    #[test]
    fn lifted_starts_spread_over_the_pool_and_wrap_round_it() {
        use pairlift_core::sampler::run::lifted_entry;
        // One seed, 4 chains, 12 entries: 0, 3, 6, 9.
        let e: Vec<usize> = (0..4).map(|c| lifted_entry(c, 1, 4, 12)).collect();
        assert_eq!(e, [0, 3, 6, 9]);
        // More chains than entries: round the pool.
        let e: Vec<usize> = (0..5).map(|c| lifted_entry(c, 1, 5, 3)).collect();
        assert_eq!(e, [0, 1, 2, 0, 1]);
        // Two seeds, 5 chains: seed 0 has chains 0, 2, 4 (3 of them), seed 1 chains 1, 3.
        let e: Vec<usize> = (0..5).map(|c| lifted_entry(c, 2, 5, 10)).collect();
        assert_eq!(e, [0, 0, 3, 5, 6]);
        // As many chains as entries: each once.
        let e: Vec<usize> = (0..6).map(|c| lifted_entry(c, 1, 6, 6)).collect();
        assert_eq!(e, [0, 1, 2, 3, 4, 5]);
    }

    #[test]
    fn a_refined_seed_raises_the_reference_level_and_keeps_the_skeleton() {
        let plain = SampleSettings {
            chains: 2,
            steps: 10,
            warmup: 0,
            views: 2,
            ..SampleSettings::default()
        };
        let refined = SampleSettings {
            refine_seed: 3000,
            ..plain.clone()
        };
        let (mut a, mut b) = (
            pairlift_core::sampler::run::VecSink::default(),
            pairlift_core::sampler::run::VecSink::default(),
        );
        let sa = demo_run(&plain, None, &mut a).unwrap();
        let sb = demo_run(&refined, None, &mut b).unwrap();
        assert!(
            sb[0].log_f0 > sa[0].log_f0,
            "log f0 {} refined, {} not",
            sb[0].log_f0,
            sa[0].log_f0
        );
        let seed = pairlift_core::demo::couple(4.0);
        let bones = |j: &[[f32; 3]]| -> Vec<f64> {
            (0..2)
                .flat_map(|p| {
                    (1..NJ).map(move |c| {
                        let (x, y) = (
                            j[p * NJ + c],
                            j[p * NJ + pairlift_core::skeleton::parent(c)],
                        );
                        ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2))
                            .sqrt() as f64
                    })
                })
                .collect()
        };
        let want: Vec<f64> = {
            let j: Vec<[f32; 3]> = seed.0.iter().map(|p| p.as_vec3().to_array()).collect();
            bones(&j)
        };
        for r in &b.records {
            for (x, y) in bones(&r.joints).iter().zip(&want) {
                assert!((x - y).abs() < 1e-5, "bone {x} against the seed's {y}");
            }
        }
    }

    #[test]
    fn resume_refuses_checkpoints_that_cannot_be_continued_saying_why() {
        let mut sink = pairlift_core::sampler::run::VecSink::default();
        demo_run(&small(2), None, &mut sink).unwrap();
        let good = sink.checkpoints.clone();
        let more = SampleSettings {
            steps: 8,
            ..small(2)
        };
        let refused = |cps: Vec<Checkpoint>| {
            let mut out = pairlift_core::sampler::run::VecSink::default();
            demo_run(&more, Some(&cps), &mut out)
                .unwrap_err()
                .to_string()
        };
        let mut odd = good.clone();
        odd[1].steps -= 1;
        assert!(refused(odd).contains("not of one moment"));
        let mut short = good.clone();
        short[0].theta.pop();
        assert_eq!(
            refused(short),
            "resume: chain 0: 107 parameters, 108 expected"
        );
        let mut moves = good.clone();
        moves[1].moves.pop();
        assert!(refused(moves).contains("chain 1: the checkpoint's move statistics"));
        assert_eq!(
            refused(good[..1].to_vec()),
            "resume: no checkpoint for chain 1"
        );
        let mut out = pairlift_core::sampler::run::VecSink::default();
        demo_run(&more, Some(&good), &mut out).unwrap();
        assert_eq!(out.records.len(), 2 * 3, "the good checkpoints continue");
    }

    #[test]
    fn a_sink_error_reaches_the_user_with_its_source_once() {
        let e = demo_run(&small(1), None, &mut Full).unwrap_err();
        let shown = format!("{:#}", anyhow::Error::from(e));
        assert_eq!(
            shown, "writing the run: no space left on the test's disk",
            "the source is kept, and shown once"
        );
    }
}
