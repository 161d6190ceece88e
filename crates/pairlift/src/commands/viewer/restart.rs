//! Restarts (the paper's sec. 5.3): a new chain from one sample with its run's settings, run in
//! one background thread at a time and saved as `restarts/NNN/`, whose run.json names its parent.

use super::data::{Source, restart_dir};
use crate::run::{Job, Start, new_meta, run_job_with};
use anyhow::{Context, Result, anyhow, bail};
use pairlift_core::sampler::run::SampleSettings;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

/// Most steps a restart may ask for.
pub const MAX_STEPS: u64 = 1_000_000;

/// Where a restart is.
#[derive(Clone, Debug, PartialEq)]
pub enum State {
    Running,
    Complete,
    Stopped,
    Failed(String),
}

impl State {
    /// The name the page shows.
    pub fn name(&self) -> &'static str {
        match self {
            State::Running => "running",
            State::Complete => "complete",
            State::Stopped => "stopped",
            State::Failed(_) => "failed",
        }
    }
}

struct Running {
    id: usize,
    stop: Arc<AtomicBool>,
    handle: JoinHandle<()>,
}

#[derive(Default)]
struct Inner {
    current: Option<Running>,
    states: BTreeMap<usize, Arc<Mutex<State>>>,
    started: usize,
}

/// The restarts started by this viewer; at most one runs at a time.
#[derive(Default)]
pub struct Restarts {
    inner: Mutex<Inner>,
}

/// What a new restart starts from.
pub struct From<'a> {
    pub source: &'a Source,
    /// The global row of the sample.
    pub row: usize,
    /// Steps (default: the parent's).
    pub steps: Option<u64>,
}

fn stop_and_join(r: Running) {
    r.stop.store(true, Ordering::SeqCst);
    // A panic in the job was already recorded as a failure; nothing more to do with it.
    let _ = r.handle.join();
}

impl Restarts {
    /// The state of restart `id`, if this viewer started it.
    pub fn state(&self, id: usize) -> Option<State> {
        let inner = self.inner.lock().expect("restart lock");
        inner
            .states
            .get(&id)
            .map(|s| s.lock().expect("state lock").clone())
    }

    /// The running restart's id, joining a finished one.
    pub fn running(&self) -> Option<usize> {
        let mut inner = self.inner.lock().expect("restart lock");
        if inner
            .current
            .as_ref()
            .is_some_and(|r| r.handle.is_finished())
        {
            stop_and_join(inner.current.take().expect("checked"));
        }
        inner.current.as_ref().map(|r| r.id)
    }

    /// How many restarts this viewer has started.
    pub fn started(&self) -> usize {
        self.inner.lock().expect("restart lock").started
    }

    /// Asks restart `id` to stop after its current block and waits for it; false if it is not
    /// running.
    pub fn stop(&self, id: usize) -> bool {
        let mut inner = self.inner.lock().expect("restart lock");
        if inner.current.as_ref().is_some_and(|r| r.id == id) {
            stop_and_join(inner.current.take().expect("checked"));
            true
        } else {
            false
        }
    }

    /// Stops any running restart and waits for it (at shutdown).
    pub fn stop_all(&self) {
        let mut inner = self.inner.lock().expect("restart lock");
        if let Some(r) = inner.current.take() {
            stop_and_join(r);
        }
    }

