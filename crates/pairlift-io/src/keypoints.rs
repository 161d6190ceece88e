//! 2D keypoints from annotation tools and pose detectors, converted to `pairlift.annotations2d`
//! (SPEC 2): COCO keypoint JSON, PoseTrack (COCO-style JSON with track, video and frame ids) and
//! OpenPose per-frame JSON folders (BODY_25 or COCO-18).
//!
//! Every source is first put in the COCO-17 order (nose, left/right eye, left/right ear, then
//! left/right shoulder, elbow, wrist, hip, knee, ankle); PoseTrack has head_bottom and head_top
//! in the eye slots and no ears. The 17 joints of SPEC 1 are then, in pixels:
//!
//! | joint | from |
//! |---|---|
//! | pelvis | midpoint of left_hip and right_hip |
//! | r_hip .. l_ankle, shoulders .. wrists | the keypoint of that name |
//! | thorax | midpoint of left_shoulder and right_shoulder |
//! | spine | midpoint of pelvis and thorax |
//! | head | COCO: midpoint of the eyes, or the nose where an eye is not usable; PoseTrack: midpoint of head_bottom and head_top |
//! | neck | COCO: midpoint of thorax and head; PoseTrack: head_bottom |
//!
//! The ears are not used: they sit at head height, not at the neck, and one is hidden in any
//! profile view. A keypoint is usable when its confidence (COCO visibility, OpenPose score) is at
//! least [`KeypointOptions::min_confidence`] (default 0.3, so COCO's v = 1 and 2 pass, v = 0
//! does not). A joint built from a keypoint that is not usable is hidden (written `null`,
//! docs/SPEC.md 5a), except the torso: a frame is kept only when it has exactly two persons
//! whose hips and shoulders are usable (the pelvis, spine and thorax follow from them, and the
//! view is estimated from them) and whose seen points make a valid annotation (SPEC 2, 3);
//! every other frame is left out and reported, with the reason, never used.

use crate::json::{FormatError, invalid as bad, read_json};
use glam::DVec2;
use pairlift_core::knowledge::{Frame, KnowledgeBase, Sequence};
use pairlift_core::skeleton::{NJ, joint};
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

/// The COCO-17 keypoint names, in order.
pub const COCO17: [&str; 17] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// PoseTrack's 17 keypoint names (COCO's with head_bottom and head_top for the eyes).
pub const POSETRACK17: [&str; 17] = [
    "nose",
    "head_bottom",
    "head_top",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// OpenPose BODY_25 index of each COCO-17 keypoint.
pub const BODY25_TO_COCO: [usize; 17] =
    [0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11];
/// OpenPose COCO-18 index of each COCO-17 keypoint.
pub const COCO18_TO_COCO: [usize; 17] = [0, 15, 14, 17, 16, 5, 2, 6, 3, 7, 4, 11, 8, 12, 9, 13, 10];

/// Which 17-keypoint layout a file uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// COCO-17 (eyes and ears).
    Coco,
    /// PoseTrack (head_bottom, head_top; no ears).
    PoseTrack,
}

/// Settings of a keypoint conversion.
#[derive(Clone, Debug, PartialEq)]
pub struct KeypointOptions {
    /// Least confidence of a usable keypoint.
    pub min_confidence: f64,
    /// Track ids of persons A and B (PoseTrack); `None`: a video's two tracks, where it has two.
    pub tracks: Option<[i64; 2]>,
    /// The keypoint layout; `None`: from the file's category keypoint names (COCO if absent).
    pub layout: Option<Layout>,
}

impl Default for KeypointOptions {
    fn default() -> Self {
        KeypointOptions {
            min_confidence: 0.3,
            tracks: None,
            layout: None,
        }
    }
}

