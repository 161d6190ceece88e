//! `pairlift bench`: end-to-end figures at the reference configuration (docs/performance.md).

use crate::reference::{Fixture, all_takes, fixture_at, salsa_dir};
use anyhow::{Context, Result, bail};
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::{self, Query, Weights};
use pairlift_core::likelihood::{Candidates, InteractionCoordinates, Likelihood, ViewMatch};
use pairlift_core::pose::{Params, free_mask, gauge_params};
use pairlift_core::posterior::{PairPosterior, Truncation};
use pairlift_core::prior::{Anatomical, PhysicalPrior};
use pairlift_core::sampler::gaussian::Gaussian;
use pairlift_core::sampler::pair::{Checkpoint, Record, chain_rng};
use pairlift_core::sampler::run::{Density, ProposalKind, SampleSettings, Session, Sink, run};
use pairlift_core::sampler::velocity::VelocityBiased;
use pairlift_core::sampler::{DiagonalMove, Kernel, MoveCount, Phase, State, Widths};
use pairlift_core::view::{SIGMA_V, View, ViewKde};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

/// Measure pairlift's speed at the reference configuration: the salsa knowledge base of 6,000
/// annotations, m = 16 views a likelihood, 2 chains.
#[derive(clap::Args)]
#[command(after_help = "Examples:
  pairlift bench                       # reference configuration, a few minutes
  pairlift bench --scale 10,100        # also 60,000 and 600,000 annotations (synthetic clips)
  pairlift bench --quick               # a smoke run for CI: tiny knowledge base, checks only

Each figure is the median of --repeat runs; other processes on the machine disturb them.")]
pub struct Args {
    /// The cmu-salsa folder (default: $PAIRLIFT_DATA/cmu-salsa or ../shared/data/cmu-salsa).
    #[arg(long)]
    data: Option<PathBuf>,
    /// A smoke run: 200 annotations, a few steps; checks that the pruned search equals brute force.
    #[arg(long)]
    quick: bool,
    /// Steps a chain in the step and run figures (at --scale sizes the default run takes this
    /// many draws after half as many warm-up steps, and the step figures a twentieth).
    #[arg(long, default_value_t = 100, value_parser = crate::commands::cli::args::count::<u64>)]
    steps: u64,
    /// Repeats of each timing (the median is reported).
    #[arg(long, default_value_t = 3, value_parser = crate::commands::cli::args::count::<usize>)]
    repeat: usize,
    /// Also measure knowledge bases this many times larger (comma-separated, e.g. 10,100).
    #[arg(long, value_delimiter = ',', value_parser = crate::commands::cli::args::count::<usize>)]
    scale: Vec<usize>,
    /// Mocap frames between a clip's annotations (4, the default of `prepare salsa`: 30 fps
    /// video; 1: 120 fps, a denser knowledge base).
    #[arg(long, default_value_t = 4, value_parser = crate::commands::cli::args::count::<usize>)]
    stride: usize,
    /// Group radii of the exact index to measure (comma-separated; default the library's, 0.08).
    #[arg(long, value_delimiter = ',', value_parser = positive_radius)]
    index_radius: Vec<f64>,
    /// Only the search figures (d_I, best candidate, the index, one likelihood): no MH steps
    /// or runs.
    #[arg(long)]
    search_only: bool,
    /// Write the figures as JSON here too.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// A group radius: a finite number above 0.
fn positive_radius(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(r) if r.is_finite() && r > 0.0 => Ok(r),
        _ => Err(format!(
            "{s:?} is not a radius above 0 (normalised units, e.g. 0.08)"
        )),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Seconds per call of `f`, the median of `repeat` timings of `n` calls.
fn time_per_call(repeat: usize, n: usize, mut f: impl FnMut()) -> f64 {
    median(
        (0..repeat.max(1))
            .map(|_| {
                let t = Instant::now();
                for _ in 0..n {
                    f();
                }
                t.elapsed().as_secs_f64() / n as f64
            })
            .collect(),
    )
}

/// Resident and peak memory of this process, bytes (Linux; 0 elsewhere).
pub fn memory() -> (u64, u64) {
    let s = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kb = |key: &str| {
        s.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|x| x.parse::<u64>().ok())
            .unwrap_or(0)
            * 1024
    };
    (kb("VmRSS:"), kb("VmHWM:"))
}

/// Keeps a run's records and the time each block arrived: the sampling phase's own rate,
/// start-up and warm-up left out.
#[derive(Default)]
struct Timed {
    kept: pairlift_core::sampler::run::VecSink,
    /// (records so far, when) at each sampling block.
    blocks: Vec<(usize, Instant)>,
}

impl Sink for Timed {
    fn block(
        &mut self,
        records: &[Record],
        checkpoints: &[Checkpoint],
    ) -> std::result::Result<(), pairlift_core::sampler::run::SinkError> {
        self.kept.block(records, checkpoints)?;
        // Warm-up blocks carry no records: the clock starts at the first sampling block.
        if !records.is_empty() {
            self.blocks.push((self.kept.records.len(), Instant::now()));
        }
        Ok(())
    }
}

impl Timed {
    /// Records a second between the first block and the last (None with fewer than two).
    fn sampling_rate(&self) -> Option<f64> {
        let (first, last) = (self.blocks.first()?, self.blocks.last()?);
        let dt = last.1.duration_since(first.1).as_secs_f64();
        (last.0 > first.0 && dt > 0.0).then(|| (last.0 - first.0) as f64 / dt)
    }
}

struct Discard;
impl Sink for Discard {
    fn block(
        &mut self,
        _: &[Record],
        _: &[Checkpoint],
    ) -> std::result::Result<(), pairlift_core::sampler::run::SinkError> {
        Ok(())
    }
}

/// One chain's target at the reference setting: chain 0's views under run seed 1, truncated
/// about the seed under them (the views stay as drawn: a step is one theta move).
fn chain_target<'a>(
    prior: &'a PhysicalPrior<Anatomical>,
    lik: &'a Likelihood<'a>,
    kde: &'a ViewKde,
    seed: &Params,
    m: usize,
) -> (
    PairPosterior<'a, Anatomical, InteractionCoordinates>,
    Vec<View>,
) {
    let mut rng = chain_rng(1, 0);
    let views: Vec<View> = (0..m).map(|_| kde.sample(&mut rng)).collect();
    let mut t = PairPosterior {
        prior,
        likelihood: lik,
        kde,
        use_likelihood: true,
        truncation: None,
        bones: None,
        chart: pairlift_core::pose::Chart::centred_on(seed),
        resolve: SampleSettings::default().resolve(),
        target: pairlift_core::posterior::Target::Max,
    };
    let f0 = t
        .evaluate(&pairlift_core::pose::Chart::start(seed).1, &views)
        .log_posterior;
    t.truncation = Some(Truncation::new(f0, 100.0));
    (t, views)
}

