//! Completing a 3D pose-pair with missing joints from a run's samples (paper sec. 7, Fig. 12):
//! the samples nearest in D_I3 over the observed joints, rigidly aligned onto the observation,
//! their coordinate-wise median deformed onto it ([`pairlift_core::completion`]).

use pairlift_core::completion::{deform, median_pair};
use pairlift_core::interaction::Seen;
use pairlift_core::retrieval::Sample;
use pairlift_core::skeleton::PosePair;
use pairlift_eval::metrics::{PreparedSeen, RigidSeen, d_c_seen, d_i3_seen};
use rayon::prelude::*;

/// At least this many samples are preselected by D_C before the D_I3 ranking.
pub const PRESELECT_MIN: usize = 1000;
/// Samples preselected by D_C per neighbour kept.
pub const PRESELECT_PER_NEIGHBOUR: usize = 10;

/// A run's distinct samples, converted once for every observation: a sample equal to an
/// earlier one (a rejected MH step; [`pairlift_core::retrieval::repeats`]) is left out, so that
/// a stuck chain does not fill the neighbours with copies.
#[derive(Clone, Debug, Default)]
pub struct Candidates {
    /// The distinct samples, in run order.
    pub pairs: Vec<PosePair>,
    /// Each one's row of samples.npy.
    pub index: Vec<usize>,
}

impl Candidates {
    /// The distinct samples of `samples` (rows of samples.npy, in order).
    pub fn new(samples: &[Sample]) -> Self {
        let mut c = Candidates::default();
        let repeat = pairlift_core::retrieval::repeats(samples);
        for (k, s) in samples.iter().enumerate() {
            if repeat[k] {
                continue;
            }
            c.pairs.push(PosePair::from_stored(s));
            c.index.push(k);
        }
        c
    }

    /// How many distinct samples there are.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether there is none.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
}

/// An observation completed: the pair and the neighbours its consensus was taken over.
#[derive(Clone, Debug, PartialEq)]
pub struct Completed3d {
    /// The completed pair, in the observation's frame; its seen joints are the observation's.
    pub pair: PosePair,
    /// The neighbours' rows of samples.npy, nearest first.
    pub neighbours: Vec<usize>,
    /// Each neighbour's D_I3 over the seen joints, metres.
    pub d_i3: Vec<f64>,
}

/// The `nearest` candidates closest to `obs` over its `seen` joints, as (D_I3, candidate
/// position) nearest first: the `max(10 nearest, 1000)` of least D_C over what is seen, re-ranked
/// by D_I3 over what is seen. Ties go to the earlier sample, so that the result does not
/// depend on the thread count.
pub fn nearest_seen(
    c: &Candidates,
    obs: &PosePair,
    seen: &Seen,
    nearest: usize,
) -> Vec<(f64, usize)> {
    let by = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    let mut dc: Vec<(f64, usize)> = c
        .pairs
        .par_iter()
        .enumerate()
        .map(|(k, s)| (d_c_seen(obs, s, seen), k))
        .collect();
    let keep = (PRESELECT_PER_NEIGHBOUR * nearest)
        .max(PRESELECT_MIN)
        .min(dc.len());
    if keep < dc.len() {
        dc.select_nth_unstable_by(keep, by);
        dc.truncate(keep);
    }
    let g = PreparedSeen::new(obs, seen);
    let mut di: Vec<(f64, usize)> = dc
        .par_iter()
        .map(|&(_, k)| (d_i3_seen(&g, &PreparedSeen::new(&c.pairs[k], seen)), k))
        .collect();
    di.sort_unstable_by(by);
    di.truncate(nearest);
    di
}

