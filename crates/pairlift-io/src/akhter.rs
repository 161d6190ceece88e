//! Reads a user's copy of the Akhter & Black joint-angle model (`jointAngleModel_v2.mat`,
//! or version 1, `jointAngleModel.mat`) into [`AkhterBlack`]. The model is research-only:
//! pairlift never bundles it, it only reads a file the user points to.

use std::path::{Path, PathBuf};

use glam::DVec3;
use pairlift_core::prior::akhter::{AkhterBlack, AkhterBlackParts, AkhterError, Grid, MODEL_NJ};

use crate::mat5::{self, MatError, MatFile, MatValue};

/// Why a model file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum AkhterLoadError {
    /// The MAT-file itself could not be read.
    #[error(transparent)]
    Mat(#[from] MatError),
    /// A variable is missing or has the wrong shape.
    #[error("{}: {what}", path.display())]
    Layout {
        /// The model file.
        path: PathBuf,
        /// Which variable, and what is wrong with it.
        what: String,
    },
    /// The arrays do not make a model.
    #[error("{}: {err}", path.display())]
    Model {
        /// The model file.
        path: PathBuf,
        /// What does not fit the release's layout.
        err: AkhterError,
    },
}

/// Loads the model from a `jointAngleModel*.mat` file.
pub fn load_akhter_black(path: impl AsRef<Path>) -> Result<AkhterBlack, AkhterLoadError> {
    let path = path.as_ref();
    let f = mat5::read(path)?;
    let parts = parts_from_mat(&f).map_err(|what| AkhterLoadError::Layout {
        path: path.to_path_buf(),
        what,
    })?;
    AkhterBlack::from_parts(parts).map_err(|err| AkhterLoadError::Model {
        path: path.to_path_buf(),
        err,
    })
}

fn numeric<'a>(f: &'a MatFile, name: &str) -> Result<(&'a [usize], &'a [f64]), String> {
    f.get(name)
        .ok_or_else(|| format!("variable `{name}` is missing"))?
        .as_numeric()
        .ok_or_else(|| format!("variable `{name}` is not a numeric array"))
}

fn indices(f: &MatFile, name: &str, n: usize) -> Result<Vec<usize>, String> {
    let (_, x) = numeric(f, name)?;
    if x.len() != n {
        return Err(format!("`{name}` holds {} values, {n} expected", x.len()));
    }
    x.iter()
        .map(|&v| {
            if (1.0..=1e6).contains(&v) && v.fract() == 0.0 {
                Ok(v as usize)
            } else {
                Err(format!("`{name}` holds {v}, not a 1-based index"))
            }
        })
        .collect()
}

fn cells(f: &MatFile, name: &str) -> Result<Vec<Option<Grid>>, String> {
    let (_, items) = f
        .get(name)
        .ok_or_else(|| format!("variable `{name}` is missing"))?
        .as_cell()
        .ok_or_else(|| format!("variable `{name}` is not a cell array"))?;
    Ok(items
        .iter()
        .map(|v| match v {
            MatValue::Numeric { dims, data, .. } if !data.is_empty() => Some(Grid {
                dims: dims.clone(),
                data: data.clone(),
            }),
            _ => None,
        })
        .collect())
}

/// The model's arrays from a parsed model file, in the release's layout.
pub fn parts_from_mat(f: &MatFile) -> Result<AkhterBlackParts, String> {
    let jmp = f
        .get("jmp")
        .and_then(MatValue::scalar)
        .ok_or("variable `jmp` is missing or not a scalar")?;
    let e = indices(f, "edges", 32)?;
    let edges = (0..16).map(|k| [e[k], e[16 + k]]).collect();
    let (_, a) = numeric(f, "a")?;
    let a: [f64; 3] = a
        .try_into()
        .map_err(|_| format!("`a` holds {} values, 3 expected", a.len()))?;
    let (_, di) = numeric(f, "di")?;
    if di.len() != 48 {
        return Err(format!("`di` holds {} values, 3x16 expected", di.len()));
    }
    let di = di.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(AkhterBlackParts {
        jmp,
        edges,
        chlds: indices(f, "chlds", 11)?,
        prnts: indices(f, "prnts", 11)?,
        a,
        di,
        angle_sprd: cells(f, "angleSprd")?,
        sep_plane: cells(f, "sepPlane")?,
        e2: cells(f, "E2")?,
        bounds: cells(f, "bounds")?,
    })
}

/// A 3x17 pose in the model's skeleton (e.g. `S1` of testPose.mat, `Si` of staticPose.mat).
pub fn model_pose(f: &MatFile, name: &str) -> Result<[DVec3; MODEL_NJ], String> {
    let (dims, x) = numeric(f, name)?;
    if dims != [3, MODEL_NJ] {
        return Err(format!("`{name}` is {dims:?}, 3x17 expected"));
    }
    let mut s = [DVec3::ZERO; MODEL_NJ];
    for (p, c) in s.iter_mut().zip(x.chunks_exact(3)) {
        *p = DVec3::new(c[0], c[1], c[2]);
    }
    Ok(s)
}

#[cfg(test)]
mod tests;
