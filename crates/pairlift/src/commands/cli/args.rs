//! Parsers for command-line values, checked by clap when the command line is read, so that a
//! value that cannot work is refused before any work, naming the flag (clap adds it).

use std::str::FromStr;

/// A count of at least 1 (chains, views, steps, clips, ...): 0 cannot work and is refused.
pub fn count<T: TryFrom<u64>>(s: &str) -> Result<T, String> {
    let n: u64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a whole number"))?;
    if n == 0 {
        return Err("must be at least 1 (0 cannot work)".into());
    }
    T::try_from(n).map_err(|_| format!("{n} is too large"))
}

/// An index of a frame or an item: a whole number, 0 or more.
pub fn index(s: &str) -> Result<usize, String> {
    let t = s.trim();
    if t.starts_with('-') && t[1..].chars().all(|c| c.is_ascii_digit()) && t.len() > 1 {
        return Err(format!("{s} is negative: frames are numbered from 0"));
    }
    t.parse()
        .map_err(|_| format!("{s:?} is not a whole number (frames are numbered from 0)"))
}

/// psi, the view's azimuth in radians: finite and within [-2 pi, 2 pi] (any angle reduces to
/// that range; a larger one is a typo, or degrees).
pub fn check_psi(psi: f64) -> Result<f64, String> {
    if !(psi.is_finite() && psi.abs() <= 2.0 * std::f64::consts::PI) {
        return Err(format!(
            "psi {psi} is outside [-2 pi, 2 pi]: give the azimuth in radians"
        ));
    }
    Ok(psi)
}

fn real(s: &str) -> Result<f64, String> {
    f64::from_str(s.trim()).map_err(|_| format!("{s:?} is not a number"))
}

/// A finite real number (not NaN, not infinite).
pub fn finite(s: &str) -> Result<f64, String> {
    let x = real(s)?;
    if !x.is_finite() {
        return Err(format!("{s:?}: must be a finite number"));
    }
    Ok(x)
}

/// A finite real number above 0 (scales, widths, bandwidths, distances that must be > 0).
pub fn positive(s: &str) -> Result<f64, String> {
    let x = finite(s)?;
    if x <= 0.0 {
        return Err(format!("{s}: must be above 0"));
    }
    Ok(x)
}

/// A finite real number of at least 0 (margins, tolerances, distances where 0 is meaningful).
pub fn non_negative(s: &str) -> Result<f64, String> {
    let x = finite(s)?;
    if x < 0.0 {
        return Err(format!("{s}: must be 0 or more"));
    }
    Ok(x)
}

/// A real number above 1; `inf` is allowed (the truncation constant c: no truncation).
pub fn above_one(s: &str) -> Result<f64, String> {
    let x = real(s)?;
    if x.is_nan() || x <= 1.0 {
        return Err(format!(
            "{s}: must be a number above 1 (inf: no truncation)"
        ));
    }
    Ok(x)
}

/// An elevation angle phi in radians, in [0, pi] (0 looks straight down, pi straight up).
pub fn phi(s: &str) -> Result<f64, String> {
    check_phi(finite(s)?)
}

/// `phi` if it is in [0, pi], else why not.
pub fn check_phi(phi: f64) -> Result<f64, String> {
    if !(0.0..=std::f64::consts::PI).contains(&phi) {
        return Err(format!(
            "phi {phi} is outside [0, pi] (0 looks straight down on the pair, pi/2 level, pi up)"
        ));
    }
    Ok(phi)
}

/// Frames a second of a BVH output: finite, above 0, and with a Frame Time that does not
/// round to 0 in the 8 decimals a BVH file is written with.
pub fn fps(s: &str) -> Result<f64, String> {
    let f = positive(s)?;
    if format!("{:.8}", 1.0 / f).parse::<f64>() == Ok(0.0) {
        return Err(format!(
            "{s} frames a second: the BVH Frame Time (1/fps, written with 8 decimals) would be 0"
        ));
    }
    Ok(f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_refuse_zero_and_garbage() {
        assert_eq!(count::<usize>("3"), Ok(3));
        assert!(count::<usize>("0").unwrap_err().contains("at least 1"));
        assert!(count::<u64>("-1").is_err());
        assert!(count::<u8>("300").unwrap_err().contains("too large"));
    }

    #[test]
    fn reals_refuse_nan_inf_and_out_of_range() {
        assert_eq!(finite("-2.5"), Ok(-2.5));
        for bad in ["nan", "inf", "-inf", "x"] {
            assert!(finite(bad).is_err(), "{bad}");
            assert!(positive(bad).is_err(), "{bad}");
        }
        assert!(positive("0").is_err());
        assert_eq!(non_negative("0"), Ok(0.0));
        assert!(non_negative("-1").is_err());
        assert_eq!(above_one("inf"), Ok(f64::INFINITY));
        assert!(above_one("1").is_err() && above_one("nan").is_err());
        assert!(phi("-0.1").is_err() && phi("3.2").is_err());
        assert_eq!(phi("1.5"), Ok(1.5));
    }

    #[test]
    fn fps_whose_frame_time_rounds_to_zero_is_refused() {
        assert_eq!(fps("30"), Ok(30.0));
        assert!(fps("1e300").is_err());
        assert!(fps("1e9").is_err());
        assert!(fps("0").is_err() && fps("nan").is_err());
    }
}
