//! `pairlift complete eval`: held-out pose-pairs rendered under random views, joints hidden
//! synthetically (an arm, the contact region, k random), completed by each method, and the
//! error on the hidden joints reported (docs/results/completion.md).

use crate::completion2d::{CompleteScratch, CompleteSettings, nearest_placed, placed};
use crate::completion3d::{Candidates, complete, nearest_seen};
use crate::explain::{Database, open};
use anyhow::{Result, bail};
use glam::{DVec2, DVec3};
use pairlift_core::completion::{Similarity2, complete_2d, median_pair};
use pairlift_core::interaction::{ALL_SEEN, Seen, normalize_seen_scaled};
use pairlift_core::knowledge::{TORSO, pixels_to_camera};
use pairlift_core::lift::{LiftSettings, lift_seen};
use pairlift_core::skeleton::{NJ, NJ2, PosePair};
use pairlift_core::synth::{Pixels, realistic_view, render_clip};
use pairlift_eval::metrics::RigidSeen;
use pairlift_io::json::{read_posepairs, write_atomic};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde_json::json;
use std::fmt::Write as _;
use std::path::PathBuf;

/// The held-out completion table (docs/results/completion.md).
/// --frames by default (all of a smaller TRUTH; a larger --frames than TRUTH holds is refused).
const DEFAULT_FRAMES: usize = 200;

#[derive(clap::Args)]
#[command(after_help = "Example (the table of docs/results/completion.md):
  pairlift complete eval --run held-out-run --prior-run prior-run \\
      --truth held-out/data/ground_truth.json --frames 200 --report docs/results/completion.md

TRUTH is pairlift.posepairs3d: pose-pairs of takes the run's knowledge base did not see. Each
is rendered under a random realistic view (SPEC 4; 400 px a metre), then every occlusion kind
hides joints of it and every method fills them in.")]
pub struct Args {
    /// The run whose samples complete (its knowledge base must not hold the truth's takes).
    #[arg(long)]
    run: PathBuf,
    /// A prior-only run (`pairlift sample --prior-only`) for the prior-only row.
    #[arg(long)]
    prior_run: Option<PathBuf>,
    /// Held-out 3D pose-pairs (pairlift.posepairs3d).
    #[arg(long)]
    truth: PathBuf,
    /// Pose-pairs taken from TRUTH, evenly spread.
    #[arg(long, default_value_t = DEFAULT_FRAMES, value_parser = crate::commands::cli::args::count::<usize>)]
    frames: usize,
    /// Seed of the views and the random occlusions.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Nearest samples of the paper's recipe.
    #[arg(long, default_value_t = pairlift_core::completion::NEAREST, value_parser = crate::commands::cli::args::count::<usize>)]
    nearest: usize,
    /// Width of the blending Gaussian, metres.
    #[arg(long, default_value_t = pairlift_core::completion::BLEND_SIGMA, value_parser = crate::commands::cli::args::positive)]
    blend_sigma: f64,
    /// Write the table as Markdown here.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Write every error as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Replace an existing --json file (--report is rewritten in place, as every report).
    #[arg(long)]
    force: bool,
}

/// The occlusion kinds of the table.
const KINDS: [&str; 5] = [
    "one arm",
    "contact region",
    "2 random",
    "4 random",
    "8 random",
];
/// The methods, in table order.
const METHODS: [&str; 5] = [
    "paper: median of nearest + blending",
    "median of nearest, no blending",
    "nearest sample alone",
    "lifting + IK on the seen joints",
    "prior-only run, paper's recipe",
];

