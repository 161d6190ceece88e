//! The joint-limit seam: how many joints of a person break their limits, and the nearest valid pose.

use crate::skeleton::{NJ, Person};

/// A joint-limit model for one person (the isvalid and theta_bar of eq. 2).
///
/// Models see joint positions, so any model (angle ranges, pose-conditioned occupancy grids)
/// fits behind it; the prior measures `|theta - theta_bar|` in parameter space.
///
/// # Example
///
/// A model that only asks that each ankle be below its knee (y is up): the nearest valid
/// pose mirrors a raised shin's direction in the horizontal plane, which keeps its length.
///
/// ```
/// use pairlift_core::demo;
/// use pairlift_core::prior::{Capsules, JointLimits, PhysicalPrior, SelfPairs};
/// use pairlift_core::skeleton::{Person, joint};
///
/// struct AnklesBelowKnees;
///
/// const SHINS: [(usize, usize); 2] = [
///     (joint::R_KNEE, joint::R_ANKLE),
///     (joint::L_KNEE, joint::L_ANKLE),
/// ];
///
/// impl JointLimits for AnklesBelowKnees {
///     fn name(&self) -> &str {
///         "ankles-below-knees"
///     }
///     fn violations(&self, person: &Person) -> usize {
///         SHINS.iter().filter(|&&(k, a)| person[a].y > person[k].y).count()
///     }
///     fn nearest_valid(&self, person: &Person) -> Person {
///         let mut p = *person;
///         for (k, a) in SHINS {
///             let d = p[a] - p[k];
///             if d.y > 0.0 {
///                 p[a].y = p[k].y - d.y; // the ankle has no children to carry along
///             }
///         }
///         p
///     }
/// }
///
/// // The choice can be made at run time: a boxed model is a model.
/// let limits: Box<dyn JointLimits> = Box::new(AnklesBelowKnees);
/// let prior = PhysicalPrior::new(limits, Capsules::new(SelfPairs::OneBoneApart));
///
/// let mut pair = demo::couple(0.0);
/// assert_eq!(prior.evaluate_pair(&pair).n_invalid, 0);
///
/// // Raise A's right ankle above its knee: one invalid joint, and the prior drops.
/// let before = prior.evaluate_pair(&pair).log_prior;
/// let (k, a) = (joint::R_KNEE, joint::R_ANKLE);
/// pair.0[a].y = 2.0 * pair.0[k].y - pair.0[a].y;
/// let after = prior.evaluate_pair(&pair);
/// assert_eq!((after.n_invalid, prior.limits.name()), (1, "ankles-below-knees"));
/// assert!(after.log_prior < before);
/// ```
pub trait JointLimits: Send + Sync {
    /// A short name for run.json and messages.
    fn name(&self) -> &str;
    /// The number of joints of `person` that break their limits.
    fn violations(&self, person: &Person) -> usize;
    /// The nearest pose the model accepts: bones keep their lengths, only directions move.
    fn nearest_valid(&self, person: &Person) -> Person;
    /// Which joints break their limits (the bone ending in each), for moves that ask where
    /// (the depth reflections' eligibility). Default, for a model that only counts: every
    /// joint where any breaks.
    fn invalid_joints(&self, person: &Person) -> [bool; NJ] {
        [self.violations(person) > 0; NJ]
    }
}

/// A boxed model is a model, so the choice can be made at run time.
impl<T: JointLimits + ?Sized> JointLimits for Box<T> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn violations(&self, person: &Person) -> usize {
        (**self).violations(person)
    }
    fn nearest_valid(&self, person: &Person) -> Person {
        (**self).nearest_valid(person)
    }
    fn invalid_joints(&self, person: &Person) -> [bool; NJ] {
        (**self).invalid_joints(person)
    }
}
