//! The pose-conditioned joint-angle limits of Akhter & Black ("Pose-Conditioned Joint Angle
//! Limits for 3D Human Pose Reconstruction", CVPR 2015) behind [`JointLimits`].
//!
//! The model's data are research-only, so none are here: [`AkhterBlack::from_parts`] takes
//! the arrays of a user's `jointAngleModel_v2.mat` (pairlift-io reads the file), and this
//! module reimplements the release's `isvalid` from its description.
//!
//! # The test (the release's `isvalid`, in the model's 17-joint skeleton)
//! Bone vectors are parent − child. In the release's bone order each tested bone gets a
//! frame: children of the torso (upper arms, head, upper legs) one built from the shoulder
//! or hip axis and the back-bone; every other bone one built from its parent bone, the
//! parent's frame and the static vectors `a`, `di`. The bone in its frame gives an azimuth
//! and elevation bin (`jmp` = 3 degrees). A torso child is valid iff its bin is set in its
//! `angleSprd` grid; any other bone, at its parent's bin, must lie on the inner side of
//! `sepPlane` and inside the `bounds` box of its projection on the plane (axes from `E2`).
//! As in the release, a NaN plane is invalid, a NaN box coordinate never is. Unlike it, a
//! bone of zero or non-finite length is invalid (the release would call it valid), and a
//! bone at exactly +180 degrees azimuth (local y = +0, x < 0) or +90 elevation is binned
//! as -180 / the top row: the release's bins 121 (azimuth) and 61 (elevation) hold only
//! those exact values and are empty in every grid, so it refuses, for one, a right upper
//! arm held exactly horizontal and sideways, though 1 degree up or down passes.
//! Frames come from the pose itself, so the test ignores rotation, translation and scale.
//!
//! # Mapping to our skeleton (SPEC 1)
//! | model joints (1-based) | ours |
//! |---|---|
//! | 1 belly, 2 neck, 9 face/upper neck | pelvis, thorax, head |
//! | 3, 4, 5: R-shoulder, elbow, wrist | r_shoulder, r_elbow, r_wrist |
//! | 6, 7, 8: L-shoulder, elbow, wrist | l_shoulder, l_elbow, l_wrist |
//! | 10, 11, 12: R-hip, knee, ankle | r_hip, r_knee, r_ankle |
//! | 14, 15, 16: L-hip, knee, ankle | l_hip, l_knee, l_ankle |
//! | 13, 17: R-foot, L-foot | none |
//!
//! The model's back-bone is our pelvis → thorax (through spine) and its head bone our
//! thorax → head (through neck); `head` rather than `neck` because the model's head bone,
//! measured against its upper leg, is as long as our thorax → head, and runs along the
//! back-bone. Our skeleton has no feet, so the two foot bones are not tested: 9 bones are,
//! and [`JointLimits::violations`] counts them by their child joint (r/l elbow, wrist, knee,
//! ankle and head), at most 9. The release's readme.pdf lists another joint order (2
//! R-shldr, ..., 8 Neck); the files' `edges` and `Si` agree with the order above.
//!
//! Handedness: the model's data are left-handed. In `staticPose.mat` and `testPose.mat`,
//! y up, the toes, forearms and shanks show the body facing −x, with its right side at +z;
//! a right-handed body facing −x with y up has its right at −z. So our poses (right-handed,
//! SPEC 9) are mirrored (x → −x) before the test and mirrored back after a repair. Without
//! the mirror a left-right symmetric pose in effect faces backwards: a hand-made standing
//! pose, forearms bent 20 degrees forwards, then fails at both wrists, and a right upper arm
//! raised forwards fails too; with it, both pass (the io tests check this).
//!
//! # The repair ([`JointLimits::nearest_valid`]), after the release's `isvalid` second output
//! Bones are visited in order; a repaired bone keeps its length, and a bone's children keep
//! their coordinates in its frame (so they move with it), as the release's `local2global`
//! does. A torso child snaps to the centre of the nearest occupied `angleSprd` bin
//! (nearest by angle; the release takes the nearest `boundries` point in bin-index space,
//! which ignores the azimuth wrap and the crowding of bins near the poles) among the bins
//! where its child has a plane. For any other bone, the release's candidate: its projection
//! on the plane clamped into the box shrunk by 0.06 a side (at most a quarter of the box
//! width here), lifted back onto the unit sphere on the inner side of the plane. A bone
//! beyond the plane keeps its in-plane coordinates, so it is reflected through the plane,
//! which can turn it far; so the point of the plane's circle nearest the bone (along its
//! great circle) is tried too, as it is and clamped and lifted the same way, and of the
//! candidates that pass the test the nearest is kept. A lower leg that lands outside its
//! `angleSprd` grid then moves to the nearest occupied bin that passes plane and box, as in
//! the release. Unlike the release, a child
//! that was valid before its parent moved is tested again under the parent's new bin, a
//! torso child is moved when its child has no plane at its bin, and the lift is exact (the
//! release's uses |Xh| for |Xh|^2, so its bones change length). The torso (hips, shoulders,
//! spine) never moves. A pose with non-finite joints or a degenerate torso comes back
//! unchanged.
//!
//! # What was checked
//! By the io crate's tests, which read the files in place:
//! - `staticPose` `Si` and `testPose` `S1` pass: 0 of their 11 tested bones are invalid,
//!   and both stay so under 10 random rotations, translations and scalings each, as do 100
//!   random poses (over 300 invalid bones among them); a standing pose of ours stays valid
//!   under 1,000 rotations.
//! - A knee bent 60 degrees backwards, an elbow bent 60 degrees backwards and a right upper
//!   arm pointing through the chest are refused (r_ankle, l_wrist, r_elbow), and repaired.
//!   A T-pose arm passes, exactly horizontal too (thanks to the wrapped bin 121).
//! - After a repair, 2,000 random poses of ours have 0 violations, bone lengths kept to
//!   1e-9. With the model's own skeleton the feet can stay invalid (about 9% of random
//!   poses): when a lower leg's bin has no foot plane only moving the lower leg would help,
//!   which the repair does not do; our skeleton has no feet, so this never shows here.
//! - Once, outside the repository: a stdlib-only Python transcription of the Python port
//!   (SaadManzur/PosePriorPython) gave the same flags on `Si`, `S1` and 400 random poses.
//! - The extra repair candidates lower the mean turn of a repaired bone over 1,000 random
//!   poses from 51.2 to 48.4 degrees; the knee bent backwards turns 63 degrees instead of
//!   85, the elbow 96 instead of 122.
//! - Cost (opt-level 2, this machine): `violations` about 2 µs, `nearest_valid` about 25 µs.