/// Why a frame was left out.
#[derive(Clone, Debug, PartialEq)]
pub enum Reason {
    /// Not exactly two persons.
    Persons {
        /// Persons found.
        found: usize,
        /// A hint on choosing two (PoseTrack track ids).
        hint: Option<String>,
    },
    /// One of the chosen tracks is not in the frame.
    TrackAbsent {
        /// The absent track id.
        track: i64,
    },
    /// One of the chosen tracks is held by several persons of the frame.
    TrackShared {
        /// The track id.
        track: i64,
        /// Persons holding it.
        count: usize,
    },
    /// --tracks was given, but no person of the frame has a track id.
    NoTracks,
    /// A used keypoint is not labelled (confidence 0).
    Missing {
        /// 0 = A, 1 = B.
        person: usize,
        /// Its name.
        keypoint: &'static str,
    },
    /// A used keypoint's confidence is below the threshold.
    LowConfidence {
        /// 0 = A, 1 = B.
        person: usize,
        /// Its name.
        keypoint: &'static str,
        /// Its confidence.
        confidence: f64,
        /// The threshold.
        min: f64,
    },
    /// The two persons do not make a valid annotation (SPEC 2, 3).
    Degenerate(String),
}

impl Reason {
    /// The reason's class, for counts: `wrong person count`, `track ids`, `missing joint`,
    /// `low confidence`, `degenerate`.
    pub fn class(&self) -> &'static str {
        match self {
            Reason::Persons { .. } => "wrong person count",
            Reason::TrackAbsent { .. } | Reason::TrackShared { .. } | Reason::NoTracks => {
                "track ids"
            }
            Reason::Missing { .. } => "missing joint",
            Reason::LowConfidence { .. } => "low confidence",
            Reason::Degenerate(_) => "degenerate",
        }
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ab = |p: &usize| if *p == 0 { "A" } else { "B" };
        match self {
            Reason::Persons { found, hint } => {
                let s = if *found == 1 { "" } else { "s" };
                write!(f, "{found} person{s} (2 needed)")?;
                if let Some(h) = hint {
                    write!(f, "; {h}")?;
                }
                Ok(())
            }
            Reason::TrackAbsent { track } => write!(f, "track {track} is not in the frame"),
            Reason::TrackShared { track, count } => write!(
                f,
                "{count} persons have track {track}: track ids must be unique in a frame"
            ),
            Reason::NoTracks => write!(
                f,
                "no person has a track id; --tracks needs PoseTrack track_id or OpenPose person_id"
            ),
            Reason::Missing { person, keypoint } => {
                write!(f, "person {}: {keypoint} is missing", ab(person))
            }
            Reason::LowConfidence {
                person,
                keypoint,
                confidence,
                min,
            } => write!(
                f,
                "person {}: {keypoint} has confidence {confidence:.3} < {min}",
                ab(person)
            ),
            Reason::Degenerate(w) => write!(f, "not a valid annotation: {w}"),
        }
    }
}

/// A frame left out, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct LeftOut {
    /// Its sequence.
    pub sequence: String,
    /// Its frame number.
    pub frame: i64,
    /// Why.
    pub reason: Reason,
}

/// The frames kept (as sequences) and those left out.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Conversion {
    /// Kept frames, by sequence, in time order; sequences without a kept frame are dropped.
    pub sequences: Vec<Sequence>,
    /// Frames left out, in input order.
    pub left_out: Vec<LeftOut>,
    /// Images marked `is_labeled: false` (PoseTrack), skipped: they carry no annotation.
    pub unlabelled: usize,
}

impl Conversion {
    /// Frames kept.
    pub fn kept(&self) -> usize {
        self.sequences.iter().map(|s| s.frames.len()).sum()
    }

    /// A report: counts by class, then every frame left out with its reason.
    pub fn report(&self) -> String {
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for l in &self.left_out {
            *counts.entry(l.reason.class()).or_default() += 1;
        }
        let by: Vec<String> = counts.iter().map(|(k, v)| format!("{v} {k}")).collect();
        let mut s = format!(
            "kept {} frames in {} sequences; left out {}",
            self.kept(),
            self.sequences.len(),
            self.left_out.len()
        );
        if !by.is_empty() {
            s += &format!(" ({})", by.join(", "));
        }
        if self.unlabelled > 0 {
            s += &format!("; {} unlabelled images skipped", self.unlabelled);
        }
        for l in &self.left_out {
            s += &format!("\n  {} frame {}: {}", l.sequence, l.frame, l.reason);
        }
        s
    }

