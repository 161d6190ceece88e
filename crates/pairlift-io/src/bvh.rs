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
    /// Pose-pairs cannot be written as BVH (see [`crate::bvh_write`]).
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

/// Words of the text, each with its 1-based line, with one word of look-ahead.
struct Cursor<'a> {
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    words: std::str::SplitAsciiWhitespace<'a>,
    line: usize,
    peeked: Option<(usize, &'a str)>,
}

impl<'a> Cursor<'a> {
    fn new(text: &'a str) -> Self {
        Cursor {
            lines: text.lines().enumerate(),
            words: "".split_ascii_whitespace(),
            line: 1,
            peeked: None,
        }
    }

    fn next(&mut self) -> Option<(usize, &'a str)> {
        if let Some(p) = self.peeked.take() {
            return Some(p);
        }
        loop {
            if let Some(w) = self.words.next() {
                return Some((self.line, w));
            }
            let (i, l) = self.lines.next()?;
            self.line = i + 1;
            self.words = l.split_ascii_whitespace();
        }
    }

    fn peek(&mut self) -> Option<(usize, &'a str)> {
        if self.peeked.is_none() {
            self.peeked = self.next();
        }
        self.peeked
    }

    /// The next word, or an error at the end of the text saying what was expected.
    fn want(&mut self, what: &str) -> Result<(usize, &'a str), BvhError> {
        self.next().ok_or_else(|| {
            perr(
                self.line,
                format!("the file ends where {what} was expected"),
            )
        })
    }

    /// Requires the next word to be `word`.
    fn require(&mut self, word: &str, context: &str) -> Result<usize, BvhError> {
        let (line, w) = self.want(&format!("`{word}` {context}"))?;
        if w == word {
            Ok(line)
        } else {
            Err(perr(
                line,
                format!("expected `{word}` {context}, found {}", quote(w)),
            ))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, BvhError> {
        let (line, w) = self.want(what)?;
        finite(w).map_err(|why| perr(line, format!("{what}: {} {why}", quote(w))))
    }
}

/// A finite number, or why the word is not one.
fn finite(w: &str) -> Result<f64, &'static str> {
    match w.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) if v.is_nan() => Err("is NaN, not a finite number"),
        Ok(_) => Err("is infinite, not a finite number"),
        Err(_) => Err("is not a number"),
    }
}

#[derive(Default)]
struct Builder {
    joints: Vec<Joint>,
    by_name: HashMap<String, usize>,
    channels: usize,
}

impl Builder {
    /// Reads `name { OFFSET x y z [CHANNELS ..]` after `ROOT`/`JOINT`; returns the joint's index.
    fn open_joint(
        &mut self,
        cur: &mut Cursor<'_>,
        parent: Option<usize>,
    ) -> Result<usize, BvhError> {
        let (line, name) = cur.want("a joint name")?;
        if name == "{" || name == "}" {
            return Err(perr(line, format!("expected a joint name, found `{name}`")));
        }
        if self.by_name.contains_key(name) {
            return Err(perr(line, format!("duplicate joint name {}", quote(name))));
        }
        let ctx = format!("after joint name {}", quote(name));
        cur.require("{", &ctx)?;
        cur.require("OFFSET", &format!("to open joint {}", quote(name)))?;
        let mut offset = DVec3::ZERO;
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            offset[k] = cur.number(&format!("OFFSET {axis} of joint {}", quote(name)))?;
        }
        let first_channel = self.channels;
        let mut channels = Vec::new();
        if let Some((_, "CHANNELS")) = cur.peek() {
            cur.next();
            let (line, w) = cur.want("the channel count")?;
            let n = match w.parse::<usize>() {
                Ok(n) if n <= 6 => n,
                _ => {
                    return Err(perr(
                        line,
                        format!(
                            "CHANNELS of joint {}: {} is not a channel count 0..=6",
                            quote(name),
                            quote(w)
                        ),
                    ));
                }
            };
            for _ in 0..n {
                let (line, w) = cur.want("a channel name")?;
                let ch = Channel::from_name(w).ok_or_else(|| {
                    perr(
                        line,
                        format!(
                            "joint {}: {} is not a channel name (Xposition, Yposition, \
                             Zposition, Xrotation, Yrotation, Zrotation)",
                            quote(name),
                            quote(w)
                        ),
                    )
                })?;
                if channels.contains(&ch) {
                    return Err(perr(
                        line,
                        format!("joint {}: channel {ch} listed twice", quote(name)),
                    ));
                }
                channels.push(ch);
            }
            self.channels += n;
        }
        let index = self.joints.len();
        self.by_name.insert(name.to_owned(), index);
        self.joints.push(Joint {
            name: name.to_owned(),
            parent,
            offset,
            channels,
            first_channel,
            end_sites: Vec::new(),
        });
        Ok(index)
    }

    /// The joint and channel of a row's channel index, for messages.
    fn channel_label(&self, c: usize) -> String {
        for j in &self.joints {
            if c >= j.first_channel && c < j.first_channel + j.channels.len() {
                return format!("{} {}", j.name, j.channels[c - j.first_channel]);
            }
        }
        "?".into()
    }
}

