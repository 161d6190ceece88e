//! BVH export of pose-pairs: two characters in one file, or one character a file, with joint
//! rotations derived from the joint positions so that [`crate::bvh`] (SPEC 9 forward kinematics)
//! and Blender's importer both give the positions back (to the printed digits, far below 1e-4 m).
//!
//! Each character is the 17-joint tree of SPEC 1, joints named as there (`A_`/`B_` before them in
//! the two-character file, under a root `pair` that stays at the origin). OFFSETs are the rest
//! (T-pose) directions of `pose::REST_DIR` (x the character's left, y up, z forward) times the
//! first frame's bone lengths. Rotation channels are `Zrotation Xrotation Yrotation` (R = Rz Rx Ry).
//!
//! Rotations: a joint with one child turns like that child's bone, by the swing-only frames of
//! `pose` (the IK of SPEC 7: no twist, a bone's frame is its parent's times the swing from its
//! rest direction); the pelvis has the root frame, the thorax its bone's frame; end joints
//! (ankles, wrists, head) do not turn. One rotation cannot aim the three children of the pelvis
//! or of the thorax, whose angles vary, so each of those children hangs from a zero-length
//! helper joint `PARENT_to_CHILD` (OFFSET 0, rotations only) that turns like its bone: a common
//! BVH idiom, and it leaves position channels to the joints that need them. Readers differ on
//! position channels below the root (Blender takes them as the joint's translation in place of
//! its OFFSET, others add them to it), so wherever a joint has them its OFFSET is 0 and the
//! channels hold its whole local translation, which both readings agree on: the root (the pelvis
//! of a one-character file, `pair` and each pelvis of the two-character file) and the end joint
//! of any bone whose length changes over the frames by more than [`LENGTH_TOLERANCE`] (the salsa
//! truth's spine and shoulders do, being two BVH bones each; a sampler v2 run's bones never do).

use crate::bvh::{BvhError, JointMapping};
use glam::{DMat3, DQuat, DVec3};
use pairlift_core::pose::{REST_DIR, bone_lengths, ik_person, swing};
use pairlift_core::skeleton::{NAMES, NJ, Person, PosePair, joint, parent};
use std::fmt::Write as _;

/// Largest change of a bone's length over the frames, in metres, that keeps rotation-only
/// channels on the joints that need none.
pub const LENGTH_TOLERANCE: f64 = 1e-6;

/// Length of the End Site stub of an end joint, metres.
const END_SITE: f64 = 0.05;

/// Settings of a BVH export.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BvhExport {
    /// Seconds a frame (`Frame Time:`).
    pub frame_time: f64,
    /// File units a metre (100 for centimetres, the usual BVH unit).
    pub units_per_metre: f64,
}

impl Default for BvhExport {
    /// 30 frames a second, centimetres.
    fn default() -> Self {
        BvhExport {
            frame_time: 1.0 / 30.0,
            units_per_metre: 100.0,
        }
    }
}

/// The mapping that reads an exported character back (`prefix` `A_`, `B_` or empty).
pub fn export_mapping(prefix: &str, units_per_metre: f64) -> Result<JointMapping, BvhError> {
    JointMapping::new(
        1.0 / units_per_metre,
        std::array::from_fn(|k| vec![format!("{prefix}{}", NAMES[k])]),
    )
}

/// The children of joint `j`, in joint order.
fn children(j: usize) -> impl Iterator<Item = usize> {
    (1..NJ).filter(move |&c| parent(c) == j)
}

/// The only child of joint `j`, if it has exactly one.
fn only_child(j: usize) -> Option<usize> {
    let mut kids = children(j);
    match (kids.next(), kids.next()) {
        (Some(c), None) => Some(c),
        _ => None,
    }
}

/// Whether joint `j` has several children (the pelvis and the thorax): each hangs from a helper.
fn branches(j: usize) -> bool {
    children(j).nth(1).is_some()
}

