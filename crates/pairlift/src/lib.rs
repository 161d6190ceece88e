//! # pairlift
//!
//! Lifting by sampling: plausible, closely interacting 3D pose-pairs from 2D annotations, by
//! Markov chain Monte Carlo (Yin et al., "A Sampling Approach to Generating Closely Interacting
//! 3D Pose-pairs from 2D Annotations", IEEE TVCG). Load annotations, make a seed, draw samples:
//!
//! ```
//! use pairlift::core::{knowledge::KnowledgeBase, likelihood::{Candidates, Likelihood}};
//! use pairlift::core::{pose::gauge_params, sampler::run::{run, Density, SampleSettings, Session, VecSink}, view::{ViewKde, SIGMA_V}};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let dir = std::env::temp_dir().join(format!("pairlift-doc-{}", std::process::id()));
//! # std::fs::create_dir_all(&dir)?;
//! # let path = dir.join("annotations.json");
//! # let clips = pairlift::demo_annotations(1);
//! # std::fs::write(&path, pairlift::io::json::annotations_json(&clips))?;
//! // 2D annotations in the pairlift.annotations2d format (SPEC 2).
//! let sequences = pairlift::io::json::read_annotations(&path)?;
//! let kb = KnowledgeBase::new(&sequences)?;
//! let kde = ViewKde::new(kb.views(), SIGMA_V).expect("at least one view");
//!
//! // A seed pose-pair (here the built-in demo couple; `pairlift::io::json::read_posepairs`
//! // or `pairlift::io::bvh::load_pair` read yours) as the 108 parameters, in person A's root
//! // frame (the gauge the chains and their samples use); its bone lengths stay for the run.
//! let seed = gauge_params(&pairlift::core::demo::seed());
//!
//! // Two chains of 50 steps, the posterior of eqs. 1-11 with the anatomical prior; each chain's
//! // 4 view samples move with it (SPEC 6).
//! let prior = pairlift::default_prior();
//! let likelihood = Likelihood::new(&kb, Candidates::Exact);
//! let settings = SampleSettings { chains: 2, steps: 50, views: 4, ..SampleSettings::default() };
//! let mut samples = VecSink::default();
//! let stop = std::sync::atomic::AtomicBool::new(false);
//! let density = Density { prior: &prior, likelihood: &likelihood, kde: &kde };
//! let session = Session { resume: None, sink: &mut samples, stop: &stop, progress: &mut |_| {} };
//! let chains = run(&density, &[seed], &settings, session)?;
//! assert_eq!(samples.records.len(), 100);
//! println!("acceptance {:.2}, first sample's pelvis {:?}", chains[0].acceptance, samples.records[0].joints[0]);
//! # Ok(())
//! # }
//! ```
//!
//! The crates: [`core`] holds the method (no files), [`io`] every format and the run folder,
//! [`eval`] reports and pictures. The `pairlift` command line is a thin layer over them.

pub mod arviz;
pub mod commands;
pub mod completion2d;
pub mod completion3d;
pub mod explain;
pub mod reference;
pub mod run;
pub mod shard;

pub use pairlift_core as core;
pub use pairlift_eval as eval;
pub use pairlift_io as io;

use pairlift_core::knowledge::Sequence;
use pairlift_core::prior::{Anatomical, Capsules, JointLimits, PhysicalPrior, SelfPairs};
use pairlift_core::synth::{Pixels, realistic_view, render_clip};
use rand::SeedableRng;

/// The default physical prior: the anatomical joint limits and capsules (one-bone-apart rule).
pub fn default_prior() -> PhysicalPrior<Anatomical> {
    PhysicalPrior::new(
        Anatomical::built_in(),
        Capsules::new(SelfPairs::OneBoneApart),
    )
}

/// The built-in demo's annotations: the procedural couple's routine
/// ([`pairlift_core::demo::couple`], 10 s) cut into [`DEMO_CLIPS`] clips of [`DEMO_CLIP_LEN`]
/// frames that cover it end to end, each seen by its own camera at a random realistic view,
/// with a keypoint detector's faults: Gaussian noise of [`DEMO_NOISE_PX`] pixels on every
/// point, and now and then a wrist or an ankle missed for a few frames (hidden, SPEC 5a).
/// Deterministic in `seed`.
pub fn demo_annotations(seed: u64) -> Vec<Sequence> {
    use rand::RngExt;
    use rand_distr::{Distribution, Normal};
    let frames = pairlift_core::demo::animation(pairlift_core::demo::SECONDS);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, DEMO_NOISE_PX).expect("a positive width");
    use pairlift_core::skeleton::joint::{L_ANKLE, L_WRIST, R_ANKLE, R_WRIST};
    let extremities = [L_WRIST, R_WRIST, L_ANKLE, R_ANKLE];
    (0..DEMO_CLIPS)
        .map(|c| {
            let start = c * (frames.len() - DEMO_CLIP_LEN) / (DEMO_CLIPS - 1);
            let clip = render_clip(
                &frames[start..start + DEMO_CLIP_LEN],
                realistic_view(&mut rng),
                Pixels::default(),
                start as i64,
            )
            .expect("the demo couple always has a local frame");
            let mut frames = clip.frames;
            for f in &mut frames {
                for p in f.persons.iter_mut().flatten() {
                    *p += glam::DVec2::new(noise.sample(&mut rng), noise.sample(&mut rng));
                }
            }
            // One missed extremity a clip, for 3 to 8 frames.
            let (who, joint) = (
                rng.random_range(0..2usize),
                extremities[rng.random_range(0..extremities.len())],
            );
            let len = rng.random_range(3..=8usize);
            let from = rng.random_range(0..DEMO_CLIP_LEN - len);
            for f in &mut frames[from..from + len] {
                f.seen[who][joint] = false;
            }
            Sequence {
                name: format!("demo-clip-{c}"),
                frames,
            }
        })
        .collect()
}

/// The demo's clips.
pub const DEMO_CLIPS: usize = 10;
/// Frames in each demo clip (1 s at 30 fps).
pub const DEMO_CLIP_LEN: usize = 30;
/// The demo detector's noise, pixels (standard deviation; 400 pixels a metre).
pub const DEMO_NOISE_PX: f64 = 2.0;

/// The prior with the anatomical limits, or with Akhter & Black's model read from a user's
/// `jointAngleModel_v2.mat` (research-only licence: pairlift never ships it).
pub fn prior_with(
    akhter_black: Option<&std::path::Path>,
) -> Result<PhysicalPrior<Box<dyn JointLimits>>, pairlift_io::akhter::AkhterLoadError> {
    let limits: Box<dyn JointLimits> = match akhter_black {
        None => Box::new(Anatomical::built_in()),
        Some(p) => Box::new(pairlift_io::akhter::load_akhter_black(p)?),
    };
    Ok(PhysicalPrior::new(
        limits,
        Capsules::new(SelfPairs::OneBoneApart),
    ))
}