/// Seconds a step, the acceptance and the mean number of views left bounded in the states of
/// one chain of `steps` theta moves from the seed.
fn chain_figures<'t, W>(
    target: &PairPosterior<'t, Anatomical, InteractionCoordinates>,
    views: &[View],
    widths: W,
    seed: &Params,
    steps: u64,
    repeat: usize,
) -> (f64, f64, f64)
where
    W: Widths<PairPosterior<'t, Anatomical, InteractionCoordinates>>,
{
    let k = DiagonalMove::new(widths);
    let (mut acc, mut bounded) = (0.0, 0);
    let t = median(
        (0..repeat.max(1))
            .map(|_| {
                let mut rng = chain_rng(1, 0);
                let start = pairlift_core::pose::Chart::start(seed).1;
                let mut s = State::new(target, start, views.to_vec());
                let mut counts = vec![MoveCount::default()];
                bounded = 0;
                let t0 = Instant::now();
                for step in 1..=steps {
                    k.apply(target, &mut s, &mut rng, step, Phase::Sampling, &mut counts);
                    bounded += s.eval.matches.iter().filter(|m| m.bounded).count();
                }
                acc = counts[0].acceptance();
                t0.elapsed().as_secs_f64() / steps as f64
            })
            .collect(),
    );
    (t, acc, bounded as f64 / steps as f64)
}

/// One whole run from `seed` into `sink`, uninterrupted.
fn run_once(
    density: &Density<'_, Anatomical, InteractionCoordinates>,
    seed: &Params,
    settings: &SampleSettings,
    sink: &mut dyn Sink,
) -> std::result::Result<
    Vec<pairlift_core::sampler::run::ChainSummary>,
    pairlift_core::sampler::run::RunError,
