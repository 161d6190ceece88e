//! A Zarr store writer: format v2 on a file system, uncompressed chunks, the subset xarray and
//! ArviZ read (docs/formats.md, "ArviZ / Zarr").
//!
//! Written by hand rather than with the `zarrs` crate: measured on this workspace, `zarrs`
//! (without default features, `filesystem` only) adds 84 crates to Cargo.lock and 1 min 46 s
//! to a release build on 2 cores, more than the clean build of the whole workspace takes
//! (1 min 44 s); what is written here is a few JSON documents and raw little-endian chunks.
//! Format v2, not v3: zarr-python 2 reads only v2 (and ArviZ 0.x's `from_zarr` requires
//! zarr-python < 3), zarr-python 3 reads both. zarr-python is the test oracle
//! (crates/pairlift/tests/arviz_python.rs).
//!
//! A store is built in a temporary folder ([`StoreWriter::create`]) and moved into place whole
//! ([`publish`]), so the name never holds a half-written store.

use crate::FileError;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// An array's element type, as Zarr v2 (numpy) spells it; little-endian throughout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    /// 32-bit float (`<f4`).
    F4,
    /// 64-bit float (`<f8`).
    F8,
    /// 64-bit signed integer (`<i8`).
    I8,
    /// Boolean, one byte (`|b1`).
    Bool,
    /// Fixed-length unicode of this many characters (numpy `<U`, UTF-32LE, zero-padded).
    Str(usize),
}

impl Dtype {
    fn name(self) -> String {
        match self {
            Dtype::F4 => "<f4".into(),
            Dtype::F8 => "<f8".into(),
            Dtype::I8 => "<i8".into(),
            Dtype::Bool => "|b1".into(),
            Dtype::Str(n) => format!("<U{n}"),
        }
    }

    /// Bytes of one element.
    pub fn size(self) -> usize {
        match self {
            Dtype::F4 => 4,
            Dtype::F8 | Dtype::I8 => 8,
            Dtype::Bool => 1,
            Dtype::Str(n) => 4 * n,
        }
    }
}

/// The bytes of `names` as a `<U{n}` array, `n` the longest name's length in characters.
pub fn encode_strings(names: &[String]) -> (Dtype, Vec<u8>) {
    let n = names
        .iter()
        .map(|s| s.chars().count())
        .max()
        .unwrap_or(0)
        .max(1);
    let mut out = Vec::with_capacity(names.len() * 4 * n);
    for s in names {
        let mut k = 0;
        for c in s.chars() {
            out.extend_from_slice(&(c as u32).to_le_bytes());
            k += 1;
        }
        out.resize(out.len() + 4 * (n - k), 0);
    }
    (Dtype::Str(n), out)
}

/// An array's shape, chunk shape and element type.
#[derive(Clone, Debug)]
pub struct ArraySpec {
    /// Its dimensions.
    pub shape: Vec<u64>,
    /// The chunk shape (one per dimension).
    pub chunks: Vec<u64>,
    /// The element type.
    pub dtype: Dtype,
}

impl ArraySpec {
    /// Bytes of one (full) chunk; edge chunks are stored full size too (Zarr v2).
    pub fn chunk_bytes(&self) -> usize {
        self.chunks.iter().product::<u64>() as usize * self.dtype.size()
    }
}

/// A Zarr v2 store being written in a folder of its own. Its metadata is also gathered into
/// the consolidated `.zmetadata` that xarray reads first.
pub struct StoreWriter {
    root: PathBuf,
    meta: BTreeMap<String, Value>,
    arrays: BTreeMap<String, ArraySpec>,
}

impl StoreWriter {
    /// Starts a store in `root`, a folder that must not exist yet.
    pub fn create(root: &Path) -> Result<Self, FileError> {
        std::fs::create_dir(root).map_err(FileError::io(root))?;
        let mut w = StoreWriter {
            root: root.to_path_buf(),
            meta: BTreeMap::new(),
            arrays: BTreeMap::new(),
        };
        w.doc("", ".zgroup", json!({"zarr_format": 2}))?;
        Ok(w)
    }