use glam::{DMat3, DQuat, DVec3};

use super::limits::JointLimits;
use crate::skeleton::{Person, joint};

/// Joints of the model's skeleton.
pub const MODEL_NJ: usize = 17;
/// Bones of the model's skeleton.
pub const MODEL_NB: usize = 16;

/// The model's bones as (parent joint, child joint), 0-based: the release's `edges` minus one.
pub const EDGES: [(usize, usize); MODEL_NB] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 4),
    (1, 5),
    (5, 6),
    (6, 7),
    (1, 8),
    (0, 9),
    (9, 10),
    (10, 11),
    (11, 12),
    (0, 13),
    (13, 14),
    (14, 15),
    (15, 16),
];

/// Names of the model's bones, in its order.
pub const BONE_NAMES: [&str; MODEL_NB] = [
    "back-bone",
    "R-shldr",
    "R-Uarm",
    "R-Larm",
    "L-shldr",
    "L-Uarm",
    "L-Larm",
    "head",
    "R-hip",
    "R-Uleg",
    "R-Lleg",
    "R-feet",
    "L-hip",
    "L-Uleg",
    "L-Lleg",
    "L-feet",
];

/// The tested bones (0-based), parents before children: the release's `chlds` minus one.
const CHLDS: [usize; 11] = [2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15];
/// The parent bone of each tested bone: the release's `prnts` minus one.
const PRNTS: [usize; 11] = [1, 2, 4, 5, 1, 8, 9, 10, 12, 13, 14];

const BACKBONE: usize = 0;
const R_SHLDR: usize = 1;
const L_SHLDR: usize = 4;
const R_HIP: usize = 8;
const L_HIP: usize = 12;

/// Our joint for each model joint; the feet have none.
pub const JOINT_MAP: [Option<usize>; MODEL_NJ] = [
    Some(joint::PELVIS),
    Some(joint::THORAX),
    Some(joint::R_SHOULDER),
    Some(joint::R_ELBOW),
    Some(joint::R_WRIST),
    Some(joint::L_SHOULDER),
    Some(joint::L_ELBOW),
    Some(joint::L_WRIST),
    Some(joint::HEAD),
    Some(joint::R_HIP),
    Some(joint::R_KNEE),
    Some(joint::R_ANKLE),
    None,
    Some(joint::L_HIP),
    Some(joint::L_KNEE),
    Some(joint::L_ANKLE),
    None,
];

/// The release's threshold for "u is along R a" in its getNormal.
const NEAR_A: f64 = 1e-4;
/// The release's box margin in the repair.
const BOX_MARGIN: f64 = 0.06;
/// How far inside the plane a repaired bone is put.
const PLANE_MARGIN: f64 = 1e-6;
/// Margin for re-testing bones whose frame moved during a repair, against rounding.
const RETEST_MARGIN: f64 = 1e-9;

/// A column-major array as MATLAB stores it (first index fastest).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid {
    /// Dimensions, e.g. `[121, 61, 4]`.
    pub dims: Vec<usize>,
    /// The values, `dims.iter().product()` of them.
    pub data: Vec<f64>,
}

