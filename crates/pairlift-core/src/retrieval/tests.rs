use super::*;
use crate::demo;
use proptest::prelude::*;

/// Frames of the demo animation as samples.
fn demo_samples(n: usize) -> Vec<Sample> {
    let frames = demo::animation(8.0);
    (0..n)
        .map(|k| frames[k * frames.len() / n].to_stored())
        .collect()
}

fn query_of(s: &Sample, v: View) -> Ic {
    project(s, v).expect("demo pairs project")
}

#[test]
fn view_set_is_in_its_zone_and_spread() {
    let spec = ViewSetSpec::default();
    let v = spec.views();
    assert_eq!(v.len(), 64);
    assert!(
        v.iter()
            .all(|x| x.phi >= spec.phi_min - 1e-12 && x.phi <= spec.phi_max + 1e-12)
    );
    let min_sep = (0..v.len())
        .flat_map(|a| (0..a).map(move |b| (a, b)))
        .map(|(a, b)| v[a].angle_to(&v[b]))
        .fold(f64::INFINITY, f64::min);
    assert!(min_sep > 0.15, "views too close: {min_sep}");
}

/// 60 demo samples under 8 views in 4 lists.
fn small_index() -> (Vec<Sample>, Index) {
    let samples = demo_samples(60);
    let settings = BuildSettings {
        views: ViewSetSpec {
            count: 8,
            ..ViewSetSpec::default()
        },
        lists: Some(4),
        seed: 3,
    };
    let index = Index::build(&samples, &settings).unwrap();
    (samples, index)
}

#[test]
fn full_shortlist_matches_brute_force() {
    let (samples, index) = small_index();
    assert_eq!(index.len(), 60 * 8);
    let all = SearchSettings {
        probe: 4,
        shortlist: index.len(),
        exact: index.len(),
    };
    let three = SearchSettings { exact: 3, ..all };
    let mut top3 = Vec::new();
    let (mut scratch, mut hits) = (Scratch::default(), Vec::new());
    let test = demo_samples(7);
    for (k, s) in test.iter().enumerate() {
        let q = query_of(s, View::new(0.3 * k as f64 - 1.0, 1.3));
        index.search(&samples, &q, &all, &mut scratch, &mut hits);
        let bf = brute_force(&samples, index.views(), &q).unwrap();
        assert_eq!(hits.len(), index.len());
        assert_eq!((hits[0].sample, hits[0].view), (bf.sample, bf.view));
        assert_eq!(hits[0].d_i.to_bits(), bf.d_i.to_bits());
        assert!(hits.windows(2).all(|w| w[0].d_i <= w[1].d_i));
        index.search(&samples, &q, &three, &mut scratch, &mut top3);
        assert_eq!(
            top3[..],
            hits[..3],
            "pruned re-ranking keeps the best three"
        );
        let (v, d) = refine_view(&samples[hits[0].sample], index.views()[hits[0].view], &q);
        assert!(d <= hits[0].d_i && v.phi > 0.0 && v.phi < PI);
    }
}

#[test]
fn exact_entry_is_found_with_zero_d_i() {
    let samples = demo_samples(200);
    let index = Index::build(&samples, &BuildSettings::default()).unwrap();
    let (mut scratch, mut hits) = (Scratch::default(), Vec::new());
    for (s, v) in [(5, 3), (77, 40), (150, 63)] {
        let q = query_of(&samples[s], index.views()[v]);
        index.search(
            &samples,
            &q,
            &SearchSettings::default(),
            &mut scratch,
            &mut hits,
        );
        assert!(hits[0].d_i < 1e-9, "{:?}", hits[0]);
        let placed = place(&samples[hits[0].sample], index.views()[hits[0].view], &q).unwrap();
        assert!(placed.is_finite());
    }
}

#[test]
fn from_parts_refuses_inconsistent() {
    let samples = demo_samples(20);
    let index = Index::build(&samples, &BuildSettings::default()).unwrap();
    let mut p = index.parts().clone();
    p.n_samples = 10;
    assert!(matches!(
        Index::from_parts(p),
        Err(RetrievalError::Inconsistent(_))
    ));
    let mut p = index.parts().clone();
    p.offsets.pop();
    assert!(Index::from_parts(p).is_err());
    let mut p = index.parts().clone();
    p.codes[0][0] = f32::NAN;
    assert!(Index::from_parts(p).is_err());
    assert_eq!(Index::from_parts(index.parts().clone()).unwrap(), index);
}

