//! A lower bound of d_I over a whole group of annotations at once (issue 17's exact index):
//! the search sets a group aside without reading its members' points when the bound clears the
//! best found so far.
//!
//! For a member p = c + delta of a group about centre c, and a projection Q (normalised, sum of
//! squares qq), the alignment m_p = <Q, p> / qq is linear in p, so m_p = m_c + eps_p with
//! |eps_p| <= min(|delta| / sqrt(qq), sum_i |Q_i| r_i / qq) (Cauchy-Schwarz; r_i the members'
//! largest offset at point i). Each edge's residual D_e(p) = u_e(p) - m_p u_e(Q) then obeys
//! |D_e(p)| >= |D_e(c)| - |u_e(delta_p)| - |eps_p| |u_e(Q)|. The first term of d_I is bounded
//! over the edges every member's graph holds, at the least normalised weight any member gives
//! them; the second over the projection's own graph (the same for every member), its weights
//! bounded through the range of the scale |m_p|. Both terms of d_I are non-negative sums, so
//! each clamped residual bounds its edge from below.

use super::{BETA, Edges, Ic, NJ2, Weights};
use glam::DVec2;

/// What a group of annotations shares for [`d_i_group_lower`]: a centre, the edges common to
/// every member's graph with their least normalised weight and largest change, and how far the
/// members stray from the centre.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupShape {
    /// The members' mean normalised points.
    pub centre: [DVec2; NJ2],
    /// The edges in every member's T(p), each `(i, j)` with `i < j`.
    pub edges: Vec<[u8; 2]>,
    /// For each of `edges`: the least w_e(p) / sum_f w_f(p) over the members.
    pub omega: Vec<f64>,
    /// For each of `edges`: the largest |u_e(p) - u_e(centre)| over the members.
    pub rho: Vec<f64>,
    /// Per point: the largest |p_i - centre_i| over the members.
    pub radius: [f64; NJ2],
    /// The largest sqrt(sum_i |p_i - centre_i|^2) over the members.
    pub spread: f64,
}

impl GroupShape {
    /// The shape of a non-empty group of annotations (their ICs and first-term weights).
    pub fn of(members: &[(&Ic, &Weights)]) -> Self {
        assert!(!members.is_empty(), "a group has members");
        let n = members.len() as f64;
        let mut centre = [DVec2::ZERO; NJ2];
        for (p, _) in members {
            for (c, x) in centre.iter_mut().zip(&p.pts) {
                *c += *x;
            }
        }
        for c in &mut centre {
            *c /= n;
        }
        // The common edges: an adjacency bit set a member, intersected.
        let mut common = [u64::MAX; NJ2];
        for (p, _) in members {
            let mut adj = [0u64; NJ2];
            for [a, b] in p.edges.as_slice() {
                adj[*a as usize] |= 1 << *b;
            }
            for (c, a) in common.iter_mut().zip(&adj) {
                *c &= a;
            }
        }
        let mut edges = Vec::new();
        for (a, bits) in common.iter().enumerate() {
            for b in (a + 1)..NJ2 {
                if bits & (1 << b) != 0 {
                    edges.push([a as u8, b as u8]);
                }
            }
        }
        let mut omega = vec![f64::INFINITY; edges.len()];
        let mut rho = vec![0.0f64; edges.len()];
        let mut radius = [0.0f64; NJ2];
        let mut spread = 0.0f64;
        // Each common edge's position in `edges`, by its endpoints.
        let mut pos = [[u8::MAX; NJ2]; NJ2];
        for (k, [a, b]) in edges.iter().enumerate() {
            pos[*a as usize][*b as usize] = k as u8;
        }
        for (p, w) in members {
            for ([a, b], we) in p.edges.as_slice().iter().zip(&w.w) {
                let k = pos[*a as usize][*b as usize];
                if k != u8::MAX {
                    omega[k as usize] = omega[k as usize].min(we / w.den);
                }
            }
            let mut ss = 0.0;
            for (i, (x, c)) in p.pts.iter().zip(&centre).enumerate() {
                let d = (*x - *c).length();
                radius[i] = radius[i].max(d);
                ss += d * d;
            }
            spread = spread.max(ss.sqrt());
            for (k, [a, b]) in edges.iter().enumerate() {
                let (a, b) = (*a as usize, *b as usize);
                let du = (p.pts[a] - p.pts[b]) - (centre[a] - centre[b]);
                rho[k] = rho[k].max(du.length());
            }
        }
        GroupShape {
            centre,
            edges,
            omega,
            rho,
            radius,
            spread,
        }
    }
}