/// Euler angles (z, x, y), radians, with `Rz(z) Rx(x) Ry(y) = m` for a rotation `m`.
pub fn euler_zxy(m: &DMat3) -> (f64, f64, f64) {
    let e = |r: usize, c: usize| m.col(c)[r];
    let cx = e(0, 1).hypot(e(1, 1));
    let x = e(2, 1).atan2(cx);
    if cx > 1e-9 {
        ((-e(0, 1)).atan2(e(1, 1)), x, (-e(2, 0)).atan2(e(2, 2)))
    } else {
        // Gimbal lock (x = +-90 degrees): only z + y or z - y is defined; put it all in z.
        (e(1, 0).atan2(e(0, 0)), x, 0.0)
    }
}

/// The swing frames of a person's bones (`frame[c]` turns REST_DIR[c] onto bone c), the
/// pelvis's being the root frame.
fn bone_frames(person: &Person) -> [DMat3; NJ] {
    let mut q = [0.0; pairlift_core::pose::NP];
    ik_person(person, &mut q);
    let mut frame = [DQuat::IDENTITY; NJ];
    frame[0] = DQuat::from_scaled_axis(DVec3::new(q[0], q[1], q[2]));
    for c in 1..NJ {
        let o = pairlift_core::pose::bone_offset(c);
        frame[c] = frame[parent(c)] * swing(c, q[o], q[o + 1]);
    }
    frame.map(DMat3::from_quat)
}

/// What a BVH joint of a character stands for.
#[derive(Clone, Copy)]
enum Node {
    /// A joint of the skeleton.
    Joint(usize),
    /// The zero-length helper at branching joint `at` that turns its child `child`.
    Helper { at: usize, child: usize },
}

impl Node {
    /// The skeleton joint where this BVH joint sits.
    fn at(self) -> usize {
        match self {
            Node::Joint(j) | Node::Helper { at: j, .. } => j,
        }
    }

    /// Its world rotation in a frame: the frame of the bone it aims.
    fn world(self, frames: &[DMat3; NJ]) -> DMat3 {
        match self {
            Node::Helper { child, .. } => frames[child],
            Node::Joint(j) => match only_child(j) {
                Some(c) => frames[c],
                // The pelvis (the root frame), the thorax (its bone's), the end joints.
                None => frames[j],
            },
        }
    }
}

/// One character's hierarchy (BVH joints in file order) and its frames' channel values.
struct Character {
    prefix: String,
    nodes: Vec<Node>,
    /// Each node's parent node (None for the character's pelvis).
    parents: Vec<Option<usize>>,
    offsets: Vec<DVec3>,
    positions: Vec<bool>,
    rows: Vec<Vec<f64>>,
}

