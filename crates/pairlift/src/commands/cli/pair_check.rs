//! Pose-pairs that cannot be two people in metres (all joints at one point, the same person
//! twice, coordinates kilometres away, bones a centimetre file would have), refused where a
//! command reads them rather than scored, sampled or converted into nonsense.

use anyhow::{Result, bail};
use pairlift_core::skeleton::{NAMES, NJ, PARENT, PosePair};

/// Farther than this from the origin, metres, a coordinate is not of a pose in metres.
const FAR_M: f64 = 1000.0;
/// No human bone is longer than this, metres (the longest, the femur, is about 0.5 m).
const LONGEST_BONE_M: f64 = 2.0;
/// Points closer than this, metres, coincide.
const SAME_M: f64 = 1e-9;

/// Why `p` is not a pose-pair of two people in metres, if it is not.
pub fn problem(p: &PosePair) -> Option<String> {
    let far =
        p.0.iter()
            .map(|q| q.abs().max_element())
            .fold(0.0, f64::max);
    if far > FAR_M {
        return Some(format!(
            "a coordinate of {far:.3e} m: not a pose in metres (more than {FAR_M} m from the origin)"
        ));
    }
    for (k, who) in ["A", "B"].iter().enumerate() {
        let person = p.person(k);
        if person.iter().all(|q| (*q - person[0]).length() < SAME_M) {
            return Some(format!(
                "person {who}'s 17 joints are all at one point (an all-zero pair?)"
            ));
        }
    }
    if (0..NJ).all(|j| (p.0[j] - p.0[NJ + j]).length() < SAME_M) {
        return Some(
            "persons A and B are the same points: two different persons are needed".into(),
        );
    }
    if (p.0[0] - p.0[NJ]).length() < SAME_M {
        return Some("the two pelvises coincide".into());
    }
    problem_seen(p, &[true; 2 * NJ])
}

/// [`problem`] for a pose-pair with missing joints: only the joints `seen` count (coordinates,
/// and bones with both ends seen).
pub fn problem_seen(p: &PosePair, seen: &[bool; 2 * NJ]) -> Option<String> {
    let far = (0..2 * NJ)
        .filter(|&j| seen[j])
        .map(|j| p.0[j].abs().max_element())
        .fold(0.0, f64::max);
    if !far.is_finite() || far > FAR_M {
        return Some(format!(
            "a coordinate of {far:.3e} m: not a pose in metres (more than {FAR_M} m from the origin)"
        ));
    }
    for k in 0..2 {
        for (j, parent) in PARENT.iter().enumerate() {
            if let Some(q) = parent
                && seen[k * NJ + j]
                && seen[k * NJ + q]
            {
                let len = (p.0[k * NJ + j] - p.0[k * NJ + q]).length();
                if len > LONGEST_BONE_M {
                    return Some(format!(
                        "person {}'s bone to {} is {len:.2} m long; pose-pairs are in metres: is the \
                         file in centimetres or millimetres? Divide the coordinates by 100 or 1000",
                        ["A", "B"][k],
                        NAMES[j]
                    ));
                }
            }
        }
    }
    None
}

/// Refuses `pairs` (read from `what`) at the first that is not a pose-pair of two people.
pub fn check(what: &str, pairs: &[PosePair]) -> Result<()> {
    for (k, p) in pairs.iter().enumerate() {
        if let Some(why) = problem(p) {
            bail!("{what}: pair #{k}: {why}");
        }
    }
    Ok(())
}
