//! `pairlift demo`: the built-in routine of a dancing couple rendered to 2D clips with a
//! detector's faults, one seed, a sampler v3 run, and what it shows: coverage of the truth
//! against samples drawn, each chain's travel, and samples that differ beside the annotations
//! they explain (the paper's Fig. 11).

use crate::commands::sample::{Report, run_job};
use crate::run::{Job, Start, new_meta};
use anyhow::{Context, Result, bail};
use pairlift_core::PosePair;
use pairlift_core::align::d_c;
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::sampler::run::SampleSettings;
use pairlift_core::view::View;
use pairlift_eval::coverage::{Metric, Set, minima};
use pairlift_eval::gap::{Gap, REPLICATES, gap_closed};
use pairlift_eval::plots::{Panel, Series, write_lines};
use pairlift_eval::sheet::{nearest_row, write_sheet};
use pairlift_io::json::{annotations_json, posepairs_json, write_atomic};
use pairlift_io::run::{RunMeta, for_each_sample, read_meta};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Run the built-in demo: a procedural couple dancing a salsa-like routine (closed hold, an
/// underarm turn, an open break, a dip), seen in 10 clips from random views with a detector's
/// noise and missed joints, sampled with sampler v3 from one seed; writes a run folder, a
/// summary and three pictures.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  pairlift demo --out pairlift-demo\n\nThen read pairlift-demo/summary.md and look at coverage.png, travel.png and samples.png."
)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "pairlift-demo")]
    out: PathBuf,
    /// Chains: the first starts at the seed, each other at the lift of an annotation.
    #[arg(long, default_value_t = DEMO_CHAINS, value_parser = crate::commands::cli::args::count::<usize>)]
    chains: usize,
    /// Steps a chain (after 500 warm-up steps).
    #[arg(long, default_value_t = DEMO_STEPS, value_parser = crate::commands::cli::args::count::<u64>)]
    steps: u64,
    /// Random seed (of the annotations' cameras and noise, and of the chains).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Replace an earlier demo in --out.
    #[arg(long)]
    force: bool,
}

/// The demo's chains (measured on the demo: docs/demo.md).
pub const DEMO_CHAINS: usize = 30;
/// The demo's steps a chain.
pub const DEMO_STEPS: u64 = 400;
/// The frame of the routine the seed is ([`pairlift_core::demo::SEED_TIME`], 1 s).
pub const SEED_FRAME: usize = 30;
/// Samples pictured in samples.png, picked farthest apart.
const PICTURED: usize = 8;
/// Distinct colours of the chains' lines (Tableau 10).
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
];

/// One draw of the run, as the pictures read it.
struct Draw {
    chain: usize,
    /// The chain's own step (1-based, after the warm-up).
    step: u64,
    pair: PosePair,
    /// The annotation's frame in the routine, and the view it is explained under.
    frame: i64,
    view: View,
}