/// The arrays of a model file, as the release stores them (1-based indices, cells of 11).
#[derive(Clone, Debug, Default)]
pub struct AkhterBlackParts {
    /// Degrees a bin (`jmp`).
    pub jmp: f64,
    /// The 16 bones as 1-based (parent, child) joints (`edges`).
    pub edges: Vec<[usize; 2]>,
    /// The tested bones, 1-based (`chlds`).
    pub chlds: Vec<usize>,
    /// Each tested bone's parent bone, 1-based (`prnts`).
    pub prnts: Vec<usize>,
    /// The static reference vector (`a`).
    pub a: [f64; 3],
    /// The static bone vectors (`di`), 16 of them.
    pub di: Vec<[f64; 3]>,
    /// `angleSprd`: occupancy grids of the torso children (and lower legs); `None` for empty cells.
    pub angle_sprd: Vec<Option<Grid>>,
    /// `sepPlane`: separating planes of the other bones, by the parent's bin.
    pub sep_plane: Vec<Option<Grid>>,
    /// `E2`: the second axis of each plane's box.
    pub e2: Vec<Option<Grid>>,
    /// `bounds`: the boxes.
    pub bounds: Vec<Option<Grid>>,
}

/// A model file that does not have the release's layout: which array, and how.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AkhterError {
    /// Cell `index` (1-based, as MATLAB counts) of cell array `what` has other dimensions.
    #[error(
        "Akhter & Black model: {what}{{{index}}} must be {want:?}, found {found:?} with {values} values"
    )]
    CellShape {
        /// The cell array's name in the file.
        what: String,
        /// The cell, 1-based.
        index: usize,
        /// The dimensions the release has.
        want: Vec<usize>,
        /// The dimensions found.
        found: Vec<usize>,
        /// How many values the cell holds.
        values: usize,
    },
    /// Cell `index` (1-based) of cell array `what` is empty.
    #[error("Akhter & Black model: {what}{{{index}}} is missing")]
    CellMissing {
        /// The cell array's name in the file.
        what: String,
        /// The cell, 1-based.
        index: usize,
    },
    /// The bin width `jmp` (degrees) is not finite or not in [0.5, 90].
    #[error("Akhter & Black model: jmp = {0} degrees is not usable")]
    Step(f64),
    /// `edges` is not the release's 17-joint skeleton (holds what was found).
    #[error("Akhter & Black model: edges {0:?} are not the release's 17-joint skeleton")]
    Edges(Vec<[usize; 2]>),
    /// `chlds` / `prnts` are not the release's tested bones and parents.
    #[error("Akhter & Black model: chlds {chlds:?} / prnts {prnts:?} are not the release's")]
    Tree {
        /// The tested bones found, 1-based.
        chlds: Vec<usize>,
        /// Their parent bones found, 1-based.
        prnts: Vec<usize>,
    },
    /// The torso axis `a` is not a finite non-zero 3-vector.
    #[error("Akhter & Black model: a must be a finite non-zero 3-vector")]
    Axis,
    /// The bone directions `di` are not 16 finite 3-vectors.
    #[error("Akhter & Black model: di must hold 16 finite 3-vectors")]
    Directions,
    /// angleSprd{index} (1-based) of the named bone has no usable bin.
    #[error("Akhter & Black model: angleSprd{{{index}}} ({bone}) has no usable bin")]
    NoBin {
        /// The cell of `angleSprd`, 1-based.
        index: usize,
        /// The bone's name in [`BONE_NAMES`], e.g. "R-Uarm".
        bone: &'static str,
    },
}

/// A separating plane with its box, for one parent bin.
#[derive(Clone, Copy, Debug)]
struct Plane {
    /// Unit normal (the first three components of `sepPlane`, normalised).
    e1: DVec3,
    /// Offset: a unit bone b is on the valid side iff `e1 . b + d <= 0`.
    d: f64,
    /// Box axes in the plane.
    t2: DVec3,
    t3: DVec3,
    /// The box `[lo1, hi1, lo2, hi2]`.
    bnd: [f64; 4],
}

/// Bins (column-major index) with the unit direction at their centre.
type Centres = Vec<(usize, DVec3)>;

#[derive(Clone, Debug)]
enum Rule {
    /// A child of the torso: occupancy by its own bin.
    Torso {
        shoulder: bool,
        spread: Vec<bool>,
        /// Repair targets: occupied bins (with planes for every child) and their centres.
        targets: Centres,
    },
    /// Any other bone: a plane and box for each parent bin.
    Cond {
        planes: Vec<Option<Plane>>,
        /// The lower legs' occupancy, used by the repair only, with its bin centres.
        spread: Option<(Vec<bool>, Centres)>,
    },
}

#[derive(Clone, Debug)]
struct Part {
    bone: usize,
    parent: usize,
    rule: Rule,
}

/// The Akhter & Black joint-angle-limit model.
#[derive(Clone, Debug)]
pub struct AkhterBlack {
    jmp: f64,
    n_az: usize,
    n_el: usize,
    /// Whether `jmp` divides 360, so the last azimuth bin holds only +180.
    az_seam: bool,
    /// Whether `jmp` divides 180, so the last elevation bin holds only +90.
    el_seam: bool,
    a: DVec3,
    di: [DVec3; MODEL_NB],
    parts: Vec<Part>,
}

