//! BVH motion capture: a reader, forward kinematics (SPEC 9) and a mapping of BVH joints to the
//! 17-joint skeleton (SPEC 1), for the salsa data and any other BVH take.
//!
//! The reader is written by hand, on purpose. The format is small (a joint tree of `OFFSET` and
//! `CHANNELS`, then one row of numbers a frame), SPEC 9 pins its semantics exactly (channels apply
//! in the order listed, degrees, translate-then-rotate), and the BVH crates we looked at do not
//! expose the per-joint channel order as data, or refuse hostile input with a line number.
//! Here every error names its 1-based line, and input never makes the reader panic, loop, or
//! allocate more than a small multiple of the input's own size (the `Frames:` count from the
//! header only bounds what is accepted; memory grows as rows actually arrive).
//!
//! Grammar accepted (whitespace-separated words; a frame is one line):
//!
//! ```text
//! HIERARCHY
//! ROOT name { OFFSET x y z [CHANNELS n c1 .. cn] (JOINT name { .. } | End Site { OFFSET x y z })* }
//! MOTION
//! Frames: N
//! Frame Time: t
//! N lines of as many numbers as the hierarchy has channels (blank lines are skipped)
//! ```
//!
//! Joint names are single words and unique; a channel is one of `Xposition Yposition Zposition
//! Xrotation Yrotation Zrotation`, each at most once a joint, in any order; nesting is at most
//! [`MAX_DEPTH`] joints deep; every number must be finite.

use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

use glam::{DAffine3, DMat3, DVec3};
use pairlift_core::skeleton::{NAMES, NJ, Person, PosePair, joint_index};
use serde::{Deserialize, Serialize};

mod fk;
mod mapping;
mod parse;
#[cfg(test)]
mod tests;
pub mod write;

pub use mapping::{JointMapping, load_pair, pair_takes};
pub use parse::{parse, read};

/// Deepest joint nesting [`parse`] accepts (the root is depth 1).
pub const MAX_DEPTH: usize = 256;

/// Longest piece of input quoted back in an error message, in characters.
const QUOTE_MAX: usize = 40;

/// Everything that can go wrong reading BVH, mapping its joints, or pairing two takes.
#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    /// The text is not BVH as this reader accepts it; `line` is 1-based.
    #[error("line {line}: {msg}")]
    Parse {
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong there.
        msg: String,
    },
    /// A file could not be read.
    #[error("cannot read {}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// An error in one named file.
    #[error("{}: {error}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The error in it.
        error: Box<BvhError>,
    },
    /// An error pairing two named files.
    #[error("{} and {}: {error}", a.display(), b.display())]
    Pair {
        /// Person A's file.
        a: PathBuf,
        /// Person B's file.
        b: PathBuf,
        /// The error.
        error: Box<BvhError>,
    },
    /// The mapping names a BVH joint the take does not have.
    #[error("{file}: the mapping puts {joint} on BVH joint `{name}`, which the file does not have")]
    MissingJoint {
        /// The take's file, or `BVH text` for a take parsed from a string.
        file: String,
        /// The skeleton joint (SPEC 1 name).
        joint: &'static str,
        /// The BVH joint name that is missing.
        name: String,
    },
    /// A joint mapping is invalid.
    #[error("joint mapping: {msg}")]
    Mapping {
        /// What is wrong.
        msg: String,
    },
    /// Forward kinematics produced a non-finite position (offsets or angles too large).
    #[error("{file}: frame {frame}: joint positions are not finite")]
    NonFinite {
        /// The take's file, or `BVH text`.
        file: String,
        /// 0-based frame.
        frame: usize,
    },
    /// Pose-pairs cannot be written as BVH (see [`crate::bvh::write`]).
    #[error("BVH export: {msg}")]
    Export {
        /// What is wrong.
        msg: String,
    },
    /// Two takes to be paired have different frame counts.
    #[error("the two takes differ in length: {a} frames and {b} frames")]
    FrameCounts {
        /// Person A's frames.
        a: usize,
        /// Person B's frames.
        b: usize,
    },
}

fn perr(line: usize, msg: impl Into<String>) -> BvhError {
    BvhError::Parse {
        line,
        msg: msg.into(),
    }
}

/// A piece of input for a message, cut to [`QUOTE_MAX`] characters.
pub(crate) fn quote(s: &str) -> String {
    match s.char_indices().nth(QUOTE_MAX) {
        Some((i, _)) => format!("`{}...`", &s[..i]),
        None => format!("`{s}`"),
    }
}

/// One BVH channel: a translation or a rotation (degrees) about a parent-frame axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Translation along x.
    Xposition,
    /// Translation along y.
    Yposition,
    /// Translation along z.
    Zposition,
    /// Rotation about x, degrees.
    Xrotation,
    /// Rotation about y, degrees.
    Yrotation,
    /// Rotation about z, degrees.
    Zrotation,
}

impl Channel {
    /// The channel of a BVH channel name (case-sensitive, as written in files).
    pub fn from_name(s: &str) -> Option<Channel> {
        Some(match s {
            "Xposition" => Channel::Xposition,
            "Yposition" => Channel::Yposition,
            "Zposition" => Channel::Zposition,
            "Xrotation" => Channel::Xrotation,
            "Yrotation" => Channel::Yrotation,
            "Zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }

    /// The BVH name of this channel.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One joint of the hierarchy (`ROOT` or `JOINT`); End Sites belong to their joint.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Its name, unique in the file.
    pub name: String,
    /// Index of its parent in [`Bvh::joints`]; `None` for the root. Parents come first.
    pub parent: Option<usize>,
    /// `OFFSET`: its origin in the parent's frame, file units.
    pub offset: DVec3,
    /// `CHANNELS`, in the order listed (the order they apply in).
    pub channels: Vec<Channel>,
    /// Index of its first channel in a frame's row.
    pub first_channel: usize,
    /// Offsets of its End Sites, in its own frame.
    pub end_sites: Vec<DVec3>,
}

/// A parsed BVH take: the joint tree and its frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    joints: Vec<Joint>,
    by_name: HashMap<String, usize>,
    channels: usize,
    frame_time: f64,
    motion: Vec<f64>,
    path: Option<PathBuf>,
}

impl Bvh {
    /// The joints, parents before children, in file order.
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.motion.len() / self.channels
    }

    /// Seconds a frame (`Frame Time:`).
    pub fn frame_time(&self) -> f64 {
        self.frame_time
    }

    /// Numbers in one frame's row (all joints' channels).
    pub fn channel_count(&self) -> usize {
        self.channels
    }

    /// The row of frame `frame`, or `None` past the end.
    pub fn frame(&self, frame: usize) -> Option<&[f64]> {
        let start = frame.checked_mul(self.channels)?;
        self.motion.get(start..start.checked_add(self.channels)?)
    }

    /// The file this take was read from, if [`read`] made it.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    fn file_label(&self) -> String {
        match &self.path {
            Some(p) => p.display().to_string(),
            None => "BVH text".to_owned(),
        }
    }
}