    /// Starts a restart under `root` (stopping the one running first); returns its id.
    pub fn start(&self, root: &Path, from: From<'_>) -> Result<usize> {
        let job = prepare(root, &from)?;
        let mut inner = self.inner.lock().expect("restart lock");
        if let Some(r) = inner.current.take() {
            stop_and_join(r);
        }
        let (id, dir) = claim_dir(root)?;
        let mut job = job;
        job.dir = dir.clone();
        job.settings.seed = job.settings.seed.wrapping_add(id as u64);
        job.meta.settings.seed = job.settings.seed;
        pairlift_io::run::write_meta(&dir, &job.meta)?;
        let state = Arc::new(Mutex::new(State::Running));
        let stop = Arc::new(AtomicBool::new(false));
        let handle = {
            let (state, stop) = (state.clone(), stop.clone());
            std::thread::Builder::new()
                .name(format!("restart-{id:03}"))
                .spawn(move || {
                    let steps = job.settings.steps;
                    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        run_job_with(job, &stop, &mut |_| {})
                    }));
                    let s = match r {
                        Ok(Ok(o)) if o.steps >= steps => State::Complete,
                        Ok(Ok(_)) => State::Stopped,
                        // Stopped before its first block: nothing committed, nothing to resume
                        // (a new run that fails so removes its files).
                        Ok(Err(_)) if stop.load(Ordering::SeqCst) => State::Stopped,
                        Ok(Err(e)) => State::Failed(format!("{e:#}")),
                        Err(_) => State::Failed("the sampler panicked".into()),
                    };
                    if let State::Failed(m) = &s {
                        eprintln!("pairlift view: restart {id:03} failed: {m}");
                    }
                    *state.lock().expect("state lock") = s;
                })
                .context("starting the restart thread")?
        };
        inner.states.insert(id, state);
        inner.started += 1;
        inner.current = Some(Running { id, stop, handle });
        Ok(id)
    }
}

/// The job of a restart: one chain from the sample, the parent's settings, a parent link.
fn prepare(root: &Path, from: &From<'_>) -> Result<Job> {
    let src = from.source;
    let m = src
        .rows
        .get(from.row)
        .ok_or_else(|| anyhow!("row {} is not a sample of this run", from.row))?;
    let mut settings: SampleSettings = src.meta.settings.clone();
    settings.chains = 1;
    if let Some(s) = from.steps {
        if s == 0 || s > MAX_STEPS {
            bail!("steps must be between 1 and {MAX_STEPS}");
        }
        settings.steps = s;
    }
    let ann = src.meta.inputs.annotations.clone();
    if !ann.is_file() {
        bail!(
            "{}: the run's annotations are gone, so it cannot be restarted",
            ann.display()
        );
    }
    let joints = src.joints(&[from.row])?;
    let seed = pairlift_core::PosePair::from_stored(&joints[0]);
    let parent_dir = std::fs::canonicalize(&src.dir).unwrap_or_else(|_| src.dir.clone());
    let source = json!({"restart_of": parent_dir, "row": from.row});
    let mut meta = new_meta(&ann, source, &settings, &[seed]);
    meta.prior = src.meta.prior.clone();
    meta.parent = Some(
        json!({"run": parent_dir, "row": from.row, "chain": m.chain, "step": m.step,
                           "source": src.id, "root": root}),
    );
    Ok(Job {
        dir: PathBuf::new(),
        meta,
        settings,
        start: Start::New,
        seeds: vec![seed],
        annotations: ann,
        interrupt_after_blocks: None,
        lock: None,
    })
}

/// Claims the next free `restarts/NNN` folder (created here, so two viewers never share one).
fn claim_dir(root: &Path) -> Result<(usize, PathBuf)> {
    let base = root.join("restarts");
    std::fs::create_dir_all(&base).with_context(|| format!("creating {}", base.display()))?;
    let mut id = std::fs::read_dir(&base)
        .with_context(|| base.display().to_string())?
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<usize>().ok())
        .max()
        .unwrap_or(0)
        + 1;
    loop {
        let dir = restart_dir(root, id);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok((id, dir)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => id += 1,
            Err(e) => return Err(e).with_context(|| format!("creating {}", dir.display())),
        }
    }
}

/// A restart's state for the page, from this viewer's record or else from its run.json.
pub fn state_json(state: Option<&State>, src: Option<&Source>) -> Value {
    match state {
        Some(State::Failed(m)) => json!({"status": "failed", "error": m}),
        Some(s) => json!({"status": s.name()}),
        None => json!({"status": src.map(|s| s.status()).unwrap_or("unknown")}),
    }
}
