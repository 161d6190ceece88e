//! The default joint-limit model: per-joint anatomical ranges of motion, read from the data file
//! `data/anatomical-limits.toml` (its header gives the sources of its figures).

use super::limits::JointLimits;
use crate::pose::{
    NP, REST_DIR, bone_offset, fk_person, ik_person, local_directions, swing_angles,
};
use crate::skeleton::{NAMES, NJ, Person, joint_index, parent};
use crate::view::TEMPLATE_BONE_LENGTHS;
use glam::DVec3;
use serde::Deserialize;

const BUILT_IN: &str = include_str!("../../data/anatomical-limits.toml");

#[derive(Deserialize)]
struct FileCone {
    axis: [f64; 3],
    half_angle_deg: f64,
    #[serde(default)]
    if_parent_y_below: Option<f64>,
    why: String,
}

#[derive(Deserialize)]
struct FileBone {
    joints: Vec<String>,
    #[allow(dead_code)]
    what: String,
    max_angle_deg: f64,
    length: [f64; 2],
    #[serde(default)]
    forbidden: Vec<FileCone>,
}

#[derive(Deserialize)]
struct File {
    bone: Vec<FileBone>,
}

/// A forbidden cone of bone directions, in the parent's swing frame.
#[derive(Clone, Debug)]
struct Cone {
    axis: DVec3,
    cos_half: f64,
    half: f64,
    if_parent_y_below: Option<f64>,
    why: String,
}

#[derive(Clone, Debug, Default)]
struct BoneLimit {
    cos_max: f64,
    max: f64,
    length: [f64; 2],
    cones: Vec<Cone>,
}

/// What a bone breaks.
#[derive(Clone, Debug, PartialEq)]
pub struct Violation {
    /// The bone's child joint.
    pub joint: usize,
    /// What it breaks, e.g. "95 degrees from rest".
    pub why: String,
}

/// Anatomical ranges of motion as cones on each bone's direction (see the data file).
#[derive(Clone, Debug)]
pub struct Anatomical {
    bones: Vec<BoneLimit>,
}

impl Anatomical {
    /// The model built into pairlift.
    pub fn built_in() -> Self {
        Self::from_toml(BUILT_IN).expect("the built-in anatomical limits parse")
    }