impl Character {
    fn new(prefix: &str, persons: &[Person], units: f64) -> Result<Self, BvhError> {
        let first = persons.first().ok_or_else(|| BvhError::Export {
            msg: "nothing to export: no frames".into(),
        })?;
        let len0 = bone_lengths(first);
        let mut stretch = [false; NJ];
        for p in persons {
            for (j, l) in bone_lengths(p).iter().enumerate() {
                stretch[j] |= (l - len0[j]).abs() > LENGTH_TOLERANCE;
            }
        }
        // The BVH joints depth first, a helper before each child of a branching joint.
        let (mut nodes, mut parents) = (vec![Node::Joint(joint::PELVIS)], vec![None]);
        Self::subtree(joint::PELVIS, 0, &mut nodes, &mut parents);
        let positions: Vec<bool> = nodes
            .iter()
            .map(|n| match *n {
                Node::Joint(j) => j == joint::PELVIS || stretch[j],
                Node::Helper { .. } => false,
            })
            .collect();
        let offsets: Vec<DVec3> = nodes
            .iter()
            .zip(&positions)
            .map(|(n, &pos)| match *n {
                Node::Joint(j) if !pos => REST_DIR[j] * len0[j] * units,
                _ => DVec3::ZERO,
            })
            .collect();
        let mut rows = Vec::with_capacity(persons.len());
        for (f, p) in persons.iter().enumerate() {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(BvhError::NonFinite {
                    file: "pose-pairs".into(),
                    frame: f,
                });
            }
            let frames = bone_frames(p);
            let mut row = Vec::with_capacity(nodes.len() * 6);
            for (k, n) in nodes.iter().enumerate() {
                let (wp, pp) = match parents[k] {
                    Some(q) => (nodes[q].world(&frames), p[nodes[q].at()]),
                    None => (DMat3::IDENTITY, DVec3::ZERO),
                };
                if positions[k] {
                    let t = wp.transpose() * (p[n.at()] - pp) * units;
                    row.extend(t.to_array());
                }
                let (z, x, y) = euler_zxy(&(wp.transpose() * n.world(&frames)));
                row.extend([z.to_degrees(), x.to_degrees(), y.to_degrees()]);
            }
            rows.push(row);
        }
        Ok(Character {
            prefix: prefix.to_owned(),
            nodes,
            parents,
            offsets,
            positions,
            rows,
        })
    }

    /// Appends the BVH joints below joint `j` (node `me`), depth first.
    fn subtree(j: usize, me: usize, nodes: &mut Vec<Node>, parents: &mut Vec<Option<usize>>) {
        for c in children(j) {
            let mut par = me;
            if branches(j) {
                nodes.push(Node::Helper { at: j, child: c });
                parents.push(Some(me));
                par = nodes.len() - 1;
            }
            nodes.push(Node::Joint(c));
            parents.push(Some(par));
            let k = nodes.len() - 1;
            Self::subtree(c, k, nodes, parents);
        }
    }

    fn name(&self, k: usize) -> String {
        match self.nodes[k] {
            Node::Joint(j) => format!("{}{}", self.prefix, NAMES[j]),
            Node::Helper { at, child } => {
                format!("{}{}_to_{}", self.prefix, NAMES[at], NAMES[child])
            }
        }
    }

    /// Writes node `k` and its subtree at `depth` tabs, as JOINT (or ROOT where `root`).
    fn hierarchy(&self, out: &mut String, k: usize, depth: usize, root: bool, units: f64) {
        let tab = "\t".repeat(depth);
        let kind = if root { "ROOT" } else { "JOINT" };
        let o = self.offsets[k];
        let _ = writeln!(out, "{tab}{kind} {}", self.name(k));
        let _ = writeln!(out, "{tab}{{");
        let _ = writeln!(out, "{tab}\tOFFSET {:.8} {:.8} {:.8}", o.x, o.y, o.z);
        let ch = if self.positions[k] {
            "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
        } else {
            "3 Zrotation Xrotation Yrotation"
        };
        let _ = writeln!(out, "{tab}\tCHANNELS {ch}");
        let kids: Vec<usize> = (0..self.nodes.len())
            .filter(|&c| self.parents[c] == Some(k))
            .collect();
        for &c in &kids {
            self.hierarchy(out, c, depth + 1, false, units);
        }
        if kids.is_empty() {
            let e = REST_DIR[self.nodes[k].at()] * END_SITE * units;
            let _ = writeln!(out, "{tab}\tEnd Site\n{tab}\t{{");
            let _ = writeln!(out, "{tab}\t\tOFFSET {:.8} {:.8} {:.8}", e.x, e.y, e.z);
            let _ = writeln!(out, "{tab}\t}}");
        }
        let _ = writeln!(out, "{tab}}}");
    }
}

fn check(opts: &BvhExport) -> Result<(), BvhError> {
    let ok = |v: f64| v.is_finite() && v > 0.0;
    if !ok(opts.frame_time) || !ok(opts.units_per_metre) {
        return Err(BvhError::Export {
            msg: format!(
                "frame time {} s and units a metre {} must be positive",
                opts.frame_time, opts.units_per_metre
            ),
        });
    }
    Ok(())
}