    fn doc(&mut self, path: &str, name: &str, v: Value) -> Result<(), FileError> {
        let key = if path.is_empty() {
            name.to_string()
        } else {
            format!("{path}/{name}")
        };
        let file = self.root.join(&key);
        let text = serde_json::to_string_pretty(&v).map_err(|e| FileError::Invalid {
            path: file.clone(),
            what: e.to_string(),
        })?;
        write_synced(&file, text.as_bytes())?;
        self.meta.insert(key, v);
        Ok(())
    }

    /// The root group's attributes.
    pub fn root_attrs(&mut self, attrs: Value) -> Result<(), FileError> {
        self.doc("", ".zattrs", attrs)
    }

    /// A group `path` (one level below the root, e.g. "posterior") with its attributes.
    pub fn group(&mut self, path: &str, attrs: Value) -> Result<(), FileError> {
        let dir = self.root.join(path);
        std::fs::create_dir(&dir).map_err(FileError::io(&dir))?;
        self.doc(path, ".zgroup", json!({"zarr_format": 2}))?;
        self.doc(path, ".zattrs", attrs)
    }

    /// An array `path` ("group/name") of `spec`, its dimensions named (xarray's
    /// `_ARRAY_DIMENSIONS`) and further attributes; its chunks follow with [`Self::chunk`].
    pub fn array(
        &mut self,
        path: &str,
        spec: ArraySpec,
        dims: &[&str],
        attrs: Value,
    ) -> Result<(), FileError> {
        let dir = self.root.join(path);
        if dims.len() != spec.shape.len() || spec.chunks.len() != spec.shape.len() {
            return Err(FileError::Invalid {
                path: dir,
                what: format!(
                    "{} dimension names and {} chunk sizes for {} dimensions",
                    dims.len(),
                    spec.chunks.len(),
                    spec.shape.len()
                ),
            });
        }
        std::fs::create_dir(&dir).map_err(FileError::io(&dir))?;
        self.doc(
            path,
            ".zarray",
            json!({
                "zarr_format": 2,
                "shape": spec.shape,
                "chunks": spec.chunks,
                "dtype": spec.dtype.name(),
                "compressor": null,
                "fill_value": null,
                "filters": null,
                "order": "C",
                "dimension_separator": ".",
            }),
        )?;
        let mut a = match attrs {
            Value::Object(m) => m,
            _ => serde_json::Map::new(),
        };
        a.insert("_ARRAY_DIMENSIONS".into(), json!(dims));
        self.doc(path, ".zattrs", Value::Object(a))?;
        self.arrays.insert(path.to_string(), spec);
        Ok(())
    }

    /// Writes the chunk at grid position `index` of array `path`: exactly one full chunk of
    /// bytes, C order (edge chunks padded).
    pub fn chunk(&self, path: &str, index: &[u64], bytes: &[u8]) -> Result<(), FileError> {
        let file = self.root.join(path).join(
            index
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join("."),
        );
        let spec = self.arrays.get(path).ok_or_else(|| FileError::Invalid {
            path: file.clone(),
            what: "a chunk of an array not declared".into(),
        })?;
        let inside = index.len() == spec.shape.len()
            && index
                .iter()
                .zip(spec.shape.iter().zip(&spec.chunks))
                .all(|(&i, (&s, &c))| i < s.div_ceil(c).max(1));
        if !inside || bytes.len() != spec.chunk_bytes() {
            return Err(FileError::Invalid {
                path: file,
                what: format!(
                    "chunk {index:?} of {} bytes; the array {:?} in chunks {:?} takes {} a chunk",
                    bytes.len(),
                    spec.shape,
                    spec.chunks,
                    spec.chunk_bytes()
                ),
            });
        }
        write_synced(&file, bytes)
    }

    /// An array written whole as one chunk (coordinates, small tables).
    pub fn whole(
        &mut self,
        path: &str,
        shape: &[u64],
        dtype: Dtype,
        bytes: &[u8],
        dims: &[&str],
        attrs: Value,
    ) -> Result<(), FileError> {
        let spec = ArraySpec {
            shape: shape.to_vec(),
            chunks: shape.iter().map(|&s| s.max(1)).collect(),
            dtype,
        };
        self.array(path, spec, dims, attrs)?;
        let zeros = vec![0u64; shape.len()];
        let mut b = bytes.to_vec();
        b.resize(self.arrays[path].chunk_bytes(), 0);
        self.chunk(path, &zeros, &b)
    }

