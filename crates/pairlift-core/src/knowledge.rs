//! The knowledge base (SPEC 2, 6): 2D annotations normalised, with their Delaunay edges, their
//! estimated views and their neighbours in time (for the velocity-biased proposal).

use crate::interaction::{ALL_SEEN, Ic, Seen, Weights};
use crate::skeleton::{NJ, NJ2, joint};
use crate::view::{View, estimate_view};
use glam::{DVec2, DVec3};

/// One annotated frame: two persons, 17 points each, in pixels (x right, y down).
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The video frame number (consecutive numbers are consecutive frames; SPEC 2).
    pub frame: i64,
    /// Persons A and B, 17 points each, pixels (x right, y down); a hidden joint's point is
    /// not read.
    pub persons: [[DVec2; NJ]; 2],
    /// Which joints are seen (`false`: hidden, missing or below the confidence threshold;
    /// docs/SPEC.md 5a).
    pub seen: [[bool; NJ]; 2],
}

/// The joints of each person that must be seen: the torso (hips and shoulders, with the pelvis
/// and thorax), from which the view is estimated (docs/SPEC.md 5a).
pub const TORSO: [usize; 6] = [
    joint::PELVIS,
    joint::R_HIP,
    joint::L_HIP,
    joint::THORAX,
    joint::L_SHOULDER,
    joint::R_SHOULDER,
];

impl Frame {
    /// A frame with every joint seen.
    pub fn new(frame: i64, persons: [[DVec2; NJ]; 2]) -> Self {
        Frame {
            frame,
            persons,
            seen: [[true; NJ]; 2],
        }
    }

    /// The 34 seen flags, A's 17 then B's.
    pub fn seen_pair(&self) -> Seen {
        std::array::from_fn(|k| self.seen[k / NJ][k % NJ])
    }

    /// Hidden joints, both persons.
    pub fn hidden(&self) -> usize {
        self.seen.iter().flatten().filter(|s| !**s).count()
    }
}

/// A sequence of frames in time order (a video clip).
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// The sequence's name in the annotation file, e.g. `clip-07`.
    pub name: String,
    /// Its frames, in time order.
    pub frames: Vec<Frame>,
}

/// Why annotations cannot enter the knowledge base; names the sequence and frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnnotationError {
    /// A frame that breaks SPEC 2 (a point not finite, or no local frame, ...).
    #[error("sequence {sequence:?}, frame {frame}: {what}")]
    BadFrame {
        /// The sequence's name.
        sequence: String,
        /// The frame number.
        frame: i64,
        /// What is wrong with it.
        what: String,
    },
    /// A frame number that is not after its predecessor's.
    #[error(
        "sequence {sequence:?}: frame {frame} follows frame {prev}; frames must be in time order"
    )]
    OutOfOrder {
        /// The sequence's name.
        sequence: String,
        /// The frame out of order.
        frame: i64,
        /// The frame number before it.
        prev: i64,
    },
    /// No sequence holds a frame.
    #[error("no annotations: the knowledge base needs at least one frame")]
    Empty,
}

/// A 2D annotation in the knowledge base.
#[derive(Clone, Debug)]
pub struct Entry {
    /// Index of its sequence.
    pub sequence: usize,
    /// Its frame number.
    pub frame: i64,
    /// Normalised points (camera frame, y up) with edges, over the seen joints (hidden ones at
    /// 0, docs/SPEC.md 5a).
    pub ic: Ic,
    /// Which of its 34 points are seen.
    pub seen: Seen,
    /// Its hidden-joint pattern: an index into [`KnowledgeBase::masks`], `None` with every
    /// joint seen.
    pub mask: Option<usize>,
    /// The first term's weights of d_I, prepared once.
    pub weights: Weights,
    /// Estimated view.
    pub view: View,
    /// Unit direction of the estimated view, local coordinates.
    pub view_dir: DVec3,
    /// The entry of frame - 1 of the same sequence, where annotated (the velocity-biased
    /// proposal and the clip move follow it).
    pub prev: Option<usize>,
    /// The entry of frame + 1 of the same sequence, where annotated.
    pub next: Option<usize>,
}