    /// The report as JSON: counts and the frames left out.
    pub fn report_json(&self) -> Value {
        let left: Vec<Value> = self
            .left_out
            .iter()
            .map(|l| {
                serde_json::json!({"sequence": l.sequence, "frame": l.frame,
                    "class": l.reason.class(), "reason": l.reason.to_string()})
            })
            .collect();
        serde_json::json!({"kept": self.kept(), "left_out": left, "unlabelled": self.unlabelled})
    }
}

/// One detected or annotated person: 17 COCO-order (x, y, confidence), and a track id.
#[derive(Clone, Debug, PartialEq)]
pub struct RawPerson {
    /// Keypoints in COCO-17 order.
    pub keypoints: [[f64; 3]; 17],
    /// Track or person id, if the source has one.
    pub track: Option<i64>,
}

/// Converts one person to the 17 joints and which of them are seen, or says which torso
/// keypoint (hips, shoulders) is not usable; a limb or head keypoint that is not usable hides
/// the joints built from it.
pub fn to_h36m(
    kp: &[[f64; 3]; 17],
    layout: Layout,
    min_confidence: f64,
    person: usize,
) -> Result<([DVec2; NJ], [bool; NJ]), Reason> {
    let names = match layout {
        Layout::Coco => &COCO17,
        Layout::PoseTrack => &POSETRACK17,
    };
    let usable = |i: usize| kp[i][2] >= min_confidence && kp[i][2] > 0.0;
    let get = |i: usize| -> Result<DVec2, Reason> {
        let [x, y, c] = kp[i];
        if usable(i) {
            Ok(DVec2::new(x, y))
        } else if c > 0.0 {
            Err(Reason::LowConfidence {
                person,
                keypoint: names[i],
                confidence: c,
                min: min_confidence,
            })
        } else {
            Err(Reason::Missing {
                person,
                keypoint: names[i],
            })
        }
    };
    let opt = |i: usize| usable(i).then(|| DVec2::new(kp[i][0], kp[i][1]));
    let mid = |a: DVec2, b: DVec2| (a + b) * 0.5;
    let both = |a: Option<DVec2>, b: Option<DVec2>| Some(mid(a?, b?));
    // The torso, left before right: the first unusable keypoint is the one reported.
    let (ls, rs) = (get(5)?, get(6)?);
    let (lh, rh) = (get(11)?, get(12)?);
    let mut p = [DVec2::ZERO; NJ];
    let mut seen = [false; NJ];
    let mut put = |j: usize, v: Option<DVec2>| {
        if let Some(v) = v {
            p[j] = v;
            seen[j] = true;
        }
    };
    let (pelvis, thorax) = (mid(lh, rh), mid(ls, rs));
    put(joint::PELVIS, Some(pelvis));
    put(joint::R_HIP, Some(rh));
    put(joint::R_KNEE, opt(14));
    put(joint::R_ANKLE, opt(16));
    put(joint::L_HIP, Some(lh));
    put(joint::L_KNEE, opt(13));
    put(joint::L_ANKLE, opt(15));
    put(joint::THORAX, Some(thorax));
    put(joint::SPINE, Some(mid(pelvis, thorax)));
    put(joint::L_SHOULDER, Some(ls));
    put(joint::L_ELBOW, opt(7));
    put(joint::L_WRIST, opt(9));
    put(joint::R_SHOULDER, Some(rs));
    put(joint::R_ELBOW, opt(8));
    put(joint::R_WRIST, opt(10));
    match layout {
        Layout::Coco => {
            let head = both(opt(1), opt(2)).or(opt(0));
            put(joint::HEAD, head);
            put(joint::NECK, head.map(|h| mid(thorax, h)));
        }
        Layout::PoseTrack => {
            let (bottom, top) = (opt(1), opt(2));
            put(joint::NECK, bottom);
            put(joint::HEAD, both(bottom, top));
        }
    }
    Ok((p, seen))
}