/// Completes `obs` (its `seen` joints observed, the rest not read) from the `nearest` samples
/// of `c` closest in D_I3 over what is seen (all of them where there are fewer): each aligned
/// rigidly onto the observation on the seen joints, their coordinate-wise median deformed onto
/// the observation with blending width `sigma` metres. `None` where nothing is seen, no
/// candidate is given or `nearest` is 0.
pub fn complete(
    c: &Candidates,
    obs: &PosePair,
    seen: &Seen,
    nearest: usize,
    sigma: f64,
) -> Option<Completed3d> {
    if !seen.iter().any(|s| *s) {
        return None;
    }
    let near = nearest_seen(c, obs, seen, nearest);
    let aligned: Vec<PosePair> = near
        .iter()
        .map(|&(_, k)| {
            let s = &c.pairs[k];
            let t = RigidSeen::fit(obs, s, seen);
            PosePair(s.0.map(|x| t.apply(x)))
        })
        .collect();
    let median = median_pair(&aligned)?;
    Some(Completed3d {
        pair: deform(&median, &obs.0, seen, sigma),
        neighbours: near.iter().map(|&(_, k)| c.index[k]).collect(),
        d_i3: near.iter().map(|&(d, _)| d).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::{DQuat, DVec3};
    use pairlift_core::completion::{BLEND_SIGMA, NEAREST};
    use pairlift_core::interaction::ALL_SEEN;
    use pairlift_core::skeleton::{NJ2, joint};

    fn moved(p: &PosePair, axis: DVec3, angle: f64, t: DVec3) -> PosePair {
        let r = DQuat::from_axis_angle(axis.normalize(), angle);
        PosePair(p.0.map(|x| r * x + t))
    }

    /// Person A's right arm missing.
    fn arm_missing() -> Seen {
        let mut seen = ALL_SEEN;
        seen[joint::R_ELBOW] = false;
        seen[joint::R_WRIST] = false;
        seen
    }

    #[test]
    fn a_rigidly_moved_pose_is_completed_exactly() {
        let truth = pairlift_core::demo::couple(3.0);
        // The run: other moments of the couple, then the truth under rigid motions, each
        // followed by a noise-free copy (a rejected step, skipped).
        let mut samples: Vec<Sample> = (0..40)
            .map(|k| pairlift_core::demo::couple(k as f64 * 0.19 % 8.0 + 0.07).to_stored())
            .collect();
        let mut truth_rows = Vec::new();
        for k in 0..12 {
            let a = k as f64;
            let m = moved(
                &truth,
                DVec3::new(0.3 + a, 1.0, -0.2 * a),
                0.4 * a - 2.0,
                DVec3::new(a * 0.5, -0.3, 2.0 - a),
            );
            truth_rows.push(samples.len());
            samples.push(m.to_stored());
            samples.push(m.to_stored());
        }
        let c = Candidates::new(&samples);
        assert_eq!(c.len(), 40 + 12);
        let seen = arm_missing();
        let mut obs = moved(
            &truth,
            DVec3::new(-0.4, 0.2, 1.0),
            1.1,
            DVec3::new(3.0, 0.1, -4.0),
        );
        let want = obs;
        for k in (0..NJ2).filter(|k| !seen[*k]) {
            obs.0[k] = DVec3::splat(100.0);
        }
        let done = complete(&c, &obs, &seen, 10, BLEND_SIGMA).unwrap();
        for j in 0..NJ2 {
            assert!(
                (done.pair.0[j] - want.0[j]).length() < 1e-6,
                "joint {j}: {} vs {}",
                done.pair.0[j],
                want.0[j]
            );
        }
        // The neighbours are copies of the truth, never a skipped duplicate, nearest first.
        assert_eq!(done.neighbours.len(), 10);
        assert!(done.neighbours.iter().all(|n| truth_rows.contains(n)));
        assert!(done.d_i3.windows(2).all(|w| w[0] <= w[1]));
        assert!(done.d_i3.iter().all(|d| *d < 1e-5));
        // More neighbours than samples takes them all; nothing asked, nothing given.
        let all = complete(&c, &obs, &seen, NEAREST, BLEND_SIGMA).unwrap();
        assert_eq!(all.neighbours.len(), c.len());
        assert!(complete(&c, &obs, &seen, 0, BLEND_SIGMA).is_none());
        assert!(complete(&c, &obs, &[false; NJ2], 5, BLEND_SIGMA).is_none());
        assert!(complete(&Candidates::default(), &obs, &seen, 5, BLEND_SIGMA).is_none());
    }

    #[test]
    fn ranking_is_deterministic_with_ties_by_index() {
        // Every other sample the same pose on the seen joints, distinct only in the missing
        // ones (which D_C and D_I3 over what is seen never read): all tie, the earliest win.
        let p = pairlift_core::demo::couple(1.0);
        let q = pairlift_core::demo::couple(2.3);
        let seen = arm_missing();
        let samples: Vec<Sample> = (0..1500)
            .map(|k| {
                if k % 2 == 1 {
                    return q.to_stored();
                }
                let mut x = p;
                for j in (0..NJ2).filter(|j| !seen[*j]) {
                    x.0[j].x += 0.001 * k as f64;
                }
                x.to_stored()
            })
            .collect();
        let c = Candidates::new(&samples);
        assert_eq!(c.len(), 751, "the copies of q count once");
        let near = nearest_seen(&c, &p, &seen, 4);
        assert_eq!(
            near.iter().map(|n| c.index[n.1]).collect::<Vec<_>>(),
            vec![0, 2, 4, 6]
        );
    }
}
