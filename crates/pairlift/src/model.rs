//! What score, sample and demo share: the prior, the likelihood and their settings.

use pairlift_core::prior::{Anatomical, Capsules, PhysicalPrior, SelfPairs};

/// The default physical prior: the anatomical joint limits and capsules (one-bone-apart rule).
pub fn default_prior() -> PhysicalPrior<Anatomical> {
    PhysicalPrior::new(
        Anatomical::built_in(),
        Capsules::new(SelfPairs::OneBoneApart),
    )
}
