//! After the search: a hit's view refined, the exhaustive search it is tested against, and a
//! sample placed onto the query.

use super::*;

/// The normalised projection of a stored sample under a view, without triangulation.
pub(super) fn normalised(sample: &Sample, view: View, seen: &Seen) -> Option<[DVec2; NJ2]> {
    let pair = PosePair::from_stored(sample);
    let f = LocalFrame::of(&pair).ok()?;
    projection(&pair, &Camera::new(&f, view), seen)
}

/// The view near `view` that lowers d_I of `sample`'s projection to `query` most: a compass
/// search on (psi, phi) from steps of 0.1 rad down to 0.003 rad (at most 6 x 8 trials a step).
/// Returns the view and its d_I (the start's if nothing is better).
pub fn refine_view(sample: &Sample, view: View, query: &Ic) -> (View, f64) {
    refine_view_seen(sample, view, query, &ALL_SEEN)
}

/// [`refine_view`] for a query with hidden points (`query` built over `seen`, d_I over what is
/// seen).
pub fn refine_view_seen(sample: &Sample, view: View, query: &Ic, seen: &Seen) -> (View, f64) {
    let score = |v: View| {
        project_seen(sample, v, seen).map_or(f64::INFINITY, |q| interaction::d_i(query, &q))
    };
    let mut best = (view, score(view));
    let mut step = 0.1;
    while step > 0.003 {
        let mut moved = false;
        for _ in 0..8 {
            let c = best.0;
            let trials = [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)];
            let found = trials
                .iter()
                .map(|(dp, dq)| View::new(c.psi + dp, (c.phi + dq).clamp(1e-3, PI - 1e-3)))
                .map(|v| (v, score(v)))
                .filter(|(_, d)| *d < best.1)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match found {
                Some(b) => {
                    best = b;
                    moved = true;
                }
                None => break,
            }
        }
        if !moved {
            step *= 0.5;
        }
    }
    let psi = (best.0.psi + PI).rem_euclid(2.0 * PI) - PI;
    (View::new(psi, best.0.phi), best.1)
}

/// The exact nearest (sample, view) in d_I over every sample and view: the first term of d_I
/// (no triangulation) bounds every entry from below, and entries are scored exactly in the
/// order of that bound until it passes the best d_I found.
pub fn brute_force(samples: &[Sample], views: &[View], query: &Ic) -> Option<Hit> {
    brute_force_seen(samples, views, query, &ALL_SEEN)
}

/// [`brute_force`] for a query with hidden points (`query` built over `seen`).
pub fn brute_force_seen(
    samples: &[Sample],
    views: &[View],
    query: &Ic,
    seen: &Seen,
) -> Option<Hit> {
    let nv = views.len();
    let repeat = repeats(samples);
    let mut lower: Vec<(f64, u32)> = samples
        .par_iter()
        .enumerate()
        .fold(
            || (Vec::new(), Vec::with_capacity(nv)),
            |(mut out, mut cams): (Vec<(f64, u32)>, Vec<Camera>), (s, sample)| {
                let pair = PosePair::from_stored(sample);
                if !repeat[s] && cameras(&pair, views, &mut cams).is_some() {
                    for (v, cam) in cams.iter().enumerate() {
                        if let Some(p) = projection(&pair, cam, seen) {
                            out.push((interaction::d_i_lower(query, &p), (s * nv + v) as u32));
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
    lower.par_sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut best: Option<Hit> = None;
    for (lb, id) in lower {
        if best.is_some_and(|b| lb > b.d_i * (1.0 + 1e-12)) {
            break;
        }
        let (sample, view) = (id as usize / nv, id as usize % nv);
        let Some(q) = project_seen(&samples[sample], views[view], seen) else {
            continue;
        };
        let d = interaction::d_i(query, &q);
        let better = best.is_none_or(|b| (d, sample, view) < (b.d_i, b.sample, b.view));
        if better {
            best = Some(Hit {
                sample,
                view,
                d_i: d,
            });
        }
    }
    best
}

/// A sample placed in the annotation's camera: x right, y up, z towards the camera (metres, the
/// sample's own scale), turned in the image plane as d_I's alignment turns its projection onto
/// `query`, its 34-joint centroid at the origin. `None` where its local frame is undefined.
pub fn place(sample: &Sample, view: View, query: &Ic) -> Option<PosePair> {
    place_seen(sample, view, query, &ALL_SEEN)
}

/// [`place`] for a query with hidden points: turned as d_I over what is seen aligns it.
pub fn place_seen(sample: &Sample, view: View, query: &Ic, seen: &Seen) -> Option<PosePair> {
    let pair = PosePair::from_stored(sample);
    let f = LocalFrame::of(&pair).ok()?;
    let cam = Camera::new(&f, view);
    let q = projection(&pair, &cam, seen).unwrap_or([DVec2::ZERO; NJ2]);
    let m = interaction::align(&query.pts, &q);
    let r = if m.length() > 1e-12 {
        m / m.length()
    } else {
        DVec2::X
    };
    let c = pair.0.iter().copied().sum::<DVec3>() / NJ2 as f64;
    Some(PosePair(pair.0.map(|p| {
        let d = p - c;
        let xy = r.rotate(DVec2::new(d.dot(cam.right), d.dot(cam.up)));
        DVec3::new(xy.x, xy.y, d.dot(cam.d))
    })))
}
