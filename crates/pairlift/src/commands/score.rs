//! `pairlift score`: the prior and likelihood of given pose-pairs under given views (SPEC 10).

use anyhow::{Context, Result, bail};
use pairlift_core::knowledge::KnowledgeBase;
use pairlift_core::likelihood::{Candidates, Likelihood, ViewMatch};
use pairlift_core::pose::ik;
use pairlift_core::view::View;
use serde_json::{Value, json};
use std::io::Write;
use std::path::PathBuf;

/// Score pose-pairs: log prior, invalid joints, penetration, log likelihood, best annotations.
///
/// Prints one JSON object a pair, in input order (JSON Lines). A negative angle is written
/// `--view=-0.5,1.5`.
#[derive(clap::Args)]
#[command(
    after_help = "Example:\n  pairlift score --annotations ann.json --pairs pairs.json --view 0.1,1.5 --view=-2.0,1.4 --exact"
)]
pub struct Args {
    /// The 2D annotations (pairlift.annotations2d).
    #[arg(long)]
    annotations: PathBuf,
    /// The 3D pose-pairs (pairlift.posepairs3d, or .npy float [N, 34, 3] as `convert` writes).
    #[arg(long)]
    pairs: PathBuf,
    /// A view PSI,PHI in radians; repeat for several view samples.
    #[arg(long = "view", required = true, value_parser = parse_view, allow_hyphen_values = true)]
    views: Vec<View>,
    /// Use Akhter & Black's joint-angle limits from this jointAngleModel_v2.mat (your copy).
    #[arg(long, value_name = "MAT")]
    akhter_black: Option<PathBuf>,
    /// Every annotation is a candidate (otherwise those of similar view, within 0.5 rad).
    #[arg(long)]
    exact: bool,
}

fn parse_view(s: &str) -> std::result::Result<View, String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected PSI,PHI in radians, found {s:?}"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{t:?} is not a finite number"))
    };
    Ok(View::new(
        crate::commands::cli::args::check_psi(num(a)?)?,
        crate::commands::cli::args::check_phi(num(b)?)?,
    ))
}

fn finite_or_null(x: f64) -> Value {
    if x.is_finite() { json!(x) } else { Value::Null }
}

pub fn run(a: Args) -> Result<()> {
    let (lines, zero) = score(&a)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    for obj in &lines {
        writeln!(out, "{obj}")?;
    }
    out.flush()?;
    if let Some(e) = zero {
        bail!("{e}");
    }
    Ok(())
}

/// Every pair's line, in input order, and what to say where some have density zero (their
/// lines carry "error"; the command fails after printing them all).
pub fn score(a: &Args) -> Result<(Vec<Value>, Option<String>)> {
    let seqs = pairlift_io::json::read_annotations(&a.annotations)?;
    let kb = KnowledgeBase::new(&seqs).with_context(|| format!("{}", a.annotations.display()))?;
    let npy = a
        .pairs
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let pairs = if npy {
        pairlift_io::npy::read_pairs_npy(&a.pairs)?
    } else {
        pairlift_io::json::read_posepairs(&a.pairs)?
    };
    if pairs.is_empty() {
        bail!("{}: no pose-pairs to score", a.pairs.display());
    }
    crate::commands::cli::pair_check::check(&a.pairs.display().to_string(), &pairs)?;
    let cands = if a.exact {
        Candidates::Exact
    } else {
        Candidates::DEFAULT_RESTRICTED
    };
    let lik = Likelihood::new(&kb, cands);
    let prior = crate::prior_with(a.akhter_black.as_deref())?;
    let mut lines = Vec::with_capacity(pairs.len());
    let mut matches: Vec<ViewMatch> = Vec::with_capacity(a.views.len());
    let mut zero = Vec::new();
    for (k, pair) in pairs.iter().enumerate() {
        let pe = prior.evaluate(pair, &ik(pair));
        let ll = lik.log_likelihood(pair, &a.views, &mut matches);
        let mut obj = json!({
            "log_prior": finite_or_null(pe.log_prior),
            "n_invalid_joints": pe.n_invalid,
            "penetration": pe.penetration,
        });
        match ll {
            Ok(ll) => {
                obj["log_likelihood"] = finite_or_null(ll);
                obj["views"] = matches
                    .iter()
                    .map(|m| {
                        let e = &kb.entries()[m.best];
                        json!({"psi": m.view.psi, "phi": m.view.phi, "d_I": m.d,
                               "sequence": kb.sequence_name(e.sequence), "frame": e.frame})
                    })
                    .collect();
            }
            Err(e) => {
                zero.push(format!("pair #{k}: {e}"));
                obj["log_likelihood"] = Value::Null;
                obj["views"] = json!([]);
                obj["error"] = json!(format!("density zero: {e}"));
            }
        }
        lines.push(obj);
    }
    let zero = zero.first().map(|first| {
        format!(
            "{} of {} pairs have density zero (their lines say \"error\"); the first: {first}",
            zero.len(),
            pairs.len()
        )
    });
    Ok((lines, zero))
}