/// A frame's persons before conversion.
struct RawFrame {
    sequence: String,
    frame: i64,
    persons: Vec<RawPerson>,
    /// The two tracks to use (PoseTrack), or a hint why there are none.
    tracks: Result<Option<[i64; 2]>, String>,
}

/// The pelvis x (mean of the hips where usable, else of all usable points), for A/B order.
fn order_x(p: &RawPerson) -> f64 {
    let k = &p.keypoints;
    if k[11][2] > 0.0 && k[12][2] > 0.0 {
        return (k[11][0] + k[12][0]) / 2.0;
    }
    let xs: Vec<f64> = k.iter().filter(|q| q[2] > 0.0).map(|q| q[0]).collect();
    xs.iter().sum::<f64>() / xs.len().max(1) as f64
}

fn convert(frames: Vec<RawFrame>, layout: Layout, opts: &KeypointOptions) -> Conversion {
    let mut out = Conversion::default();
    let mut seqs: Vec<Sequence> = Vec::new();
    for f in frames {
        let leave = |reason: Reason| LeftOut {
            sequence: f.sequence.clone(),
            frame: f.frame,
            reason,
        };
        let chosen: Result<[&RawPerson; 2], Reason> = match &f.tracks {
            Ok(Some(_)) if f.persons.iter().all(|p| p.track.is_none()) => Err(Reason::NoTracks),
            Ok(Some(t)) => t
                .iter()
                .map(|&id| {
                    let mut with = f.persons.iter().filter(|p| p.track == Some(id));
                    match (with.next(), with.count()) {
                        (None, _) => Err(Reason::TrackAbsent { track: id }),
                        (Some(p), 0) => Ok(p),
                        (Some(_), more) => Err(Reason::TrackShared {
                            track: id,
                            count: more + 1,
                        }),
                    }
                })
                .collect::<Result<Vec<_>, _>>()
                .map(|v| [v[0], v[1]]),
            // A video without two tracks: persons cannot be told apart over time.
            Err(hint) => Err(Reason::Persons {
                found: f.persons.len(),
                hint: Some(hint.clone()),
            }),
            Ok(None) if f.persons.len() != 2 => Err(Reason::Persons {
                found: f.persons.len(),
                hint: None,
            }),
            _ => {
                let (a, b) = (&f.persons[0], &f.persons[1]);
                let swap = match (a.track, b.track) {
                    (Some(x), Some(y)) if x >= 0 && y >= 0 && x != y => x > y,
                    _ => order_x(a) > order_x(b),
                };
                Ok(if swap { [b, a] } else { [a, b] })
            }
        };
        let persons = chosen.and_then(|[a, b]| {
            Ok([
                to_h36m(&a.keypoints, layout, opts.min_confidence, 0)?,
                to_h36m(&b.keypoints, layout, opts.min_confidence, 1)?,
            ])
        });
        let frame = persons.and_then(|[(pa, sa), (pb, sb)]| {
            let fr = Frame {
                frame: f.frame,
                persons: [pa, pb],
                seen: [sa, sb],
            };
            let one = Sequence {
                name: f.sequence.clone(),
                frames: vec![fr.clone()],
            };
            KnowledgeBase::new(&[one]).map_err(|e| Reason::Degenerate(e.to_string()))?;
            Ok(fr)
        });
        match frame {
            Ok(fr) => match seqs.iter_mut().find(|s| s.name == f.sequence) {
                Some(s) => s.frames.push(fr),
                None => seqs.push(Sequence {
                    name: f.sequence.clone(),
                    frames: vec![fr],
                }),
            },
            Err(r) => out.left_out.push(leave(r)),
        }
    }
    for s in &mut seqs {
        s.frames.sort_by_key(|f| f.frame);
    }
    out.sequences = seqs;
    out
}

