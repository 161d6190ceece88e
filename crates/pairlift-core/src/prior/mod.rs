//! The physical prior of eq. 2: joint limits, interpenetration, and their combination.

pub mod akhter;
pub mod limits;

pub use akhter::AkhterBlack;
pub use limits::JointLimits;
