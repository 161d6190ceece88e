//! The salsa report: the measured results as Markdown tables, with the pictures and the facts
//! needed to reproduce them (command, machine, revision, time).

use pairlift_core::likelihood::DissimilarityKind;
use pairlift_eval::gap::Gap;
use serde::Serialize;
use std::fmt::Write;
use std::path::Path;

/// One sampled density.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Density {
    /// Its folder name.
    pub key: &'static str,
    pub label: &'static str,
    pub colour: (u8, u8, u8),
    /// `None`: prior only.
    pub dissimilarity: Option<DissimilarityKind>,
    /// The velocity-biased proposal (else the unbiased Gaussian).
    pub velocity: bool,
}

/// What was measured of one run.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub density: Density,
    pub prefixes: Vec<usize>,
    /// Per metric name, coverage at each prefix.
    pub coverage: Vec<(String, Vec<f64>)>,
    pub coverage_seconds: f64,
    /// Mean, median and 90th percentile of the best d_I to the annotations.
    pub plausibility: (f64, f64, f64),
    pub acceptance: f64,
    pub steps_per_s: f64,
    pub seconds: f64,
    /// Rank R-hat (split R-hat for format-1 runs) and bulk ESS of the pelvis-pelvis distance.
    pub rhat: f64,
    pub ess: f64,
    /// Mean and largest D_C from the seed (metres, aligned) over the plausibility samples.
    pub spread: (f64, f64),
    /// The sample counts of `gap` (the tables').
    pub gap_at: Vec<usize>,
    /// Per metric name, the gap closed at each of `gap_at`.
    pub gap: Vec<(String, Vec<Gap>)>,
}

impl RunResult {
    /// Coverage under `metric` at `n` samples.
    pub fn at(&self, metric: &str, n: usize) -> f64 {
        let i = self.prefixes.iter().position(|p| *p == n);
        match (self.coverage.iter().find(|c| c.0 == metric), i) {
            (Some(c), Some(i)) => c.1[i],
            _ => f64::NAN,
        }
    }

    /// The gap closed under `metric` at `n` samples.
    pub fn gap_at(&self, metric: &str, n: usize) -> Option<Gap> {
        let i = self.gap_at.iter().position(|p| *p == n)?;
        self.gap.iter().find(|g| g.0 == metric)?.1.get(i).copied()
    }
}

/// One protocol's results.
#[derive(Clone, Debug, Serialize)]
pub struct ProtocolResult {
    pub name: String,
    pub kb_takes: Vec<String>,
    pub gt_takes: Vec<String>,
    pub annotations: usize,
    pub ground_truth: usize,
    /// Plausibility of the ground truth itself (mean, median): the reference.
    pub gt_plausibility: (f64, f64, f64),
    /// Coverage by the seed alone, per metric: where every density starts.
    pub seed_coverage: Vec<(String, f64)>,
    /// The oracle set's size: the true 3D pose-pair behind each annotation.
    pub oracle_pairs: usize,
    /// Coverage by the oracle set, per metric: perfect lifting of every annotation.
    pub oracle_coverage: Vec<(String, f64)>,
    /// Gap closed by the seed alone, per metric (0: the reference rows go through the same
    /// function as the runs).
    pub seed_gap: Vec<(String, Gap)>,
    /// Gap closed by the oracle set itself, per metric (1).
    pub oracle_gap: Vec<(String, Gap)>,
    pub runs: Vec<RunResult>,
}

/// Everything the report shows.
#[derive(Clone, Debug, Serialize)]
pub struct Results {
    pub command: String,
    pub quick: bool,
    pub seed: u64,
    pub seed_take: String,
    pub seed_frame: usize,
    pub chains: usize,
    pub views: usize,
    pub samples: usize,
    pub at: Vec<usize>,
    pub clips: usize,
    pub clip_len: usize,
    pub plausibility_samples: usize,
    pub plausibility_views: usize,
    /// Bootstrap replicates of the gap closed's intervals.
    pub bootstrap: usize,
    pub mds_explained: f64,
    pub mds_gt: usize,
    pub mds_samples: usize,
    pub protocols: Vec<ProtocolResult>,
    /// (caption, file beside the report).
    pub pictures: Vec<(String, String)>,
    pub seconds: f64,
}

