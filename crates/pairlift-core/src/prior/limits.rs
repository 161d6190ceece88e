//! The joint-limit seam: how many joints of a person break their limits, and the nearest valid pose.

use crate::skeleton::Person;

/// A joint-limit model for one person (the isvalid and theta_bar of eq. 2).
///
/// Models see joint positions, so any model (angle ranges, pose-conditioned occupancy grids)
/// fits behind it; the prior measures `|theta - theta_bar|` in parameter space.
pub trait JointLimits: Send + Sync {
    /// A short name for run.json and messages.
    fn name(&self) -> &str;
    /// The number of joints of `person` that break their limits.
    fn violations(&self, person: &Person) -> usize;
    /// The nearest pose the model accepts: bones keep their lengths, only directions move.
    fn nearest_valid(&self, person: &Person) -> Person;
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
}