/// `n` (x, y, c) triples from a flat JSON list at `at`.
fn triples(v: &Value, n: usize, path: &Path, at: &str) -> Result<Vec<[f64; 3]>, FormatError> {
    let a = v
        .as_array()
        .ok_or_else(|| bad(path, at, "must be a list of numbers"))?;
    if a.len() != 3 * n {
        return Err(bad(
            path,
            at,
            format!(
                "has {} numbers, {} (x, y, confidence for {n} keypoints) are needed",
                a.len(),
                3 * n
            ),
        ));
    }
    let mut out = Vec::with_capacity(n);
    for (k, t) in a.chunks_exact(3).enumerate() {
        let mut q = [0.0; 3];
        for (c, (qc, x)) in q.iter_mut().zip(t).enumerate() {
            *qc = x.as_f64().filter(|x| x.is_finite()).ok_or_else(|| {
                bad(
                    path,
                    format!("{at}[{}]", 3 * k + c),
                    format!("{x} is not a finite number"),
                )
            })?;
        }
        out.push(q);
    }
    Ok(out)
}

/// An id (integer or string) as text, for grouping.
fn id_text(v: &Value) -> Option<String> {
    match v {
        Value::Number(n) => Some(n.to_string()),
        Value::String(s) => Some(s.clone()),
        _ => None,
    }
}

/// The layout a COCO-style file declares in its person category's keypoint names.
fn detect_layout(v: &Value, path: &Path) -> Result<Layout, FormatError> {
    let Some(cats) = v.get("categories").and_then(Value::as_array) else {
        return Ok(Layout::Coco);
    };
    for (i, c) in cats.iter().enumerate() {
        let Some(names) = c.get("keypoints").and_then(Value::as_array) else {
            continue;
        };
        let names: Vec<&str> = names.iter().filter_map(Value::as_str).collect();
        if names == COCO17 {
            return Ok(Layout::Coco);
        }
        if names == POSETRACK17 {
            return Ok(Layout::PoseTrack);
        }
        return Err(bad(
            path,
            format!("categories[{i}].keypoints"),
            format!("unknown keypoint layout {names:?}; COCO-17 and PoseTrack are supported"),
        ));
    }
    Ok(Layout::Coco)
}

/// Reads a COCO keypoint file or a PoseTrack file (COCO style, with `vid_id` and `track_id`).
///
/// Images with a `vid_id` form one sequence a video, named by the folder of their `file_name`
/// (else the `vid_id`), frame number the `file_name` stem where it is a number (else `frame_id`);
/// other images are one sequence each, named by their `file_name` stem, frame 0. A person is an
/// annotation with at least one labelled keypoint that is not a crowd.
pub fn read_coco(path: &Path, opts: &KeypointOptions) -> Result<Conversion, FormatError> {
    coco_from_value(&read_json(path)?, path, opts)
}