> {
    run(
        density,
        std::slice::from_ref(seed),
        settings,
        Session {
            resume: None,
            sink,
            stop: &AtomicBool::new(false),
            progress: &mut |_| {},
        },
    )
}

/// The figures of one knowledge base.
fn measure(fx: &Fixture, a: &Args, large: bool) -> Result<Value> {
    let kb = &fx.kb;
    let kde = ViewKde::new(kb.views(), SIGMA_V).context("no views")?;
    let prior = crate::default_prior();
    let lik = Likelihood::new(kb, Candidates::Exact);
    let seed = gauge_params(&fx.seed);
    let m = 16;
    let (target, views) = chain_target(&prior, &lik, &kde, &seed, m);
    let frame = LocalFrame::of(&fx.seed).context("seed frame")?;
    let queries: Vec<Query> = views
        .iter()
        .map(|v| {
            Query::new(Likelihood::<InteractionCoordinates>::project(
                &fx.seed, &frame, *v,
            ))
        })
        .collect();
    let n = kb.len();
    // Large knowledge bases: one timing of one call each (a step takes seconds).
    let rep = if large { 1 } else { a.repeat };
    let few = |k: usize| if a.quick || large { 1 } else { k };

    // One pair of annotations: the reference d_I and the bounded one without a bound.
    let p = &kb.entries()[n / 2];
    let pw = Weights::of(&p.ic);
    let q = &queries[0];
    let calls = if a.quick { 100 } else { 100_000 };
    let d_ref = time_per_call(rep, calls, || {
        std::hint::black_box(interaction::d_i(std::hint::black_box(&p.ic), &q.ic));
    });
    let d_fast = time_per_call(rep, calls, || {
        std::hint::black_box(interaction::d_i_within(
            std::hint::black_box(&p.ic),
            &pw,
            q,
            f64::INFINITY,
        ));
    });

    // One view's best-candidate search: brute force, pruned from nothing, pruned from a hint.
    let brute: Vec<ViewMatch> = queries
        .iter()
        .zip(&views)
        .map(|(q, v)| lik.best_match_brute_force(&q.ic, *v))
        .collect();
    let mut checked = 0;
    for (q, (v, b)) in queries.iter().zip(views.iter().zip(&brute)) {
        for hint in [None, Some(0), Some(b.best), Some(n - 1)] {
            let got = lik.best_match_from(q, *v, hint);
            if got.best != b.best || got.d.to_bits() != b.d.to_bits() {
                bail!("pruned search differs from brute force: {got:?} vs {b:?}");
            }
            checked += 1;
        }
    }
    let search_brute = time_per_call(rep, few(4), || {
        for (q, v) in queries.iter().zip(&views) {
            std::hint::black_box(lik.best_match_brute_force(&q.ic, *v));
        }
    }) / m as f64;
    let mut evaluated = [0usize; 2];
    let search = [None, Some(())].map(|warm| {
        time_per_call(rep, few(10), || {
            for (i, (q, v)) in queries.iter().zip(&views).enumerate() {
                let hint = warm.map(|_| brute[i].best);
                let r = lik.best_match_from(q, *v, hint);
                evaluated[warm.is_some() as usize] = r.evaluated;
                std::hint::black_box(r);
            }
        }) / m as f64
    });

    // The exact index: cold searches (no hint) with and without it, and the share of
    // candidates whose points a search reads.
    let plain = Likelihood::new(kb, Candidates::Exact).without_index();
    let mut index = Vec::new();
    let radii = if a.index_radius.is_empty() {
        vec![pairlift_core::likelihood::groups::GROUP_RADIUS]
    } else {
        a.index_radius.clone()
    };
    let cold_plain = time_per_call(rep, few(3), || {
        for (q, v) in queries.iter().zip(&views) {
            std::hint::black_box(plain.best_match_from(q, *v, None));
        }
    }) / m as f64;
    for r in radii {
        let li = Likelihood::new(kb, Candidates::Exact)
            .with_index(r, pairlift_core::likelihood::groups::GROUP_SIZE);
        let ng = li.groups().map_or(0, |g| g.len());
        let (mut touched, mut evald) = (0usize, 0usize);
        for (q, (v, b)) in queries.iter().zip(views.iter().zip(&brute)) {
            let got = li.best_match_from(q, *v, None);
            if got.best != b.best || got.d.to_bits() != b.d.to_bits() {
                bail!("indexed search differs from brute force: {got:?} vs {b:?}");
            }
            checked += 1;
            touched += got.scored - got.grouped;
            evald += got.evaluated;
        }
        let cold = time_per_call(rep, few(3), || {
            for (q, v) in queries.iter().zip(&views) {
                std::hint::black_box(li.best_match_from(q, *v, None));
            }
        }) / m as f64;
        index.push(json!({"radius": r, "groups": ng, "cold_s": cold, "cold_s_without_index": cold_plain,
            "touched_share": touched as f64 / (m * n) as f64, "evaluated_per_view": evald as f64 / m as f64}));
    }

    // One full likelihood (16 views), cold and warm.
    let mut matches = Vec::new();
    let hints: Vec<usize> = brute.iter().map(|b| b.best).collect();
    let lik_cold = time_per_call(rep, few(5), || {
        std::hint::black_box(lik.log_likelihood(&fx.seed, &views, &mut matches).ok());
    });
    let lik_warm = time_per_call(rep, few(5), || {
        std::hint::black_box(
            lik.log_likelihood_from(&fx.seed, &views, &hints, &mut matches)
                .ok(),
        );
    });
    let lik_plain = [&[][..], &hints[..]].map(|h| {
        time_per_call(rep, few(5), || {
            std::hint::black_box(
                plain
                    .log_likelihood_from(&fx.seed, &views, h, &mut matches)
                    .ok(),
            );
        })
    });

    let mut r = json!({
        "annotations": n, "views": m, "stride": a.stride,
        "d_i_s": {"reference": d_ref, "bounded_unpruned": d_fast},
        "best_candidate_s": {"brute_force": search_brute, "pruned_cold": search[0], "pruned_warm": search[1],
            "evaluated_cold": evaluated[0], "evaluated_warm": evaluated[1]},
        "likelihood_s": {"cold": lik_cold, "warm": lik_warm,
            "cold_without_index": lik_plain[0], "warm_without_index": lik_plain[1]},
        "index": index, "checked_against_brute_force": checked,
    });
    if a.search_only {
        return Ok(r);
    }
    // One MH step, each proposal.
    let steps = if a.quick {
        3
    } else if large {
        (a.steps / 20).max(4)
    } else {
        a.steps
    };
    let settings = SampleSettings::default();
    let free = free_mask(false);
    let vel = VelocityBiased::new(settings.velocity, &free);
    let gau = Gaussian::new(settings.widths, &free);
    let (step_vel, acc_vel, bounded_vel) = chain_figures(&target, &views, vel, &seed, steps, rep);
    let (step_gau, acc_gau, _) = chain_figures(&target, &views, gau, &seed, steps, rep);

    let density = Density {
        prior: &prior,
        likelihood: &lik,
        kde: &kde,
    };
    // Whole runs: 2 chains, on 1 and 2 threads, output discarded. A large knowledge base runs
    // the default cycle alone (below): a step there takes a second.
    let mut runs = Vec::new();
    let kinds: &[ProposalKind] = if large {
        &[]
    } else {
        &[ProposalKind::Velocity, ProposalKind::Gaussian]
    };
    for &proposal in kinds {
        for t in [1, 2] {
            let s = SampleSettings {
                chains: 2,
                steps,
                block: 100,
                proposal,
                ..SampleSettings::default()
            };
            let pool = rayon::ThreadPoolBuilder::new().num_threads(t).build()?;
            let mut fig = Vec::new();
            for _ in 0..rep.max(1) {
                let t0 = Instant::now();
                let sum = pool.install(|| run_once(&density, &seed, &s, &mut Discard))?;
                let el = t0.elapsed().as_secs_f64();
                let st: u64 = sum.iter().map(|c| c.steps).sum();
                let ac: u64 = sum.iter().map(|c| c.accepted).sum();
                fig.push((st as f64 / el, ac as f64 / el));
            }
            fig.sort_by(|x, y| x.0.total_cmp(&y.0));
            let (sps, aps) = fig[fig.len() / 2];
            runs.push(
                json!({"proposal": proposal, "threads": t, "chains": 2, "steps_per_chain": steps,
                "steps_per_s": sps, "accepted_per_s": aps}),
            );
        }
    }
    // The default run (the v2 cycle, m = 4), its draws a second and ESS a second; and, at the
    // reference size, the exhaustive run (every view searched to its best every step) with the
    // same records. A large knowledge base takes a.steps draws after a.steps / 2 warm-up
    // steps (the default 500 would take most of an hour at 600,000 annotations).
    let (draws, warmup) = if large {
        (a.steps, (a.steps / 2).max(1))
    } else {
        (steps, SampleSettings::default().warmup)
    };
    let modes: &[bool] = if large { &[false] } else { &[false, true] };
    let mut done = modes.iter().map(|&exhaustive| {
        let base = SampleSettings {
            exhaustive,
            ..SampleSettings::default()
        };
        timed_run(&density, &seed, draws, warmup, base)
    });
    let (lazy_sum, timed, lazy_s) = done.next().expect("the default run");
    let lazy_sum = lazy_sum?;
    let sampling_draws_per_s = timed.sampling_rate();
    let lazy_sink = timed.kept;
    let total_steps = 2.0 * (draws + warmup) as f64;
    let full = match done.next() {
        Some((sum, full, full_s)) => {
            sum?;
            let full_sink = full.kept;
            let same = lazy_sink.records.len() == full_sink.records.len()
                && lazy_sink
                    .records
                    .iter()
                    .zip(&full_sink.records)
                    .all(|(x, y)| {
                        (x.accepted, x.log_posterior.to_bits(), x.joints)
                            == (y.accepted, y.log_posterior.to_bits(), y.joints)
                    });
            anyhow::ensure!(
                same,
                "the default run's records differ from the exhaustive run's: a bound decided wrongly"
            );
            Some(total_steps / full_s)
        }
        None => None,
    };
    let (mut view_proposed, mut view_settled) = (0u64, 0u64);
    for m in lazy_sum.iter().flat_map(|c| &c.moves) {
        if m.name.starts_with("view-") {
            view_proposed += m.proposed;
            view_settled += m.settled_by_bound;
        }
    }
    // Bulk ESS of the run's four summaries (the diagnostics of `sample`), over the whole run's
    // wall time, start-up and warm-up included.
    let ess_per_s = ess_per_s(&lazy_sink.records, lazy_s);
    r["decisions"] = json!({
        "identical_records": full.map(|_| lazy_sink.records.len()),
        "draws_per_chain": draws, "warmup": warmup, "elapsed_s": lazy_s,
        "steps_per_s": total_steps / lazy_s, "steps_per_s_exhaustive": full,
        "draws_per_s": (2 * draws) as f64 / lazy_s, "ess_per_s": ess_per_s,
        "sampling_draws_per_s": sampling_draws_per_s,
        "view_proposals": view_proposed, "view_proposals_settled_by_bound": view_settled,
        "views_bounded_per_state": bounded_vel,
    });
    r["latent"] = latent_run(&density, &seed, draws, warmup)?;
    r["checked_against_brute_force"] = json!(checked + 1);
    r["step_s"] = json!({"velocity": step_vel, "gaussian": step_gau});
    r["acceptance"] = json!({"velocity": acc_vel, "gaussian": acc_gau});
    r["runs"] = json!(runs);
    Ok(r)
}