/// 1000 -> "1k", 100000 -> "100k", 600 -> "600".
pub fn count(n: usize) -> String {
    if n >= 1000 && n.is_multiple_of(1000) {
        format!("{}k", n / 1000)
    } else {
        n.to_string()
    }
}

/// CPU model, cores and memory, from /proc (Linux); "unknown" elsewhere.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let mem = std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("MemTotal"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|k| k.parse::<f64>().ok())
        })
        .map(|kb| format!("{:.0} GiB", kb / 1048576.0))
        .unwrap_or_else(|| "unknown memory".into());
    format!("{cpu}, {cores} cores, {mem}")
}

/// The source revision this binary was built from (embedded by build.rs; `-dirty` with
/// uncommitted changes at build time).
pub fn revision() -> String {
    env!("PAIRLIFT_REVISION").to_string()
}

const METRICS: [&str; 3] = ["D_I3", "D_C", "D_S"];

fn f(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.4}")
    } else {
        "-".into()
    }
}

/// A gap closed and its interval, "0.123 [0.045, 0.210]"; "-" where undefined.
fn fg(g: Option<Gap>) -> String {
    let three = |x: f64| {
        if x.is_finite() {
            // No "-0.000" for a gap of zero.
            format!("{:.3}", if x == 0.0 { 0.0 } else { x })
        } else {
            "-".into()
        }
    };
    match g {
        Some(g) if g.gap.is_finite() => {
            format!("{} [{}, {}]", three(g.gap), three(g.lo), three(g.hi))
        }
        _ => "-".into(),
    }
}

/// The value of `metric` in a per-metric list.
fn of<T: Copy>(v: &[(String, T)], metric: &str) -> Option<T> {
    v.iter().find(|c| c.0 == metric).map(|c| c.1)
}

/// The main four densities (the ablation's run is shown in its own table).
fn main_runs(p: &ProtocolResult) -> impl Iterator<Item = &RunResult> {
    p.runs
        .iter()
        .filter(|r| r.density.velocity || r.density.dissimilarity.is_none())
}

/// Which density covers best under each metric at `n`, and whether that is the paper's.
fn ordering(p: &ProtocolResult, n: usize) -> String {
    let mut s = String::new();
    for m in METRICS {
        let mut v: Vec<(&str, f64)> = main_runs(p)
            .map(|r| (r.density.label, r.at(m, n)))
            .collect();
        v.sort_by(|a, b| a.1.total_cmp(&b.1));
        let order: Vec<String> = v.iter().map(|(l, c)| format!("{l} {}", f(*c))).collect();
        let ic_best = v.first().is_some_and(|x| x.0 == "interaction coord.");
        let prior_last = v.last().is_some_and(|x| x.0 == "prior only");
        let _ = writeln!(
            s,
            "- {m} at {}: {} -- interaction coordinates {}, prior only {}.",
            count(n),
            order.join(" < "),
            if ic_best {
                "best (as the paper)"
            } else {
                "NOT best (the paper has it best)"
            },
            if prior_last { "worst" } else { "not worst" }
        );
    }
    s
}

/// The report as Markdown; `notes` (hand-written) is included as its discussion where given.
pub fn render(r: &Results, machine: &str, revision: &str, notes: Option<&str>) -> String {
    let mut s = String::new();
    let w = &mut s;
    head_section(w, r, machine, revision);
    setup_section(w, r);
    coverage_section(w, r);
    gap_section(w, r);
    plausibility_section(w, r);
    proposal_section(w, r);
    runs_section(w, r);
    pictures_section(w, r);
    if let Some(n) = notes {
        let _ = writeln!(w, "## Discussion\n\n{}", n.trim_end());
    }
    s
}