pub fn run(a: Args) -> Result<()> {
    let t0 = Instant::now();
    // A sample run folder is never a demo's place, not even with --force.
    crate::commands::cli::output::check_dir("--out", &a.out, &[], true)?;
    crate::commands::cli::memory::check(
        &format!("--chains {}", a.chains),
        crate::commands::sample::run_memory(a.chains, 1, 100),
    )?;
    if a.out.join("run").exists() {
        if !a.force {
            bail!(
                "{} holds a demo already: pass --force to replace it, or choose another --out",
                a.out.display()
            );
        }
        if !a.out.join("demo.json").exists() {
            bail!(
                "{}: not a pairlift demo folder; not replacing it",
                a.out.display()
            );
        }
        std::fs::remove_dir_all(&a.out).with_context(|| format!("removing {}", a.out.display()))?;
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let truth = pairlift_core::demo::animation(pairlift_core::demo::SECONDS);
    let seqs = crate::demo_annotations(a.seed);
    let seed_pair = truth[SEED_FRAME];
    debug_assert_eq!(seed_pair, pairlift_core::demo::seed());
    let ann_path = a.out.join("annotations.json");
    write_atomic(&ann_path, annotations_json(&seqs).as_bytes())?;
    write_atomic(
        &a.out.join("seed.json"),
        posepairs_json(&[seed_pair]).as_bytes(),
    )?;
    write_atomic(&a.out.join("truth.json"), posepairs_json(&truth).as_bytes())?;
    write_atomic(
        &a.out.join("demo.json"),
        json!({"pairlift": env!("CARGO_PKG_VERSION"), "seed": a.seed})
            .to_string()
            .as_bytes(),
    )?;

    let settings = demo_settings(a.chains, a.steps, a.seed);
    let ann_abs = std::fs::canonicalize(&ann_path)?;
    let dir = a.out.join("run");
    let seeds = vec![seed_pair];
    let meta = new_meta(
        &ann_abs,
        json!({"demo": format!("the couple at frame {SEED_FRAME} (t = 1 s)")}),
        &settings,
        &seeds,
    );
    let n_ann: usize = seqs.iter().map(|s| s.frames.len()).sum();
    eprintln!(
        "demo: {n_ann} annotations in {} clips; sampling {} chains x {} steps (sampler v3, \
         lifted starts) ...",
        seqs.len(),
        settings.chains,
        settings.steps
    );
    let outcome = run_job(
        Job {
            dir: dir.clone(),
            meta,
            settings: settings.clone(),
            start: Start::New,
            seeds,
            annotations: ann_abs,
            interrupt_after_blocks: None,
            lock: None,
        },
        Report::default(),
    )?;
    if !outcome.complete {
        return Err(crate::commands::sample::Interrupted(dir).into());
    }
    let sampled_s = t0.elapsed().as_secs_f64();

    let kb = KnowledgeBase::new(&seqs)?;
    let draws = read_draws(&dir, &kb)?;
    let cov = coverage_figures(&truth, &seed_pair, &draws);
    write_coverage_png(&a.out.join("coverage.png"), &cov)?;
    write_travel_png(&a.out.join("travel.png"), &seed_pair, &draws, a.chains)?;
    let picks = farthest_picks(&seed_pair, &draws, PICTURED);
    let rows: Vec<_> = picks
        .iter()
        .filter_map(|&i| {
            let d = &draws[i];
            let label = format!("chain {}, step {}", d.chain, d.step);
            nearest_row(&kb, &d.pair, &[d.view], 3, label)
        })
        .collect();
    write_sheet(&a.out.join("samples.png"), &rows)?;
    let apart = min_apart(&picks, &draws);

    let m = read_meta(&dir)?;
    let summary = summary_md(&SummaryInputs {
        meta: &m,
        settings: &settings,
        seed: a.seed,
        annotations: n_ann,
        clips: seqs.len(),
        cov: &cov,
        pictured: picks.len(),
        apart,
        sampled_s,
        total_s: t0.elapsed().as_secs_f64(),
    });
    write_atomic(&a.out.join("summary.md"), summary.as_bytes())?;
    let last = cov.gaps.last().map(|g| g.1);
    eprintln!(
        "demo: done in {:.1} s; gap closed {}; see {}",
        t0.elapsed().as_secs_f64(),
        last.map_or("n/a".into(), |g| format!(
            "{:.2} [{:.2}, {:.2}]",
            g.gap, g.lo, g.hi
        )),
        a.out.join("summary.md").display(),
    );
    Ok(())
}

/// The demo's sampling: `pairlift sample`'s default (sampler v3: the latent target and its
/// moves), its chains started at the seed and at lifts of annotations spread over the clips
/// (`--lifted-starts`) and a depth reflection proposed every step (`--reflect-every 1`): what
/// closed the most of the gap on the demo in its time (docs/demo.md).
pub fn demo_settings(chains: usize, steps: u64, seed: u64) -> SampleSettings {
    let mut s = SampleSettings {
        chains,
        steps,
        block: 100,
        seed,
        ..SampleSettings::latent_target()
    };
    s.jump.lifted_starts = true;
    s.latent.jump_lifts = chains.saturating_sub(1).max(1);
    s.latent.reflect_every = 1;
    s
}

/// Every committed draw with its chain, its chain's step, its annotation's frame and its view.
fn read_draws(dir: &Path, kb: &KnowledgeBase) -> Result<Vec<Draw>> {
    let mut draws: Vec<Draw> = Vec::new();
    let mut steps: Vec<u64> = Vec::new();
    for_each_sample(dir, |chain, j| {
        if steps.len() <= chain {
            steps.resize(chain + 1, 0);
        }
        steps[chain] += 1;
        draws.push(Draw {
            chain,
            step: steps[chain],
            pair: PosePair::from_stored(j),
            frame: 0,
            view: View::new(0.0, std::f64::consts::FRAC_PI_2),
        });
    })?;
    let mut k = 0;
    let latent = crate::shard::for_each_latent_row(dir, |r| {
        if let (Some(l), Some(d)) = (&r.latent, draws.get_mut(k)) {
            d.frame = kb.entries().get(l.annotation).map_or(l.frame, |e| e.frame);
            d.view = l.view;
        }
        k += 1;
    })?;
    anyhow::ensure!(
        latent && k == draws.len(),
        "{}: the demo's run is of the latent target, one samples.csv row a draw",
        dir.display()
    );
    Ok(draws)
}

/// Coverage of the truth under D_C, and the gap closed, at sample counts spread over the run.
struct CoverageFigures {
    /// C(G, {s0}): the seed's coverage of the truth (its mean D_C to the true pairs).
    seed: f64,
    /// (samples drawn, C(G, S)) at each count.
    coverage: Vec<(usize, f64)>,
    /// (samples drawn, gap closed with its interval) at each count.
    gaps: Vec<(usize, Gap)>,
}

fn coverage_figures(truth: &[PosePair], seed: &PosePair, draws: &[Draw]) -> CoverageFigures {
    let metric = Metric::Cartesian;
    let n = draws.len();
    let mut at: Vec<usize> = [10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000, 20_000]
        .into_iter()
        .filter(|&k| k < n)
        .collect();
    at.push(n);
    let g = Set::new(metric, truth);
    let s0 = minima(metric, &g, &Set::new(metric, &[*seed]), &[1]).per_g(0);
    // Perfect lifting recovers the truth itself: every minimum is 0.
    let o = vec![0.0; truth.len()];
    let samples: Vec<PosePair> = draws.iter().map(|d| d.pair).collect();
    let s = minima(metric, &g, &Set::new(metric, &samples), &at);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let last = at.len() - 1;
    CoverageFigures {
        seed: mean(&s0),
        coverage: at
            .iter()
            .enumerate()
            .map(|(k, &a)| (a, mean(&s.per_g(k))))
            .collect(),
        gaps: at
            .iter()
            .enumerate()
            .map(|(k, &a)| {
                let reps = if k == last { REPLICATES } else { 0 };
                (a, gap_closed(&s0, &s.per_g(k), &o, reps))
            })
            .collect(),
    }
}

fn write_coverage_png(path: &Path, c: &CoverageFigures) -> Result<()> {
    let flat = |y: f64| -> Vec<(f64, f64)> {
        let x1 = c.coverage.last().map_or(10.0, |p| p.0 as f64);
        let x0 = c.coverage.first().map_or(1.0, |p| p.0 as f64);
        vec![(x0, y), (x1, y)]
    };
    let line = |label: &str, colour, dashed, points| Series {
        label: label.into(),
        colour,
        dashed,
        points,
    };
    let panels = [
        Panel {
            title: "Coverage of the demo's truth".into(),
            y_label: "mean D_C to the nearest sample (m)".into(),
            series: vec![
                line(
                    "samples",
                    (31, 119, 180),
                    false,
                    c.coverage.iter().map(|p| (p.0 as f64, p.1)).collect(),
                ),
                line("the seed", (90, 90, 90), true, flat(c.seed)),
                line("perfect lifting", (44, 160, 44), true, flat(0.0)),
            ],
        },
        Panel {
            title: "Gap closed".into(),
            y_label: "gap closed, seed 0 to perfect lifting 1".into(),
            series: vec![
                line(
                    "samples",
                    (31, 119, 180),
                    false,
                    c.gaps.iter().map(|p| (p.0 as f64, p.1.gap)).collect(),
                ),
                line("the seed", (90, 90, 90), true, flat(0.0)),
                line("perfect lifting", (44, 160, 44), true, flat(1.0)),
            ],
        },
    ];
    write_lines(path, &panels, "samples drawn", true)?;
    Ok(())
}

/// Each chain's D_C distance from the seed, and the frame of the routine its annotation shows,
/// against its step (at most 400 points a chain, at most 10 chains).
fn write_travel_png(path: &Path, seed: &PosePair, draws: &[Draw], chains: usize) -> Result<()> {
    let per_chain = draws.iter().filter(|d| d.chain == 0).count().max(1);
    let every = per_chain.div_ceil(400).max(1) as u64;
    let mut dist: Vec<Vec<(f64, f64)>> = vec![Vec::new(); chains];
    let mut when: Vec<Vec<(f64, f64)>> = vec![Vec::new(); chains];
    for d in draws
        .iter()
        .filter(|d| d.step.is_multiple_of(every) || d.step == 1)
    {
        if let (Some(x), Some(y)) = (dist.get_mut(d.chain), when.get_mut(d.chain)) {
            x.push((d.step as f64, d_c(seed, &d.pair)));
            y.push((d.step as f64, d.frame as f64 / pairlift_core::demo::FPS));
        }
    }
    // At most 10 chains drawn, spread over the run's (chain 0, the seed's, first).
    let shown = chains.div_ceil(PALETTE.len()).max(1);
    let series = |v: Vec<Vec<(f64, f64)>>| -> Vec<Series> {
        v.into_iter()
            .enumerate()
            .filter(|(c, _)| c % shown == 0)
            .map(|(c, points)| Series {
                label: if c == 0 {
                    "chain 0 (the seed)".into()
                } else {
                    format!("chain {c}")
                },
                colour: PALETTE[(c / shown) % PALETTE.len()],
                dashed: false,
                points,
            })
            .collect()
    };
    let panels = [
        Panel {
            title: "Each chain's distance from the seed".into(),
            y_label: "D_C from the seed (m)".into(),
            series: series(dist),
        },
        Panel {
            title: "What each chain explains".into(),
            y_label: "its annotation's time in the routine (s)".into(),
            series: series(when),
        },
    ];
    write_lines(path, &panels, "step", false)?;
    Ok(())
}

/// `k` draws picked farthest apart in D_C (of each chain's every n-th, at most 2,000 looked at): each
/// the draw farthest from the seed and the draws picked before it, from a chain not yet picked
/// while there is one (a chain's own draws differ mostly in depth, which a picture hides).
fn farthest_picks(seed: &PosePair, draws: &[Draw], k: usize) -> Vec<usize> {
    // Every chain's every so many steps (rows go step by step, chain by chain).
    let stride = draws.len().div_ceil(2000).max(1) as u64;
    let pool: Vec<usize> = (0..draws.len())
        .filter(|&i| draws[i].step.is_multiple_of(stride))
        .collect();
    let mut near: Vec<f64> = pool.iter().map(|&i| d_c(seed, &draws[i].pair)).collect();
    let mut picks: Vec<usize> = Vec::new();
    while picks.len() < k.min(pool.len()) {
        let fresh = |p: usize| !picks.iter().any(|&q| draws[q].chain == draws[p].chain);
        let any_fresh = pool.iter().any(|&p| fresh(p));
        let (j, _) = near
            .iter()
            .enumerate()
            .filter(|(j, _)| !any_fresh || fresh(pool[*j]))
            .fold(
                (0, f64::NEG_INFINITY),
                |b, (j, &d)| {
                    if d > b.1 { (j, d) } else { b }
                },
            );
        let i = pool[j];
        picks.push(i);
        for (n, &p) in near.iter_mut().zip(&pool) {
            *n = n.min(d_c(&draws[i].pair, &draws[p].pair));
        }
    }
    picks
}

/// The least D_C between two of the picked draws.
fn min_apart(picks: &[usize], draws: &[Draw]) -> f64 {
    let mut m = f64::INFINITY;
    for (x, &i) in picks.iter().enumerate() {
        for &j in &picks[x + 1..] {
            m = m.min(d_c(&draws[i].pair, &draws[j].pair));
        }
    }
    m
}

struct SummaryInputs<'a> {
    meta: &'a RunMeta,
    settings: &'a SampleSettings,
    seed: u64,
    annotations: usize,
    clips: usize,
    cov: &'a CoverageFigures,
    pictured: usize,
    apart: f64,
    sampled_s: f64,
    total_s: f64,
}