    /// A model from the text of a limits file (same layout as the built-in one).
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let file: File = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut bones = vec![None; NJ];
        for b in file.bone {
            for name in &b.joints {
                let j = joint_index(name).filter(|j| *j > 0).ok_or_else(|| {
                    format!("unknown bone {name:?}: name a non-root joint of {NAMES:?}")
                })?;
                let mirror = name.starts_with("r_");
                let cones = b
                    .forbidden
                    .iter()
                    .map(|c| {
                        let mut a = DVec3::from_array(c.axis);
                        if mirror {
                            a.x = -a.x;
                        }
                        let half = c.half_angle_deg.to_radians();
                        Cone {
                            axis: a.normalize(),
                            cos_half: half.cos(),
                            half,
                            if_parent_y_below: c.if_parent_y_below,
                            why: c.why.clone(),
                        }
                    })
                    .collect();
                let max = b.max_angle_deg.to_radians();
                bones[j] = Some(BoneLimit {
                    cos_max: max.cos(),
                    max,
                    length: b.length,
                    cones,
                });
            }
        }
        let mut out = vec![BoneLimit::default(); NJ];
        for (j, slot) in bones.into_iter().enumerate().skip(1) {
            out[j] = slot.ok_or_else(|| format!("no limits for bone {}", NAMES[j]))?;
        }
        Ok(Anatomical { bones: out })
    }

    fn cone_applies(c: &Cone, parent_dir: DVec3) -> bool {
        c.if_parent_y_below.is_none_or(|y| parent_dir.y < y)
    }

    /// Every limit a person's parameters break, bone by bone.
    pub fn violations_of_params(&self, p: &[f64]) -> Vec<Violation> {
        let dirs = local_directions(p);
        let mut out = Vec::new();
        for c in 1..NJ {
            let lim = &self.bones[c];
            let d = dirs[c];
            let len = p[bone_offset(c) + 2] / TEMPLATE_BONE_LENGTHS[c];
            if d.dot(REST_DIR[c]) < lim.cos_max - 1e-12 {
                let deg = d.dot(REST_DIR[c]).clamp(-1.0, 1.0).acos().to_degrees();
                out.push(Violation {
                    joint: c,
                    why: format!("{deg:.0} degrees from rest"),
                });
            }
            let pd = dirs[parent(c)];
            for cone in &lim.cones {
                if Self::cone_applies(cone, pd) && d.dot(cone.axis) > cone.cos_half + 1e-12 {
                    out.push(Violation {
                        joint: c,
                        why: cone.why.clone(),
                    });
                }
            }
            if !(lim.length[0]..=lim.length[1]).contains(&len) {
                out.push(Violation {
                    joint: c,
                    why: format!("bone length {len:.2} x template"),
                });
            }
        }
        out.dedup_by_key(|v| v.joint);
        out
    }

    /// The number of bones whose limits a person's parameters break.
    pub fn count_params(&self, p: &[f64]) -> usize {
        self.violations_of_params(p).len()
    }

    /// Every limit a person's positions break.
    pub fn violations_of(&self, person: &Person) -> Vec<Violation> {
        let mut p = [0.0; NP];
        ik_person(person, &mut p);
        self.violations_of_params(&p)
    }

    /// Moves each breaking bone's direction to the nearest allowed one on the sphere (and its
    /// length into range), keeping every other parameter: theta_bar in parameter space.
    pub fn nearest_valid_params(&self, p: &mut [f64]) {
        let mut dirs = local_directions(p);
        for c in 1..NJ {
            let lim = &self.bones[c];
            let mut d = dirs[c];
            for _ in 0..4 {
                let before = d;
                let rest = REST_DIR[c];
                if d.dot(rest) < lim.cos_max {
                    d = rotate_towards(d, rest, lim.max);
                }
                for cone in &lim.cones {
                    if Self::cone_applies(cone, dirs[parent(c)]) && d.dot(cone.axis) > cone.cos_half
                    {
                        d = push_out(d, cone.axis, cone.half + 1e-9);
                    }
                }
                if (d - before).length() < 1e-15 {
                    break;
                }
            }
            dirs[c] = d;
            let o = bone_offset(c);
            let (a, b) = swing_angles(c, d);
            p[o] = a;
            p[o + 1] = b;
            let t = TEMPLATE_BONE_LENGTHS[c];
            p[o + 2] = p[o + 2].clamp(lim.length[0] * t, lim.length[1] * t);
        }
    }
}

/// `d` turned on the great circle through `toward` so that their angle is `max`.
fn rotate_towards(d: DVec3, toward: DVec3, max: f64) -> DVec3 {
    let perp = d - toward * d.dot(toward);
    let perp = if perp.length() < 1e-12 {
        toward.any_orthonormal_vector()
    } else {
        perp.normalize()
    };
    toward * max.cos() + perp * max.sin()
}

/// `d` pushed away from `axis` on their great circle to angle `half`.
fn push_out(d: DVec3, axis: DVec3, half: f64) -> DVec3 {
    rotate_towards(d, axis, half)
}

impl JointLimits for Anatomical {
    fn name(&self) -> &str {
        "anatomical"
    }

    fn violations(&self, person: &Person) -> usize {
        self.violations_of(person).len()
    }

    fn invalid_joints(&self, person: &Person) -> [bool; NJ] {
        let mut out = [false; NJ];
        for v in self.violations_of(person) {
            out[v.joint] = true;
        }
        out
    }