/// The title, how to regenerate the report, and what made it (version, revision, machine, time).
fn head_section(w: &mut String, r: &Results, machine: &str, revision: &str) {
    let _ = writeln!(w, "# Salsa evaluation: coverage, plausibility, ablation\n");
    let _ = writeln!(w, "Regenerate with:\n\n```\n{}\n```\n", r.command);
    if r.quick {
        let _ = writeln!(
            w,
            "**This is the quick version (`--quick`, for CI): its sizes are too small for its numbers to mean anything.**\n"
        );
    }
    let runs = r.protocols.iter().flat_map(|p| &p.runs);
    let sampling: f64 = runs.clone().map(|run| run.seconds).sum();
    let measuring: f64 = runs.map(|run| run.coverage_seconds).sum();
    let _ = writeln!(
        w,
        "Made by pairlift {} at git revision `{revision}` on {machine}. Sampling took {sampling:.0} s \
         and measuring coverage {measuring:.0} s of wall time in all (the Runs table, as recorded \
         when each was done); the command that wrote this report took {:.0} s, reusing what the \
         work folder already held.\n",
        env!("CARGO_PKG_VERSION"),
        r.seconds
    );
}

/// The sampler's settings (paper sec. 6) and each protocol's knowledge base and ground truth.
fn setup_section(w: &mut String, r: &Results) {
    let _ = writeln!(
        w,
        "Setup (paper sec. 6): every chain starts from salsa take {} frame {}. {} chains a density, \
         {} samples in all (every step after a {}-step warm-up kept), m = {} view samples a \
         chain (auxiliary variables that move with it, sampler v2), sigma_l = 0.01, c = 100, f0 \
         from the seed's best view with a margin of {} in d_I, random seed {}. Each protocol's knowledge base is {} clips of {} frames, each clip \
         under one random camera; coverage is measured over the protocol's {} ground-truth pose-pairs, \
         evenly subsampled from the close frames (pelvises within 1 m) of its ground-truth takes.\n",
        r.seed_take,
        r.seed_frame,
        r.chains,
        r.samples,
        pairlift_core::sampler::run::SampleSettings::default().warmup,
        r.views,
        pairlift_core::sampler::run::REFERENCE_MARGIN,
        r.seed,
        r.clips,
        r.clip_len,
        r.protocols.first().map(|p| p.ground_truth).unwrap_or(0)
    );
    for p in &r.protocols {
        let _ = writeln!(
            w,
            "- **{}**: knowledge base ({} annotations) from takes {}; ground truth from takes {}.",
            p.name,
            p.annotations,
            p.kb_takes.join(","),
            p.gt_takes.join(",")
        );
    }
    let _ = writeln!(w);
}

/// A table's head and rule: the leading columns, then one column a metric and sample count.
fn metric_table_head(w: &mut String, head: &str, rule: &str, at: &[usize]) {
    let mut head = head.to_string();
    let mut rule = rule.to_string();
    for m in METRICS {
        for n in at {
            let _ = write!(head, " {m} {} |", count(*n));
            rule.push_str("---:|");
        }
    }
    let _ = writeln!(w, "{head}\n{rule}");
}

/// Coverage (eq. 13) of each protocol's references and runs, the ordering, and its pictures.
fn coverage_section(w: &mut String, r: &Results) {
    let _ = writeln!(
        w,
        "## Coverage (eq. 13: mean distance from each ground-truth pair to its nearest sample; lower is better)\n"
    );
    for p in &r.protocols {
        coverage_table(w, r, p);
    }
    for (caption, file) in r.pictures.iter().filter(|p| p.1.contains("coverage")) {
        let _ = writeln!(w, "![{caption}]({file})\n\n*{caption}.*\n");
    }
}