/// The joints `kind` hides in `g` (truth, 3D); never a torso joint.
fn occlusion(kind: usize, g: &PosePair, rng: &mut rand_chacha::ChaCha8Rng) -> Seen {
    let limbs: Vec<usize> = (0..NJ2).filter(|k| !TORSO.contains(&(k % NJ))).collect();
    let mut seen = ALL_SEEN;
    match kind {
        0 => {
            // Elbow and wrist of one arm of one person (H36M: 12, 13 left; 15, 16 right).
            let p = rng.random_range(0..2usize);
            let side: [usize; 2] = if rng.random_bool(0.5) {
                [12, 13]
            } else {
                [15, 16]
            };
            for j in side {
                seen[p * NJ + j] = false;
            }
        }
        1 => {
            // The 4 limb joints nearest the other person.
            let mut near: Vec<(f64, usize)> = limbs
                .iter()
                .map(|&k| {
                    let other = if k < NJ { NJ..NJ2 } else { 0..NJ };
                    let d = other
                        .map(|o| (g.0[k] - g.0[o]).length())
                        .fold(f64::INFINITY, f64::min);
                    (d, k)
                })
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for (_, k) in &near[..4] {
                seen[*k] = false;
            }
        }
        _ => {
            let k = [2, 4, 8][kind - 2];
            while seen.iter().filter(|s| !**s).count() < k {
                seen[limbs[rng.random_range(0..limbs.len())]] = false;
            }
        }
    }
    seen
}

/// One case: a truth pair's image and an occlusion of it.
struct Case {
    kind: usize,
    truth: PosePair,
    /// The image, camera plane (y up), pixels.
    image: [DVec2; NJ2],
    seen: Seen,
}

/// A method's answer: the 2D points (observation units) and the 3D pair; `None` = failed.
type Answer = Option<([DVec2; NJ2], PosePair)>;

/// Errors on the hidden joints: normalised units, pixels, metres (after the rigid alignment
/// of the answer onto the truth on the seen joints).
fn errors(c: &Case, a: &([DVec2; NJ2], PosePair)) -> [f64; 3] {
    let hidden: Vec<usize> = (0..NJ2).filter(|k| !c.seen[*k]).collect();
    let unit = normalize_seen_scaled(&c.image, &c.seen).map_or(1.0, |(_, s)| s);
    let px = hidden
        .iter()
        .map(|&k| (a.0[k] - c.image[k]).length())
        .sum::<f64>()
        / hidden.len() as f64;
    let t = RigidSeen::fit(&c.truth, &a.1, &c.seen);
    let m = hidden
        .iter()
        .map(|&k| (c.truth.0[k] - t.apply(a.1.0[k])).length())
        .sum::<f64>()
        / hidden.len() as f64;
    [px / unit, px, m]
}

/// The hidden points of `image` read off a placed 3D pair by the similarity on the seen ones.
fn read_off(pair: &PosePair, obs: &[DVec2; NJ2], seen: &Seen) -> Answer {
    let im: [DVec2; NJ2] = pair.0.map(|p| p.truncate());
    let t = Similarity2::fit(obs, &im, seen)?;
    let pts = std::array::from_fn(|k| if seen[k] { obs[k] } else { t.invert(im[k]) });
    Some((pts, *pair))
}

/// The run-based answers for a case: paper, median without blending, nearest alone.
fn from_run(
    db: &Database,
    c: &Case,
    s: &CompleteSettings,
    buf: &mut CompleteScratch,
) -> [Answer; 3] {
    if nearest_placed(&db.samples, &db.index, &c.image, &c.seen, s, buf).is_none() {
        return [None, None, None];
    }
    let ps = placed(buf);
    let Some(median) = median_pair(ps) else {
        return [None, None, None];
    };
    let paper = complete_2d(&median, &c.image, &c.seen, s.sigma).map(|x| (x.points, x.pair));
    [
        paper,
        read_off(&median, &c.image, &c.seen),
        read_off(&ps[0], &c.image, &c.seen),
    ]
}