/// The annotations, ready for the likelihood.
#[derive(Clone, Debug)]
pub struct KnowledgeBase {
    names: Vec<String>,
    entries: Vec<Entry>,
    masks: Vec<Seen>,
}

/// Pixels (y down) to the camera plane (y up), as SPEC 4 says annotations enter.
pub fn pixels_to_camera(persons: &[[DVec2; NJ]; 2]) -> [DVec2; NJ2] {
    std::array::from_fn(|k| {
        let p = persons[k / NJ][k % NJ];
        DVec2::new(p.x, -p.y)
    })
}

/// The points with each hidden joint moved onto its nearest seen ancestor (a zero-length bone),
/// so that the view estimate's fallback (bone-length ratios) reads no hidden point.
pub fn with_hidden_filled(pts: &[DVec2; NJ2], seen: &Seen) -> [DVec2; NJ2] {
    let mut out = *pts;
    for k in 0..NJ2 {
        let (base, j) = (k - k % NJ, k % NJ);
        if !seen[k] {
            // Parents come before children (SPEC 1), so the parent is already filled.
            out[k] = if j == 0 {
                DVec2::ZERO
            } else {
                out[base + crate::skeleton::parent(j)]
            };
        }
    }
    out
}

/// Checks each person of an annotated frame as every reader of annotations does: finite
/// points, and a torso (hips, shoulders, pelvis, thorax) seen, which the view estimate needs.
pub fn check_persons(sequence: &str, fr: &Frame) -> Result<(), AnnotationError> {
    let bad = |what: String| AnnotationError::BadFrame {
        sequence: sequence.to_string(),
        frame: fr.frame,
        what,
    };
    let joint_names = crate::skeleton::NAMES;
    for (pi, person) in fr.persons.iter().enumerate() {
        let seen = &fr.seen[pi];
        if let Some(j) = (0..NJ).find(|&j| seen[j] && !person[j].is_finite()) {
            return Err(bad(format!(
                "person {pi}, joint {} ({}) is not a finite number",
                j, joint_names[j]
            )));
        }
        if !seen.iter().any(|s| *s) {
            return Err(bad(format!(
                "person {pi} is hidden whole: each person needs its torso seen"
            )));
        }
        if let Some(&j) = TORSO.iter().find(|&&j| !seen[j]) {
            return Err(bad(format!(
                "person {pi}'s {} is hidden: the torso (hips, shoulders, pelvis, thorax) must \
                 be seen to estimate the view",
                joint_names[j]
            )));
        }
    }
    Ok(())
}

/// [`check_persons`] over every frame of `seqs`.
pub fn check_all_persons(seqs: &[Sequence]) -> Result<(), AnnotationError> {
    for s in seqs {
        for fr in &s.frames {
            check_persons(&s.name, fr)?;
        }
    }
    Ok(())
}

impl KnowledgeBase {
    /// Checks and prepares every frame; the first bad frame is refused with its name.
    pub fn new(sequences: &[Sequence]) -> Result<Self, AnnotationError> {
        let mut names = Vec::with_capacity(sequences.len());
        let mut entries: Vec<Entry> = Vec::new();
        let mut masks: Vec<Seen> = Vec::new();
        for (si, seq) in sequences.iter().enumerate() {
            names.push(seq.name.clone());
            let mut prev_frame: Option<(i64, usize)> = None;
            for fr in &seq.frames {
                let bad = |what: &str| AnnotationError::BadFrame {
                    sequence: seq.name.clone(),
                    frame: fr.frame,
                    what: what.to_string(),
                };
                if let Some((pf, _)) = prev_frame
                    && fr.frame <= pf
                {
                    return Err(AnnotationError::OutOfOrder {
                        sequence: seq.name.clone(),
                        frame: fr.frame,
                        prev: pf,
                    });
                }
                check_persons(&seq.name, fr)?;
                let seen = fr.seen_pair();
                let cam = with_hidden_filled(&pixels_to_camera(&fr.persons), &seen);
                let ic = Ic::from_raw_seen(&cam, &seen).ok_or_else(|| {
                    bad(if seen == ALL_SEEN {
                        "all 34 points coincide"
                    } else {
                        "the seen points coincide"
                    })
                })?;
                let view = estimate_view(&cam).ok_or_else(|| bad("no view can be estimated"))?;
                let mask = (seen != ALL_SEEN).then(|| {
                    masks.iter().position(|m| *m == seen).unwrap_or_else(|| {
                        masks.push(seen);
                        masks.len() - 1
                    })
                });
                let idx = entries.len();
                let prev = prev_frame
                    .filter(|(pf, _)| *pf == fr.frame - 1)
                    .map(|(_, i)| i);
                if let Some(p) = prev {
                    entries[p].next = Some(idx);
                }
                entries.push(Entry {
                    sequence: si,
                    frame: fr.frame,
                    weights: Weights::of(&ic),
                    ic,
                    seen,
                    mask,
                    view,
                    view_dir: view.local_direction(),
                    prev,
                    next: None,
                });
                prev_frame = Some((fr.frame, idx));
            }
        }
        if entries.is_empty() {
            return Err(AnnotationError::Empty);
        }
        Ok(KnowledgeBase {
            names,
            entries,
            masks,
        })
    }