/// One protocol's coverage table (the seed and the oracle set first), then which density is best.
fn coverage_table(w: &mut String, r: &Results, p: &ProtocolResult) {
    let _ = writeln!(w, "### {} protocol\n", p.name);
    metric_table_head(w, "| density |", "|---|", &r.at);
    for (label, refs) in [
        ("*the seed alone*", &p.seed_coverage),
        ("*oracle set (perfect lifting)*", &p.oracle_coverage),
    ] {
        let mut row = format!("| {label} |");
        for m in METRICS {
            let c = of(refs, m).unwrap_or(f64::NAN);
            for _ in &r.at {
                let _ = write!(row, " {} |", f(c));
            }
        }
        let _ = writeln!(w, "{row}");
    }
    for run in &p.runs {
        let mut row = format!("| {} |", run.density.label);
        for m in METRICS {
            for n in &r.at {
                let _ = write!(row, " {} |", f(run.at(m, *n)));
            }
        }
        let _ = writeln!(w, "{row}");
    }
    let _ = writeln!(w);
    if let Some(n) = r.at.last() {
        let _ = writeln!(w, "{}", ordering(p, *n));
    }
}

/// Plausibility: the best d_I of each run's samples to the annotations, the ground truth's first.
fn plausibility_section(w: &mut String, r: &Results) {
    let _ = writeln!(
        w,
        "## Plausibility (best d_I of a run's samples to the annotations; lower is more plausible)\n\n\
         For {} samples evenly spread over each run: the least d_I between any of their projections \
         under {} views (drawn once from the knowledge base's view KDE) and any annotation. The \
         ground truth's own value is the reference: a run whose 90th percentile is no higher than \
         the ground truth's has no more implausible tail than real pairs.\n",
        r.plausibility_samples, r.plausibility_views
    );
    let _ = writeln!(
        w,
        "| protocol | density | mean | median | 90th percentile |\n|---|---|---:|---:|---:|"
    );
    for p in &r.protocols {
        let _ = writeln!(
            w,
            "| {} | *ground truth* | {} | {} | {} |",
            p.name,
            f(p.gt_plausibility.0),
            f(p.gt_plausibility.1),
            f(p.gt_plausibility.2)
        );
        for run in &p.runs {
            let _ = writeln!(
                w,
                "| {} | {} | {} | {} | {} |",
                p.name,
                run.density.label,
                f(run.plausibility.0),
                f(run.plausibility.1),
                f(run.plausibility.2)
            );
        }
    }
    let _ = writeln!(w);
}

/// The ablation (paper Figs. 6-7): velocity-biased vs unbiased proposal in the first protocol.
fn proposal_section(w: &mut String, r: &Results) {
    let Some(p) = r.protocols.first() else {
        return;
    };
    let n = r.at.last().copied().unwrap_or(r.samples);
    let _ = writeln!(
        w,
        "## Velocity-biased vs unbiased proposal (paper Figs. 6-7; {} protocol, interaction coordinates)\n",
        p.name
    );
    let _ = writeln!(
        w,
        "| proposal | acceptance | D_C from the seed, mean / max (m) | plausibility mean | D_I3 {n} | D_C {n} | D_S {n} |\n|---|---:|---:|---:|---:|---:|---:|",
        n = count(n)
    );
    for run in p
        .runs
        .iter()
        .filter(|r| r.density.dissimilarity == Some(DissimilarityKind::InteractionCoordinates))
    {
        let _ = writeln!(
            w,
            "| {} | {:.3} | {:.3} / {:.3} | {} | {} | {} | {} |",
            if run.density.velocity {
                "velocity-biased (eq. 12, scale 0.1)"
            } else {
                "unbiased Gaussian"
            },
            run.acceptance,
            run.spread.0,
            run.spread.1,
            f(run.plausibility.0),
            f(run.at("D_I3", n)),
            f(run.at("D_C", n)),
            f(run.at("D_S", n))
        );
    }
    let _ = writeln!(w);
}

/// Each run's cost and convergence: wall time, speed, acceptance, spread, R-hat, ESS.
fn runs_section(w: &mut String, r: &Results) {
    let _ = writeln!(w, "## Runs\n");
    let _ = writeln!(
        w,
        "| protocol | density | wall s | steps/s | acceptance | D_C from the seed, mean (m) | R-hat (pelvis distance; rank, ArviZ's default) | bulk ESS | coverage s |\n|---|---|---:|---:|---:|---:|---:|---:|---:|"
    );
    for p in &r.protocols {
        for run in &p.runs {
            let _ = writeln!(
                w,
                "| {} | {} | {:.0} | {:.1} | {:.3} | {:.3} | {:.2} | {:.1} | {:.0} |",
                p.name,
                run.density.label,
                run.seconds,
                run.steps_per_s,
                run.acceptance,
                run.spread.0,
                run.rhat,
                run.ess,
                run.coverage_seconds
            );
        }
    }
    let _ = writeln!(w);
}

