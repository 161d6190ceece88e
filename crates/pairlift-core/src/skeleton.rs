//! The 17-joint skeleton (Human3.6M order) and the 34-joint pose-pair layout (SPEC 1).

use glam::DVec3;

/// Joints a person.
pub const NJ: usize = 17;
/// Joints a pose-pair: person A is `0..17`, person B is `17..34`.
pub const NJ2: usize = 2 * NJ;
/// Bones (non-root joints) a person.
pub const NB: usize = NJ - 1;

/// Joint indices of one person, in SPEC order.
pub mod joint {
    /// Pelvis, the root (the "hip joint").
    pub const PELVIS: usize = 0;
    /// Right hip.
    pub const R_HIP: usize = 1;
    /// Right knee.
    pub const R_KNEE: usize = 2;
    /// Right ankle.
    pub const R_ANKLE: usize = 3;
    /// Left hip.
    pub const L_HIP: usize = 4;
    /// Left knee.
    pub const L_KNEE: usize = 5;
    /// Left ankle.
    pub const L_ANKLE: usize = 6;
    /// Spine.
    pub const SPINE: usize = 7;
    /// Thorax (the "chest joint"); the backbone is pelvis -> thorax.
    pub const THORAX: usize = 8;
    /// Neck.
    pub const NECK: usize = 9;
    /// Head.
    pub const HEAD: usize = 10;
    /// Left shoulder.
    pub const L_SHOULDER: usize = 11;
    /// Left elbow.
    pub const L_ELBOW: usize = 12;
    /// Left wrist.
    pub const L_WRIST: usize = 13;
    /// Right shoulder.
    pub const R_SHOULDER: usize = 14;
    /// Right elbow.
    pub const R_ELBOW: usize = 15;
    /// Right wrist.
    pub const R_WRIST: usize = 16;
}

/// Parent of each joint; the root (pelvis) has none.
pub const PARENT: [Option<usize>; NJ] = [
    None,
    Some(0),
    Some(1),
    Some(2),
    Some(0),
    Some(4),
    Some(5),
    Some(0),
    Some(7),
    Some(8),
    Some(9),
    Some(8),
    Some(11),
    Some(12),
    Some(8),
    Some(14),
    Some(15),
];

/// Joint names, as used in files and messages.
pub const NAMES: [&str; NJ] = [
    "pelvis",
    "r_hip",
    "r_knee",
    "r_ankle",
    "l_hip",
    "l_knee",
    "l_ankle",
    "spine",
    "thorax",
    "neck",
    "head",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
];

/// Parent of a non-root joint (`1..17`).
#[inline]
pub fn parent(j: usize) -> usize {
    PARENT[j].expect("the root has no parent")
}

/// The 16 bones of one person as (parent, child), in child order; child `k` is bone `k - 1`.
pub fn bones() -> impl Iterator<Item = (usize, usize)> {
    (1..NJ).map(|c| (parent(c), c))
}

/// Index of a joint name, for mapping files and messages.
pub fn joint_index(name: &str) -> Option<usize> {
    NAMES.iter().position(|n| *n == name)
}

/// One person's 17 joint positions, metres.
pub type Person = [DVec3; NJ];

/// A pose-pair: 34 joint positions in metres, person A then person B.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PosePair(pub [DVec3; NJ2]);

/// A pose-pair as a run stores it (a row of samples.npy, a sample of the retrieval index): the
/// 34 joints in float32 metres.
pub type StoredPair = [[f32; 3]; NJ2];

impl PosePair {
    /// The pair of stored (float32) joints.
    pub fn from_stored(s: &StoredPair) -> Self {
        PosePair(s.map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)))
    }

    /// The pair's joints as a run stores them (rounded to float32).
    pub fn to_stored(&self) -> StoredPair {
        self.0.map(|p| [p.x as f32, p.y as f32, p.z as f32])
    }

    /// Builds a pair from its two persons.
    pub fn from_persons(a: &Person, b: &Person) -> Self {
        let mut j = [DVec3::ZERO; NJ2];
        j[..NJ].copy_from_slice(a);
        j[NJ..].copy_from_slice(b);
        PosePair(j)
    }

    /// Person `p` (0 = A, 1 = B).
    pub fn person(&self, p: usize) -> Person {
        let mut out = [DVec3::ZERO; NJ];
        out.copy_from_slice(&self.0[p * NJ..(p + 1) * NJ]);
        out
    }

    /// Whether every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|p| p.is_finite())
    }

    /// From `[x, y, z]` rows, as files store them.
    pub fn from_rows(rows: &[[f64; 3]; NJ2]) -> Self {
        let mut j = [DVec3::ZERO; NJ2];
        for (d, r) in j.iter_mut().zip(rows) {
            *d = DVec3::from_array(*r);
        }
        PosePair(j)
    }

    /// As `[x, y, z]` rows.
    pub fn to_rows(&self) -> [[f64; 3]; NJ2] {
        self.0.map(|p| p.to_array())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parents_come_before_children() {
        for (p, c) in bones() {
            assert!(p < c, "{} before {}", NAMES[p], NAMES[c]);
        }
        assert_eq!(bones().count(), NB);
    }

    #[test]
    fn names_round_trip() {
        for (i, n) in NAMES.iter().enumerate() {
            assert_eq!(joint_index(n), Some(i));
        }
        assert_eq!(joint_index("tail"), None);
    }
}