pub fn run(a: Args) -> Result<()> {
    // Every output place is checked before the evaluation's minutes of work.
    use crate::commands::cli::output;
    let mut inputs: Vec<(&str, &std::path::Path)> = vec![("--truth", &a.truth), ("--run", &a.run)];
    if let Some(p) = &a.prior_run {
        inputs.push(("--prior-run", p));
    }
    if let Some(p) = &a.report {
        output::check_report("--report", p)?;
        if output::resolved(p) == output::resolved(&a.truth) {
            bail!(
                "--report {}: this is the command's input (--truth): choose another --report",
                p.display()
            );
        }
    }
    if let Some(p) = &a.json {
        output::check("--json", p, &inputs, a.force)?;
        if let Some(r) = &a.report
            && output::resolved(p) == output::resolved(r)
        {
            bail!("--json and --report are the same file: give them different names");
        }
    }
    if let Some(p) = &a.prior_run {
        let m = pairlift_io::run::read_meta(p)
            .map_err(|e| anyhow::anyhow!("--prior-run {}: not a run folder: {e}", p.display()))?;
        if !m.settings.prior_only {
            bail!(
                "--prior-run {}: a run of the likelihood, not of the prior alone; the prior-only \
                 row needs a run of `pairlift sample --prior-only`",
                p.display()
            );
        }
    }
    let truth = read_posepairs(&a.truth)?;
    if truth.is_empty() {
        bail!("{}: no pose-pairs", a.truth.display());
    }
    crate::commands::cli::pair_check::check(&a.truth.display().to_string(), &truth)?;
    if a.frames > truth.len() && a.frames != DEFAULT_FRAMES {
        bail!(
            "--frames {} is more than the {} pose-pairs of {}: give at most {}",
            a.frames,
            truth.len(),
            a.truth.display(),
            truth.len()
        );
    }
    let n = a.frames.min(truth.len());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let mut cases = Vec::with_capacity(n * KINDS.len());
    for i in 0..n {
        let g = truth[i * truth.len() / n];
        let clip = render_clip(&[g], realistic_view(&mut rng), Pixels::default(), 0)
            .map_err(|e| anyhow::anyhow!("{}: pair #{i}: {e}", a.truth.display()))?;
        let image = pixels_to_camera(&clip.frames[0].persons);
        for kind in 0..KINDS.len() {
            let seen = occlusion(kind, &g, &mut rng);
            cases.push(Case {
                kind,
                truth: g,
                image,
                seen,
            });
        }
    }
    let (db, _) = open(&a.run, None)?;
    let prior_db = a
        .prior_run
        .as_ref()
        .map(|p| open(p, None))
        .transpose()?
        .map(|x| x.0);
    let s = CompleteSettings {
        nearest: a.nearest,
        sigma: a.blend_sigma,
        ..CompleteSettings::default()
    };
    let prior = crate::default_prior();
    let lift = LiftSettings::default();
    let t = std::time::Instant::now();
    let answers: Vec<[Answer; 5]> = cases
        .par_iter()
        .map_init(CompleteScratch::default, |buf, c| {
            let [paper, median, nearest] = from_run(&db, c, &s, buf);
            let lifted = lift_seen(&c.image, &c.seen, &prior, &lift, None)
                .ok()
                .and_then(|l| read_off(&l.pair, &c.image, &c.seen));
            let prior_only = prior_db.as_ref().and_then(|p| from_run(p, c, &s, buf)[0]);
            [paper, median, nearest, lifted, prior_only]
        })
        .collect();
    let secs = t.elapsed().as_secs_f64();
    let mut md = String::new();
    writeln!(
        md,
        "| occlusion | method | hidden joints | failed | 2D, normalised (median) | 2D, px (mean) | 2D, px (median) | 3D, m (mean) | 3D, m (median) |"
    )?;
    writeln!(md, "|---|---|---|---|---|---|---|---|---|")?;
    let mut all = Vec::new();
    for (kind, kname) in KINDS.iter().enumerate() {
        for (m, mname) in METHODS.iter().enumerate() {
            if m == 4 && prior_db.is_none() {
                continue;
            }
            let ours: Vec<(&Case, &Answer)> = cases
                .iter()
                .zip(&answers)
                .filter(|(c, _)| c.kind == kind)
                .map(|(c, a)| (c, &a[m]))
                .collect();
            let hidden = ours
                .iter()
                .map(|(c, _)| c.seen.iter().filter(|s| !**s).count())
                .sum::<usize>() as f64
                / ours.len() as f64;
            let errs: Vec<[f64; 3]> = ours
                .iter()
                .filter_map(|(c, a)| a.as_ref().map(|a| errors(c, a)))
                .collect();
            let failed = ours.len() - errs.len();
            let col = |i: usize| -> Vec<f64> { errs.iter().map(|e| e[i]).collect() };
            let (norm, px, m3) = (col(0), col(1), col(2));
            writeln!(
                md,
                "| {kname} | {mname} | {hidden:.1} | {failed} | {:.3} | {:.1} | {:.1} | {:.3} | {:.3} |",
                median(&norm),
                mean(&px),
                median(&px),
                mean(&m3),
                median(&m3)
            )?;
            all.push(
                json!({"occlusion": kname, "method": mname, "cases": ours.len(), "failed": failed,
                "normalised": norm, "pixels": px, "metres": m3}),
            );
        }
    }
    // The paper's Fig. 12 case: the 3D pair itself observed with the same joints missing.
    let t3 = std::time::Instant::now();
    writeln!(
        md,
        "\n3D input (the truth pose-pair with the same joints missing; error in metres on them, in the observation's own frame):\n"
    )?;
    writeln!(md, "| occlusion | method | 3D, m (mean) | 3D, m (median) |")?;
    writeln!(md, "|---|---|---|---|")?;
    let mut sets = vec![("run", Candidates::new(&db.samples))];
    if let Some(p) = &prior_db {
        sets.push(("prior-only run", Candidates::new(&p.samples)));
    }
    let three: Vec<Vec<[Option<f64>; 2]>> = sets
        .iter()
        .map(|(_, cands)| {
            cases
                .par_iter()
                .map(|c| three_d(cands, c, a.nearest, a.blend_sigma))
                .collect()
        })
        .collect();
    for (kind, kname) in KINDS.iter().enumerate() {
        for ((sname, _), res) in sets.iter().zip(&three) {
            for (m, mname) in [
                "D_I3 nearest: median + blending",
                "D_I3 nearest sample alone",
            ]
            .iter()
            .enumerate()
            {
                let e: Vec<f64> = cases
                    .iter()
                    .zip(res)
                    .filter(|(c, _)| c.kind == kind)
                    .filter_map(|(_, r)| r[m])
                    .collect();
                writeln!(
                    md,
                    "| {kname} | {sname}, {mname} | {:.3} | {:.3} |",
                    mean(&e),
                    median(&e)
                )?;
                all.push(
                    json!({"occlusion": kname, "method": format!("3D input: {sname}, {mname}"),
                    "metres": e}),
                );
            }
        }
    }
    let secs3 = t3.elapsed().as_secs_f64();
    print!("{md}");
    eprintln!(
        "{} cases ({n} pose-pairs x {} occlusions) in {secs:.1} s (2D input), {secs3:.1} s (3D input)",
        cases.len(),
        KINDS.len()
    );
    if let Some(p) = &a.report {
        write_atomic(p, md.as_bytes())?;
    }
    if let Some(p) = &a.json {
        let doc = json!({"run": a.run, "prior_run": a.prior_run, "truth": a.truth, "frames": n,
            "seed": a.seed, "nearest": a.nearest, "sigma_m": a.blend_sigma, "rows": all});
        write_atomic(p, doc.to_string().as_bytes())?;
    }
    Ok(())
}

