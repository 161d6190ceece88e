//! The index: every sample under every view, encoded and listed; the search.

use super::kmeans::{dist2, kmeans, nearest};
use super::refine::normalised;
use super::*;

/// How to build an index.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BuildSettings {
    /// The fixed views every sample is projected under.
    pub views: ViewSetSpec,
    /// Coarse lists; `None` chooses sqrt(entries / 100), between 1 and 1024.
    pub lists: Option<usize>,
    /// Seed of the quantiser's initial centres.
    pub seed: u64,
}

impl Default for BuildSettings {
    fn default() -> Self {
        BuildSettings {
            views: ViewSetSpec::default(),
            lists: None,
            seed: 1,
        }
    }
}

/// An index's content, every field as stored (see [`Index::from_parts`] for the checks).
#[derive(Clone, Debug, PartialEq)]
pub struct IndexParts {
    /// Samples the index was built over (entries name samples below this).
    pub n_samples: usize,
    /// The fixed views of the index.
    pub views: ViewSetSpec,
    /// The descriptor the lists were built in.
    pub encoder: Encoder,
    /// Centres of the coarse lists, `DIM` floats each.
    pub centroids: Vec<[f32; DIM]>,
    /// List `l` is entries `offsets[l]..offsets[l + 1]`.
    pub offsets: Vec<u32>,
    /// Entry ids, `sample * views + view`, in list order.
    pub ids: Vec<u32>,
    /// Descriptors, in list order.
    pub codes: Vec<[f32; DIM]>,
}

/// A retrieval index over (sample, view) projections.
#[derive(Clone, Debug, PartialEq)]
pub struct Index {
    parts: IndexParts,
    views: Vec<View>,
}

/// How to search.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SearchSettings {
    /// Coarse lists scanned, nearest centre first.
    pub probe: usize,
    /// Candidates taken by descriptor distance, then bounded and re-ranked by exact d_I.
    pub shortlist: usize,
    /// Hits wanted: the best `exact` of the shortlist by exact d_I.
    pub exact: usize,
}

impl Default for SearchSettings {
    fn default() -> Self {
        SearchSettings {
            probe: 8,
            shortlist: 1024,
            exact: 1,
        }
    }
}

/// One retrieved explanation: a sample, a view of the index's set, and its exact d_I.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Index of the sample in the database.
    pub sample: usize,
    /// Index of the view in the index's view set.
    pub view: usize,
    /// The exact d_I of the sample's projection under the view to the query.
    pub d_i: f64,
}

/// Buffers of a search, kept between queries.
#[derive(Default, Debug)]
pub struct Scratch {
    lists: Vec<(f32, u32)>,
    bounds: Vec<(f64, u32)>,
    heap: std::collections::BinaryHeap<(u32, u32)>,
}