/// Parses BVH text (see the module doc for what is accepted).
pub fn parse(text: &str) -> Result<Bvh, BvhError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut cur = Cursor::new(text);
    cur.require("HIERARCHY", "at the start of the file")?;
    cur.require("ROOT", "after HIERARCHY")?;
    let mut b = Builder::default();
    let root = b.open_joint(&mut cur, None)?;
    let mut stack = vec![root];
    while let Some(&top) = stack.last() {
        let Some((line, w)) = cur.next() else {
            return Err(perr(
                cur.line,
                format!(
                    "the file ends inside joint {}; expected `}}`",
                    quote(&b.joints[top].name)
                ),
            ));
        };
        match w {
            "JOINT" => {
                if stack.len() >= MAX_DEPTH {
                    return Err(perr(line, format!("joints nest deeper than {MAX_DEPTH}")));
                }
                let j = b.open_joint(&mut cur, Some(top))?;
                stack.push(j);
            }
            "End" => {
                cur.require("Site", "after `End`")?;
                cur.require("{", "after `End Site`")?;
                cur.require("OFFSET", "in End Site")?;
                let mut o = DVec3::ZERO;
                for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                    o[k] = cur.number(&format!(
                        "End Site OFFSET {axis} of joint {}",
                        quote(&b.joints[top].name)
                    ))?;
                }
                cur.require("}", "to close End Site")?;
                b.joints[top].end_sites.push(o);
            }
            "}" => {
                stack.pop();
            }
            _ => {
                return Err(perr(
                    line,
                    format!(
                        "expected JOINT, End Site or `}}` in joint {}, found {}",
                        quote(&b.joints[top].name),
                        quote(w)
                    ),
                ));
            }
        }
    }
    match cur.next() {
        Some((_, "MOTION")) => {}
        Some((line, "ROOT")) => {
            return Err(perr(line, "a second ROOT: only one is supported"));
        }
        Some((line, w)) => {
            return Err(perr(
                line,
                format!("expected MOTION after the hierarchy, found {}", quote(w)),
            ));
        }
        None => {
            return Err(perr(
                cur.line,
                "the file ends after the hierarchy: MOTION is missing",
            ));
        }
    }
    if b.channels == 0 {
        return Err(perr(cur.line, "the hierarchy declares no channels"));
    }
    let frames_line = cur.require("Frames:", "after MOTION")?;
    let (line, w) = cur.want("the frame count")?;
    let frames: usize = w
        .parse()
        .map_err(|_| perr(line, format!("Frames: {} is not a frame count", quote(w))))?;
    cur.require("Frame", "after the frame count")?;
    cur.require("Time:", "after `Frame`")?;
    let (line, w) = cur.want("the frame time")?;
    let frame_time = match finite(w) {
        Ok(t) if t >= 0.0 => t,
        Ok(_) => return Err(perr(line, format!("Frame Time: {} is negative", quote(w)))),
        Err(why) => return Err(perr(line, format!("Frame Time: {} {why}", quote(w)))),
    };
    if let Some(w) = cur.words.next() {
        return Err(perr(
            line,
            format!("unexpected {} after the frame time", quote(w)),
        ));
    }

    let c = b.channels;
    // The header count is not trusted for allocation: each number takes at least two bytes.
    let mut motion = Vec::with_capacity(frames.saturating_mul(c).min(text.len() / 2 + 1));
    let mut read = 0usize;
    let mut last_line = cur.line;
    for (i, l) in cur.lines.by_ref() {
        let line = i + 1;
        last_line = line;
        let mut words = l.split_ascii_whitespace().peekable();
        if words.peek().is_none() {
            continue;
        }
        if read == frames {
            return Err(perr(
                line,
                format!(
                    "more frames than the {frames} that `Frames:` (line {frames_line}) announces"
                ),
            ));
        }
        let mut found = 0usize;
        for w in words {
            if found < c {
                let v = finite(w).map_err(|why| {
                    perr(
                        line,
                        format!(
                            "frame {read}, number {} ({}): {} {why}",
                            found + 1,
                            b.channel_label(found),
                            quote(w)
                        ),
                    )
                })?;
                motion.push(v);
            }
            found += 1;
        }
        if found != c {
            return Err(perr(
                line,
                format!("expected {c} numbers in frame {read}, found {found}"),
            ));
        }
        read += 1;
    }
    if read < frames {
        return Err(perr(
            last_line,
            format!(
                "the file ends after {read} frames; `Frames:` (line {frames_line}) says {frames}"
            ),
        ));
    }
    Ok(Bvh {
        joints: b.joints,
        by_name: b.by_name,
        channels: c,
        frame_time,
        motion,
        path: None,
    })
}

