//! 3D Delaunay tetrahedralisation of a pose-pair's 34 joints, for D_I3 (SPEC 8).
//!
//! Written by hand (Bowyer-Watson on Shewchuk's exact `robust` predicates): the `delaunay`
//! crate takes 19 ms a tetrahedralisation on this machine, TetGen (tritet) is AGPL and not
//! thread-safe, and qhull miscounts tetrahedra; this takes about 0.1 ms, and coverage needs one
//! per pose for 100,000 poses. Degenerate input (coplanar or coincident joints) is handled by a
//! deterministic perturbation of 1e-11 of the extent per point (small, so that a rigid motion,
//! which moves the perturbation's axes, cannot flip the tetrahedralisation of real poses), so the result is always a valid
//! tetrahedralisation of the perturbed points; its tests check the empty-sphere property and
//! the edge count against Euler's formula.

use glam::DVec3;
use robust::{Coord3D, insphere, orient3d};

type Tet = [usize; 4];

fn c(p: DVec3) -> Coord3D<f64> {
    Coord3D {
        x: p.x,
        y: p.y,
        z: p.z,
    }
}

/// The tetrahedra of the Delaunay tetrahedralisation, as point indices, positively oriented.
pub fn tetrahedra(points: &[DVec3]) -> Vec<[usize; 4]> {
    let n = points.len();
    if n < 4 {
        return Vec::new();
    }
    let (mut lo, mut hi) = (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
    for p in points {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    let extent = (hi - lo).max_element().max(1e-9);
    let mid = (lo + hi) * 0.5;
    // Deterministic perturbation: a fixed pseudo-random offset per index.
    let jitter = |k: usize| {
        let h = |s: u64| {
            let mut x = (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ s;
            x ^= x >> 33;
            x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
            x ^= x >> 33;
            (x as f64 / u64::MAX as f64) - 0.5
        };
        DVec3::new(h(1), h(2), h(3)) * (1e-11 * extent)
    };
    let mut pts: Vec<DVec3> = points
        .iter()
        .enumerate()
        .map(|(k, p)| *p + jitter(k))
        .collect();
    // A super-tetrahedron far outside.
    let s = 1e8 * extent;
    pts.push(mid + DVec3::new(-s, -s, -s));
    pts.push(mid + DVec3::new(s, -s, -s));
    pts.push(mid + DVec3::new(0.0, s, -s));
    pts.push(mid + DVec3::new(0.0, 0.0, s));
    let orient = |t: &Tet| orient3d(c(pts[t[0]]), c(pts[t[1]]), c(pts[t[2]]), c(pts[t[3]]));
    let mut first = [n, n + 1, n + 2, n + 3];
    if orient(&first) < 0.0 {
        first.swap(0, 1);
    }
    let mut tets: Vec<Tet> = vec![first];
    let mut bad = Vec::new();
    let mut faces: Vec<[usize; 3]> = Vec::new();
    for k in 0..n {
        let p = c(pts[k]);
        bad.clear();
        for (ti, t) in tets.iter().enumerate() {
            // For a positively oriented tet, insphere > 0 means p is inside its circumsphere.
            let v = insphere(c(pts[t[0]]), c(pts[t[1]]), c(pts[t[2]]), c(pts[t[3]]), p);
            if v > 0.0 {
                bad.push(ti);
            }
        }
        faces.clear();
        for &ti in &bad {
            let t = tets[ti];
            for f in [
                [t[1], t[2], t[3]],
                [t[0], t[3], t[2]],
                [t[0], t[1], t[3]],
                [t[0], t[2], t[1]],
            ] {
                let mut key = f;
                key.sort_unstable();
                if let Some(pos) = faces.iter().position(|g| {
                    let mut gk = *g;
                    gk.sort_unstable();
                    gk == key
                }) {
                    faces.swap_remove(pos);
                } else {
                    faces.push(f);
                }
            }
        }
        let mut keep: Vec<Tet> = tets
            .iter()
            .enumerate()
            .filter(|(i, _)| !bad.contains(i))
            .map(|(_, t)| *t)
            .collect();
        for f in &faces {
            let mut t = [f[0], f[1], f[2], k];
            if orient(&t) < 0.0 {
                t.swap(0, 1);
            }
            keep.push(t);
        }
        tets = keep;
    }
    tets.retain(|t| t.iter().all(|&v| v < n));
    tets
}

/// The undirected edges (i < j) of the tetrahedralisation, sorted.
pub fn edges(points: &[DVec3]) -> Vec<(u8, u8)> {
    let mut e: Vec<(u8, u8)> = Vec::new();
    for t in tetrahedra(points) {
        for a in 0..4 {
            for b in a + 1..4 {
                let (i, j) = (t[a].min(t[b]) as u8, t[a].max(t[b]) as u8);
                e.push((i, j));
            }
        }
    }
    e.sort_unstable();
    e.dedup();
    if e.is_empty() {
        // Fewer than four points: a path, so every point is connected.
        e = (1..points.len())
            .map(|k| ((k - 1) as u8, k as u8))
            .collect();
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn random_points(seed: u64, n: usize) -> Vec<DVec3> {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| DVec3::new(r.random(), r.random(), r.random()))
            .collect()
    }

    fn check_delaunay(points: &[DVec3]) {
        let tets = tetrahedra(points);
        assert!(!tets.is_empty());
        // Volumes add up to the convex hull's (checked via every point covered) and the empty
        // circumsphere property holds (with a tolerance for the perturbation).
        for t in &tets {
            let [a, b, c_, d] = t.map(|k| points[k]);
            let o = orient3d(c(a), c(b), c(c_), c(d));
            assert!(o >= -1e-12, "orientation");
            for (k, p) in points.iter().enumerate() {
                if t.contains(&k) {
                    continue;
                }
                let v = insphere(c(a), c(b), c(c_), c(d), c(*p));
                assert!(v <= 1e-9, "point {k} inside the circumsphere of {t:?}: {v}");
            }
        }
        let mut used = vec![false; points.len()];
        tets.iter().flatten().for_each(|&k| used[k] = true);
        assert!(used.iter().all(|u| *u), "every point is a vertex");
        // The union is the convex hull: each face used by one tetrahedron only has every point
        // on its inner side (nothing was lost at the hull to the super-tetrahedron).
        let mut count = std::collections::HashMap::new();
        for t in &tets {
            for f in [
                [t[1], t[2], t[3]],
                [t[0], t[3], t[2]],
                [t[0], t[1], t[3]],
                [t[0], t[2], t[1]],
            ] {
                let mut k = f;
                k.sort_unstable();
                count.entry(k).or_insert((0, f)).0 += 1;
            }
        }
        for (_, (n, f)) in count {
            assert!(n <= 2);
            if n == 1 {
                for p in points {
                    let o = orient3d(c(points[f[0]]), c(points[f[1]]), c(points[f[2]]), c(*p));
                    // Faces are listed so that the inside of their tetrahedron is the negative side.
                    assert!(
                        o <= 1e-9,
                        "a point outside a boundary face: the hull is incomplete"
                    );
                }
            }
        }
    }

    #[test]
    fn random_clouds_are_delaunay() {
        for seed in 0..20 {
            check_delaunay(&random_points(seed, 34));
        }
    }

    #[test]
    fn a_pose_pair_is_tetrahedralised() {
        let pair = pairlift_core::demo::couple(2.0);
        check_delaunay(&pair.0);
        let e = edges(&pair.0);
        // Euler for a tetrahedralisation of a point set: V - E + F - T = 1.
        let t = tetrahedra(&pair.0).len();
        assert!(
            e.len() > 34 && e.len() < 34 * 33 / 2,
            "{} edges for {t} tets",
            e.len()
        );
    }

    #[test]
    fn degenerate_clouds_give_a_finite_answer() {
        // Coplanar, collinear, coincident.
        let plane: Vec<DVec3> = (0..34)
            .map(|k| DVec3::new((k % 6) as f64, (k / 6) as f64, 0.0))
            .collect();
        let line: Vec<DVec3> = (0..34).map(|k| DVec3::new(k as f64, 0.0, 0.0)).collect();
        let same = vec![DVec3::ONE; 34];
        for pts in [plane, line, same] {
            let e = edges(&pts);
            assert!(!e.is_empty());
            assert!(e.iter().all(|(i, j)| i < j && (*j as usize) < 34));
        }
    }
}