/// The 3D-input answers' errors on the hidden joints (metres, in the truth's frame): the
/// paper's recipe, and the nearest sample alone aligned on the seen joints.
fn three_d(cands: &Candidates, c: &Case, nearest: usize, sigma: f64) -> [Option<f64>; 2] {
    let err = |p: &PosePair| {
        let h: Vec<usize> = (0..NJ2).filter(|k| !c.seen[*k]).collect();
        h.iter()
            .map(|&k| (p.0[k] - c.truth.0[k]).length())
            .sum::<f64>()
            / h.len() as f64
    };
    // The observation: the truth with its hidden joints wiped, so nothing can leak.
    let obs = PosePair(std::array::from_fn(|k| {
        if c.seen[k] { c.truth.0[k] } else { DVec3::ZERO }
    }));
    let paper = complete(cands, &obs, &c.seen, nearest, sigma).map(|x| err(&x.pair));
    let alone = nearest_seen(cands, &obs, &c.seen, 1)
        .first()
        .map(|&(_, k)| {
            let s = &cands.pairs[k];
            let t = RigidSeen::fit(&obs, s, &c.seen);
            err(&PosePair(s.0.map(|x| t.apply(x))))
        });
    [paper, alone]
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len().max(1) as f64
}

fn median(x: &[f64]) -> f64 {
    let mut v = x.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}