    fn nearest_valid(&self, person: &Person) -> Person {
        let mut p = [0.0; NP];
        ik_person(person, &mut p);
        self.nearest_valid_params(&mut p);
        fk_person(&p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::joint::*;
    use crate::testutil::standing;
    use glam::DQuat;

    #[test]
    fn a_standing_person_is_valid_in_any_orientation() {
        let m = Anatomical::built_in();
        let s = standing();
        assert_eq!(m.violations_of(&s), vec![]);
        let r = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, 0.5).normalize(), 2.1);
        assert_eq!(m.violations(&s.map(|p| r * p)), 0);
    }

    fn bend(mut p: Person, joint: usize, child: usize, dir: DVec3) -> Person {
        let len = (p[child] - p[joint]).length();
        let delta = p[joint] + dir.normalize() * len - p[child];
        // Move the child and everything below it rigidly.
        let mut moved = [false; NJ];
        moved[child] = true;
        for c in child..NJ {
            if moved[parent(c)] || c == child {
                moved[c] = true;
                p[c] += delta;
            }
        }
        p
    }

    #[test]
    fn impossible_poses_are_refused() {
        let m = Anatomical::built_in();
        let s = standing();
        // Knee bent backwards: the shank swings forward (+z) 60 degrees with the thigh straight.
        let knee_back = bend(s, L_KNEE, L_ANKLE, DVec3::new(0.0, -0.5, 0.866));
        assert!(
            m.violations_of(&knee_back)
                .iter()
                .any(|v| v.why.contains("knee bent backwards"))
        );
        // Elbow bent backwards: arm down, forearm pointing behind (-z).
        let elbow_back = bend(s, R_ELBOW, R_WRIST, DVec3::new(0.0, -0.3, -0.95));
        assert!(
            m.violations_of(&elbow_back)
                .iter()
                .any(|v| v.why.contains("elbow bent backwards"))
        );
        // Upper arm through the torso: the left upper arm pointing right (medially).
        let through = bend(s, L_SHOULDER, L_ELBOW, DVec3::new(-1.0, -0.1, 0.05));
        assert!(
            m.violations_of(&through)
                .iter()
                .any(|v| v.why.contains("through the torso"))
        );
        // Ordinary flexion is fine: knee bent 90 degrees backwards-down, elbow bent forward.
        let knee_ok = bend(s, L_KNEE, L_ANKLE, DVec3::new(0.0, 0.0, -1.0));
        let elbow_ok = bend(s, R_ELBOW, R_WRIST, DVec3::new(0.0, 0.0, 1.0));
        assert_eq!(m.violations(&knee_ok), 0);
        assert_eq!(m.violations(&elbow_ok), 0);
    }

    #[test]
    fn nearest_valid_is_valid_and_keeps_valid_bones() {
        let m = Anatomical::built_in();
        let s = standing();
        let bad = bend(
            bend(s, L_KNEE, L_ANKLE, DVec3::new(0.0, -0.5, 0.866)),
            R_ELBOW,
            R_WRIST,
            DVec3::new(0.0, -0.3, -0.95),
        );
        let fixed = m.nearest_valid(&bad);
        assert_eq!(m.violations_of(&fixed), vec![]);
        // Untouched joints stay where they were.
        for j in [
            PELVIS, R_HIP, R_KNEE, R_ANKLE, SPINE, THORAX, HEAD, L_WRIST, R_ELBOW,
        ] {
            assert!((fixed[j] - bad[j]).length() < 1e-9, "{}", NAMES[j]);
        }
        assert_eq!(
            m.nearest_valid(&s).map(|p| (p * 1e9).round()),
            s.map(|p| (p * 1e9).round())
        );
    }

    #[test]
    fn limits_files_are_checked() {
        assert!(
            Anatomical::from_toml("bone = []")
                .unwrap_err()
                .contains("no limits")
        );
        let t = "[[bone]]\njoints=[\"tail\"]\nwhat=\"\"\nmax_angle_deg=1\nlength=[1,1]";
        assert!(
            Anatomical::from_toml(t)
                .unwrap_err()
                .contains("unknown bone")
        );
    }
}