/// The outcome of testing one bone.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Verdict {
    Valid,
    Invalid,
    /// A non-torso bone whose parent bin has no plane (or no bin).
    NoPlane,
}

/// Per-bone state of a test: frames, local bones, bins, flags.
struct Eval {
    frames: [DMat3; MODEL_NB],
    local: [DVec3; MODEL_NB],
    bins: [Option<usize>; MODEL_NB],
    valid: [bool; MODEL_NB],
}

fn gram_schmidt(a: DVec3, b: DVec3, c: DVec3) -> DMat3 {
    let e1 = a / a.length();
    let b = b - e1 * e1.dot(b);
    let e2 = b / b.length();
    let c = c - e1 * e1.dot(c) - e2 * e2.dot(c);
    let e3 = c / c.length();
    DMat3::from_cols(e1, e2, e3)
}

/// Cell `i` of `v`, which must be an array of `dims`.
fn take_grid(
    v: &[Option<Grid>],
    i: usize,
    dims: &[usize],
    what: &str,
) -> Result<Grid, AkhterError> {
    match v.get(i).and_then(Option::as_ref) {
        Some(g) if g.dims == dims && g.data.len() == dims.iter().product::<usize>() => {
            Ok(g.clone())
        }
        Some(g) => Err(AkhterError::CellShape {
            what: what.to_string(),
            index: i + 1,
            want: dims.to_vec(),
            found: g.dims.clone(),
            values: g.data.len(),
        }),
        None => Err(AkhterError::CellMissing {
            what: what.to_string(),
            index: i + 1,
        }),
    }
}

impl AkhterBlack {
    /// Builds the model from a file's arrays, checking they have the release's layout.
    pub fn from_parts(p: AkhterBlackParts) -> Result<Self, AkhterError> {
        if !(p.jmp.is_finite() && (0.5..=90.0).contains(&p.jmp)) {
            return Err(AkhterError::Step(p.jmp));
        }
        let n_az = (360.0 / p.jmp).floor() as usize + 1;
        let n_el = (180.0 / p.jmp).floor() as usize + 1;
        let want_edges: Vec<[usize; 2]> = EDGES.iter().map(|&(a, b)| [a + 1, b + 1]).collect();
        if p.edges != want_edges {
            return Err(AkhterError::Edges(p.edges));
        }
        let one = |v: &[usize]| v.iter().map(|x| x.wrapping_sub(1)).collect::<Vec<_>>();
        if one(&p.chlds) != CHLDS || one(&p.prnts) != PRNTS {
            return Err(AkhterError::Tree {
                chlds: p.chlds,
                prnts: p.prnts,
            });
        }
        let a = DVec3::from_array(p.a);
        if !a.is_finite() || a.length() == 0.0 {
            return Err(AkhterError::Axis);
        }
        if p.di.len() != MODEL_NB || p.di.iter().flatten().any(|x| !x.is_finite()) {
            return Err(AkhterError::Directions);
        }
        let mut di = [DVec3::ZERO; MODEL_NB];
        for (d, v) in di.iter_mut().zip(&p.di) {
            *d = DVec3::from_array(*v);
        }
        let mut model = AkhterBlack {
            jmp: p.jmp,
            n_az,
            n_el,
            az_seam: (360.0 / p.jmp).fract() == 0.0,
            el_seam: (180.0 / p.jmp).fract() == 0.0,
            a,
            di,
            parts: Vec::with_capacity(CHLDS.len()),
        };
        let nbin = n_az * n_el;
        for (i, (&bone, &parent)) in CHLDS.iter().zip(&PRNTS).enumerate() {
            let torso_parent = [R_SHLDR, L_SHLDR, R_HIP, L_HIP].contains(&parent);
            let rule = if torso_parent {
                let g = take_grid(&p.angle_sprd, i, &[n_az, n_el], "angleSprd")?;
                Rule::Torso {
                    shoulder: parent == R_SHLDR || parent == L_SHLDR,
                    spread: g.data.iter().map(|&x| x != 0.0).collect(),
                    targets: Vec::new(),
                }
            } else {
                let sp = take_grid(&p.sep_plane, i, &[n_az, n_el, 4], "sepPlane")?;
                let e2 = take_grid(&p.e2, i, &[n_az, n_el, 3], "E2")?;
                let bd = take_grid(&p.bounds, i, &[n_az, n_el, 4], "bounds")?;
                let planes = (0..nbin)
                    .map(|k| {
                        let n = [0, 1, 2, 3].map(|c| sp.data[k + nbin * c]);
                        let norm = DVec3::new(n[0], n[1], n[2]).length();
                        let n = n.map(|x| x / norm);
                        if n.iter().any(|x| !x.is_finite()) {
                            return None;
                        }
                        let e1 = DVec3::new(n[0], n[1], n[2]);
                        let e2 = DVec3::new(e2.data[k], e2.data[k + nbin], e2.data[k + 2 * nbin]);
                        let t = gram_schmidt(e1, e2, e1.cross(e2));
                        Some(Plane {
                            e1,
                            d: n[3],
                            t2: t.y_axis,
                            t3: t.z_axis,
                            bnd: [0, 1, 2, 3].map(|c| bd.data[k + nbin * c]),
                        })
                    })
                    .collect();
                // A 2-D occupancy grid for a non-torso bone (the lower legs) feeds the repair.
                let spread = p
                    .angle_sprd
                    .get(i)
                    .and_then(Option::as_ref)
                    .filter(|g| g.dims == [n_az, n_el] && g.data.len() == nbin)
                    .map(|g| {
                        let occ: Vec<bool> = g.data.iter().map(|&x| x != 0.0).collect();
                        let centres = model.centres(&occ);
                        (occ, centres)
                    });
                Rule::Cond { planes, spread }
            };
            model.parts.push(Part { bone, parent, rule });
        }
        // Repair targets of the torso children: occupied bins where every child has a plane.
        for t in 0..model.parts.len() {
            let Rule::Torso { spread, .. } = &model.parts[t].rule else {
                continue;
            };
            let bone = model.parts[t].bone;
            let mut ok = spread.clone();
            for q in &model.parts {
                if let (true, Rule::Cond { planes, .. }) = (q.parent == bone, &q.rule) {
                    for (o, pl) in ok.iter_mut().zip(planes) {
                        *o &= pl.is_some();
                    }
                }
            }
            let targets = model.centres(&ok);
            if targets.is_empty() {
                return Err(AkhterError::NoBin {
                    index: t + 1,
                    bone: BONE_NAMES[bone],
                });
            }
            if let Rule::Torso { targets: tg, .. } = &mut model.parts[t].rule {
                *tg = targets;
            }
        }
        Ok(model)
    }

