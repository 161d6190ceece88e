//! The coarse quantiser: k-means lists over the descriptors.

use super::*;

#[inline]
pub(crate) fn dist2(a: &[f32; DIM], b: &[f32; DIM]) -> f32 {
    let mut s = 0.0;
    for k in 0..DIM {
        let d = a[k] - b[k];
        s += d * d;
    }
    s
}

pub(crate) fn nearest(centroids: &[[f32; DIM]], x: &[f32; DIM]) -> usize {
    let mut best = (f32::INFINITY, 0);
    for (c, y) in centroids.iter().enumerate() {
        let d = dist2(x, y);
        if d < best.0 {
            best = (d, c);
        }
    }
    best.1
}

/// Lloyd's k-means from `k` distinct random training points (an emptied list keeps its centre).
pub(crate) fn kmeans(train: &[[f32; DIM]], k: usize, seed: u64) -> Vec<[f32; DIM]> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut idx: Vec<usize> = (0..train.len()).collect();
    for i in 0..k.min(idx.len()) {
        let j = rng.random_range(i..idx.len());
        idx.swap(i, j);
    }
    let mut cent: Vec<[f32; DIM]> = idx[..k.min(train.len())]
        .iter()
        .map(|&i| train[i])
        .collect();
    let mut assign = vec![0usize; train.len()];
    for _ in 0..KMEANS_ITERS {
        assign
            .par_iter_mut()
            .zip(train)
            .for_each(|(a, x)| *a = nearest(&cent, x));
        let mut sum = vec![[0f64; DIM]; cent.len()];
        let mut n = vec![0usize; cent.len()];
        for (a, x) in assign.iter().zip(train) {
            n[*a] += 1;
            for d in 0..DIM {
                sum[*a][d] += x[d] as f64;
            }
        }
        for ((c, s), n) in cent.iter_mut().zip(&sum).zip(&n) {
            if *n > 0 {
                *c = s.map(|v| (v / *n as f64) as f32);
            }
        }
    }
    cent
}
