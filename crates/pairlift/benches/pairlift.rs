//! Micro-benchmarks at the reference configuration (docs/performance.md): d_I for one pair,
//! one view's best-candidate search against 6,000 and 60,000 annotations, one likelihood, one
//! MH step. `cargo bench --bench pairlift -- --test` runs each once (CI's short mode).
//! Needs the salsa data (`$PAIRLIFT_DATA/cmu-salsa`); without it the benchmarks are skipped.

use divan::Bencher;
use pairlift::reference::{Fixture, all_takes, fixture, salsa_dir};
use pairlift_core::frame::LocalFrame;
use pairlift_core::ic::{self, Query, Weights};
use pairlift_core::likelihood::{Candidates, InteractionCoordinates, Likelihood};
use pairlift_core::pose::{Params, ik};
use pairlift_core::posterior::{PairPosterior, Truncation};
use pairlift_core::prior::{Anatomical, PhysicalPrior};
use pairlift_core::sampler::gaussian::Gaussian;
use pairlift_core::sampler::pair::chain_rng;
use pairlift_core::sampler::run::SampleSettings;
use pairlift_core::sampler::velocity::VelocityBiased;
use pairlift_core::sampler::{ChainState, Proposal, step};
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
        b.bench(|| ic::d_i(divan::black_box(p), &qs[0].ic));
    }

    #[divan::bench]
    fn bounded_without_bound(b: Bencher) {
        let fx = data(6000);
        let (_, qs) = views_and_queries(fx);
        let p = &fx.kb.entries()[3000].ic;
        let w = Weights::of(p);
        b.bench(|| ic::d_i_within(divan::black_box(p), &w, &qs[0], f64::INFINITY));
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

#[divan::bench(sample_count = 10)]
fn likelihood_16_views(b: Bencher) {
    let fx = data(6000);
    let (views, _) = views_and_queries(fx);
    let lik = Likelihood::new(&fx.kb, Candidates::Exact);
    let mut m = Vec::new();
    lik.log_likelihood(&fx.seed, &views, &mut m).unwrap();
    let hints: Vec<usize> = m.iter().map(|x| x.best).collect();
    b.bench_local(|| lik.log_likelihood_from(&fx.seed, &views, &hints, &mut m));
}

fn target<'a>(
    fx: &'a Fixture,
    prior: &'a PhysicalPrior<Anatomical>,
    lik: &'a Likelihood<'a>,
) -> PairPosterior<'a, Anatomical, InteractionCoordinates> {
    let (views, _) = views_and_queries(fx);
    let mut t = PairPosterior {
        prior,
        likelihood: lik,
        views,
        use_likelihood: true,
        truncation: None,
    };
    let f0 = t.evaluate(&ik(&fx.seed)).log_posterior;
    t.truncation = Some(Truncation::new(f0, 100.0));
    t
}

fn bench_steps<P>(b: Bencher, proposal: &P)
where
    P: for<'t> Proposal<PairPosterior<'t, Anatomical, InteractionCoordinates>>,
{
    let fx = data(6000);
    let prior = pairlift::default_prior();
    let lik = Likelihood::new(&fx.kb, Candidates::Exact);
    let t = target(fx, &prior, &lik);
    let seed: Params = ik(&fx.seed);
    let mut s = ChainState::start(&t, proposal, seed);
    let mut rng = chain_rng(1, 0);
    b.bench_local(|| step(&t, proposal, &mut s, &mut rng));
}

#[divan::bench_group(sample_count = 20)]
mod mh_step {
    use super::*;

    #[divan::bench]
    fn velocity(b: Bencher) {
        bench_steps(b, &VelocityBiased::new(SampleSettings::default().velocity));
    }

    #[divan::bench]
    fn gaussian(b: Bencher) {
        bench_steps(b, &Gaussian::new(SampleSettings::default().widths));
    }
}