/// A run of 2 chains with `base`'s sampler, `draws` a chain after `warmup` steps, a tenth of
/// them a block: its summaries, what it recorded and its wall time, seconds.
fn timed_run(
    density: &Density<'_, Anatomical, InteractionCoordinates>,
    seed: &Params,
    draws: u64,
    warmup: u64,
    base: SampleSettings,
) -> (
    std::result::Result<
        Vec<pairlift_core::sampler::run::ChainSummary>,
        pairlift_core::sampler::run::RunError,
    >,
    Timed,
    f64,
) {
    let s = SampleSettings {
        chains: 2,
        steps: draws,
        warmup,
        block: (draws / 10).max(1),
        ..base
    };
    let mut sink = Timed::default();
    let t0 = Instant::now();
    let sum = run_once(density, seed, &s, &mut sink);
    (sum, sink, t0.elapsed().as_secs_f64())
}

/// `pairlift sample`'s default cycle (sampler v3: the latent target and its moves), 2 chains
/// on the bench's threads: draws/s over the whole run and while sampling, and the bulk ESS/s
/// of the four summaries.
fn latent_run(
    density: &Density<'_, Anatomical, InteractionCoordinates>,
    seed: &Params,
    draws: u64,
    warmup: u64,
) -> Result<Value> {
    let (sum, sink, el) = timed_run(
        density,
        seed,
        draws,
        warmup,
        SampleSettings::latent_target(),
    );
    sum?;
    let ess_per_s = ess_per_s(&sink.kept.records, el);
    Ok(json!({
        "draws_per_chain": draws, "warmup": warmup, "elapsed_s": el,
        "draws_per_s": (2 * draws) as f64 / el,
        "sampling_draws_per_s": sink.sampling_rate(), "ess_per_s": ess_per_s,
    }))
}

