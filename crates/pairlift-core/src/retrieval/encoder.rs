//! The descriptor: a projection rotated onto a reference shape, then its principal components.

use super::*;

/// The similarity-invariant descriptor: rotation onto a reference shape, then principal components.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoder {
    /// The normalised reference shape that fixes the image rotation.
    pub reference: [DVec2; NJ2],
    /// Mean of the canonical projections, x0 y0 x1 y1 ...
    pub mean: [f64; FULL],
    /// The principal axes, largest variance first.
    pub basis: [[f64; FULL]; DIM],
}

impl Encoder {
    /// Normalised points rotated (about their centroid) onto the reference; unrotated where the
    /// best rotation is undefined (a shape orthogonal to the reference).
    pub fn canonical(&self, p: &[DVec2; NJ2]) -> [DVec2; NJ2] {
        let m = interaction::align(&self.reference, p);
        let l = m.length();
        let r = if l > 1e-9 { m / l } else { DVec2::X };
        p.map(|x| r.rotate(x))
    }

    /// The descriptor of normalised points (see [`interaction::normalize`]).
    pub fn encode(&self, p: &[DVec2; NJ2]) -> [f32; DIM] {
        let c = self.canonical(p);
        let mut out = [0f32; DIM];
        for (o, axis) in out.iter_mut().zip(&self.basis) {
            let mut s = 0.0;
            for (k, q) in c.iter().enumerate() {
                s += axis[2 * k] * (q.x - self.mean[2 * k])
                    + axis[2 * k + 1] * (q.y - self.mean[2 * k + 1]);
            }
            *o = s as f32;
        }
        out
    }

    /// The descriptor of points normalised over `seen` ([`interaction::normalize_seen`]): the
    /// hidden points are filled from the reference shape, moved by the similarity that best
    /// takes its seen points onto the query's, and the whole renormalised before
    /// [`Encoder::encode`]. With every point seen it is `encode` itself. The fill only picks the
    /// shortlist; ranking is by exact d_I over what is seen.
    pub fn encode_seen(&self, p: &[DVec2; NJ2], seen: &interaction::Seen) -> [f32; DIM] {
        if seen.iter().all(|s| *s) {
            return self.encode(p);
        }
        let n = seen.iter().filter(|s| **s).count().max(1) as f64;
        let c = self
            .reference
            .iter()
            .zip(seen)
            .filter(|(_, s)| **s)
            .map(|(x, _)| *x)
            .sum::<DVec2>()
            / n;
        let r: [DVec2; NJ2] = std::array::from_fn(|k| {
            if seen[k] {
                self.reference[k] - c
            } else {
                DVec2::ZERO
            }
        });
        let m = interaction::align(p, &r);
        let filled: [DVec2; NJ2] = std::array::from_fn(|k| {
            if seen[k] {
                p[k]
            } else {
                m.rotate(self.reference[k] - c)
            }
        });
        self.encode(&interaction::normalize(&filled).unwrap_or(*p))
    }

    /// Fits the reference and the axes to normalised projections (at least one).
    ///
    /// The axes are those of largest variance under a metric fitted to d_I: a pair of joints
    /// (i, j) weighs c_ij, the mean over the training projections of its normalised weight
    /// `w_e / sum w` in d_I's first term where it is a Delaunay edge (0 where it is not), so that
    /// `sum c_ij |u_ij(p) - u_ij(q)|^2` (a graph Laplacian's quadratic form) stands in for d_I.
    /// The descriptor is that form's square root applied to the canonical points, then projected
    /// on its `DIM` principal axes (one 16 x 68 matrix).
    pub fn fit(train: &[[DVec2; NJ2]]) -> Option<Self> {
        let first = train.first()?;
        let mut sum = [DVec2::ZERO; NJ2];
        for p in train {
            for (s, x) in sum.iter_mut().zip(p) {
                *s += *x;
            }
        }
        let reference = interaction::normalize(&sum).unwrap_or(*first);
        let mut enc = Encoder {
            reference,
            mean: [0.0; FULL],
            basis: [[0.0; FULL]; DIM],
        };
        let sqrt_l = edge_metric_sqrt(train);
        let canon: Vec<[DVec2; NJ2]> = train.iter().map(|p| enc.canonical(p)).collect();
        for c in &canon {
            for (k, x) in c.iter().enumerate() {
                enc.mean[2 * k] += x.x / canon.len() as f64;
                enc.mean[2 * k + 1] += x.y / canon.len() as f64;
            }
        }
        // Covariance of y = S (x - mean), S = sqrt(L) on each coordinate.
        let mut cov = nalgebra::DMatrix::<f64>::zeros(FULL, FULL);
        let mut y = [0.0; FULL];
        for c in &canon {
            for (r, yr) in y.iter_mut().enumerate() {
                let (k, xy) = (r / 2, r % 2);
                *yr = (0..NJ2)
                    .map(|j| sqrt_l[(k, j)] * ([c[j].x, c[j].y][xy] - enc.mean[2 * j + xy]))
                    .sum();
            }
            for r in 0..FULL {
                for col in r..FULL {
                    cov[(r, col)] += y[r] * y[col];
                }
            }
        }
        for r in 0..FULL {
            for col in 0..r {
                cov[(r, col)] = cov[(col, r)];
            }
        }
        let eig = nalgebra::SymmetricEigen::new(cov);
        let mut order: Vec<usize> = (0..FULL).collect();
        order.sort_by(|a, b| {
            eig.eigenvalues[*b]
                .total_cmp(&eig.eigenvalues[*a])
                .then(a.cmp(b))
        });
        // basis = P S: axis d's weight on x coordinate (j, xy) is sum_k P[d][(k, xy)] S[k][j].
        for (axis, &e) in enc.basis.iter_mut().zip(&order) {
            for (r, a) in axis.iter_mut().enumerate() {
                let (j, xy) = (r / 2, r % 2);
                *a = (0..NJ2)
                    .map(|k| eig.eigenvectors[(2 * k + xy, e)] * sqrt_l[(k, j)])
                    .sum();
            }
        }
        Some(enc)
    }
}

/// The square root of the Laplacian of d_I's mean normalised edge weights over `train` (see
/// [`Encoder::fit`]), 34 x 34.
fn edge_metric_sqrt(train: &[[DVec2; NJ2]]) -> nalgebra::DMatrix<f64> {
    let mut lap = nalgebra::DMatrix::<f64>::zeros(NJ2, NJ2);
    let step = (train.len() / 5_000).max(1);
    let used = train.iter().step_by(step);
    let n = train.len().div_ceil(step) as f64;
    for p in used {
        let ic = Ic::new(*p);
        let w = interaction::Weights::of(&ic);
        for ([a, b], we) in ic.edges.as_slice().iter().zip(&w.w) {
            let (a, b) = (*a as usize, *b as usize);
            let c = we / w.den / n;
            lap[(a, a)] += c;
            lap[(b, b)] += c;
            lap[(a, b)] -= c;
            lap[(b, a)] -= c;
        }
    }
    let eig = nalgebra::SymmetricEigen::new(lap);
    let mut root = nalgebra::DMatrix::<f64>::zeros(NJ2, NJ2);
    for (k, l) in eig.eigenvalues.iter().enumerate() {
        let v = eig.eigenvectors.column(k);
        root += v * v.transpose() * l.max(0.0).sqrt();
    }
    root
}
