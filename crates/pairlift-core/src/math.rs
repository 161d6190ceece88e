//! Small numerical helpers shared by the modules.

/// log(sum(exp(x))) without overflow; -infinity for an empty or all -infinity input.
pub fn logsumexp(xs: impl IntoIterator<Item = f64> + Clone) -> f64 {
    let m = xs.clone().into_iter().fold(f64::NEG_INFINITY, f64::max);
    if m == f64::NEG_INFINITY || m.is_nan() {
        return m;
    }
    if m == f64::INFINITY {
        return m;
    }
    m + xs.into_iter().map(|x| (x - m).exp()).sum::<f64>().ln()
}

/// `n` items spread evenly over `all`, first included (all of them where there are fewer).
pub fn evenly<T: Copy>(all: &[T], n: usize) -> Vec<T> {
    if all.len() <= n {
        return all.to_vec();
    }
    (0..n).map(|i| all[i * all.len() / n]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn evenly_spreads_and_keeps_all_of_few() {
        let v: Vec<u32> = (0..10).collect();
        assert_eq!(evenly(&v, 4), vec![0, 2, 5, 7]);
        assert_eq!(evenly(&v, 10), v);
        assert_eq!(evenly(&v, 20), v);
        assert!(evenly(&v, 0).is_empty());
    }

    #[test]
    fn logsumexp_is_stable() {
        assert_eq!(logsumexp([f64::NEG_INFINITY; 3]), f64::NEG_INFINITY);
        assert_eq!(logsumexp(std::iter::empty::<f64>()), f64::NEG_INFINITY);
        let v = logsumexp([-1000.0, -1000.0]);
        assert!((v - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert!((logsumexp([0.0, 3f64.ln()]) - 4f64.ln()).abs() < 1e-12);
    }
}