/// The bulk ESS a second of wall time `el` of the four summaries of `sample`, over the
/// records of a 2-chain run.
fn ess_per_s(records: &[pairlift_core::sampler::pair::Record], el: f64) -> Vec<f64> {
    let mut series = vec![vec![Vec::new(); 2]; crate::run::SUMMARY_NAMES.len()];
    for rec in records {
        for (sr, v) in series.iter_mut().zip(crate::run::summaries(&rec.joints)) {
            sr[rec.chain].push(v);
        }
    }
    series
        .iter()
        .map(|s| pairlift_core::sampler::diagnostics::bulk_ess(s) / el)
        .collect()
}

/// One timed run's line: draws, warm-up, draws/s over the run and while sampling, ESS/s.
fn run_line(label: &str, d: &Value) {
    let f = |x: &Value| x.as_f64().unwrap_or(f64::NAN);
    println!(
        "  {label}, 2 chains x {} draws after {} warm-up: {:.1} draws/s ({:.1} s, start-up and warm-up included; {:.1} draws/s while sampling), bulk ESS/s {}",
        d["draws_per_chain"],
        d["warmup"],
        f(&d["draws_per_s"]),
        f(&d["elapsed_s"]),
        f(&d["sampling_draws_per_s"]),
        range_of(&d["ess_per_s"])
    );
}