/// [`read_coco`] of parsed JSON; `path` names the file in errors.
pub fn coco_from_value(
    v: &Value,
    path: &Path,
    opts: &KeypointOptions,
) -> Result<Conversion, FormatError> {
    let layout = match opts.layout {
        Some(l) => l,
        None => detect_layout(v, path)?,
    };
    let images = v
        .get("images")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(path, "top level", "\"images\" must be a list"))?;
    let anns = v
        .get("annotations")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(path, "top level", "\"annotations\" must be a list"))?;
    // Image id -> its frame.
    let mut by_id: BTreeMap<String, usize> = BTreeMap::new();
    let mut frames: Vec<RawFrame> = Vec::new();
    let mut video_of: Vec<Option<String>> = Vec::new();
    let mut out_unlabelled = 0;
    let mut labelled: Vec<bool> = Vec::new();
    for (i, im) in images.iter().enumerate() {
        let at = format!("images[{i}]");
        let id = im
            .get("id")
            .and_then(id_text)
            .ok_or_else(|| bad(path, &at, "\"id\" must be a number or a string"))?;
        let file = im.get("file_name").and_then(Value::as_str).unwrap_or("");
        let fpath = Path::new(file);
        let stem = fpath.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let video = im.get("vid_id").and_then(id_text);
        let (sequence, frame) = match &video {
            Some(vid) => {
                let folder = fpath
                    .parent()
                    .and_then(|p| p.file_name())
                    .and_then(|s| s.to_str())
                    .filter(|s| !s.is_empty())
                    .map_or_else(|| vid.clone(), str::to_owned);
                let frame = stem
                    .parse::<i64>()
                    .ok()
                    .or_else(|| im.get("frame_id").and_then(Value::as_i64))
                    .ok_or_else(|| {
                        bad(path, &at, "needs a numeric file_name stem or \"frame_id\"")
                    })?;
                (folder, frame)
            }
            None if !stem.is_empty() => (stem.to_owned(), 0),
            None => (format!("image-{id}"), 0),
        };
        if by_id.insert(id.clone(), frames.len()).is_some() {
            return Err(bad(path, &at, format!("image id {id} appears twice")));
        }
        labelled.push(im.get("is_labeled").and_then(Value::as_bool) != Some(false));
        video_of.push(video);
        frames.push(RawFrame {
            sequence,
            frame,
            persons: Vec::new(),
            tracks: Ok(None),
        });
    }
    for (i, a) in anns.iter().enumerate() {
        let at = format!("annotations[{i}]");
        let img = a
            .get("image_id")
            .and_then(id_text)
            .ok_or_else(|| bad(path, &at, "\"image_id\" must be a number or a string"))?;
        let &fi = by_id.get(&img).ok_or_else(|| {
            bad(
                path,
                &at,
                format!("image_id {img} is not an image of the file"),
            )
        })?;
        let kv = a
            .get("keypoints")
            .ok_or_else(|| bad(path, &at, "no \"keypoints\""))?;
        let kp = triples(kv, 17, path, &format!("{at}.keypoints"))?;
        let crowd = matches!(a.get("iscrowd"), Some(Value::Bool(true)))
            || a.get("iscrowd").and_then(Value::as_i64) == Some(1);
        if crowd || kp.iter().all(|q| q[2] <= 0.0) {
            continue;
        }
        let track = match a.get("track_id") {
            None | Some(Value::Null) => None,
            Some(t) => Some(
                t.as_i64()
                    .ok_or_else(|| bad(path, format!("{at}.track_id"), "must be an integer"))?,
            ),
        };
        frames[fi].persons.push(RawPerson {
            keypoints: kp.try_into().expect("17 triples"),
            track,
        });
    }
    // Tracks a video: the chosen two, or the video's only two.
    let mut tracks_of: BTreeMap<String, Vec<i64>> = BTreeMap::new();
    for (f, vid) in frames.iter().zip(&video_of) {
        if let Some(vid) = vid {
            let t = tracks_of.entry(vid.clone()).or_default();
            t.extend(f.persons.iter().filter_map(|p| p.track));
            t.sort_unstable();
            t.dedup();
        }
    }
    for (f, vid) in frames.iter_mut().zip(&video_of) {
        let has_tracks = f.persons.iter().any(|p| p.track.is_some());
        f.tracks = match (opts.tracks, vid) {
            (Some(t), _) if has_tracks || vid.is_some() => Ok(Some(t)),
            (None, Some(vid)) if has_tracks => match tracks_of[vid].as_slice() {
                &[a, b] => Ok(Some([a, b])),
                ids if ids.len() < 2 => Ok(None),
                ids => Err(format!(
                    "the video has {} tracks ({}); choose two with --tracks A,B",
                    ids.len(),
                    ids.iter()
                        .map(|i| i.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
            },
            _ => Ok(None),
        };
    }
    let kept: Vec<RawFrame> = frames
        .into_iter()
        .zip(labelled)
        .filter_map(|(f, l)| {
            if !l {
                out_unlabelled += 1;
            }
            l.then_some(f)
        })
        .collect();
    let mut c = convert(kept, layout, opts);
    c.unlabelled = out_unlabelled;
    Ok(c)
}

/// The frame number in an OpenPose file name (`name_000000000042_keypoints.json` is 42): the
/// last run of digits of the stem.
fn openpose_frame(name: &str) -> Option<i64> {
    let stem = name.strip_suffix(".json")?;
    let stem = stem.strip_suffix("_keypoints").unwrap_or(stem);
    let end = stem.rfind(|c: char| c.is_ascii_digit())? + 1;
    let start = stem[..end]
        .rfind(|c: char| !c.is_ascii_digit())
        .map_or(0, |i| i + 1);
    stem[start..end].parse().ok()
}

/// Reads one OpenPose JSON file's persons (BODY_25 or COCO-18 `pose_keypoints_2d`).
pub fn read_openpose_file(path: &Path) -> Result<Vec<RawPerson>, FormatError> {
    openpose_from_value(&read_json(path)?, path)
}

/// [`read_openpose_file`] of parsed JSON; `path` names the file in errors.
pub fn openpose_from_value(v: &Value, path: &Path) -> Result<Vec<RawPerson>, FormatError> {
    let people = v
        .get("people")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(path, "top level", "\"people\" must be a list"))?;
    let mut out = Vec::new();
    for (i, p) in people.iter().enumerate() {
        let key = if p.get("pose_keypoints_2d").is_some() {
            "pose_keypoints_2d"
        } else {
            "pose_keypoints"
        };
        let at = format!("people[{i}].{key}");
        let kv = p
            .get(key)
            .ok_or_else(|| bad(path, format!("people[{i}]"), "no \"pose_keypoints_2d\""))?;
        let n = kv.as_array().map_or(0, Vec::len) / 3;
        let map = match n {
            25 => &BODY25_TO_COCO,
            18 => &COCO18_TO_COCO,
            _ => {
                return Err(bad(
                    path,
                    &at,
                    format!(
                        "has {} numbers: OpenPose writes 75 (BODY_25) or 54 (COCO-18) a person, \
                         the ones supported; is this file cut short?",
                        kv.as_array().map_or(0, Vec::len)
                    ),
                ));
            }
        };
        let kp = triples(kv, n, path, &at)?;
        if kp.iter().all(|q| q[2] <= 0.0) {
            continue;
        }
        let track = p
            .get("person_id")
            .and_then(|id| id.as_array().and_then(|a| a.first()).or(Some(id)))
            .and_then(Value::as_i64)
            .filter(|&id| id >= 0);
        out.push(RawPerson {
            keypoints: map.map(|k| kp[k]),
            track,
        });
    }
    Ok(out)
}

/// Reads an OpenPose `--write_json` folder as one sequence named by the folder; frame numbers
/// come from the file names (the last run of digits), and two files may not share one.
pub fn read_openpose_dir(dir: &Path, opts: &KeypointOptions) -> Result<Conversion, FormatError> {
    let io = |e| FormatError::Io {
        path: dir.into(),
        err: e,
    };
    let mut files: Vec<(i64, PathBuf)> = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io)? {
        let p = e.map_err(io)?.path();
        let Some(name) = p.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        if !name.ends_with(".json") {
            continue;
        }
        let n = openpose_frame(name)
            .ok_or_else(|| bad(&p, "file name", "no frame number in the file name"))?;
        files.push((n, p));
    }
    files.sort();
    if let Some(w) = files.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(bad(
            &w[1].1,
            "file name",
            format!("frame {} again (also {})", w[0].0, w[0].1.display()),
        ));
    }
    if files.is_empty() {
        return Err(bad(dir, "folder", "no .json files"));
    }
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("openpose")
        .to_owned();
    let mut frames = Vec::with_capacity(files.len());
    // Every file is read, so that all bad ones are named, not only the first in frame order.
    let mut errors = Vec::new();
    for (n, p) in files {
        match read_openpose_file(&p) {
            Ok(persons) => frames.push(RawFrame {
                sequence: name.clone(),
                frame: n,
                persons,
                tracks: Ok(opts.tracks),
            }),
            Err(e) => errors.push(e),
        }
    }
    match errors.len() {
        0 => Ok(convert(frames, Layout::Coco, opts)),
        1 => Err(errors.remove(0)),
        k => {
            let list: Vec<String> = errors.iter().map(|e| format!("\n  {e}")).collect();
            Err(bad(
                dir,
                "folder",
                format!("{k} files cannot be read:{}", list.concat()),
            ))
        }
    }
}

#[cfg(test)]
mod tests;