    /// The unit direction at the centre of bin `(ti, pi)` (0-based).
    fn centre(&self, ti: usize, pi: usize) -> DVec3 {
        let az = (-180.0 + (ti as f64 + 0.5) * self.jmp).to_radians();
        let el = (-90.0 + (pi as f64 + 0.5) * self.jmp).to_radians();
        DVec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
    }

    /// Bins set in `occ` whose centre falls in the bin itself (not the degenerate last row).
    fn centres(&self, occ: &[bool]) -> Centres {
        let mut out = Vec::new();
        for pi in 0..self.n_el {
            for ti in 0..self.n_az {
                let k = ti + self.n_az * pi;
                if occ.get(k).copied().unwrap_or(false) {
                    let c = self.centre(ti, pi);
                    if self.bin(c) == Some(k) {
                        out.push((k, c));
                    }
                }
            }
        }
        out
    }

    /// The bin of a local bone (column-major index), as the release computes it, except that
    /// the bins holding exactly +180 azimuth or +90 elevation (never filled) are wrapped.
    fn bin(&self, b: DVec3) -> Option<usize> {
        let t = b.y.atan2(b.x).to_degrees();
        let p = b.z.atan2(b.x.hypot(b.y)).to_degrees();
        let mut tj = ((t + 180.0) / self.jmp + 1.0).floor();
        let mut pj = ((p + 90.0) / self.jmp + 1.0).floor();
        if !(tj >= 1.0 && tj <= self.n_az as f64 && pj >= 1.0 && pj <= self.n_el as f64) {
            return None;
        }
        if self.az_seam && tj == self.n_az as f64 {
            tj = 1.0; // +180 is -180
        }
        if self.el_seam && pj == self.n_el as f64 {
            pj -= 1.0; // the pole, into the top row
        }
        Some((tj as usize - 1) + self.n_az * (pj as usize - 1))
    }

    /// The frame of `part` given the bone vectors and the frames of earlier bones.
    fn frame(&self, part: &Part, ds: &[DVec3; MODEL_NB], frames: &[DMat3; MODEL_NB]) -> DMat3 {
        let (u, v) = match &part.rule {
            Rule::Torso { shoulder, .. } => {
                let axis = if *shoulder {
                    ds[L_SHLDR] - ds[R_SHLDR]
                } else {
                    ds[L_HIP] - ds[R_HIP]
                };
                (axis.normalize(), ds[BACKBONE].normalize())
            }
            Rule::Cond { .. } => {
                let u = ds[part.parent].normalize();
                let rp = frames[part.parent];
                let x1 = rp * self.di[part.parent];
                let ra = rp * self.a;
                let v = if (u - ra).length() < NEAR_A || (u + ra).length() < NEAR_A {
                    u.cross(x1)
                } else {
                    ra.cross(u)
                };
                (u, v.normalize())
            }
        };
        let w = u.cross(v).normalize();
        gram_schmidt(u, v, w)
    }