fn motion(out: &mut String, frames: usize, frame_time: f64, rows: impl Fn(usize) -> Vec<f64>) {
    let _ = writeln!(out, "MOTION\nFrames: {frames}\nFrame Time: {frame_time:.8}");
    for f in 0..frames {
        let line: Vec<String> = rows(f).iter().map(|v| format!("{v:.8}")).collect();
        out.push_str(&line.join(" "));
        out.push('\n');
    }
}

/// One character a frame as BVH text, joints named as in SPEC 1.
pub fn persons_bvh(persons: &[Person], opts: &BvhExport) -> Result<String, BvhError> {
    check(opts)?;
    let c = Character::new("", persons, opts.units_per_metre)?;
    let mut out = String::from("HIERARCHY\n");
    c.hierarchy(&mut out, 0, 0, true, opts.units_per_metre);
    motion(&mut out, persons.len(), opts.frame_time, |f| {
        c.rows[f].clone()
    });
    Ok(out)
}

/// Both characters of each pose-pair in one BVH text: root `pair`, then `A_*` and `B_*` joints.
pub fn pairs_bvh(pairs: &[PosePair], opts: &BvhExport) -> Result<String, BvhError> {
    check(opts)?;
    let a: Vec<Person> = pairs.iter().map(|p| p.person(0)).collect();
    let b: Vec<Person> = pairs.iter().map(|p| p.person(1)).collect();
    let ca = Character::new("A_", &a, opts.units_per_metre)?;
    let cb = Character::new("B_", &b, opts.units_per_metre)?;
    let mut out = String::from(
        "HIERARCHY\nROOT pair\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition \
         Zrotation Xrotation Yrotation\n",
    );
    ca.hierarchy(&mut out, 0, 1, false, opts.units_per_metre);
    cb.hierarchy(&mut out, 0, 1, false, opts.units_per_metre);
    out.push_str("}\n");
    motion(&mut out, pairs.len(), opts.frame_time, |f| {
        let mut row = vec![0.0; 6];
        row.extend(&ca.rows[f]);
        row.extend(&cb.rows[f]);
        row
    });
    Ok(out)
}