    /// Writes the consolidated metadata and syncs the folders; the store is then complete in
    /// its temporary folder, ready for [`publish`].
    pub fn finish(mut self) -> Result<PathBuf, FileError> {
        let all = json!({
            "zarr_consolidated_format": 1,
            "metadata": std::mem::take(&mut self.meta),
        });
        self.doc("", ".zmetadata", all)?;
        let mut dirs: Vec<PathBuf> = self.arrays.keys().map(|a| self.root.join(a)).collect();
        for k in self.arrays.keys() {
            if let Some((g, _)) = k.split_once('/') {
                dirs.push(self.root.join(g));
            }
        }
        dirs.push(self.root.clone());
        dirs.dedup();
        for d in dirs {
            sync_dir(&d);
        }
        Ok(self.root)
    }
}

fn write_synced(file: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let mut f = File::create(file).map_err(FileError::io(file))?;
    f.write_all(bytes).map_err(FileError::io(file))?;
    f.sync_data().map_err(FileError::io(file))
}

/// Best effort: a folder's entries reach the disk (not every platform can sync a folder).
fn sync_dir(d: &Path) {
    if let Ok(f) = File::open(d) {
        let _ = f.sync_all();
    }
}

/// Whether `dir` is a Zarr store (v2 `.zgroup`/`.zarray`, or v3 `zarr.json`).
pub fn is_store(dir: &Path) -> bool {
    [".zgroup", ".zarray", "zarr.json"]
        .iter()
        .any(|f| dir.join(f).is_file())
}

/// A temporary folder beside `dest` for a store to be built in (hidden, named by the process).
pub fn temporary_beside(dest: &Path) -> PathBuf {
    dest.with_file_name(format!(".{}.tmp-{}", short_name(dest), std::process::id()))
}

/// `dest`'s file name cut to 200 bytes (on a character boundary), so that a hidden name made
/// from it stays within the 255 bytes file systems allow.
fn short_name(dest: &Path) -> String {
    let mut name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "store".into());
    let mut cut = name.len().min(200);
    while !name.is_char_boundary(cut) {
        cut -= 1;
    }
    name.truncate(cut);
    name
}

/// Where a store at `dest` is renamed to before it is deleted (hidden, named by the process).
fn aside_of(dest: &Path) -> PathBuf {
    dest.with_file_name(format!(".{}.old-{}", short_name(dest), std::process::id()))
}

/// Moves the finished store `built` to `dest`: a rename, so `dest` holds either no store, the
/// one it held, or the new one whole. An existing store at `dest` is first renamed aside
/// (removed after), so a kill between leaves no store at `dest` rather than a mixed one.
pub fn publish(built: &Path, dest: &Path) -> Result<(), FileError> {
    let aside = aside_of(dest);
    let replaced = dest.exists();
    if replaced {
        if !is_store(dest) {
            return Err(FileError::Invalid {
                path: dest.to_path_buf(),
                what: "exists and is not a Zarr store; not replaced".into(),
            });
        }
        std::fs::rename(dest, &aside).map_err(FileError::io(dest))?;
    }
    std::fs::rename(built, dest).map_err(FileError::io(dest))?;
    if let Some(p) = dest.parent().filter(|p| !p.as_os_str().is_empty()) {
        sync_dir(p);
    }
    if replaced {
        std::fs::remove_dir_all(&aside).map_err(FileError::io(&aside))?;
    }
    Ok(())
}

/// Refuses `dest` where something that is not a Zarr store is there: [`remove`] leaves what is
/// not pairlift's alone, and a writer checks this before it writes anything.
pub fn check_removable(dest: &Path) -> Result<(), FileError> {
    if dest.exists() && !is_store(dest) {
        return Err(FileError::invalid(
            dest,
            "is not a Zarr store, so pairlift leaves it alone; move it away (a run writes its \
             own run.zarr here with --zarr)",
        ));
    }
    Ok(())
}