/// Reads and parses a BVH file; errors name the file.
pub fn read(path: impl AsRef<Path>) -> Result<Bvh, BvhError> {
    let path = path.as_ref();
    let text = crate::read_text(path, "a BVH file").map_err(|error| BvhError::Io {
        path: path.to_owned(),
        error,
    })?;
    let mut bvh = parse(&text).map_err(|e| BvhError::File {
        path: path.to_owned(),
        error: Box::new(e),
    })?;
    bvh.path = Some(path.to_owned());
    Ok(bvh)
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

    /// World transform of each joint at frame `frame` (SPEC 9): parent × translate(OFFSET +
    /// position channels) × R, with R the rotation channels multiplied in the order listed.
    ///
    /// # Panics
    /// If `frame >= self.frame_count()`.
    pub fn world_transforms(&self, frame: usize) -> Vec<DAffine3> {
        let Some(row) = self.frame(frame) else {
            panic!(
                "frame {frame} out of range: the take has {} frames",
                self.frame_count()
            );
        };
        let mut out: Vec<DAffine3> = Vec::with_capacity(self.joints.len());
        for j in &self.joints {
            let mut t = j.offset;
            let mut r = DMat3::IDENTITY;
            for (ch, v) in j.channels.iter().zip(&row[j.first_channel..]) {
                match ch {
                    Channel::Xposition => t.x += v,
                    Channel::Yposition => t.y += v,
                    Channel::Zposition => t.z += v,
                    Channel::Xrotation => r *= DMat3::from_rotation_x(v.to_radians()),
                    Channel::Yrotation => r *= DMat3::from_rotation_y(v.to_radians()),
                    Channel::Zrotation => r *= DMat3::from_rotation_z(v.to_radians()),
                }
            }
            let local = DAffine3::from_mat3_translation(r, t);
            // Parents precede children, so `out[p]` exists.
            let world = match j.parent {
                Some(p) => out[p] * local,
                None => local,
            };
            out.push(world);
        }
        out
    }

    /// World position of each joint's origin at frame `frame`, file units.
    ///
    /// # Panics
    /// If `frame >= self.frame_count()`.
    pub fn world_positions(&self, frame: usize) -> Vec<DVec3> {
        self.world_transforms(frame)
            .into_iter()
            .map(|t| t.translation)
            .collect()
    }

    /// The BVH joint indices of each of the 17 joints under `mapping`; errors name a missing one.
    pub fn resolve(&self, mapping: &JointMapping) -> Result<[Vec<usize>; NJ], BvhError> {
        let mut out: [Vec<usize>; NJ] = Default::default();
        for (k, names) in mapping.joints.iter().enumerate() {
            for n in names {
                let i = self.joint_index(n).ok_or_else(|| BvhError::MissingJoint {
                    file: self.file_label(),
                    joint: NAMES[k],
                    name: n.clone(),
                })?;
                out[k].push(i);
            }
        }
        Ok(out)
    }

    /// One [`Person`] a frame, in metres, under `mapping`.
    pub fn persons(&self, mapping: &JointMapping) -> Result<Vec<Person>, BvhError> {
        let idx = self.resolve(mapping)?;
        let mut out = Vec::with_capacity(self.frame_count());
        for f in 0..self.frame_count() {
            let pos = self.world_positions(f);
            let mut p = [DVec3::ZERO; NJ];
            for (dst, ids) in p.iter_mut().zip(&idx) {
                let sum: DVec3 = ids.iter().map(|&i| pos[i]).sum();
                *dst = sum / ids.len() as f64 * mapping.scale;
            }
            if !p.iter().all(|v| v.is_finite()) {
                return Err(BvhError::NonFinite {
                    file: self.file_label(),
                    frame: f,
                });
            }
            out.push(p);
        }
        Ok(out)
    }
}

/// Which BVH joint(s) each of the 17 joints is (their mean where several), and the unit scale.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawMapping", into = "RawMapping")]
pub struct JointMapping {
    scale: f64,
    joints: [Vec<String>; NJ],
}

/// The file form of a [`JointMapping`]: `scale` and a `joints` table keyed by SPEC 1 names.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMapping {
    scale: f64,
    joints: BTreeMap<String, Vec<String>>,
}

impl TryFrom<RawMapping> for JointMapping {
    type Error = String;

