//! `--mapping` of `convert` and `sample`: which BVH joints are pairlift's 17, by one of the
//! built-in names or a mapping file, and the persons a BVH file holds under it.

use anyhow::{Result, bail};
use pairlift_core::skeleton::Person;
use pairlift_io::bvh::write::export_mapping;
use pairlift_io::bvh::{self, JointMapping};
use std::path::{Path, PathBuf};

/// The built-in mappings, as `--mapping` takes them.
pub const NAMES: [&str; 2] = ["pairlift", "salsa"];

/// A `--mapping` value.
#[derive(Clone, Debug, PartialEq)]
pub enum Mapping {
    /// The joint names pairlift writes (`pelvis`, ... or `A_pelvis`, `B_pelvis`, ...).
    Pairlift,
    /// The CMU salsa takes' joints (SPEC 9).
    Salsa,
    /// A mapping file (.toml or .json).
    File(PathBuf),
}

/// Parses `--mapping`: a built-in name, or the path of a mapping file that exists; anything
/// else (a typo such as `Salsa`) is refused with the names there are.
pub fn parse(s: &str) -> Result<Mapping, String> {
    match s {
        "pairlift" => return Ok(Mapping::Pairlift),
        "salsa" => return Ok(Mapping::Salsa),
        _ => {}
    }
    if Path::new(s).is_file() {
        return Ok(Mapping::File(PathBuf::from(s)));
    }
    let hint = NAMES
        .iter()
        .find(|n| n.eq_ignore_ascii_case(s))
        .map(|n| format!(" (did you mean {n}?)"))
        .unwrap_or_default();
    Err(format!(
        "{s:?} is neither a built-in mapping ({}) nor a mapping file that exists{hint}",
        NAMES.join(", ")
    ))
}

/// Whether a BVH file has the joints pairlift writes.
fn written_by_pairlift(b: &bvh::Bvh) -> bool {
    b.joint_index("A_pelvis").is_some() || b.joint_index("pelvis").is_some()
}

/// The persons of a BVH file under `mapping` (`None`: pairlift's names where the file has
/// them, else salsa's): one, or two for a pairlift two-character file. `units_per_metre` is
/// the unit of pairlift-written files. Also the file's frame time.
pub fn bvh_persons(
    path: &Path,
    mapping: Option<&Mapping>,
    units_per_metre: f64,
) -> Result<(Vec<Vec<Person>>, f64)> {
    let b = bvh::read(path)?;
    let mapping = match mapping {
        Some(m) => m.clone(),
        None if written_by_pairlift(&b) => Mapping::Pairlift,
        None => Mapping::Salsa,
    };
    let persons = match mapping {
        Mapping::Pairlift if b.joint_index("A_pelvis").is_some() => vec![
            b.persons(&export_mapping("A_", units_per_metre)?)?,
            b.persons(&export_mapping("B_", units_per_metre)?)?,
        ],
        Mapping::Pairlift if b.joint_index("pelvis").is_some() => {
            vec![b.persons(&export_mapping("", units_per_metre)?)?]
        }
        Mapping::Pairlift => bail!(
            "{}: not a BVH that pairlift wrote (no `pelvis` or `A_pelvis` joint); give its joints \
             with --mapping salsa or --mapping FILE",
            path.display()
        ),
        Mapping::Salsa => vec![b.persons(&JointMapping::cmu_salsa())?],
        Mapping::File(f) => vec![b.persons(&JointMapping::read(f)?)?],
    };
    Ok((persons, b.frame_time()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_names_and_typos() {
        assert_eq!(parse("salsa"), Ok(Mapping::Salsa));
        assert_eq!(parse("pairlift"), Ok(Mapping::Pairlift));
        let e = parse("Salsa").unwrap_err();
        assert!(
            e.contains("pairlift, salsa") && e.contains("did you mean salsa"),
            "{e}"
        );
        assert!(parse("no/such/file.toml").is_err());
    }
}