    /// Tests the local bone `b` of `part`; `margin` > 0 asks for that much room inside.
    fn verdict(
        &self,
        part: &Part,
        b: DVec3,
        bins: &[Option<usize>; MODEL_NB],
        margin: f64,
    ) -> Verdict {
        match &part.rule {
            Rule::Torso { spread, .. } => match self.bin(b) {
                Some(k) if spread[k] => Verdict::Valid,
                _ => Verdict::Invalid,
            },
            Rule::Cond { planes, .. } => {
                let Some(pl) = bins[part.parent].and_then(|k| planes[k]) else {
                    return Verdict::NoPlane;
                };
                let bn = b / b.length();
                // The release's test is `n . [b; 1] > 0`; -0.0 keeps it exactly at margin 0.
                if !bn.is_finite() || pl.e1.dot(bn) + pl.d > -margin {
                    return Verdict::Invalid;
                }
                let (u1, u2) = (pl.t2.dot(bn), pl.t3.dot(bn));
                // NaN comparisons are false, so a NaN box never flags, as in the release.
                if u1 < pl.bnd[0] + margin
                    || u1 > pl.bnd[1] - margin
                    || u2 < pl.bnd[2] + margin
                    || u2 > pl.bnd[3] - margin
                {
                    Verdict::Invalid
                } else {
                    Verdict::Valid
                }
            }
        }
    }

    /// The release's test of model-skeleton bone vectors; `tested[i]` selects parts.
    fn evaluate(&self, ds: &[DVec3; MODEL_NB], tested: &[bool; 11]) -> Eval {
        let mut e = Eval {
            frames: [DMat3::IDENTITY; MODEL_NB],
            local: *ds,
            bins: [None; MODEL_NB],
            valid: [true; MODEL_NB],
        };
        for (part, _) in self.parts.iter().zip(tested).filter(|(_, t)| **t) {
            let r = self.frame(part, ds, &e.frames);
            let b = r.transpose() * ds[part.bone];
            e.frames[part.bone] = r;
            e.local[part.bone] = b;
            e.bins[part.bone] = self.bin(b);
            e.valid[part.bone] = self.verdict(part, b, &e.bins, 0.0) == Verdict::Valid;
        }
        e
    }

    /// Which bones of a pose in the model's own skeleton and coordinates pass (the release's
    /// `isvalid` flags; untested bones are `true`).
    pub fn check_native(&self, s: &[DVec3; MODEL_NJ]) -> [bool; MODEL_NB] {
        self.evaluate(&bone_vectors(s), &[true; 11]).valid
    }

    /// The repaired pose of a pose in the model's own skeleton and coordinates.
    pub fn nearest_valid_native(&self, s: &[DVec3; MODEL_NJ]) -> [DVec3; MODEL_NJ] {
        let (out, _) = self.repair(s, &[true; 11]);
        out
    }

    /// Repairs model-skeleton joints; also says which bones changed.
    fn repair(
        &self,
        s: &[DVec3; MODEL_NJ],
        tested: &[bool; 11],
    ) -> ([DVec3; MODEL_NJ], [bool; MODEL_NB]) {
        let ds = bone_vectors(s);
        let ev = self.evaluate(&ds, tested);
        let mut changed = [false; MODEL_NB];
        if self
            .parts
            .iter()
            .zip(tested)
            .all(|(p, t)| !t || ev.valid[p.bone])
        {
            return (*s, changed);
        }
        let mut nds = ds;
        let mut frames = ev.frames;
        let mut bins = ev.bins;
        for (part, _) in self.parts.iter().zip(tested).filter(|(_, t)| **t) {
            let cond = matches!(part.rule, Rule::Cond { .. });
            if cond && changed[part.parent] {
                frames[part.bone] = self.frame(part, &nds, &frames);
            }
            let margin = if cond && changed[part.parent] {
                RETEST_MARGIN
            } else {
                0.0
            };
            let mut local = ev.local[part.bone];
            let mut verdict = self.verdict(part, local, &bins, margin);
            if verdict == Verdict::NoPlane
                && let Some(pp) = self.parts.iter().find(|q| q.bone == part.parent)
                && let Rule::Torso { targets, .. } = &pp.rule
            {
                // Move the torso parent to a bin where this bone has a plane, then test again.
                let pr = frames[pp.bone];
                let pl = pr.transpose() * nds[pp.bone];
                if let Some(&(k, c)) = nearest(targets, pl) {
                    nds[pp.bone] = pr * (c * pl.length());
                    bins[pp.bone] = Some(k);
                    changed[pp.bone] = true;
                    frames[part.bone] = self.frame(part, &nds, &frames);
                    verdict = self.verdict(part, local, &bins, RETEST_MARGIN);
                }
            }
            if verdict != Verdict::Valid {
                if let Some(fixed) = self.repair_bone(part, local, &bins) {
                    local = fixed;
                    changed[part.bone] = true;
                }
            } else if cond && changed[part.parent] {
                changed[part.bone] = true; // the same local bone in the parent's new frame
            }
            if changed[part.bone] {
                nds[part.bone] = frames[part.bone] * local;
                bins[part.bone] = self.bin(local);
            }
        }
        // Joints from the root down; unchanged bones under unmoved joints keep their bits.
        let mut out = *s;
        let mut moved = [false; MODEL_NJ];
        for (k, &(p, c)) in EDGES.iter().enumerate() {
            if changed[k] || moved[p] {
                out[c] = out[p] - nds[k];
                moved[c] = true;
            }
        }
        (out, changed)
    }