/// The pictures other than coverage's, after how the MDS embedding is made.
fn pictures_section(w: &mut String, r: &Results) {
    let _ = writeln!(
        w,
        "## Pictures\n\nMDS: classical MDS of the symmetrised D_I3 between {} ground-truth pairs, {} samples \
         of each density at each sample count (evenly spread over the first N), and the seed; one embedding \
         for all panels (its two axes carry {:.0} % of the positive spectrum).\n",
        r.mds_gt,
        r.mds_samples,
        100.0 * r.mds_explained
    );
    for (caption, file) in r.pictures.iter().filter(|p| !p.1.contains("coverage")) {
        let _ = writeln!(w, "![{caption}]({file})\n\n*{caption}.*\n");
    }
}

/// The gap closed (SPEC 8) of every run, with how its interval is made.
fn gap_section(w: &mut String, r: &Results) {
    let _ = writeln!(
        w,
        "## Gap closed (SPEC 8: how far from the seed towards perfect lifting of every annotation; higher is better)\n\n\
         gap(S) = (C(G, {{s0}}) - C(G, S)) / (C(G, {{s0}}) - C(G, O)), with C the coverage above, s0 the \
         seed and O the oracle set: the true 3D pose-pairs behind the protocol's annotations ({}), which \
         the sampler never sees. 0: no better than the seed alone; 1: as good as perfect lifting of every \
         annotation (a reference, not a ceiling). Both reference rows are computed by the same function \
         as the densities.\n\n\
         In brackets, a 95 % percentile bootstrap interval over G: each of {} replicates draws the \
         protocol's {} ground-truth pairs with replacement and re-averages the three per-pair nearest \
         distances (to the samples, to the seed and to the oracle set, each measured once) at the same \
         draws; the interval runs from the 2.5th to the 97.5th percentile of the replicates' gaps. The \
         draws come from a fixed random seed, the same for every density and metric of a protocol. The \
         interval shows how much the figure depends on which ground-truth pairs were chosen, not how \
         much it varies between sampler seeds; and as every density is measured on the same pairs, two \
         densities' intervals overlapping is not by itself a test of their difference.\n",
        r.protocols
            .iter()
            .map(|p| format!("{}: {}", p.name, p.oracle_pairs))
            .collect::<Vec<_>>()
            .join(", "),
        r.bootstrap,
        r.protocols.first().map(|p| p.ground_truth).unwrap_or(0)
    );
    metric_table_head(w, "| protocol | density |", "|---|---|", &r.at);
    for p in &r.protocols {
        for (label, refs) in [
            ("*the seed alone*", &p.seed_gap),
            ("*oracle set (perfect lifting)*", &p.oracle_gap),
        ] {
            let mut row = format!("| {} | {label} |", p.name);
            for m in METRICS {
                for _ in &r.at {
                    let _ = write!(row, " {} |", fg(of(refs, m)));
                }
            }
            let _ = writeln!(w, "{row}");
        }
        for run in &p.runs {
            let mut row = format!("| {} | {} |", p.name, run.density.label);
            for m in METRICS {
                for n in &r.at {
                    let _ = write!(row, " {} |", fg(run.gap_at(m, *n)));
                }
            }
            let _ = writeln!(w, "{row}");
        }
    }
    let _ = writeln!(w);
}

/// The discussion kept beside the report (`STEM-notes.md`), if there is one.
pub fn notes_for(report: &Path) -> Option<String> {
    let stem = report.file_stem()?.to_string_lossy().to_string();
    std::fs::read_to_string(report.with_file_name(format!("{stem}-notes.md"))).ok()
}