/// The two characters of pose-pairs as two BVH texts (A's and B's), one world frame.
pub fn pairs_bvh_split(pairs: &[PosePair], opts: &BvhExport) -> Result<[String; 2], BvhError> {
    let a: Vec<Person> = pairs.iter().map(|p| p.person(0)).collect();
    let b: Vec<Person> = pairs.iter().map(|p| p.person(1)).collect();
    Ok([persons_bvh(&a, opts)?, persons_bvh(&b, opts)?])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::{pair_takes, parse};
    use pairlift_core::skeleton::NJ2;
    use proptest::prelude::*;

    fn standing() -> Person {
        let mut p = [DVec3::ZERO; NJ];
        let set = |p: &mut Person, j: usize, v: [f64; 3]| p[j] = DVec3::from_array(v);
        set(&mut p, 0, [0.0, 1.0, 0.0]);
        set(&mut p, 1, [-0.12, 1.0, 0.0]);
        set(&mut p, 2, [-0.12, 0.55, 0.02]);
        set(&mut p, 3, [-0.12, 0.1, 0.0]);
        set(&mut p, 4, [0.12, 1.0, 0.0]);
        set(&mut p, 5, [0.12, 0.55, 0.02]);
        set(&mut p, 6, [0.12, 0.1, 0.0]);
        set(&mut p, 7, [0.0, 1.25, 0.0]);
        set(&mut p, 8, [0.0, 1.5, 0.0]);
        set(&mut p, 9, [0.0, 1.6, 0.02]);
        set(&mut p, 10, [0.0, 1.72, 0.05]);
        set(&mut p, 11, [0.18, 1.48, 0.0]);
        set(&mut p, 12, [0.2, 1.2, 0.05]);
        set(&mut p, 13, [0.22, 0.95, 0.15]);
        set(&mut p, 14, [-0.18, 1.48, 0.0]);
        set(&mut p, 15, [-0.2, 1.2, 0.05]);
        set(&mut p, 16, [-0.22, 0.95, 0.15]);
        p
    }

    fn max_err(a: &[PosePair], b: &[PosePair]) -> f64 {
        a.iter()
            .zip(b)
            .flat_map(|(p, q)| p.0.iter().zip(&q.0).map(|(x, y)| (*x - *y).length()))
            .fold(0.0, f64::max)
    }

    fn reread_pairs(text: &str, units: f64) -> Vec<PosePair> {
        let b = parse(text).unwrap();
        let pa = b.persons(&export_mapping("A_", units).unwrap()).unwrap();
        let pb = b.persons(&export_mapping("B_", units).unwrap()).unwrap();
        pair_takes(&pa, &pb).unwrap()
    }

    fn rigid(p: &Person, rot: DQuat, t: DVec3) -> Person {
        p.map(|v| rot * v + t)
    }

    #[test]
    fn euler_zxy_recomposes() {
        for (z, x, y) in [
            (0.3, -0.4, 1.2),
            (3.0, std::f64::consts::FRAC_PI_2, -2.0),
            (-1.0, -std::f64::consts::FRAC_PI_2, 0.5),
            (0.0, 0.0, 0.0),
            (3.1, 1.4, -3.1),
        ] {
            let m =
                DMat3::from_rotation_z(z) * DMat3::from_rotation_x(x) * DMat3::from_rotation_y(y);
            let (a, b, c) = euler_zxy(&m);
            let back =
                DMat3::from_rotation_z(a) * DMat3::from_rotation_x(b) * DMat3::from_rotation_y(c);
            assert!(
                (back - m).abs().to_cols_array().iter().all(|d| *d < 1e-12),
                "{z} {x} {y}"
            );
        }
    }

    #[test]
    fn rigid_take_round_trips_with_few_position_channels() {
        let s = standing();
        let pairs: Vec<PosePair> = (0..5)
            .map(|k| {
                let a = rigid(
                    &s,
                    DQuat::from_rotation_y(0.3 * k as f64),
                    DVec3::X * k as f64 * 0.1,
                );
                let b = rigid(
                    &s,
                    DQuat::from_rotation_y(3.0 - 0.2 * k as f64),
                    DVec3::new(0.6, 0.0, 0.3),
                );
                PosePair::from_persons(&a, &b)
            })
            .collect();
        let text = pairs_bvh(&pairs, &BvhExport::default()).unwrap();
        let b = parse(&text).unwrap();
        // pair 6 + per character: pelvis 6, six helpers and sixteen joints 3: positions on the
        // roots alone.
        assert_eq!(b.channel_count(), 6 + 2 * (6 + 22 * 3));
        assert_eq!(text.matches("Xposition").count(), 3);
        assert!(b.joint_index("A_pelvis_to_spine").is_some());
        assert_eq!(b.joints()[0].name, "pair");
        assert_eq!(
            b.joint_index("B_r_wrist")
                .map(|i| b.joints()[i].end_sites.len()),
            Some(1)
        );
        assert!((b.frame_time() - 1.0 / 30.0).abs() < 1e-8);
        let err = max_err(&pairs, &reread_pairs(&text, 100.0));
        assert!(err < 1e-7, "{err}");
        assert!(text.contains("CHANNELS 3 Zrotation Xrotation Yrotation"));
    }

    #[test]
    fn a_stretching_bone_gets_position_channels_alone() {
        let s = standing();
        let mut t = s;
        t[joint::R_WRIST] = t[joint::R_ELBOW] + (s[joint::R_WRIST] - s[joint::R_ELBOW]) * 1.2;
        let pairs = [
            PosePair::from_persons(&s, &s),
            PosePair::from_persons(&t, &s),
        ];
        let text = pairs_bvh(&pairs, &BvhExport::default()).unwrap();
        let b = parse(&text).unwrap();
        assert_eq!(b.channel_count(), 6 + 2 * (6 + 22 * 3) + 3);
        let w = b.joint_index("A_r_wrist").unwrap();
        assert_eq!(b.joints()[w].channels.len(), 6);
        assert!(max_err(&pairs, &reread_pairs(&text, 100.0)) < 1e-7);
    }

    #[test]
    fn split_files_and_metres_round_trip() {
        let s = standing();
        let pairs = vec![PosePair::from_persons(
            &s,
            &rigid(&s, DQuat::from_rotation_x(0.5), DVec3::Z),
        )];
        let opts = BvhExport {
            frame_time: 0.5,
            units_per_metre: 1.0,
        };
        let [ta, tb] = pairs_bvh_split(&pairs, &opts).unwrap();
        let m = export_mapping("", 1.0).unwrap();
        let pa = parse(&ta).unwrap().persons(&m).unwrap();
        let pb = parse(&tb).unwrap().persons(&m).unwrap();
        assert!(ta.starts_with("HIERARCHY\nROOT pelvis\n"));
        assert_eq!(parse(&ta).unwrap().frame_time(), 0.5);
        assert!(max_err(&pairs, &pair_takes(&pa, &pb).unwrap()) < 1e-7);
    }

    #[test]
    fn bad_exports_are_refused() {
        let e = pairs_bvh(&[], &BvhExport::default())
            .unwrap_err()
            .to_string();
        assert_eq!(e, "BVH export: nothing to export: no frames");
        let s = standing();
        let p = PosePair::from_persons(&s, &s);
        let opts = BvhExport {
            frame_time: 0.0,
            ..Default::default()
        };
        assert!(
            pairs_bvh(&[p], &opts)
                .unwrap_err()
                .to_string()
                .contains("must be positive")
        );
        let mut bad = p;
        bad.0[20].y = f64::NAN;
        let e = pairs_bvh(&[p, bad], &BvhExport::default())
            .unwrap_err()
            .to_string();
        assert_eq!(e, "pose-pairs: frame 1: joint positions are not finite");
    }

    proptest! {
        #[test]
        fn any_positions_round_trip(
            coords in proptest::collection::vec(-1.5f64..1.5, 2 * 3 * NJ2),
        ) {
            // Two frames of arbitrary joints: every bone stretches, so every joint has positions.
            let pairs: Vec<PosePair> = coords
                .chunks(3 * NJ2)
                .map(|c| PosePair::from_rows(&std::array::from_fn(|j| [c[3 * j], c[3 * j + 1], c[3 * j + 2]])))
                .collect();
            let text = pairs_bvh(&pairs, &BvhExport::default()).unwrap();
            // Every joint but the helpers (6 a character) carries positions.
            prop_assert_eq!(parse(&text).unwrap().channel_count(), 6 + 2 * (6 * NJ + 6 * 3));
            let err = max_err(&pairs, &reread_pairs(&text, 100.0));
            prop_assert!(err < 1e-6, "{}", err);
        }

        #[test]
        fn rigid_motion_round_trips(
            angles in proptest::collection::vec(-3.2f64..3.2, 12),
            bend in proptest::collection::vec(-0.3f64..0.3, NJ * 3),
        ) {
            // A rigid body turned every way (gimbal lock included), limbs bent once for all frames.
            let mut s = standing();
            for (j, v) in s.iter_mut().enumerate().skip(1) {
                *v += DVec3::new(bend[3 * j], bend[3 * j + 1], bend[3 * j + 2]);
            }
            let pairs: Vec<PosePair> = angles
                .chunks(3)
                .map(|a| {
                    let r = DQuat::from_euler(glam::EulerRot::ZXY, a[0], a[1], a[2]);
                    PosePair::from_persons(&rigid(&s, r, DVec3::ONE), &rigid(&s, r.inverse(), DVec3::ZERO))
                })
                .collect();
            let text = pairs_bvh(&pairs, &BvhExport::default()).unwrap();
            prop_assert_eq!(parse(&text).unwrap().channel_count(), 6 + 2 * (6 + 22 * 3));
            let err = max_err(&pairs, &reread_pairs(&text, 100.0));
            prop_assert!(err < 1e-6, "{}", err);
        }
    }
}