fn summary_md(s: &SummaryInputs) -> String {
    let m = s.meta;
    let last = s.cov.gaps.last().map(|g| g.1);
    let gap = last.map_or("n/a".into(), |g| {
        format!("**{:.2}** [{:.2}, {:.2}]", g.gap, g.lo, g.hi)
    });
    let mut diag = String::new();
    let mut worst: f64 = 0.0;
    if let Some(d) = &m.diagnostics {
        for (name, x) in &d.summaries {
            worst = worst.max(x.rhat);
            diag += &format!("| {name} | {:.3} | {:.0} |\n", x.rhat, x.bulk_ess);
        }
    }
    // Each move's proposals and acceptances over every chain.
    let mut moves: Vec<(String, u64, u64)> = Vec::new();
    for c in &m.chains {
        for mv in &c.moves {
            match moves.iter_mut().find(|x| x.0 == mv.name) {
                Some(x) => {
                    x.1 += mv.proposed;
                    x.2 += mv.accepted;
                }
                None => moves.push((mv.name.clone(), mv.proposed, mv.accepted)),
            }
        }
    }
    let moves: String = moves
        .iter()
        .filter(|x| x.1 > 0)
        .map(|(n, p, a)| format!("| {n} | {p} | {a} | {:.3} |\n", *a as f64 / *p as f64))
        .collect();
    let mixing = if worst < 1.1 {
        "The chains mixed (every rank R-hat below 1.1).".to_string()
    } else {
        format!(
            "**The chains have not mixed** (worst rank R-hat {worst:.2}, against 1.1): each \
             stays near the annotations of its start, so their samples differ by chain. Their \
             union is what covers the routine; no move of sampler v3 yet carries a chain from \
             one figure of the dance to another (docs/demo.md)."
        )
    };
    let draws_per_s = m.samples as f64 / s.sampled_s.max(1e-9);
    format!(
        "# pairlift demo\n\n\
         A procedural couple dances a 10 s salsa-like routine: a basic step in closed hold, an \
         underarm turn, an open break with free arms raised, a dip. It is seen in {clips} clips \
         of 1 s from random views, with a detector's faults (2 px noise on every point, a wrist \
         or an ankle missed for a few frames in each clip): {ann} annotations. The seed is the \
         couple at t = 1 s; the routine's true pose-pairs lie {seedcov:.3} m (mean D_C) from it.\n\n\
         Sampled with sampler v3 (`pairlift sample`'s default: the latent-annotation target, SPEC \
         6b, and its moves), {chains} chains x {steps} steps (after {warm} warm-up steps), chain 0 \
         at the seed and the others at lifts of annotations spread over the clips \
         (`--lifted-starts`), a depth reflection proposed every step (`--reflect-every 1`); random \
         seed {seed}.\n\n\
         | figure | value |\n|---|---|\n\
         | samples | {samples} |\n\
         | gap closed (D_C, seed 0, perfect lifting 1), 95 % interval | {gap} |\n\
         | coverage of the truth by the samples (mean D_C) | {cov:.3} m (the seed: {seedcov:.3} m) |\n\
         | pictured samples, least D_C between two | {pictured}, {apart:.3} m |\n\
         | draws/s (start-up included) | {dps:.0} |\n\
         | wall time: sampling, whole demo | {ss:.1} s, {ts:.1} s |\n\n\
         {mixing}\n\n\
         | summary | rank R-hat | bulk ESS |\n|---|---|---|\n{diag}\n\
         | move | proposed | accepted | acceptance |\n|---|---|---|---|\n{moves}\n\
         ![coverage](coverage.png)\n\n\
         Coverage of the truth (lower is better) and the gap closed against samples drawn (the \
         run's first N, every chain's first N / {chains} steps), the seed and perfect lifting as \
         reference lines.\n\n\
         ![travel](travel.png)\n\n\
         Each chain's D_C distance from the seed, and the time in the routine of the annotation \
         it explains, against its step (at most 10 chains drawn, spread over the run's).\n\n\
         ![samples](samples.png)\n\n\
         Samples picked farthest apart in D_C, each (white; person A blue, B red) under the view \
         of its draw, beside the three annotations nearest it in d_I (grey).\n\n\
         ## Next\n\n\
         - `pairlift view --run run` shows the samples in 3D in a browser.\n\
         - `pairlift convert --run run --bvh samples.bvh` writes them for Blender or Maya.\n\
         - `pairlift sample --annotations annotations.json --seeds seed.json --out my-run` samples \
         with the defaults, one chain at the seed.\n",
        clips = s.clips,
        ann = s.annotations,
        seedcov = s.cov.seed,
        chains = s.settings.chains,
        steps = s.settings.steps,
        warm = s.settings.warmup,
        seed = s.seed,
        samples = m.samples,
        cov = s.cov.coverage.last().map_or(f64::NAN, |c| c.1),
        pictured = s.pictured,
        apart = s.apart,
        dps = draws_per_s,
        ss = s.sampled_s,
        ts = s.total_s,
    )
}