impl Index {
    /// Builds the index of `samples` under the views of `settings` (samples without a local
    /// frame, repeats of the sample before, and degenerate projections get no entry).
    pub fn build(samples: &[Sample], settings: &BuildSettings) -> Result<Index, RetrievalError> {
        let views = settings.views.views();
        let nv = views.len();
        if nv == 0 {
            return Err(RetrievalError::NoViews);
        }
        let total = samples
            .len()
            .checked_mul(nv)
            .filter(|t| *t <= u32::MAX as usize);
        let total = total.ok_or(RetrievalError::TooLarge {
            samples: samples.len(),
            views: nv,
        })?;
        // Fit the encoder on evenly spread entries.
        let t = total.min(TRAIN);
        let train: Vec<[DVec2; NJ2]> = (0..t)
            .into_par_iter()
            .filter_map(|k| {
                let e = k * total / t;
                let pair = PosePair::from_stored(&samples[e / nv]);
                let f = LocalFrame::of(&pair).ok()?;
                projection(&pair, &Camera::new(&f, views[e % nv]), &ALL_SEEN)
            })
            .collect();
        let encoder = Encoder::fit(&train).ok_or(RetrievalError::Empty)?;
        drop(train);
        // Encode every entry.
        let repeat = repeats(samples);
        let entries: Vec<(u32, [f32; DIM])> = samples
            .par_iter()
            .enumerate()
            .fold(
                || (Vec::new(), Vec::with_capacity(nv)),
                |(mut out, mut cams): (Vec<(u32, [f32; DIM])>, Vec<Camera>), (s, sample)| {
                    let pair = PosePair::from_stored(sample);
                    if !repeat[s] && cameras(&pair, &views, &mut cams).is_some() {
                        for (v, cam) in cams.iter().enumerate() {
                            if let Some(p) = projection(&pair, cam, &ALL_SEEN) {
                                out.push(((s * nv + v) as u32, encoder.encode(&p)));
                            }
                        }
                    }
                    (out, cams)
                },
            )
            .map(|(out, _)| out)
            .reduce(Vec::new, |mut a, mut b| {
                a.append(&mut b);
                a
            });
        if entries.is_empty() {
            return Err(RetrievalError::Empty);
        }
        let n = entries.len();
        let k = settings
            .lists
            .unwrap_or(((n as f64 / 100.0).sqrt().round() as usize).clamp(1, 1024))
            .clamp(1, n);
        let t = n.min(64 * k).max(k);
        let train: Vec<[f32; DIM]> = (0..t).map(|i| entries[i * n / t].1).collect();
        let centroids = kmeans(&train, k, settings.seed);
        let assign: Vec<u32> = entries
            .par_iter()
            .map(|(_, c)| nearest(&centroids, c) as u32)
            .collect();
        let mut offsets = vec![0u32; centroids.len() + 1];
        for a in &assign {
            offsets[*a as usize + 1] += 1;
        }
        for l in 0..centroids.len() {
            offsets[l + 1] += offsets[l];
        }
        let mut fill: Vec<u32> = offsets[..centroids.len()].to_vec();
        let mut ids = vec![0u32; n];
        let mut codes = vec![[0f32; DIM]; n];
        for ((id, code), a) in entries.into_iter().zip(&assign) {
            let slot = &mut fill[*a as usize];
            ids[*slot as usize] = id;
            codes[*slot as usize] = code;
            *slot += 1;
        }
        Index::from_parts(IndexParts {
            n_samples: samples.len(),
            views: settings.views,
            encoder,
            centroids,
            offsets,
            ids,
            codes,
        })
    }

    /// An index from stored parts, checked for consistency (list bounds, entry ids, lengths).
    pub fn from_parts(parts: IndexParts) -> Result<Index, RetrievalError> {
        let bad = |s: String| Err(RetrievalError::Inconsistent(s));
        let views = parts.views.views();
        if views.is_empty() {
            return Err(RetrievalError::NoViews);
        }
        let n = parts.ids.len();
        if parts.codes.len() != n {
            return bad(format!("{} ids but {} descriptors", n, parts.codes.len()));
        }
        if parts.offsets.len() != parts.centroids.len() + 1
            || parts.offsets.first() != Some(&0)
            || parts.offsets.last().map(|x| *x as usize) != Some(n)
            || parts.offsets.windows(2).any(|w| w[0] > w[1])
        {
            return bad("list offsets do not partition the entries".into());
        }
        let limit = parts.n_samples as u64 * views.len() as u64;
        if let Some(id) = parts.ids.iter().find(|id| **id as u64 >= limit) {
            return bad(format!(
                "entry {id} beyond {} samples x {} views",
                parts.n_samples,
                views.len()
            ));
        }
        let finite = |x: &[f32; DIM]| x.iter().all(|v| v.is_finite());
        if !parts.codes.iter().all(finite) || !parts.centroids.iter().all(finite) {
            return bad("a descriptor or centre is not finite".into());
        }
        Ok(Index { parts, views })
    }

    /// The stored parts (for writing).
    pub fn parts(&self) -> &IndexParts {
        &self.parts
    }

    /// The index's views; a hit's `view` indexes this.
    pub fn views(&self) -> &[View] {
        &self.views
    }

    /// Entries (sample, view projections).
    pub fn len(&self) -> usize {
        self.parts.ids.len()
    }

    /// Whether the index has no entry.
    pub fn is_empty(&self) -> bool {
        self.parts.ids.is_empty()
    }

