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
//! let seed = gauge_params(&pairlift::core::demo::couple(4.0));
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

/// The demo's 2D annotations: the built-in couple in 8 clips of 30 frames from random views.
pub fn demo_annotations(seed: u64) -> Vec<Sequence> {
    const CLIPS: usize = 8;
    const LEN: usize = 30;
    let frames = pairlift_core::demo::animation(8.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..CLIPS)
        .map(|c| {
            let start = c * (frames.len() - LEN) / (CLIPS - 1);
            let clip = render_clip(
                &frames[start..start + LEN],
                realistic_view(&mut rng),
                Pixels::default(),
                start as i64,
            )
            .expect("the demo couple always has a local frame");
            Sequence {
                name: format!("demo-clip-{c}"),
                frames: clip.frames,
            }
        })
        .collect()
}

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