/// The lowest and highest finite figure of a list, as "lo-hi".
fn range_of(v: &Value) -> String {
    let xs: Vec<f64> = v
        .as_array()
        .map(|v| v.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default();
    let (lo, hi) = xs
        .iter()
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    if lo <= hi {
        format!("{lo:.3}-{hi:.3}")
    } else {
        "n/a (too few draws)".to_string()
    }
}

fn us(x: &Value) -> String {
    format!("{:.2}", x.as_f64().unwrap_or(f64::NAN) * 1e6)
}

fn print_table(r: &Value) {
    let n = &r["annotations"];
    println!("annotations {n}, m = {} views", r["views"]);
    println!(
        "  d_I one pair:           {} us (reference d_i), {} us (bounded, no bound)",
        us(&r["d_i_s"]["reference"]),
        us(&r["d_i_s"]["bounded_unpruned"])
    );
    let b = &r["best_candidate_s"];
    println!(
        "  best candidate, 1 view: {} us brute force; {} us pruned cold ({} evaluated); {} us warm ({} evaluated)",
        us(&b["brute_force"]),
        us(&b["pruned_cold"]),
        b["evaluated_cold"],
        us(&b["pruned_warm"]),
        b["evaluated_warm"]
    );
    let l = &r["likelihood_s"];
    println!(
        "  likelihood, 16 views:   {} us cold, {} us warm ({} and {} us without the index)",
        us(&l["cold"]),
        us(&l["warm"]),
        us(&l["cold_without_index"]),
        us(&l["warm_without_index"])
    );
    for x in r["index"].as_array().into_iter().flatten() {
        println!(
            "  exact index, radius {}: {} groups; cold search, 1 view: {} us ({} us without the index); {:.2} % of candidates touched, {:.1} evaluated",
            x["radius"],
            x["groups"],
            us(&x["cold_s"]),
            us(&x["cold_s_without_index"]),
            100.0 * x["touched_share"].as_f64().unwrap_or(f64::NAN),
            x["evaluated_per_view"].as_f64().unwrap_or(f64::NAN)
        );
    }
    if r.get("step_s").is_none() {
        return;
    }
    println!(
        "  MH step (one chain):    {} us velocity (acceptance {:.3}), {} us gaussian (acceptance {:.3})",
        us(&r["step_s"]["velocity"]),
        r["acceptance"]["velocity"].as_f64().unwrap_or(0.0),
        us(&r["step_s"]["gaussian"]),
        r["acceptance"]["gaussian"].as_f64().unwrap_or(0.0)
    );
    let d = &r["decisions"];
    let f = |x: &Value| x.as_f64().unwrap_or(f64::NAN);
    run_line("default run", d);
    run_line("sampler v3 (sample's default)", &r["latent"]);
    match d["identical_records"].as_u64() {
        Some(n) => println!(
            "  decisions: {n} records of the default run equal the exhaustive run's; {:.1} steps/s against {:.1} exhaustive",
            f(&d["steps_per_s"]),
            f(&d["steps_per_s_exhaustive"])
        ),
        None => println!(
            "  decisions: not compared with the exhaustive run at this size ({:.1} steps/s)",
            f(&d["steps_per_s"])
        ),
    }
    println!(
        "  bounds: {} of {} view proposals refused on a bound; {:.1} of {} views left bounded in a state (16-view chain)",
        d["view_proposals_settled_by_bound"],
        d["view_proposals"],
        f(&d["views_bounded_per_state"]),
        r["views"]
    );
    for x in r["runs"].as_array().into_iter().flatten() {
        println!(
            "  run {:>8}, 2 chains, {} thread(s): {:.1} steps/s, {:.1} accepted/s",
            x["proposal"].as_str().unwrap_or(""),
            x["threads"],
            x["steps_per_s"].as_f64().unwrap_or(0.0),
            x["accepted_per_s"].as_f64().unwrap_or(0.0)
        );
    }
    if let Some(m) = r["memory_bytes"].as_array() {
        println!(
            "  resident memory (with the salsa takes loaded): {:.1} MB",
            m[0].as_f64().unwrap_or(0.0) / 1e6
        );
    }
}

/// Memory the bench takes per annotation of its knowledge base, bytes (2.4 GB at 600,000,
/// rounded up).
const BYTES_PER_ANNOTATION: f64 = 4000.0;

pub fn run_cmd(a: Args) -> Result<()> {
    if let Some(p) = &a.json {
        crate::commands::cli::output::check_report("--json", p)?;
    }
    let data = match &a.data {
        Some(d) => d.clone(),
        None => salsa_dir().context(
            "no cmu-salsa folder: give --data, or set PAIRLIFT_DATA to the folder that holds cmu-salsa",
        )?,
    };
    if let Some(&s) = a.scale.iter().max() {
        // Resident memory measured at 600,000 annotations (docs/performance.md): 2.4 GB.
        let annotations = 6000.0 * s as f64;
        crate::commands::cli::memory::check(
            &format!("--scale {s} ({annotations:.0} annotations)"),
            annotations * BYTES_PER_ANNOTATION,
        )?;
    }
    let takes = all_takes(&data)?;
    let mut scales = vec![1];
    scales.extend(a.scale.iter().copied().filter(|&s| s > 1));
    let mut results = Vec::new();
    for s in scales {
        let clips = if a.quick { 10 } else { 300 * s };
        let t0 = Instant::now();
        let fx = fixture_at(&takes, clips, a.stride)?;
        let build = t0.elapsed().as_secs_f64();
        let mem = memory();
        let mut r = measure(&fx, &a, s > 1)?;
        r["build_s"] = json!(build);
        r["memory_bytes"] = json!([mem.0, mem.1]);
        print_table(&r);
        results.push(r);
        if a.quick {
            break;
        }
    }
    let checked: u64 = results
        .iter()
        .map(|r| r["checked_against_brute_force"].as_u64().unwrap_or(0))
        .sum();
    let out = json!({
        "pairlift": env!("CARGO_PKG_VERSION"),
        "machine": {"cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)},
        "quick": a.quick,
        "results": results,
    });
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&out)?)
            .with_context(|| p.display().to_string())?;
    }
    println!("pruned search = brute force on every check; every figure ran");
    println!("bench: {checked} passed, 0 failed");
    Ok(())
}
