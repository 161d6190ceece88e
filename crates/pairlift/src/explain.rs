//! Lifting by retrieval (issue 6): a run's samples with their index, and the explanations of a
//! 2D pose-pair among them (the best, or the K best that differ in 3D).

use anyhow::{Context, Result, bail};
use pairlift_core::interaction::{Ic, Seen};
use pairlift_core::retrieval::{
    BuildSettings, Hit, Index, Sample, Scratch, SearchSettings, ViewSetSpec, place_seen,
    refine_view_seen,
};
use pairlift_core::skeleton::PosePair;
use pairlift_core::view::View;
use pairlift_io::index::{index_path, read_index, read_samples, write_index};
use std::path::Path;

/// A run's samples and their retrieval index.
pub struct Database {
    /// The run's samples, as stored.
    pub samples: Vec<Sample>,
    /// The retrieval index over them.
    pub index: Index,
}

/// How a database was opened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Opened {
    /// The index file was read.
    Read,
    /// The index was built (there was none, or a rebuild was asked for) and written, in seconds.
    Built(f64),
}

/// Builds a run's index and writes it to `RUN/index/index.bin`.
pub fn build_index(run: &Path, settings: &BuildSettings) -> Result<(Database, f64)> {
    let (samples, hash) = read_samples(run)?;
    if samples.is_empty() {
        bail!(
            "{}: the run has no samples",
            run.join("samples.npy").display()
        );
    }
    // An entry a distinct sample and view: its interaction coordinates and list (about 300
    // bytes; the bound of `lift bench`).
    crate::commands::cli::memory::check(
        &format!(
            "an index of {} samples x --views {}",
            samples.len(),
            settings.views.count
        ),
        samples.len() as f64 * settings.views.count as f64 * 300.0,
    )?;
    let t = std::time::Instant::now();
    let index = Index::build(&samples, settings)
        .with_context(|| format!("{}: building the index", run.display()))?;
    let secs = t.elapsed().as_secs_f64();
    write_index(run, &index, hash)?;
    Ok((Database { samples, index }, secs))
}

/// A run's samples and index: the index file if there is one (refused if stale or built over
/// other views than `views` asks for), else built now and saved beside the samples.
pub fn open(run: &Path, views: Option<ViewSetSpec>) -> Result<(Database, Opened)> {
    if !index_path(run).is_file() {
        let settings = BuildSettings {
            views: views.unwrap_or_default(),
            ..BuildSettings::default()
        };
        let (db, secs) = build_index(run, &settings)?;
        return Ok((db, Opened::Built(secs)));
    }
    let (samples, hash) = read_samples(run)?;
    let index = read_index(run, samples.len(), hash, views.as_ref())?;
    Ok((Database { samples, index }, Opened::Read))
}

pub use pairlift_core::align::d_c;

/// One explanation of a 2D pose-pair: a sample, the view it is seen from, d_I, and the sample
/// placed in the annotation's camera ([`place`]).
#[derive(Clone, Debug)]
pub struct Explanation {
    /// Index of the sample in the run.
    pub sample: usize,
    /// The view it is seen under.
    pub view: View,
    /// d_I of its projection to the query.
    pub d_i: f64,
    /// The sample placed onto the query (its 3D pose-pair in camera coordinates).
    pub pair: PosePair,
}

/// Buffers of [`explain`], kept between queries.
#[derive(Default)]
pub struct ExplainScratch {
    scratch: Scratch,
    hits: Vec<Hit>,
    refined: Vec<(f64, usize, View)>,
    chosen: Vec<PosePair>,
}

/// What [`explain`] looks for: how many explanations, how far apart, how hard to search.
#[derive(Clone, Debug)]
pub struct ExplainSettings {
    /// Explanations wanted, best first.
    pub top: usize,
    /// The least D_C (metres) between an explanation and every better one.
    pub min_dc: f64,
    /// The index search's settings (raised for `top > 1`, see [`explain`]).
    pub search: SearchSettings,
    /// The best hits whose view is refined ([`refine_view_seen`]) before the choice.
    pub refine: usize,
}

/// The `top` best explanations of a normalised annotation among `samples` (indexed by
/// `index`), best d_I first (over the `seen` points, `query` built over them: docs/SPEC.md 5a), each at least `min_dc` metres (D_C) from every better one. The
/// `refine` best hits get their view refined ([`refine_view_seen`]) before the choice. With
/// `top > 1` the shortlist is at least 64 and the exact hits 16 a wanted explanation; fewer come
/// back when those hold fewer distinct ones.
pub fn explain(
    samples: &[Sample],
    index: &Index,
    query: &Ic,
    seen: &Seen,
    settings: &ExplainSettings,
    buf: &mut ExplainScratch,
) -> Vec<Explanation> {
    let ExplainSettings {
        top,
        min_dc,
        ref search,
        refine,
    } = *settings;
    let many = top > 1;
    let s = SearchSettings {
        shortlist: if many {
            search.shortlist.max(64 * top)
        } else {
            search.shortlist
        },
        exact: if many {
            search.exact.max(16 * top)
        } else {
            search.exact
        }
        .max(refine),
        ..*search
    };
    index.search_seen(samples, query, seen, &s, &mut buf.scratch, &mut buf.hits);
    buf.refined.clear();
    for (k, h) in buf.hits.iter().enumerate() {
        let view = index.views()[h.view];
        let (view, d_i) = if k < refine {
            refine_view_seen(&samples[h.sample], view, query, seen)
        } else {
            (view, h.d_i)
        };
        buf.refined.push((d_i, h.sample, view));
    }
    buf.refined
        .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    buf.chosen.clear();
    let mut out = Vec::with_capacity(top);
    for &(d_i, sample, view) in &buf.refined {
        if out.len() == top {
            break;
        }
        let pair = PosePair::from_stored(&samples[sample]);
        if buf.chosen.iter().any(|c| d_c(c, &pair) < min_dc) {
            continue;
        }
        let Some(placed) = place_seen(&samples[sample], view, query, seen) else {
            continue;
        };
        buf.chosen.push(pair);
        out.push(Explanation {
            sample,
            view,
            d_i,
            pair: placed,
        });
    }
    out
}