#[test]
fn degenerate_samples_get_no_entry() {
    let mut samples = demo_samples(10);
    samples[3] = [[0.0; 3]; NJ2];
    let index = Index::build(&samples, &BuildSettings::default()).unwrap();
    assert_eq!(index.len(), 9 * 64);
    samples[5] = samples[4];
    let index = Index::build(&samples, &BuildSettings::default()).unwrap();
    assert_eq!(index.len(), 8 * 64, "a repeated sample gets no entry");
    assert_eq!(
        Index::build(&[[[0.0; 3]; NJ2]], &BuildSettings::default()),
        Err(RetrievalError::Empty)
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// The descriptor ignores translation, scale and rotation in the image plane, as d_I does.
    #[test]
    fn descriptor_is_similarity_invariant(angle in -PI..PI, scale in 0.01f64..100.0,
            tx in -1e3f64..1e3, ty in -1e3f64..1e3, k in 0usize..40, v in 0usize..64) {
        let samples = demo_samples(40);
        let enc = {
            let views = ViewSetSpec::default().views();
            let train: Vec<_> = samples.iter().flat_map(|s| views.iter().map(|v| project(s, *v).unwrap().pts)).collect();
            Encoder::fit(&train).unwrap()
        };
        let p = project(&samples[k], ViewSetSpec::default().views()[v]).unwrap().pts;
        let r = DVec2::from_angle(angle);
        let moved = p.map(|x| r.rotate(x) * scale + DVec2::new(tx, ty));
        let a = enc.encode(&p);
        let b = enc.encode(&interaction::normalize(&moved).unwrap());
        for (x, y) in a.iter().zip(&b) {
            prop_assert!((x - y).abs() < 1e-4, "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn hidden_points_search_equals_brute_force_over_what_is_seen() {
    let (samples, index) = small_index();
    let all = SearchSettings {
        probe: 4,
        shortlist: index.len(),
        exact: 1,
    };
    let (mut scratch, mut hits) = (Scratch::default(), Vec::new());
    let test = demo_samples(7);
    for (k, s) in test.iter().enumerate() {
        let v = View::new(0.3 * k as f64 - 1.0, 1.3);
        let mut raw = [DVec2::ZERO; NJ2];
        let pair = PosePair::from_stored(s);
        Camera::new(&LocalFrame::of(&pair).unwrap(), v).project_pair(&pair.0, &mut raw);
        let mut seen = ALL_SEEN;
        // One arm of each person, and a knee: the hidden points are moved far away, which
        // must change nothing.
        for j in [12, 13, 17 + 15, 17 + 16, 5] {
            seen[j] = false;
            raw[j] = DVec2::new(1e3, -1e3);
        }
        let q = Ic::from_raw_seen(&raw, &seen).unwrap();
        index.search_seen(&samples, &q, &seen, &all, &mut scratch, &mut hits);
        let bf = brute_force_seen(&samples, index.views(), &q, &seen).unwrap();
        assert_eq!((hits[0].sample, hits[0].view), (bf.sample, bf.view));
        assert_eq!(hits[0].d_i.to_bits(), bf.d_i.to_bits());
        let want = interaction::d_i_seen(
            &raw,
            &{
                let p = PosePair::from_stored(&samples[bf.sample]);
                let mut out = [DVec2::ZERO; NJ2];
                Camera::new(&LocalFrame::of(&p).unwrap(), index.views()[bf.view])
                    .project_pair(&p.0, &mut out);
                out
            },
            &seen,
        )
        .unwrap();
        assert!((bf.d_i - want).abs() < 1e-12, "{} vs {want}", bf.d_i);
        // A refined view is never worse; the placed pair is finite.
        let (_, d) = refine_view_seen(&samples[bf.sample], index.views()[bf.view], &q, &seen);
        assert!(d <= bf.d_i);
        let placed = place_seen(&samples[bf.sample], index.views()[bf.view], &q, &seen).unwrap();
        assert!(placed.0.iter().all(|p| p.is_finite()));
    }
    // With every point seen the descriptor is the full one.
    let q = query_of(&test[0], View::new(0.2, 1.2));
    let e = &index.parts().encoder;
    assert_eq!(e.encode_seen(&q.pts, &ALL_SEEN), e.encode(&q.pts));
}

#[test]
fn repeats_are_found_across_interleaved_chains() {
    let s = demo_samples(3);
    // Two chains' rows interleaved: chain 0 stays put at step 2, chain 1 at step 1.
    let rows = [s[0], s[1], s[0], s[1], s[0], s[2]];
    assert_eq!(repeats(&rows), vec![false, false, true, true, true, false]);
    let mut neg = s[0];
    neg[0][0] = -0.0;
    let mut pos = s[0];
    pos[0][0] = 0.0;
    assert_eq!(
        repeats(&[pos, neg]),
        vec![false, false],
        "bit patterns, not =="
    );
}