    fn try_from(raw: RawMapping) -> Result<Self, String> {
        let mut joints: [Vec<String>; NJ] = Default::default();
        for (k, names) in raw.joints {
            let j = joint_index(&k).ok_or_else(|| {
                format!("`{k}` is not one of the 17 joints ({})", NAMES.join(", "))
            })?;
            joints[j] = names;
        }
        JointMapping::new(raw.scale, joints).map_err(|e| match e {
            BvhError::Mapping { msg } => msg,
            other => other.to_string(),
        })
    }
}

impl From<JointMapping> for RawMapping {
    fn from(m: JointMapping) -> Self {
        RawMapping {
            scale: m.scale,
            joints: NAMES.iter().map(|n| n.to_string()).zip(m.joints).collect(),
        }
    }
}

impl JointMapping {
    /// A mapping from BVH joint names per joint (SPEC 1 order) and metres per file unit.
    pub fn new(scale: f64, joints: [Vec<String>; NJ]) -> Result<Self, BvhError> {
        let bad = |msg: String| BvhError::Mapping { msg };
        if !(scale.is_finite() && scale > 0.0) {
            return Err(bad(format!(
                "scale {scale} is not a positive finite number"
            )));
        }
        for (k, names) in joints.iter().enumerate() {
            if names.is_empty() {
                return Err(bad(format!("joint {} is not mapped", NAMES[k])));
            }
            if names.iter().any(|n| n.is_empty()) {
                return Err(bad(format!(
                    "joint {} has an empty BVH joint name",
                    NAMES[k]
                )));
            }
        }
        Ok(JointMapping { scale, joints })
    }

    /// The CMU salsa mapping (SPEC 9): generic Poser-style joints, metres = file units / 0.76.
    pub fn cmu_salsa() -> Self {
        let s = |names: &[&str]| names.iter().map(|n| n.to_string()).collect::<Vec<_>>();
        JointMapping {
            scale: 1.0 / 0.76,
            joints: [
                s(&["hip"]),
                s(&["rThigh"]),
                s(&["rShin"]),
                s(&["rFoot"]),
                s(&["lThigh"]),
                s(&["lShin"]),
                s(&["lFoot"]),
                s(&["chest"]),
                s(&["neck"]),
                s(&["head"]),
                s(&["leftEye", "rightEye"]),
                s(&["lShldr"]),
                s(&["lForeArm"]),
                s(&["lHand"]),
                s(&["rShldr"]),
                s(&["rForeArm"]),
                s(&["rHand"]),
            ],
        }
    }

    /// Metres per file unit.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The BVH joint names of joint `j` (SPEC 1 index).
    ///
    /// # Panics
    /// If `j >= 17`.
    pub fn names(&self, j: usize) -> &[String] {
        &self.joints[j]
    }

    /// Parses a mapping from TOML (`scale = ..`, `[joints] pelvis = ["hip"] ..`).
    pub fn from_toml_str(text: &str) -> Result<Self, BvhError> {
        toml::from_str(text).map_err(|e| BvhError::Mapping { msg: e.to_string() })
    }

    /// Parses a mapping from JSON (`{"scale": .., "joints": {"pelvis": ["hip"], ..}}`).
    pub fn from_json_str(text: &str) -> Result<Self, BvhError> {
        serde_json::from_str(text).map_err(|e| BvhError::Mapping { msg: e.to_string() })
    }

    /// Reads a mapping file: JSON if it ends in `.json`, TOML otherwise; errors name the file.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, BvhError> {
        let path = path.as_ref();
        let text = crate::read_text(path, "a joint mapping (.toml or .json)").map_err(|error| {
            BvhError::Io {
                path: path.to_owned(),
                error,
            }
        })?;
        let json = path.extension().is_some_and(|e| e == "json");
        let m = if json {
            Self::from_json_str(&text)
        } else {
            Self::from_toml_str(&text)
        };
        m.map_err(|e| BvhError::File {
            path: path.to_owned(),
            error: Box::new(e),
        })
    }
}

/// Pairs two takes frame by frame (person A from `a`, B from `b`); frame counts must agree.
pub fn pair_takes(a: &[Person], b: &[Person]) -> Result<Vec<PosePair>, BvhError> {
    if a.len() != b.len() {
        return Err(BvhError::FrameCounts {
            a: a.len(),
            b: b.len(),
        });
    }
    Ok(a.iter()
        .zip(b)
        .map(|(pa, pb)| PosePair::from_persons(pa, pb))
        .collect())
}

