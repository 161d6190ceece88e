//! Classical (Torgerson) multidimensional scaling, for the paper's Fig. 8 embedding.

use nalgebra::{DMatrix, SymmetricEigen};

/// Why an embedding could not be made.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MdsError {
    /// The row-major matrix does not hold n x n entries.
    #[error("the dissimilarity matrix has {got} entries, not {n} x {n}")]
    Shape {
        /// The number of items.
        n: usize,
        /// The number of entries given.
        got: usize,
    },
    /// An entry is negative, infinite or NaN.
    #[error("dissimilarity ({i}, {j}) is {value}: it must be finite and non-negative")]
    Bad {
        /// Its row.
        i: usize,
        /// Its column.
        j: usize,
        /// The entry.
        value: f64,
    },
}

/// A 2D embedding and how much of the (positive) spectrum its two axes carry.
#[derive(Clone, Debug)]
pub struct Embedding {
    /// Each item's 2D coordinates, in input order.
    pub points: Vec<[f64; 2]>,
    /// The two largest eigenvalues over the sum of the positive ones.
    pub explained: f64,
}

/// Classical MDS of a symmetric `n x n` dissimilarity matrix (row-major): double-centre the
/// squared dissimilarities, `B = -J D^2 J / 2`, and take its two leading eigenvectors scaled
/// by the square roots of their (non-negative) eigenvalues.
pub fn classical_mds(d: &[f64], n: usize) -> Result<Embedding, MdsError> {
    if d.len() != n * n {
        return Err(MdsError::Shape { n, got: d.len() });
    }
    for i in 0..n {
        for j in 0..n {
            let v = d[i * n + j];
            if !(v.is_finite() && v >= 0.0) {
                return Err(MdsError::Bad { i, j, value: v });
            }
        }
    }
    if n == 0 {
        return Ok(Embedding {
            points: Vec::new(),
            explained: 0.0,
        });
    }
    let sq = DMatrix::from_fn(n, n, |i, j| {
        let v = 0.5 * (d[i * n + j] + d[j * n + i]);
        v * v
    });
    let row: Vec<f64> = (0..n).map(|i| sq.row(i).sum() / n as f64).collect();
    let all = row.iter().sum::<f64>() / n as f64;
    let b = DMatrix::from_fn(n, n, |i, j| -0.5 * (sq[(i, j)] - row[i] - row[j] + all));
    let eig = SymmetricEigen::new(b);
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|x, y| eig.eigenvalues[*y].total_cmp(&eig.eigenvalues[*x]));
    let positive: f64 = eig.eigenvalues.iter().filter(|v| **v > 0.0).sum();
    let axis = |k: usize| -> (f64, Vec<f64>) {
        match order.get(k) {
            Some(&c) => {
                let l = eig.eigenvalues[c].max(0.0);
                let v = eig.eigenvectors.column(c);
                // A fixed sign (the largest component positive), so that pictures are stable.
                let big = (0..n)
                    .max_by(|a, b| v[*a].abs().total_cmp(&v[*b].abs()))
                    .unwrap_or(0);
                let sign = if v[big] < 0.0 { -1.0 } else { 1.0 };
                (l, (0..n).map(|i| sign * v[i] * l.sqrt()).collect())
            }
            None => (0.0, vec![0.0; n]),
        }
    };
    let (l0, x) = axis(0);
    let (l1, y) = axis(1);
    Ok(Embedding {
        points: (0..n).map(|i| [x[i], y[i]]).collect(),
        explained: if positive > 0.0 {
            (l0 + l1) / positive
        } else {
            0.0
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
    }

    #[test]
    fn recovers_planar_points_up_to_a_rigid_motion() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let pts: Vec<[f64; 2]> = (0..40)
            .map(|_| [rng.random_range(-5.0..5.0), rng.random_range(-2.0..2.0)])
            .collect();
        let n = pts.len();
        let d: Vec<f64> = (0..n * n).map(|k| dist(pts[k / n], pts[k % n])).collect();
        let e = classical_mds(&d, n).unwrap();
        assert!((e.explained - 1.0).abs() < 1e-9, "{}", e.explained);
        for i in 0..n {
            for j in 0..n {
                assert!((dist(e.points[i], e.points[j]) - d[i * n + j]).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn hand_checked_three_points_on_a_line() {
        // 0, 1, 3 on a line: the first axis holds them, centred at 4/3.
        let d = [0.0, 1.0, 3.0, 1.0, 0.0, 2.0, 3.0, 2.0, 0.0];
        let e = classical_mds(&d, 3).unwrap();
        let xs: Vec<f64> = e.points.iter().map(|p| p[0]).collect();
        let want = [-4.0 / 3.0, -1.0 / 3.0, 5.0 / 3.0];
        for (x, w) in xs.iter().zip(want) {
            assert!((x - w).abs() < 1e-9, "{xs:?}");
        }
        assert!(e.points.iter().all(|p| p[1].abs() < 1e-6));
    }

    #[test]
    fn refuses_bad_input() {
        assert_eq!(
            classical_mds(&[0.0; 3], 2).unwrap_err(),
            MdsError::Shape { n: 2, got: 3 }
        );
        let e = classical_mds(&[0.0, f64::NAN, 1.0, 0.0], 2).unwrap_err();
        assert!(matches!(e, MdsError::Bad { i: 0, j: 1, .. }));
    }
}
