//! Micro-benchmarks at the reference configuration (docs/performance.md): d_I for one pair,
//! one view's best-candidate search against 6,000 and 60,000 annotations, one likelihood, one
//! MH step, and retrieval (a query against the index of up to 20,000 salsa frames x 64 views,
//! its brute force, an index build). `cargo bench --bench pairlift -- --test` runs each once (CI's short mode).
//! Needs the salsa data (`$PAIRLIFT_DATA/cmu-salsa`); without it the benchmarks are skipped.

use divan::Bencher;
use pairlift::reference::{Fixture, all_takes, fixture};
use pairlift_core::frame::LocalFrame;
use pairlift_core::interaction::{self, Query, Weights};
use pairlift_core::likelihood::{Candidates, InteractionCoordinates, Likelihood};
use pairlift_core::pose::{free_mask, gauge_params};
use pairlift_core::posterior::{PairPosterior, Truncation};
use pairlift_core::prior::{Anatomical, PhysicalPrior};
use pairlift_core::sampler::gaussian::Gaussian;
use pairlift_core::sampler::pair::chain_rng;
use pairlift_core::sampler::run::SampleSettings;
use pairlift_core::sampler::velocity::VelocityBiased;
use pairlift_core::sampler::{DiagonalMove, Kernel, MoveCount, Phase, State, Widths};
use pairlift_core::view::{SIGMA_V, View, ViewKde};
use std::sync::OnceLock;

/// The reference knowledge base of `n` annotations: 6,000, or 60,000 cut the same way.
fn data(n: usize) -> &'static Fixture {
    static SMALL: OnceLock<Fixture> = OnceLock::new();
    static LARGE: OnceLock<Fixture> = OnceLock::new();
    let cell = if n == 6000 { &SMALL } else { &LARGE };
    cell.get_or_init(|| {
        let takes = all_takes(&salsa_dir().expect("data checked in main")).expect("salsa loads");
        fixture(&takes, n / 20).expect("reference knowledge base")
    })
}

/// Chain 0's 16 views under run seed 1 and the seed's projections under them.
fn views_and_queries(fx: &Fixture) -> (Vec<View>, Vec<Query>) {
    let kde = ViewKde::new(fx.kb.views(), SIGMA_V).unwrap();
    let mut rng = chain_rng(1, 0);
    let views: Vec<View> = (0..16).map(|_| kde.sample(&mut rng)).collect();
    let f = LocalFrame::of(&fx.seed).unwrap();
    let qs = views
        .iter()
        .map(|v| {
            Query::new(Likelihood::<InteractionCoordinates>::project(
                &fx.seed, &f, *v,
            ))
        })
        .collect();
    (views, qs)
}

/// The `cmu-salsa` folder of the tests' data folder, where it holds the takes.
fn salsa_dir() -> Option<std::path::PathBuf> {
    let d = pairlift_io::data::test_data_dir().join("cmu-salsa");
    d.join("60").is_dir().then_some(d)
}

fn main() {
    if salsa_dir().is_none() {
        assert!(
            std::env::var_os("PAIRLIFT_REQUIRE_DATA").is_none(),
            "PAIRLIFT_REQUIRE_DATA is set but cmu-salsa is missing"
        );
        eprintln!("benchmarks skipped: no cmu-salsa data (set PAIRLIFT_DATA)");
        return;
    }
    divan::main();
}

#[divan::bench_group]
mod d_i {
    use super::*;

    #[divan::bench]
    fn reference(b: Bencher) {
        let fx = data(6000);
        let (_, qs) = views_and_queries(fx);
        let p = &fx.kb.entries()[3000].ic;
        b.bench(|| interaction::d_i(divan::black_box(p), &qs[0].ic));
    }

    #[divan::bench]
    fn bounded_without_bound(b: Bencher) {
        let fx = data(6000);
        let (_, qs) = views_and_queries(fx);
        let p = &fx.kb.entries()[3000].ic;
        let w = Weights::of(p);
        b.bench(|| interaction::d_i_within(divan::black_box(p), &w, &qs[0], f64::INFINITY));
    }
}