/// Reads two BVH files of one take (A and B, one world frame) and pairs them under `mapping`.
pub fn load_pair(
    path_a: impl AsRef<Path>,
    path_b: impl AsRef<Path>,
    mapping: &JointMapping,
) -> Result<Vec<PosePair>, BvhError> {
    let (pa, pb) = (path_a.as_ref(), path_b.as_ref());
    let a = read(pa)?.persons(mapping)?;
    let b = read(pb)?.persons(mapping)?;
    pair_takes(&a, &b).map_err(|e| BvhError::Pair {
        a: pa.to_owned(),
        b: pb.to_owned(),
        error: Box::new(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A root with the given channels and one child at OFFSET 1 2 3; one frame `row`.
    fn two_joints(root_channels: &str, row: &str) -> String {
        let n = root_channels.split_whitespace().count();
        format!(
            "HIERARCHY\nROOT hip\n{{\n  OFFSET 0 0 0\n  CHANNELS {n} {root_channels}\n  \
             JOINT a\n  {{\n    OFFSET 1 2 3\n    End Site\n    {{\n      OFFSET 0 1 0\n    }}\n  \
             }}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n{row}\n"
        )
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).length() < 1e-12
    }

    fn parse_err(text: &str) -> String {
        match parse(text) {
            Ok(_) => panic!("parsed, but should not have:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn channel_order_zxy_is_rz_rx_ry() {
        // By hand, rotations of 90 degrees: Ry(1,2,3) = (3,2,-1); Rx(3,2,-1) = (3,1,2);
        // Rz(3,1,2) = (-1,3,2). Plus the root translation (10,20,30): (9,23,32).
        let text = two_joints(
            "Xposition Yposition Zposition Zrotation Xrotation Yrotation",
            "10 20 30 90 90 90",
        );
        let b = parse(&text).unwrap();
        let p = b.world_positions(0);
        assert!(close(p[0], DVec3::new(10.0, 20.0, 30.0)), "{:?}", p[0]);
        assert!(close(p[1], DVec3::new(9.0, 23.0, 32.0)), "{:?}", p[1]);
        // Listed X Y Z instead: Rx Ry Rz (1,2,3) = Rx Ry (-2,1,3) = Rx (3,1,2) = (3,-2,1).
        let text = two_joints(
            "Xposition Yposition Zposition Xrotation Yrotation Zrotation",
            "10 20 30 90 90 90",
        );
        let p = parse(&text).unwrap().world_positions(0);
        assert!(close(p[1], DVec3::new(13.0, 18.0, 31.0)), "{:?}", p[1]);
    }

    #[test]
    fn degrees_and_position_channels_after_rotations() {
        // Position channels translate before R wherever they are listed (SPEC 9).
        let text = two_joints("Zrotation Xposition", "30 5");
        let p = parse(&text).unwrap().world_positions(0);
        let (s, c) = 30f64.to_radians().sin_cos();
        let want = DVec3::new(5.0, 0.0, 0.0) + DVec3::new(c - 2.0 * s, s + 2.0 * c, 3.0);
        assert!(close(p[1], want), "{:?} vs {want:?}", p[1]);
    }

    #[test]
    fn parent_rotations_compose_and_non_root_positions_count() {
        let text = "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Zrotation\n\
            JOINT a\n{\nOFFSET 1 0 0\nCHANNELS 4 Zrotation Xposition Yposition Zposition\n\
            JOINT b\n{\nOFFSET 1 0 0\n}\n}\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n\
            90 90 0 0 0\n90 0 0 5 0\n";
        let b = parse(text).unwrap();
        assert_eq!(b.frame_count(), 2);
        assert_eq!(b.channel_count(), 5);
        assert_eq!(b.joints()[1].first_channel, 1);
        // Frame 0: a at Rz90(1,0,0) = (0,1,0); b at a + Rz180(1,0,0) = (-1,1,0).
        let p = b.world_positions(0);
        assert!(close(p[1], DVec3::new(0.0, 1.0, 0.0)), "{:?}", p[1]);
        assert!(close(p[2], DVec3::new(-1.0, 1.0, 0.0)), "{:?}", p[2]);
        // Frame 1: a's own translation (0,5,0) is added to its OFFSET in r's frame.
        let p = b.world_positions(1);
        assert!(close(p[1], DVec3::new(-5.0, 1.0, 0.0)), "{:?}", p[1]);
        assert!(close(p[2], DVec3::new(-5.0, 2.0, 0.0)), "{:?}", p[2]);
    }

    #[test]
    fn header_fields_and_quirks() {
        // Leading-dot numbers, CRLF, blank lines between rows, a BOM, `{` on the name's line.
        let text = "\u{feff}HIERARCHY\r\nROOT r {\r\nOFFSET .5 0 0\r\nCHANNELS 1 Yrotation\r\n\
                    }\r\nMOTION\r\nFrames: 2\r\nFrame Time: .0083333\r\n1\r\n\r\n2\r\n\r\n";
        let b = parse(text).unwrap();
        assert_eq!(b.frame_count(), 2);
        assert_eq!(b.frame(1), Some(&[2.0][..]));
        assert_eq!(b.frame(2), None);
        assert_eq!(b.frame_time(), 0.0083333);
        assert_eq!(b.joints()[0].offset, DVec3::new(0.5, 0.0, 0.0));
        assert_eq!(b.joint_index("r"), Some(0));
        assert_eq!(b.path(), None);
        // Zero frames is a valid (empty) take.
        let b = parse(
            "HIERARCHY ROOT r { OFFSET 0 0 0 CHANNELS 1 Xrotation } MOTION Frames: 0 Frame Time: 1",
        )
        .unwrap();
        assert_eq!(b.frame_count(), 0);
    }

    #[test]
    fn truncated_and_overlong_rows_are_refused_with_their_line() {
        let text = two_joints("Xposition Yposition Zposition", "1 2");
        assert_eq!(
            parse_err(&text),
            "line 18: expected 3 numbers in frame 0, found 2"
        );
        let text = two_joints("Xposition Yposition Zposition", "1 2 3 4");
        assert_eq!(
            parse_err(&text),
            "line 18: expected 3 numbers in frame 0, found 4"
        );
        let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: 3");
        let e = parse_err(&format!("{text}2\n\n"));
        assert_eq!(
            e,
            "line 20: the file ends after 2 frames; `Frames:` (line 16) says 3"
        );
        let e = parse_err(&format!("{}2\n", two_joints("Xposition", "1")));
        assert_eq!(
            e,
            "line 19: more frames than the 1 that `Frames:` (line 16) announces"
        );
    }

    #[test]
    fn non_finite_numbers_are_refused() {
        let e = parse_err(&two_joints("Xposition Zrotation", "1 NaN"));
        assert_eq!(
            e,
            "line 18: frame 0, number 2 (hip Zrotation): `NaN` is NaN, not a finite number"
        );
        let e = parse_err(&two_joints("Xposition", "-inf"));
        assert!(e.starts_with("line 18: ") && e.contains("infinite"), "{e}");
        let e = parse_err(&two_joints("Xposition", "1e999"));
        assert!(e.starts_with("line 18: ") && e.contains("infinite"), "{e}");
        let e = parse_err(&two_joints("Xposition", "1,5"));
        assert!(e.contains("`1,5` is not a number"), "{e}");
        let e = parse_err(&two_joints("Xposition", "1").replace("OFFSET 1 2 3", "OFFSET 1 nan 3"));
        assert_eq!(
            e,
            "line 8: OFFSET y of joint `a`: `nan` is NaN, not a finite number"
        );
        let e = parse_err(&two_joints("Xposition", "1").replace("Time: 0.1", "Time: inf"));
        assert!(e.starts_with("line 17: Frame Time:"), "{e}");
    }

    #[test]
    fn huge_frame_counts_fail_cleanly() {
        let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: 4000000000");
        let e = parse_err(&text);
        assert_eq!(
            e,
            "line 18: the file ends after 1 frames; `Frames:` (line 16) says 4000000000"
        );
        let text =
            two_joints("Xposition", "1").replace("Frames: 1", &format!("Frames: {}", usize::MAX));
        assert!(parse_err(&text).contains("the file ends after 1 frames"));
        let text =
            two_joints("Xposition", "1").replace("Frames: 1", "Frames: 99999999999999999999999");
        assert_eq!(
            parse_err(&text),
            "line 16: Frames: `99999999999999999999999` is not a frame count"
        );
        let text = two_joints("Xposition", "1").replace("Frames: 1", "Frames: -1");
        assert!(parse_err(&text).starts_with("line 16: "));
    }

    #[test]
    fn structural_errors_name_their_line() {
        let ok = two_joints("Xposition", "1");
        let motion_at = ok.find("MOTION").unwrap();
        assert_eq!(
            parse_err(&ok[..motion_at]),
            "line 14: the file ends after the hierarchy: MOTION is missing"
        );
        let e = parse_err(&two_joints("Xposition Zrot", "1 2"));
        assert!(
            e.starts_with("line 5: joint `hip`: `Zrot` is not a channel name"),
            "{e}"
        );
        let e = parse_err(&two_joints("Xposition Xposition", "1 2"));
        assert_eq!(e, "line 5: joint `hip`: channel Xposition listed twice");
        let e = parse_err(&ok.replace("CHANNELS 1", "CHANNELS 7"));
        assert!(e.starts_with("line 5: CHANNELS of joint `hip`: `7`"), "{e}");
        let e = parse_err(&ok.replace("JOINT a", "JOINT hip"));
        assert_eq!(e, "line 6: duplicate joint name `hip`");
        assert_eq!(
            parse_err(""),
            "line 1: the file ends where `HIERARCHY` at the start of the file was expected"
        );
        assert!(
            parse_err("HIERARCHY\nROOT").starts_with("line 2: the file ends where a joint name")
        );
        let e = parse_err(&ok[..ok.find("End Site").unwrap()]);
        assert_eq!(e, "line 9: the file ends inside joint `a`; expected `}`");
        let e = parse_err(&ok.replace("MOTION", "ROOT b { OFFSET 0 0 0 }\nMOTION"));
        assert_eq!(e, "line 15: a second ROOT: only one is supported");
        let e = parse_err(&ok.replace("End Site", "Bone"));
        assert_eq!(
            e,
            "line 9: expected JOINT, End Site or `}` in joint `a`, found `Bone`"
        );
        let e = parse_err(&ok.replace("CHANNELS 1 Xposition", ""));
        assert_eq!(e, "line 15: the hierarchy declares no channels");
        let e = parse_err(&ok.replace("Time: 0.1", "Time: 0.1 7"));
        assert_eq!(e, "line 17: unexpected `7` after the frame time");
        let long = "x".repeat(1000);
        let e = parse_err(&ok.replace("End Site", &long));
        assert!(e.len() < 200, "{e}");
    }

    #[test]
    fn nesting_is_limited() {
        let nest = |depth: usize| {
            let mut s = String::from("HIERARCHY\nROOT j0 { OFFSET 0 0 0 CHANNELS 1 Xrotation\n");
            for d in 1..depth {
                s += &format!("JOINT j{d} {{ OFFSET 0 1 0\n");
            }
            s += &"}\n".repeat(depth);
            s + "MOTION\nFrames: 1\nFrame Time: 1\n0\n"
        };
        let b = parse(&nest(MAX_DEPTH)).unwrap();
        assert_eq!(b.joints().len(), MAX_DEPTH);
        let last = b.world_positions(0)[MAX_DEPTH - 1];
        assert!(close(last, DVec3::new(0.0, (MAX_DEPTH - 1) as f64, 0.0)));
        let e = parse_err(&nest(MAX_DEPTH + 1));
        assert_eq!(
            e,
            format!("line {}: joints nest deeper than 256", MAX_DEPTH + 2)
        );
        // Far deeper input is refused at the limit, not by running out of stack.
        assert!(parse_err(&nest(100_000)).contains("deeper than 256"));
    }

    #[test]
    fn read_names_the_file() {
        let dir = std::env::temp_dir().join(format!("pairlift-bvh-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.bvh");
        std::fs::write(&bad, two_joints("Xposition", "oops")).unwrap();
        let e = read(&bad).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("{}: line 18: ", bad.display())),
            "{e}"
        );
        let good = dir.join("good.bvh");
        std::fs::write(&good, two_joints("Xposition", "1")).unwrap();
        assert_eq!(read(&good).unwrap().path(), Some(good.as_path()));
        let e = read(dir.join("absent.bvh")).unwrap_err().to_string();
        assert!(
            e.starts_with("cannot read ") && e.contains("absent.bvh"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    const SALSA_TOML: &str = r#"
        scale = 1.3157894736842106
        [joints]
        pelvis = ["hip"]
        r_hip = ["rThigh"]
        r_knee = ["rShin"]
        r_ankle = ["rFoot"]
        l_hip = ["lThigh"]
        l_knee = ["lShin"]
        l_ankle = ["lFoot"]
        spine = ["chest"]
        thorax = ["neck"]
        neck = ["head"]
        head = ["leftEye", "rightEye"]
        l_shoulder = ["lShldr"]
        l_elbow = ["lForeArm"]
        l_wrist = ["lHand"]
        r_shoulder = ["rShldr"]
        r_elbow = ["rForeArm"]
        r_wrist = ["rHand"]
    "#;

    #[test]
    fn mapping_files_round_trip() {
        let m = JointMapping::from_toml_str(SALSA_TOML).unwrap();
        assert_eq!(m, JointMapping::cmu_salsa());
        assert_eq!(m.scale(), 1.3157894736842106);
        assert_eq!(m.names(10), ["leftEye", "rightEye"]);
        let json = serde_json::to_string(&m).unwrap();
        assert_eq!(JointMapping::from_json_str(&json).unwrap(), m);
        let toml_text = toml::to_string(&m).unwrap();
        assert_eq!(JointMapping::from_toml_str(&toml_text).unwrap(), m);
    }

    #[test]
    fn mapping_validation() {
        let e = JointMapping::from_toml_str(&SALSA_TOML.replace("r_ankle = [\"rFoot\"]", ""))
            .unwrap_err()
            .to_string();
        assert!(e.contains("joint r_ankle is not mapped"), "{e}");
        let e = JointMapping::from_toml_str(
            &SALSA_TOML.replace("r_ankle = [\"rFoot\"]", "r_ankle = []"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("joint r_ankle is not mapped"), "{e}");
        let e = JointMapping::from_toml_str(&SALSA_TOML.replace("r_hip =", "tail ="))
            .unwrap_err()
            .to_string();
        assert!(e.contains("`tail` is not one of the 17 joints"), "{e}");
        let e = JointMapping::from_toml_str(&SALSA_TOML.replace("1.3157894736842106", "-1"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("scale -1 is not a positive finite number"),
            "{e}"
        );
        let e = JointMapping::from_json_str("{\"scale\": 1}")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("joint mapping: "), "{e}");
    }

    /// A 17-joint mapping onto a two-joint take: everything on `hip` except head = mean(hip, a).
    fn tiny_mapping(scale: f64) -> JointMapping {
        let mut joints: [Vec<String>; NJ] = Default::default();
        for j in joints.iter_mut() {
            *j = vec!["hip".to_owned()];
        }
        joints[10] = vec!["hip".to_owned(), "a".to_owned()];
        JointMapping::new(scale, joints).unwrap()
    }

    #[test]
    fn persons_map_average_and_scale() {
        let b = parse(&two_joints("Xposition Yposition Zposition", "2 0 0")).unwrap();
        let ps = b.persons(&tiny_mapping(0.5)).unwrap();
        assert_eq!(ps.len(), 1);
        assert!(close(ps[0][0], DVec3::new(1.0, 0.0, 0.0)));
        // head = mean((2,0,0), (3,2,3)) * 0.5
        assert!(
            close(ps[0][10], DVec3::new(1.25, 0.5, 0.75)),
            "{:?}",
            ps[0][10]
        );
        let e = b
            .persons(&JointMapping::cmu_salsa())
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "BVH text: the mapping puts r_hip on BVH joint `rThigh`, which the file does not have"
        );
        let huge = parse(
            &two_joints("Xposition", "1")
                .replace("OFFSET 1 2 3", "OFFSET 1e308 0 0")
                .replace("\n1\n", "\n1e308\n"),
        )
        .unwrap();
        let e = huge.persons(&tiny_mapping(1.0)).unwrap_err().to_string();
        assert_eq!(e, "BVH text: frame 0: joint positions are not finite");
    }

    #[test]
    fn pairing_requires_equal_lengths() {
        let b = parse(&two_joints("Xposition", "1")).unwrap();
        let p = b.persons(&tiny_mapping(1.0)).unwrap();
        let pairs = pair_takes(&p, &p).unwrap();
        assert_eq!(pairs.len(), 1);
        assert_eq!(pairs[0].person(1), p[0]);
        let e = pair_takes(&p, &[]).unwrap_err().to_string();
        assert_eq!(e, "the two takes differ in length: 1 frames and 0 frames");
    }

    /// Interesting fragments for mutating headers.
    const SPICE: &[&str] = &[
        "{",
        "}",
        "\n",
        " ",
        "JOINT x {",
        "End Site",
        "OFFSET",
        "CHANNELS 6",
        "CHANNELS 4000000000",
        "Xrotation",
        "MOTION",
        "Frames: 4000000000",
        "Frame Time:",
        "nan",
        "inf",
        "-1",
        "1e999",
        "ROOT",
        "\r\n",
        "\u{feff}",
        "é",
        "0",
    ];

    fn mutate(base: &str, edits: &[(usize, usize, usize)]) -> String {
        let mut b = base.as_bytes().to_vec();
        for &(pos, kind, pick) in edits {
            let at = if b.is_empty() { 0 } else { pos % (b.len() + 1) };
            match kind % 4 {
                0 => b.truncate(at),
                1 => {
                    let end = (at + 1 + pick % 8).min(b.len());
                    b.drain(at..end);
                }
                2 => {
                    let s = SPICE[pick % SPICE.len()].as_bytes();
                    b.splice(at..at, s.iter().copied());
                }
                _ => {
                    if at < b.len() {
                        b[at] = pick as u8;
                    }
                }
            }
        }
        String::from_utf8_lossy(&b).into_owned()
    }

    proptest! {
        #[test]
        fn parse_never_panics_on_strings(s in any::<String>()) {
            let _ = parse(&s);
        }

        #[test]
        fn parse_never_panics_on_bytes(b in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse(&String::from_utf8_lossy(&b));
        }

        #[test]
        fn parse_never_panics_on_mutated_headers(
            edits in proptest::collection::vec((any::<usize>(), any::<usize>(), any::<usize>()), 1..6)
        ) {
            let base = "HIERARCHY\nROOT hip\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition \
                Zposition Zrotation Xrotation Yrotation\n JOINT a\n {\n  OFFSET 1 2 3\n  CHANNELS 3 \
                Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\n\
                Frames: 2\nFrame Time: 0.008333\n1 2 3 4 5 6 7 8 9\n9 8 7 6 5 4 3 2 1\n";
            let text = mutate(base, &edits);
            if let Ok(b) = parse(&text) {
                for f in 0..b.frame_count() {
                    let _ = b.world_positions(f);
                }
                let _ = b.persons(&tiny_mapping(1.0));
            }
        }
    }
}
