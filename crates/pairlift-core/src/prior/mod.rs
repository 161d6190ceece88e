//! The physical prior of eq. 2: joint limits, interpenetration, and their combination.

pub mod akhter;
pub mod anatomical;
pub mod capsules;
pub mod limits;

pub use akhter::AkhterBlack;
pub use anatomical::Anatomical;
pub use capsules::{Capsules, SelfPairs};
pub use limits::JointLimits;

use crate::pose::{NP, NP2, Params, ik_person};
use crate::skeleton::{NJ, PosePair};

/// The paper's prior settings (SPEC 7).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PriorSettings {
    /// Weight of eta^2 (alpha).
    pub alpha: f64,
    /// Bandwidth sigma_p.
    pub sigma_p: f64,
    /// More invalid joints than this (over both persons) is density zero.
    pub max_invalid: usize,
}

impl Default for PriorSettings {
    fn default() -> Self {
        PriorSettings {
            alpha: 10.0,
            sigma_p: 0.05,
            max_invalid: 8,
        }
    }
}

/// The prior's value at a pose-pair and what it is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PriorEval {
    /// log f(theta); -infinity above `max_invalid` invalid joints.
    pub log_prior: f64,
    /// Invalid joints over both persons.
    pub n_invalid: usize,
    /// eta, metres.
    pub penetration: f64,
    /// |theta - theta_bar|^2.
    pub dist2: f64,
}

/// f(theta) of eq. 2: a joint-limit model, capsules, and the settings.
pub struct PhysicalPrior<L: JointLimits> {
    /// The joint-limit model (isvalid and theta_bar of eq. 2).
    pub limits: L,
    /// The bone capsules whose penetration depths make eta.
    pub capsules: Capsules,
    /// alpha, sigma_p and the invalid-joint cut-off.
    pub settings: PriorSettings,
}

/// Squared parameter distance with the root rotations compared by their geodesic angle (a
/// rotation vector is not unique near pi).
pub fn param_dist2(a: &Params, b: &Params) -> f64 {
    let mut d = 0.0;
    for p in 0..2 {
        let o = p * NP;
        let ra = glam::DQuat::from_scaled_axis(glam::DVec3::from_slice(&a.0[o..o + 3]));
        let rb = glam::DQuat::from_scaled_axis(glam::DVec3::from_slice(&b.0[o..o + 3]));
        let ang = ra.angle_between(rb);
        d += ang * ang;
        for k in o + 3..o + NP {
            d += (a.0[k] - b.0[k]).powi(2);
        }
    }
    d
}

impl<L: JointLimits> PhysicalPrior<L> {
    /// The prior with the SPEC's settings and the given model and capsules.
    pub fn new(limits: L, capsules: Capsules) -> Self {
        PhysicalPrior {
            limits,
            capsules,
            settings: PriorSettings::default(),
        }
    }

    /// Evaluates log f at a pose-pair given as positions and parameters (both of the same pair).
    pub fn evaluate(&self, pair: &PosePair, theta: &Params) -> PriorEval {
        let mut n_invalid = 0;
        let mut bar = [0.0; NP2];
        for p in 0..2 {
            let person = pair.person(p);
            n_invalid += self.limits.violations(&person);
            let fixed = self.limits.nearest_valid(&person);
            ik_person(&fixed, &mut bar[p * NP..(p + 1) * NP]);
        }
        let penetration = self.capsules.penetration(pair);
        let dist2 = param_dist2(theta, &Params(bar));
        let s = &self.settings;
        let log_prior = if n_invalid > s.max_invalid {
            f64::NEG_INFINITY
        } else {
            -(dist2 + s.alpha * penetration * penetration) / (2.0 * s.sigma_p * s.sigma_p)
        };
        PriorEval {
            log_prior,
            n_invalid,
            penetration,
            dist2,
        }
    }

    /// Evaluates log f at a pose-pair given as positions.
    pub fn evaluate_pair(&self, pair: &PosePair) -> PriorEval {
        self.evaluate(pair, &crate::pose::ik(pair))
    }
}

const _: () = assert!(NJ == 17);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::joint::*;
    use crate::testutil::facing_pair;
    use glam::DVec3;

    fn prior() -> PhysicalPrior<Anatomical> {
        PhysicalPrior::new(
            Anatomical::built_in(),
            Capsules::new(SelfPairs::OneBoneApart),
        )
    }

    #[test]
    fn a_valid_pair_far_apart_has_log_prior_zero() {
        let mut pair = facing_pair();
        for k in NJ..2 * NJ {
            pair.0[k].x += 2.0;
        }
        let e = prior().evaluate_pair(&pair);
        assert_eq!((e.n_invalid, e.penetration), (0, 0.0));
        assert!(e.log_prior.abs() < 1e-12, "{}", e.log_prior);
    }

    #[test]
    fn penetration_and_invalid_joints_lower_the_prior() {
        let pr = prior();
        let mut pair = facing_pair();
        // B walks into A: torsos overlap.
        for k in NJ..2 * NJ {
            pair.0[k].x -= 0.55;
        }
        let e = pr.evaluate_pair(&pair);
        assert!(e.penetration > 0.1);
        let expect = -(10.0 * e.penetration * e.penetration) / (2.0 * 0.05 * 0.05);
        assert!((e.log_prior - expect).abs() < 1e-9);
        // A knee bent backwards costs its distance to the nearest valid pose.
        let mut pair = facing_pair();
        for k in NJ..2 * NJ {
            pair.0[k].x += 2.0;
        }
        let knee = pair.0[L_KNEE];
        let len = (pair.0[L_ANKLE] - knee).length();
        let fwd = DVec3::X; // A faces +x
        pair.0[L_ANKLE] = knee + (fwd * 0.8 - DVec3::Y * 0.6).normalize() * len;
        let e = pr.evaluate_pair(&pair);
        assert_eq!(e.n_invalid, 1);
        assert!(e.dist2 > 0.01 && e.log_prior < -1.0, "{e:?}");
    }

    #[test]
    fn too_many_invalid_joints_is_density_zero() {
        let pr = prior();
        let mut pair = facing_pair();
        // Fold every limb straight up: knees, elbows and more break their limits.
        for p in 0..2 {
            for &c in &[
                R_KNEE, R_ANKLE, L_KNEE, L_ANKLE, L_ELBOW, L_WRIST, R_ELBOW, R_WRIST, HEAD,
            ] {
                let k = p * NJ + c;
                let par = p * NJ + crate::skeleton::parent(c);
                let len = (pair.0[k] - pair.0[par]).length() * 3.0;
                pair.0[k] = pair.0[par] + DVec3::new(0.0, -1.0, 0.0).cross(DVec3::Z) * len;
            }
        }
        let e = pr.evaluate_pair(&pair);
        assert!(e.n_invalid > 8, "{e:?}");
        assert_eq!(e.log_prior, f64::NEG_INFINITY);
    }
}