#[divan::bench_group(sample_count = 20)]
mod best_candidate {
    use super::*;

    #[divan::bench(args = [6000, 60000])]
    fn brute_force(b: Bencher, n: usize) {
        let fx = data(n);
        let (views, qs) = views_and_queries(fx);
        let lik = Likelihood::new(&fx.kb, Candidates::Exact);
        b.bench(|| lik.best_match_brute_force(&qs[1].ic, views[1]));
    }

    #[divan::bench(args = [6000, 60000])]
    fn pruned_cold(b: Bencher, n: usize) {
        let fx = data(n);
        let (views, qs) = views_and_queries(fx);
        let lik = Likelihood::new(&fx.kb, Candidates::Exact);
        b.bench(|| lik.best_match_from(&qs[1], views[1], None));
    }

    #[divan::bench(args = [6000, 60000])]
    fn pruned_warm(b: Bencher, n: usize) {
        let fx = data(n);
        let (views, qs) = views_and_queries(fx);
        let lik = Likelihood::new(&fx.kb, Candidates::Exact);
        let hint = lik.best_match_from(&qs[1], views[1], None).best;
        b.bench(|| lik.best_match_from(&qs[1], views[1], Some(hint)));
    }
}

/// The 16-view likelihood of the seed, warm (hints of its own best matches), resolved as `how`.
fn likelihood_warm(b: Bencher, how: pairlift_core::likelihood::Resolve) {
    let fx = data(6000);
    let (views, _) = views_and_queries(fx);
    let lik = Likelihood::new(&fx.kb, Candidates::Exact);
    let mut m = Vec::new();
    lik.log_likelihood(&fx.seed, &views, &mut m).unwrap();
    let hints: Vec<usize> = m.iter().map(|x| x.best).collect();
    b.bench_local(|| lik.log_likelihood_resolved(&fx.seed, &views, &hints, how, &mut m));
}

#[divan::bench(sample_count = 10)]
fn likelihood_16_views(b: Bencher) {
    likelihood_warm(b, pairlift_core::likelihood::Resolve::Every);
}

/// As `likelihood_16_views`, only the views that count in L-hat resolved (the sampler's way).
#[divan::bench(sample_count = 10)]
fn likelihood_16_views_contributing(b: Bencher) {
    likelihood_warm(b, pairlift_core::likelihood::Resolve::Contributing);
}