/// A lower bound of d_I(p, q) for every member p of group `g` (see the module's docs): `pts`
/// the projection's normalised points and `graph` its Delaunay edges and their lengths (for
/// the second term; `None` bounds the first term alone, as for annotations with hidden joints
/// whose masked query is not triangulated). 0 for a degenerate or non-finite projection.
///
/// The bound holds in exact arithmetic; a caller compares it with a small slack
/// ([`group_pruned`]) so that rounding never sets aside a member that could win.
pub fn d_i_group_lower(g: &GroupShape, pts: &[DVec2; NJ2], graph: Option<(&Edges, &[f64])>) -> f64 {
    let (mut a, mut b, mut qq, mut qr) = (0.0, 0.0, 0.0, 0.0);
    for ((q, c), r) in pts.iter().zip(&g.centre).zip(&g.radius) {
        a += q.dot(*c);
        b += q.perp_dot(*c);
        qq += q.length_squared();
        qr += q.length() * r;
    }
    if !(qq > 0.0 && qq.is_finite() && a.is_finite() && b.is_finite()) {
        return 0.0;
    }
    let m = DVec2::new(a, b) / qq;
    let eps = (g.spread / qq.sqrt()).min(qr / qq);
    let qa: [DVec2; NJ2] = pts.map(|x| m.rotate(x));
    let resid = |i: usize, j: usize| ((g.centre[i] - g.centre[j]) - (qa[i] - qa[j])).length();
    let mut first = 0.0;
    for (([i, j], w), r) in g.edges.iter().zip(&g.omega).zip(&g.rho) {
        let (i, j) = (*i as usize, *j as usize);
        let lq = (pts[i] - pts[j]).length();
        first += w * (resid(i, j) - r - eps * lq).max(0.0);
    }
    let Some((edges, lens)) = graph else {
        return first;
    };
    let s = m.length();
    let (lo, hi) = ((s - eps).max(0.0), s + eps);
    let mut den = 0.0;
    for l in &lens[..edges.len()] {
        den += 1.0 / (lo * l).max(BETA);
    }
    let mut num = 0.0;
    for ([i, j], l) in edges.as_slice().iter().zip(lens) {
        let (i, j) = (*i as usize, *j as usize);
        let slack = g.radius[i] + g.radius[j] + eps * l;
        num += (resid(i, j) - slack).max(0.0) / (hi * l).max(BETA);
    }
    first + num / den
}

/// Whether a lower bound `lower` sets aside everything it bounds against the best value so far,
/// `bound`: with a relative slack of 1e-9 and an absolute 1e-12, far above the rounding of the
/// bound and of d_I, so a member that could equal or beat `bound` is never set aside.
#[inline]
pub fn group_pruned(lower: f64, bound: f64) -> bool {
    lower > bound + bound.abs() * 1e-9 + 1e-12
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interaction::{Query, d_i, d_i_lower, normalize};
    use proptest::prelude::*;

    /// A pose-pair-like cloud: 34 points on two figures, moved by `jitter`.
    fn cloud(seed: &[f64], jitter: f64) -> [DVec2; NJ2] {
        std::array::from_fn(|k| {
            let t = k as f64 * 0.37;
            let base = DVec2::new(
                (k % 17) as f64 * 0.1 + if k >= 17 { 1.0 } else { 0.0 },
                t.sin() + 0.3 * (k / 17) as f64,
            );
            base + jitter * DVec2::new(seed[k % seed.len()], seed[(k * 7 + 3) % seed.len()])
        })
    }

    fn ic(seed: &[f64], jitter: f64) -> Option<Ic> {
        normalize(&cloud(seed, jitter)).map(Ic::new)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// The bound never exceeds any member's d_I, nor its first term when the second is left out.
        #[test]
        fn bound_is_below_every_members_d_i(
            members in proptest::collection::vec(proptest::collection::vec(-1.0f64..1.0, 5..9), 1..6),
            spread in 0.0f64..0.3,
            q in proptest::collection::vec(-1.0f64..1.0, 5..9),
            qj in 0.0f64..1.5,
        ) {
            let ics: Vec<Ic> = members.iter().filter_map(|s| ic(s, spread)).collect();
            prop_assume!(!ics.is_empty());
            let ws: Vec<Weights> = ics.iter().map(Weights::of).collect();
            let g = GroupShape::of(&ics.iter().zip(&ws).collect::<Vec<_>>());
            let Some(qic) = ic(&q, qj) else { return Ok(()) };
            let query = Query::new(qic);
            let lb = d_i_group_lower(&g, &query.ic.pts, Some((&query.ic.edges, &query.ic.lens)));
            let lb1 = d_i_group_lower(&g, &query.ic.pts, None);
            prop_assert!(lb1 <= lb + 1e-12);
            for p in &ics {
                let d = d_i(p, &query.ic);
                prop_assert!(lb <= d * (1.0 + 1e-9) + 1e-12, "bound {lb} above d_I {d}");
                let f = d_i_lower(p, &query.ic.pts);
                prop_assert!(lb1 <= f * (1.0 + 1e-9) + 1e-12, "bound {lb1} above first term {f}");
                prop_assert!(!group_pruned(lb, d));
            }
        }
    }

    #[test]
    fn a_group_of_one_is_bounded_by_a_clamp_free_first_term() {
        // One member: the centre is the member, every slack is 0, so the first-term bound is
        // the member's own first term up to the weights (its own, normalised).
        let p = ic(&[0.3, -0.2, 0.5, 0.1, -0.4], 0.2).unwrap();
        let w = Weights::of(&p);
        let g = GroupShape::of(&[(&p, &w)]);
        assert_eq!(g.spread, 0.0);
        assert_eq!(g.edges.len(), p.edges.len());
        let q = ic(&[-0.1, 0.4, 0.2, -0.3, 0.6], 0.5).unwrap();
        let lb = d_i_group_lower(&g, &q.pts, None);
        let f = d_i_lower(&p, &q.pts);
        assert!((lb - f).abs() < 1e-12, "{lb} vs {f}");
        assert!(lb > 0.05, "a different cloud is bounded away from 0: {lb}");
    }

    #[test]
    fn degenerate_and_non_finite_projections_bound_nothing() {
        let p = ic(&[0.3, -0.2, 0.5, 0.1, -0.4], 0.2).unwrap();
        let w = Weights::of(&p);
        let g = GroupShape::of(&[(&p, &w)]);
        assert_eq!(d_i_group_lower(&g, &[DVec2::ZERO; NJ2], None), 0.0);
        let mut nan = p.pts;
        nan[3].x = f64::NAN;
        assert_eq!(d_i_group_lower(&g, &nan, None), 0.0);
        assert!(!group_pruned(f64::INFINITY, f64::INFINITY));
        assert!(!group_pruned(0.5, 0.5));
        assert!(group_pruned(0.6, 0.5));
    }
}