    /// Bytes the index holds in memory (descriptors, ids, centres, offsets).
    pub fn memory_bytes(&self) -> usize {
        self.parts.codes.len() * 4 * DIM
            + self.parts.ids.len() * 4
            + self.parts.centroids.len() * 4 * DIM
            + self.parts.offsets.len() * 4
    }

    /// The shortlist's entry ids, nearest descriptor first (no d_I yet).
    fn shortlist(&self, query: &Ic, seen: &Seen, s: &SearchSettings, scratch: &mut Scratch) {
        let code = self.parts.encoder.encode_seen(&query.pts, seen);
        let p = &self.parts;
        scratch.lists.clear();
        scratch.lists.extend(
            p.centroids
                .iter()
                .enumerate()
                .map(|(l, c)| (dist2(&code, c), l as u32)),
        );
        let probe = s.probe.clamp(1, scratch.lists.len());
        scratch
            .lists
            .select_nth_unstable_by(probe - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        scratch.heap.clear();
        let cap = s.shortlist.max(1);
        for &(_, l) in &scratch.lists[..probe] {
            let (a, b) = (
                p.offsets[l as usize] as usize,
                p.offsets[l as usize + 1] as usize,
            );
            for (id, c) in p.ids[a..b].iter().zip(&p.codes[a..b]) {
                // Non-negative floats order as their bits.
                let key = (dist2(&code, c).to_bits(), *id);
                if scratch.heap.len() < cap {
                    scratch.heap.push(key);
                } else if key < *scratch.heap.peek().expect("full") {
                    scratch.heap.pop();
                    scratch.heap.push(key);
                }
            }
        }
    }

    /// The `s.exact` best of the shortlist by exact d_I, best first, into `out` (cleared
    /// first): the same hits as scoring every candidate exactly, but candidates are scored in
    /// the order of d_I's first-term lower bound ([`interaction::d_i_lower`], no triangulation) and
    /// scoring stops once that bound passes the `exact`-th best. `query` is a normalised
    /// annotation; `samples` are the ones the index was built over.
    pub fn search(
        &self,
        samples: &[Sample],
        query: &Ic,
        s: &SearchSettings,
        scratch: &mut Scratch,
        out: &mut Vec<Hit>,
    ) {
        self.search_seen(samples, query, &ALL_SEEN, s, scratch, out);
    }

    /// [`Index::search`] for a query with hidden points: `query` is built over `seen`
    /// ([`Ic::from_raw_seen`]), candidates are ranked by d_I over what is seen (docs/SPEC.md
    /// 5a), and the descriptor fills the hidden points from the reference shape
    /// ([`Encoder::encode_seen`]).
    pub fn search_seen(
        &self,
        samples: &[Sample],
        query: &Ic,
        seen: &Seen,
        s: &SearchSettings,
        scratch: &mut Scratch,
        out: &mut Vec<Hit>,
    ) {
        self.shortlist(query, seen, s, scratch);
        out.clear();
        let nv = self.views.len();
        scratch.bounds.clear();
        for &(_, id) in scratch.heap.iter() {
            let (sample, view) = (id as usize / nv, id as usize % nv);
            if let Some(p) = samples
                .get(sample)
                .and_then(|x| normalised(x, self.views[view], seen))
            {
                scratch.bounds.push((interaction::d_i_lower(query, &p), id));
            }
        }
        scratch
            .bounds
            .sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let need = s.exact.max(1);
        for &(lb, id) in &scratch.bounds {
            if out.len() >= need && lb > out[need - 1].d_i * (1.0 + 1e-12) {
                break;
            }
            let (sample, view) = (id as usize / nv, id as usize % nv);
            let Some(q) = project_seen(&samples[sample], self.views[view], seen) else {
                continue;
            };
            let h = Hit {
                sample,
                view,
                d_i: interaction::d_i(query, &q),
            };
            let at = out.partition_point(|x| hit_order(x, &h).is_lt());
            out.insert(at, h);
        }
        out.truncate(need);
    }
}

/// Hits by d_I, then sample and view (a total order, for determinism).
fn hit_order(a: &Hit, b: &Hit) -> std::cmp::Ordering {
    a.d_i
        .total_cmp(&b.d_i)
        .then((a.sample, a.view).cmp(&(b.sample, b.view)))
}