fn target<'a>(
    fx: &'a Fixture,
    prior: &'a PhysicalPrior<Anatomical>,
    lik: &'a Likelihood<'a>,
    kde: &'a ViewKde,
) -> (
    PairPosterior<'a, Anatomical, InteractionCoordinates>,
    Vec<View>,
) {
    let (views, _) = views_and_queries(fx);
    let seed = &gauge_params(&fx.seed);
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

/// One theta move (the views kept) per iteration.
fn bench_steps<W>(b: Bencher, widths: W)
where
    W: Widths<PairPosterior<'static, Anatomical, InteractionCoordinates>>,
{
    // The target's parts live for the whole benchmark process.
    static PARTS: OnceLock<(PhysicalPrior<Anatomical>, Likelihood<'static>, ViewKde)> =
        OnceLock::new();
    let fx = data(6000);
    let (prior, lik, kde) = PARTS.get_or_init(|| {
        let kde = ViewKde::new(fx.kb.views(), SIGMA_V).expect("views");
        (
            pairlift::default_prior(),
            Likelihood::new(&fx.kb, Candidates::Exact),
            kde,
        )
    });
    let (t, views) = target(fx, prior, lik, kde);
    let start = pairlift_core::pose::Chart::start(&gauge_params(&fx.seed)).1;
    let mut s = State::new(&t, start, views);
    let k = DiagonalMove::new(widths);
    let mut counts = vec![MoveCount::default()];
    let mut rng = chain_rng(1, 0);
    let mut step = 0;
    b.bench_local(|| {
        step += 1;
        k.apply(&t, &mut s, &mut rng, step, Phase::Sampling, &mut counts)
    });
}

#[divan::bench_group(sample_count = 20)]
mod mh_step {
    use super::*;

    #[divan::bench]
    fn velocity(b: Bencher) {
        bench_steps(
            b,
            VelocityBiased::new(SampleSettings::default().velocity, &free_mask(false)),
        );
    }

    #[divan::bench]
    fn gaussian(b: Bencher) {
        bench_steps(
            b,
            Gaussian::new(SampleSettings::default().widths, &free_mask(false)),
        );
    }
}

/// The retrieval index over close salsa frames of takes 01-07 (at most 20,000) x 64 views, and
/// queries: close frames of take 09 under realistic views.
fn retrieval_db() -> &'static (
    Vec<pairlift_core::retrieval::Sample>,
    pairlift_core::retrieval::Index,
    Vec<pairlift_core::interaction::Ic>,
) {
    use pairlift_core::retrieval::{BuildSettings, Index};
    static DB: OnceLock<(
        Vec<pairlift_core::retrieval::Sample>,
        Index,
        Vec<pairlift_core::interaction::Ic>,
    )> = OnceLock::new();
    DB.get_or_init(|| {
        let takes = all_takes(&salsa_dir().expect("data checked in main")).expect("salsa loads");
        let close = |p: &&pairlift_core::PosePair| pairlift::reference::close(p, 1.0);
        let pick = |names: &[&str]| -> Vec<pairlift_core::PosePair> {
            takes
                .iter()
                .filter(|t| names.contains(&t.name.as_str()))
                .flat_map(|t| t.pairs.iter().filter(close).copied())
                .collect()
        };
        let kb = pick(&["01", "02", "03", "04", "05", "06", "07"]);
        let n = kb.len().min(20_000);
        let samples: Vec<_> = (0..n).map(|i| kb[i * kb.len() / n].to_stored()).collect();
        let index = Index::build(&samples, &BuildSettings::default()).expect("index");
        let test = pick(&["09"]);
        let views = pairlift_core::retrieval::ViewSetSpec::default().views();
        let queries = (0..16)
            .map(|k| {
                let s = test[k * test.len() / 16].to_stored();
                let v = views[(7 * k + 3) % views.len()];
                let v = View::new(v.psi + 0.05, v.phi + 0.03);
                pairlift_core::retrieval::project(&s, v).expect("a close frame projects")
            })
            .collect();
        (samples, index, queries)
    })
}

#[divan::bench_group(sample_count = 20)]
mod retrieval {
    use super::*;
    use pairlift_core::retrieval::{BuildSettings, Index, Scratch, SearchSettings, brute_force};

    /// One query against the index, by shortlist size (the 16 queries in turn).
    #[divan::bench(args = [64, 256, 1024])]
    fn query(b: Bencher, shortlist: usize) {
        let (samples, index, queries) = retrieval_db();
        let s = SearchSettings {
            shortlist,
            ..SearchSettings::default()
        };
        let (mut scratch, mut hits, mut k) = (Scratch::default(), Vec::new(), 0);
        b.bench_local(|| {
            k = (k + 1) % queries.len();
            index.search(samples, &queries[k], &s, &mut scratch, &mut hits);
            hits.first().map(|h| h.d_i)
        });
    }

    /// The exact minimum over every sample x view (both cores).
    #[divan::bench(sample_count = 3)]
    fn brute_force_query(b: Bencher) {
        let (samples, index, queries) = retrieval_db();
        b.bench(|| brute_force(samples, index.views(), &queries[0]));
    }

    /// Building the index of 2,000 of the samples x 64 views (both cores).
    #[divan::bench(sample_count = 3)]
    fn build_2000(b: Bencher) {
        let (samples, _, _) = retrieval_db();
        let part = &samples[..2000.min(samples.len())];
        b.bench(|| Index::build(part, &BuildSettings::default()));
    }
}