    /// A new local bone for an invalid `part`, of the same length; `None` if none is found.
    fn repair_bone(
        &self,
        part: &Part,
        b: DVec3,
        bins: &[Option<usize>; MODEL_NB],
    ) -> Option<DVec3> {
        let r = b.length();
        if !(r > 0.0 && r.is_finite()) {
            return None;
        }
        match &part.rule {
            Rule::Torso { targets, .. } => nearest(targets, b).map(|&(_, c)| c * r),
            Rule::Cond { planes, spread } => {
                let pl = bins[part.parent].and_then(|k| planes[k])?;
                let bn = b / r;
                let (t2, t3, bnd) = if pl.t2.is_finite() && pl.t3.is_finite() {
                    (pl.t2, pl.t3, pl.bnd)
                } else {
                    let (t2, t3) = pl.e1.any_orthonormal_pair();
                    (t2, t3, [f64::NAN; 4])
                };
                let bx = shrink(bnd);
                let rmax = disc_radius(pl.d)?;
                let alpha0 = pl.e1.dot(bn);
                let u0 = [t2.dot(bn), t3.dot(bn)];
                let admits =
                    |x: &DVec3| self.verdict(part, *x, bins, RETEST_MARGIN) == Verdict::Valid;
                let mut best: Option<DVec3> = None;
                let mut consider = |x: Option<DVec3>| {
                    if let Some(x) = x.filter(admits)
                        && best.is_none_or(|b| x.dot(bn) > b.dot(bn))
                    {
                        best = Some(x);
                    }
                };
                // The release's candidate: the projection clamped into the box, lifted.
                consider(lift(
                    project_box_disc(u0, bx, rmax),
                    pl.e1,
                    t2,
                    t3,
                    pl.d,
                    alpha0,
                ));
                // A bone beyond the plane: the nearest point of the plane's circle on the
                // sphere (along the great circle), as it is and clamped into the box.
                let h = pl.d + 2.0 * PLANE_MARGIN;
                let n0 = u0[0].hypot(u0[1]);
                if alpha0 + pl.d > -PLANE_MARGIN && h.abs() < 1.0 && n0 > 0.0 {
                    let rb = (1.0 - h * h).sqrt();
                    let ub = [u0[0] * rb / n0, u0[1] * rb / n0];
                    consider(Some((t2 * ub[0] + t3 * ub[1] - pl.e1 * h).normalize()));
                    let uc = project_box_disc(ub, bx, rmax);
                    consider(lift(uc, pl.e1, t2, t3, pl.d, alpha0));
                }
                let mut x = best?;
                let u = [t2.dot(x), t3.dot(x)];
                if let Some((occ, cands)) = spread
                    && !self.bin(x).is_some_and(|k| occ[k])
                {
                    // As the release does for the lower legs: the nearest occupied bin that
                    // passes the plane, its projection clamped into the box.
                    let mut nearest_bin: Option<([f64; 2], f64)> = None;
                    for &(_, c) in cands {
                        if pl.e1.dot(c) + pl.d >= 0.0 {
                            continue;
                        }
                        let uc = project_box_disc([t2.dot(c), t3.dot(c)], bx, rmax);
                        let dist = (uc[0] - u[0]).powi(2) + (uc[1] - u[1]).powi(2);
                        if nearest_bin.is_none_or(|(_, d)| dist < d) {
                            nearest_bin = Some((uc, dist));
                        }
                    }
                    if let Some((uc, _)) = nearest_bin
                        && let Some(xc) = lift(uc, pl.e1, t2, t3, pl.d, alpha0).filter(admits)
                    {
                        x = xc;
                    }
                }
                Some(x * r)
            }
        }
    }

    /// Our pose mirrored into the model's skeleton; the feet sit on the ankles (untested).
    fn to_model(person: &Person) -> [DVec3; MODEL_NJ] {
        let mirror = |p: DVec3| DVec3::new(-p.x, p.y, p.z);
        let mut s = [DVec3::ZERO; MODEL_NJ];
        for (j, m) in JOINT_MAP.iter().enumerate() {
            s[j] = match m {
                Some(o) => mirror(person[*o]),
                None => mirror(person[JOINT_MAP[EDGES[j - 1].0].unwrap_or(joint::PELVIS)]),
            };
        }
        s
    }

    /// Which model parts our skeleton can test (all but the feet).
    fn tested_ours() -> [bool; 11] {
        CHLDS.map(|b| JOINT_MAP[EDGES[b].1].is_some())
    }

