//! The physical prior of eq. 2: joint limits, interpenetration, and their combination.

pub mod limits;

pub use limits::JointLimits;