/// Removes the store at `dest` without ever leaving part of it under that name (renamed
/// aside, then deleted), and the temporaries of earlier processes beside it
/// (`.NAME.tmp-*`, `.NAME.old-*`).
pub fn remove(dest: &Path) -> Result<(), FileError> {
    check_removable(dest)?;
    if dest.exists() {
        let aside = aside_of(dest);
        std::fs::rename(dest, &aside).map_err(FileError::io(dest))?;
        std::fs::remove_dir_all(&aside).map_err(FileError::io(&aside))?;
    }
    remove_temporaries(dest)
}

/// Removes what killed writers of `dest` left beside it.
pub fn remove_temporaries(dest: &Path) -> Result<(), FileError> {
    let (Some(dir), Some(name)) = (dest.parent(), dest.file_name()) else {
        return Ok(());
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let _ = name;
    let name = short_name(dest);
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    for e in rd.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        let ours = [".tmp-", ".old-"]
            .iter()
            .any(|t| n.starts_with(&format!(".{name}{t}")));
        if ours && e.path().is_dir() {
            std::fs::remove_dir_all(e.path()).map_err(FileError::io(&e.path()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pairlift-zarr-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn strings_are_utf32_padded_to_the_longest() {
        let (d, b) = encode_strings(&["ab".into(), "c".into()]);
        assert_eq!(d, Dtype::Str(2));
        assert_eq!(b, [97, 0, 0, 0, 98, 0, 0, 0, 99, 0, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn chunks_of_the_wrong_size_or_place_are_refused() {
        let d = temp("chunk");
        let mut w = StoreWriter::create(&d.join("s.zarr")).unwrap();
        w.group("g", json!({})).unwrap();
        let spec = ArraySpec {
            shape: vec![5, 3],
            chunks: vec![2, 3],
            dtype: Dtype::F8,
        };
        w.array("g/x", spec, &["a", "b"], json!({"units": "m"}))
            .unwrap();
        assert!(w.chunk("g/x", &[2, 0], &[0u8; 48]).is_ok(), "edge chunk");
        assert!(w.chunk("g/x", &[3, 0], &[0u8; 48]).is_err(), "outside");
        assert!(w.chunk("g/x", &[0, 0], &[0u8; 40]).is_err(), "short");
        let root = w.finish().unwrap();
        let z: Value =
            serde_json::from_str(&std::fs::read_to_string(root.join(".zmetadata")).unwrap())
                .unwrap();
        assert_eq!(z["metadata"]["g/x/.zarray"]["dtype"], "<f8");
        assert_eq!(
            z["metadata"]["g/x/.zattrs"]["_ARRAY_DIMENSIONS"],
            json!(["a", "b"])
        );
        assert!(root.join("g/x/2.0").is_file());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn publish_replaces_a_store_and_never_a_folder_of_other_files() {
        let d = temp("publish");
        let dest = d.join("run.zarr");
        for k in 0..2 {
            let tmp = temporary_beside(&dest);
            let mut w = StoreWriter::create(&tmp).unwrap();
            w.root_attrs(json!({"k": k})).unwrap();
            publish(&w.finish().unwrap(), &dest).unwrap();
            let a = std::fs::read_to_string(dest.join(".zattrs")).unwrap();
            assert!(a.contains(&format!("\"k\": {k}")), "{a}");
        }
        let names: Vec<_> = std::fs::read_dir(&d).unwrap().flatten().collect();
        assert_eq!(names.len(), 1, "no temporaries left");
        let other = d.join("other");
        std::fs::create_dir(&other).unwrap();
        std::fs::write(other.join("notes.txt"), "mine").unwrap();
        let tmp = temporary_beside(&other);
        let w = StoreWriter::create(&tmp).unwrap();
        let e = publish(&w.finish().unwrap(), &other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a Zarr store"), "{e}");
        assert!(other.join("notes.txt").is_file());
        remove(&dest).unwrap();
        remove_temporaries(&other).unwrap();
        assert!(!dest.exists() && !tmp.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