    /// For each of our joints, whether the bone ending in it breaks the model's limits.
    pub fn invalid_joints(&self, person: &Person) -> [bool; crate::NJ] {
        let ev = self.evaluate(&bone_vectors(&Self::to_model(person)), &Self::tested_ours());
        let mut out = [false; crate::NJ];
        for (b, &(_, c)) in EDGES.iter().enumerate() {
            if let (false, Some(o)) = (ev.valid[b], JOINT_MAP[c]) {
                out[o] = true;
            }
        }
        out
    }
}

/// Bone vectors parent − child of model-skeleton joints.
fn bone_vectors(s: &[DVec3; MODEL_NJ]) -> [DVec3; MODEL_NB] {
    EDGES.map(|(p, c)| s[p] - s[c])
}

/// The candidate whose direction is closest to `b`.
fn nearest(cands: &[(usize, DVec3)], b: DVec3) -> Option<&(usize, DVec3)> {
    let bn = b.normalize_or_zero();
    cands
        .iter()
        .max_by(|x, y| x.1.dot(bn).total_cmp(&y.1.dot(bn)))
}

/// The box moved inwards by the release's margin, at most a quarter of its width.
fn shrink(b: [f64; 4]) -> [f64; 4] {
    let m1 = BOX_MARGIN.min((b[1] - b[0]) / 4.0).max(0.0);
    let m2 = BOX_MARGIN.min((b[3] - b[2]) / 4.0).max(0.0);
    [b[0] + m1, b[1] - m1, b[2] + m2, b[3] - m2]
}

/// The largest |u| of a unit bone on the inner side of a plane of offset `d`.
fn disc_radius(d: f64) -> Option<f64> {
    let h = d + PLANE_MARGIN;
    if h <= 0.0 {
        Some(1.0)
    } else if h < 1.0 {
        Some((1.0 - h * h).sqrt())
    } else {
        None
    }
}

/// A point near `u` in the box (NaN sides are open) and the disc of radius `rmax`.
fn project_box_disc(u: [f64; 2], bx: [f64; 4], rmax: f64) -> [f64; 2] {
    let clamp = |x: f64, lo: f64, hi: f64| {
        let x = if lo.is_nan() || x >= lo { x } else { lo };
        if hi.is_nan() || x <= hi { x } else { hi }
    };
    let mut u = u;
    // Alternating projections onto the two convex sets; ends on the disc.
    for _ in 0..64 {
        let c = [clamp(u[0], bx[0], bx[1]), clamp(u[1], bx[2], bx[3])];
        let n = c[0].hypot(c[1]);
        let d = if n > rmax {
            [c[0] * rmax / n, c[1] * rmax / n]
        } else {
            c
        };
        let done = d == c;
        u = d;
        if done {
            break;
        }
    }
    u
}

/// The unit bone with plane coordinates `u` on the inner side, nearer `alpha0` along `e1`.
fn lift(u: [f64; 2], e1: DVec3, t2: DVec3, t3: DVec3, d: f64, alpha0: f64) -> Option<DVec3> {
    let s = (1.0 - u[0] * u[0] - u[1] * u[1]).max(0.0).sqrt();
    let ok = |a: f64| a + d <= -PLANE_MARGIN * 0.5;
    let alpha = match (ok(s), ok(-s)) {
        (true, true) => {
            if (s - alpha0).abs() <= (-s - alpha0).abs() {
                s
            } else {
                -s
            }
        }
        (true, false) => s,
        (false, true) => -s,
        (false, false) => return None,
    };
    let x = e1 * alpha + t2 * u[0] + t3 * u[1];
    let x = x.normalize();
    x.is_finite().then_some(x)
}

impl JointLimits for AkhterBlack {
    fn name(&self) -> &str {
        "akhter-black"
    }

    fn violations(&self, person: &Person) -> usize {
        self.invalid_joints(person).iter().filter(|&&b| b).count()
    }

    fn invalid_joints(&self, person: &Person) -> [bool; crate::NJ] {
        AkhterBlack::invalid_joints(self, person)
    }

    fn nearest_valid(&self, person: &Person) -> Person {
        let s = Self::to_model(person);
        let (fixed, changed) = self.repair(&s, &Self::tested_ours());
        let unmirror = |p: DVec3| DVec3::new(-p.x, p.y, p.z);
        let mut out = *person;
        for (j, m) in JOINT_MAP.iter().enumerate() {
            if let Some(o) = m
                && fixed[j] != s[j]
            {
                out[*o] = unmirror(fixed[j]);
            }
        }
        // The model's head bone is our thorax -> neck -> head: turn neck and head together.
        if changed[7] {
            let t = person[joint::THORAX];
            let from = (person[joint::HEAD] - t).normalize();
            let to = (out[joint::HEAD] - t).normalize();
            let q = DQuat::from_rotation_arc(from, to);
            out[joint::NECK] = t + q * (person[joint::NECK] - t);
            out[joint::HEAD] = t + q * (person[joint::HEAD] - t);
        }
        if out.iter().all(|p| p.is_finite()) {
            out
        } else {
            *person
        }
    }
}

#[cfg(test)]
mod tests;