    /// All annotations, in file order.
    pub fn entries(&self) -> &[Entry] {
        &self.entries
    }

    /// The number of annotations.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether there are none (never, once built).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The sequences' names, in order.
    pub fn sequence_names(&self) -> &[String] {
        &self.names
    }

    /// The name of sequence `i`.
    pub fn sequence_name(&self, i: usize) -> &str {
        &self.names[i]
    }

    /// The distinct hidden-joint patterns of the annotations ([`Entry::mask`] indexes them).
    pub fn masks(&self) -> &[Seen] {
        &self.masks
    }

    /// Annotations with a hidden joint.
    pub fn hidden_count(&self) -> usize {
        self.entries.iter().filter(|e| e.mask.is_some()).count()
    }

    /// The estimated views, for the view KDE.
    pub fn views(&self) -> Vec<View> {
        self.entries.iter().map(|e| e.view).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(n: i64, x0: f64) -> Frame {
        let person = |dx: f64| -> [DVec2; NJ] {
            std::array::from_fn(|k| {
                DVec2::new(x0 + dx + (k % 5) as f64 * 7.0, 100.0 + k as f64 * 9.0)
            })
        };
        Frame::new(n, [person(0.0), person(40.0)])
    }

    #[test]
    fn neighbours_link_consecutive_frames_only() {
        let seq = Sequence {
            name: "clip".into(),
            frames: vec![frame(0, 0.0), frame(1, 1.0), frame(3, 2.0)],
        };
        let kb = KnowledgeBase::new(&[seq]).unwrap();
        let e = kb.entries();
        assert_eq!((e[0].prev, e[0].next), (None, Some(1)));
        assert_eq!((e[1].prev, e[1].next), (Some(0), None));
        assert_eq!((e[2].prev, e[2].next), (None, None));
    }

    #[test]
    fn bad_frames_are_refused_by_name() {
        let mut f = frame(4, 0.0);
        f.persons[1][7].y = f64::NAN;
        let seq = Sequence {
            name: "clip-07".into(),
            frames: vec![frame(3, 0.0), f],
        };
        let err = KnowledgeBase::new(&[seq]).unwrap_err().to_string();
        assert!(
            err.contains("clip-07") && err.contains("frame 4") && err.contains("spine"),
            "{err}"
        );
        let seq = Sequence {
            name: "c".into(),
            frames: vec![frame(3, 0.0), frame(3, 0.0)],
        };
        assert!(matches!(
            KnowledgeBase::new(&[seq]),
            Err(AnnotationError::OutOfOrder { .. })
        ));
        let same = Frame::new(0, [[DVec2::splat(5.0); NJ]; 2]);
        let seq = Sequence {
            name: "c".into(),
            frames: vec![same],
        };
        assert!(
            KnowledgeBase::new(&[seq])
                .unwrap_err()
                .to_string()
                .contains("coincide")
        );
        assert_eq!(KnowledgeBase::new(&[]).unwrap_err(), AnnotationError::Empty);
    }
}
