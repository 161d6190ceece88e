//! Which BVH joints are the 17 of SPEC 1, and two takes paired as pose-pairs.

use super::*;

impl Bvh {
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
