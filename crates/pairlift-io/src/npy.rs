//! NumPy files: `.npy` (one array) and `.npz` (a zip of `.npy` members), written so that
//! `numpy.load` reads them, and read back (for round trips and `pairlift convert`).
//!
//! Pose-pairs are float32 `[N, 34, 3]` in metres (SPEC 1). An `.npz` holds `pairs` (that array),
//! `joint_names` (`<U10`, the 17 SPEC names) and `parents` (`<i8`, -1 for the root).
//!
//! The zip is written by hand with stored (uncompressed) members, as `numpy.savez` writes them;
//! the reader also takes deflated members (`numpy.savez_compressed`). The `zip` crate was not
//! used: with `default-features = false` and `deflate` it still pulls in zopfli and switches
//! flate2 to zlib-rs, for a format whose stored form is four fixed records and a CRC-32 (flate2,
//! already a dependency, has both the CRC and the inflater).
//!
//! Hostile input never makes the reader panic or allocate more than the input's own size: every
//! count in a header (array shape, zip sizes) is checked against the bytes actually there first,
//! and inflation stops at the member's declared size.

use crate::json::{FormatError, invalid as bad, write_atomic};
use pairlift_core::skeleton::{NAMES, NJ, NJ2, PARENT, PosePair};
use std::io::Read;
use std::path::Path;

/// Longest `.npy` header accepted, in bytes (numpy's own limit is 10,000 for untrusted files).
const MAX_HEADER: usize = 10_000;

/// The elements of an array read from a `.npy`.
#[derive(Clone, Debug, PartialEq)]
pub enum NpyData {
    /// Floating-point or integer elements, converted to f64.
    Numbers(Vec<f64>),
    /// Unicode strings (`<U`n).
    Strings(Vec<String>),
}

/// One array: its shape (C order) and elements.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// The shape, outermost first.
    pub shape: Vec<usize>,
    /// The elements in C order.
    pub data: NpyData,
}

/// A `.npy` v1.0 file of `descr` elements of the given shape; `data` is their bytes.
fn npy_with(descr: &str, shape: &[usize], data: &[u8]) -> Vec<u8> {
    let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    let mut out = header(descr, &shape);
    out.extend_from_slice(data);
    out
}

/// The `.npy` v1.0 header of `descr` elements of the given shape, padded with spaces to a
/// multiple of 64 bytes (the one header writer: files here and the run folder's samples.npy).
pub fn header(descr: &str, shape: &[u64]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Magic (6) + version (2) + length (2) + dict + '\n' is padded to a multiple of 64.
    let total = (10 + dict.len() + 1).div_ceil(64) * 64;
    dict.extend(std::iter::repeat_n(' ', total - 10 - dict.len() - 1));
    dict.push('\n');
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out
}

/// The `.npy` bytes of pose-pairs: float32 `[N, 34, 3]`, metres.
pub fn pairs_npy(pairs: &[PosePair]) -> Vec<u8> {
    let mut data = Vec::with_capacity(pairs.len() * NJ2 * 12);
    for p in pairs {
        for j in &p.0 {
            for c in j.to_array() {
                data.extend_from_slice(&(c as f32).to_le_bytes());
            }
        }
    }
    npy_with("<f4", &[pairs.len(), NJ2, 3], &data)
}

/// The `.npz` bytes of pose-pairs: `pairs`, `joint_names` and `parents` (see the module doc).
pub fn pairs_npz(pairs: &[PosePair]) -> Result<Vec<u8>, String> {
    let mut names = Vec::with_capacity(NJ * 40);
    for n in NAMES {
        let mut chars: Vec<char> = n.chars().collect();
        chars.resize(10, '\0');
        for c in chars {
            names.extend_from_slice(&(c as u32).to_le_bytes());
        }
    }
    let parents: Vec<u8> = PARENT
        .iter()
        .flat_map(|p| p.map_or(-1i64, |p| p as i64).to_le_bytes())
        .collect();
    zip_stored(&[
        ("pairs.npy", pairs_npy(pairs)),
        ("joint_names.npy", npy_with("<U10", &[NJ], &names)),
        ("parents.npy", npy_with("<i8", &[NJ], &parents)),
    ])
}

/// Writes pose-pairs as `.npy` (whole or not at all).
pub fn write_pairs_npy(path: &Path, pairs: &[PosePair]) -> Result<(), FormatError> {
    write_atomic(path, &pairs_npy(pairs))
}

/// Writes pose-pairs as `.npz` (whole or not at all).
pub fn write_pairs_npz(path: &Path, pairs: &[PosePair]) -> Result<(), FormatError> {
    let bytes = pairs_npz(pairs).map_err(|e| bad(path, "zip", e))?;
    write_atomic(path, &bytes)
}

/// A zip archive of stored members; refuses what would need zip64 (4 GiB or more).
fn zip_stored(members: &[(&str, Vec<u8>)]) -> Result<Vec<u8>, String> {
    const DOS_DATE: u16 = (1 << 5) | 1; // 1980-01-01
    let mut out = Vec::new();
    let mut central = Vec::new();
    for (name, data) in members {
        let size = u32::try_from(data.len())
            .ok()
            .filter(|&s| s < u32::MAX)
            .ok_or_else(|| format!("{name} is 4 GiB or more; write .npy instead"))?;
        let offset = u32::try_from(out.len())
            .map_err(|_| "the archive would reach 4 GiB; write .npy instead".to_string())?;
        let mut crc = flate2::Crc::new();
        crc.update(data);
        let crc = crc.sum();
        let common = |v: &mut Vec<u8>| {
            v.extend_from_slice(&20u16.to_le_bytes()); // version needed
            v.extend_from_slice(&0u16.to_le_bytes()); // flags
            v.extend_from_slice(&0u16.to_le_bytes()); // method: stored
            v.extend_from_slice(&0u16.to_le_bytes()); // time
            v.extend_from_slice(&DOS_DATE.to_le_bytes());
            v.extend_from_slice(&crc.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&size.to_le_bytes());
            v.extend_from_slice(&(name.len() as u16).to_le_bytes());
            v.extend_from_slice(&0u16.to_le_bytes()); // extra length
        };
        out.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(data);
        central.extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        central.extend_from_slice(&20u16.to_le_bytes()); // version made by
        common(&mut central);
        central.extend_from_slice(&[0; 6]); // comment length, disk, internal attributes
        central.extend_from_slice(&0u32.to_le_bytes()); // external attributes
        central.extend_from_slice(&offset.to_le_bytes());
        central.extend_from_slice(name.as_bytes());
    }
    let cd_offset = u32::try_from(out.len())
        .map_err(|_| "the archive would reach 4 GiB; write .npy instead".to_string())?;
    let n = members.len() as u16;
    out.extend_from_slice(&central);
    out.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
    out.extend_from_slice(&[0; 4]); // disk numbers
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&n.to_le_bytes());
    out.extend_from_slice(&(central.len() as u32).to_le_bytes());
    out.extend_from_slice(&cd_offset.to_le_bytes());
    out.extend_from_slice(&0u16.to_le_bytes()); // comment length
    Ok(out)
}

/// The value text of `key` in a `.npy` header dict, up to the next top-level comma or brace.
fn dict_value<'a>(dict: &'a str, key: &str) -> Option<&'a str> {
    let k = dict.find(&format!("'{key}'"))?;
    let rest = dict[k + key.len() + 2..].trim_start().strip_prefix(':')?;
    let rest = rest.trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find([',', '}'])?
    };
    Some(rest[..end].trim())
}

/// Parses a `.npy` file's bytes; `path` only names the file in errors.
pub fn parse_npy(bytes: &[u8], path: &Path) -> Result<NpyArray, FormatError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad(path, "byte 0", "not a .npy file (no \\x93NUMPY magic)"));
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => {
            return Err(bad(
                path,
                "byte 6",
                format!("unsupported .npy version {v}.{}", bytes[7]),
            ));
        }
    };
    if len > MAX_HEADER || start + len > bytes.len() {
        return Err(bad(
            path,
            "header",
            format!(
                "header length {len} is beyond the file's {} bytes or the {MAX_HEADER}-byte limit",
                bytes.len()
            ),
        ));
    }
    let dict = std::str::from_utf8(&bytes[start..start + len])
        .map_err(|_| bad(path, "header", "the header is not text"))?;
    let field = |key: &str| {
        dict_value(dict, key).ok_or_else(|| bad(path, "header", format!("no '{key}' in {dict:?}")))
    };
    let descr = field("descr")?.trim_matches(['\'', '"']);
    if field("fortran_order")? != "False" {
        return Err(bad(
            path,
            "header",
            "Fortran-order arrays are not supported",
        ));
    }
    let shape_text = field("shape")?;
    let inner = shape_text
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| bad(path, "header", format!("shape {shape_text} is not a tuple")))?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|_| {
            bad(
                path,
                "header",
                format!("shape {shape_text} is not a list of sizes"),
            )
        })?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| bad(path, "header", format!("shape {shape_text} overflows")))?;
    let (kind, width) = descr.split_at(descr.len().min(2));
    let width: usize = width
        .parse()
        .map_err(|_| bad(path, "header", format!("dtype {descr:?} is not supported")))?;
    let supported = matches!(
        (kind, width),
        ("<f" | ">f", 4 | 8) | ("<i", 4 | 8) | ("<U", 1..)
    );
    if !supported {
        return Err(bad(
            path,
            "header",
            format!("dtype {descr:?} is not supported (<f4, <f8, >f4, >f8, <i4, <i8, <U)"),
        ));
    }
    let item = if kind == "<U" { 4 * width } else { width };
    let body = &bytes[start + len..];
    if count.checked_mul(item) != Some(body.len()) {
        return Err(bad(
            path,
            "data",
            format!(
                "shape {shape_text} of {descr} needs {} bytes after the header, the file has {}",
                count
                    .checked_mul(item)
                    .map_or("more than 2^64".to_string(), |n| n.to_string()),
                body.len()
            ),
        ));
    }
    let chunks = body.chunks_exact(item.max(1));
    let data = match (kind, width) {
        ("<f" | ">f", 4) => NpyData::Numbers(
            chunks
                .map(|c| {
                    let b = [c[0], c[1], c[2], c[3]];
                    f64::from(if kind == "<f" {
                        f32::from_le_bytes(b)
                    } else {
                        f32::from_be_bytes(b)
                    })
                })
                .collect(),
        ),
        ("<f" | ">f", 8) => NpyData::Numbers(
            chunks
                .map(|c| {
                    let b: [u8; 8] = c.try_into().expect("chunks of 8");
                    if kind == "<f" {
                        f64::from_le_bytes(b)
                    } else {
                        f64::from_be_bytes(b)
                    }
                })
                .collect(),
        ),
        ("<i", 8) => NpyData::Numbers(
            chunks
                .map(|c| i64::from_le_bytes(c.try_into().expect("chunks of 8")) as f64)
                .collect(),
        ),
        ("<i", 4) => NpyData::Numbers(
            chunks
                .map(|c| f64::from(i32::from_le_bytes(c.try_into().expect("chunks of 4"))))
                .collect(),
        ),
        _ if kind == "<U" => NpyData::Strings(
            chunks
                .map(|c| {
                    c.chunks_exact(4)
                        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .take_while(|&u| u != 0)
                        .map(|u| char::from_u32(u).unwrap_or('\u{fffd}'))
                        .collect()
                })
                .collect(),
        ),
        _ => unreachable!("dtype checked above"),
    };
    Ok(NpyArray { shape, data })
}

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(b.get(at..at + 2)?.try_into().ok()?))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// Parses a `.npz` file's bytes: each `.npy` member by name (without `.npy`), in archive order.
pub fn parse_npz(bytes: &[u8], path: &Path) -> Result<Vec<(String, NpyArray)>, FormatError> {
    let zip = |at: String, what: &str| bad(path, at, what.to_string());
    // The end record is in the last 22 + 65535 bytes (a comment may follow it).
    let lo = bytes.len().saturating_sub(22 + 65_535);
    let eocd = (lo..bytes.len().saturating_sub(21))
        .rev()
        .find(|&i| u32_at(bytes, i) == Some(0x0605_4b50))
        .ok_or_else(|| {
            zip(
                "end".into(),
                "not a zip archive (no end-of-directory record)",
            )
        })?;
    let n = u16_at(bytes, eocd + 10).unwrap_or(0) as usize;
    let mut at = u32_at(bytes, eocd + 16).unwrap_or(u32::MAX) as usize;
    if n == 0xffff || at == u32::MAX as usize {
        return Err(zip(
            format!("byte {eocd}"),
            "zip64 archives are not supported",
        ));
    }
    let mut out = Vec::new();
    let mut stored_total = 0usize;
    for k in 0..n {
        let place = format!("directory entry {k} (byte {at})");
        if u32_at(bytes, at) != Some(0x0201_4b50) {
            return Err(zip(place, "not a central directory record"));
        }
        let field = |off: usize| u32_at(bytes, at + off).unwrap_or(0) as usize;
        let method = u16_at(bytes, at + 10).unwrap_or(0);
        let crc = u32_at(bytes, at + 16).unwrap_or(0);
        let (csize, usize_) = (field(20), field(24));
        let name_len = u16_at(bytes, at + 28).unwrap_or(0) as usize;
        let skip = name_len
            + u16_at(bytes, at + 30).unwrap_or(0) as usize
            + u16_at(bytes, at + 32).unwrap_or(0) as usize;
        let local = field(42);
        let name = bytes
            .get(at + 46..at + 46 + name_len)
            .map(|b| String::from_utf8_lossy(b).into_owned())
            .ok_or_else(|| zip(place.clone(), "the entry runs past the end of the file"))?;
        at += 46 + skip;
        let place = format!("member {name:?}");
        if u32_at(bytes, local) != Some(0x0403_4b50) {
            return Err(zip(place, "its local header is missing"));
        }
        let data_at = local
            + 30
            + u16_at(bytes, local + 26).unwrap_or(0) as usize
            + u16_at(bytes, local + 28).unwrap_or(0) as usize;
        let raw = bytes
            .get(data_at..data_at.saturating_add(csize))
            .ok_or_else(|| zip(place.clone(), "its data run past the end of the file"))?;
        // Members that overlap could make a small file copy itself many times over.
        stored_total += csize;
        if stored_total > bytes.len() {
            return Err(zip(
                place,
                "members overlap: their sizes add up to more than the file",
            ));
        }
        let data = match method {
            0 => raw.to_vec(),
            // Deflate expands at most 1032-fold: a larger declared size is a lie.
            8 if usize_ > csize.saturating_mul(1032) + 64 => {
                return Err(zip(place, "its declared size is impossible for deflate"));
            }
            8 => {
                let mut d = Vec::with_capacity(usize_.min(raw.len().saturating_mul(8)));
                flate2::read::DeflateDecoder::new(raw)
                    .take(usize_ as u64 + 1)
                    .read_to_end(&mut d)
                    .map_err(|e| zip(place.clone(), &format!("cannot inflate: {e}")))?;
                d
            }
            m => {
                return Err(zip(
                    place,
                    &format!("compression method {m} is not supported (stored or deflate)"),
                ));
            }
        };
        if data.len() != usize_ {
            return Err(zip(place, "its size differs from the directory's"));
        }
        let mut c = flate2::Crc::new();
        c.update(&data);
        if c.sum() != crc {
            return Err(zip(place, "CRC-32 mismatch: the member is corrupt"));
        }
        let stem = name.strip_suffix(".npy").unwrap_or(&name).to_string();
        let member = path.join(&name);
        let arr = parse_npy(&data, &member)?;
        out.push((stem, arr));
    }
    Ok(out)
}

/// Pose-pairs from a float `[N, 34, 3]` array; values must be finite.
pub fn pairs_from_array(arr: &NpyArray, path: &Path) -> Result<Vec<PosePair>, FormatError> {
    let NpyData::Numbers(v) = &arr.data else {
        return Err(bad(
            path,
            "data",
            "pose-pairs must be numbers, found strings",
        ));
    };
    if arr.shape.len() != 3 || arr.shape[1] != NJ2 || arr.shape[2] != 3 {
        return Err(bad(
            path,
            "shape",
            format!("pose-pairs must be [N, 34, 3], found {:?}", arr.shape),
        ));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        let (p, j, c) = (i / (NJ2 * 3), i / 3 % NJ2, i % 3);
        return Err(bad(
            path,
            format!("pair {p}, joint {j}, coordinate {c}"),
            "not a finite number",
        ));
    }
    Ok(v.chunks_exact(NJ2 * 3)
        .map(|c| {
            PosePair::from_rows(&std::array::from_fn(|j| {
                [c[3 * j], c[3 * j + 1], c[3 * j + 2]]
            }))
        })
        .collect())
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, FormatError> {
    std::fs::read(path).map_err(|e| FormatError::Io {
        path: path.into(),
        err: e,
    })
}

/// Reads pose-pairs from a `.npy` file of shape `[N, 34, 3]`.
pub fn read_pairs_npy(path: &Path) -> Result<Vec<PosePair>, FormatError> {
    pairs_from_array(&parse_npy(&read_bytes(path)?, path)?, path)
}

/// Reads pose-pairs from the `pairs` member of a `.npz` file.
pub fn read_pairs_npz(path: &Path) -> Result<Vec<PosePair>, FormatError> {
    let members = parse_npz(&read_bytes(path)?, path)?;
    let (_, arr) = members
        .iter()
        .find(|(n, _)| n == "pairs")
        .ok_or_else(|| bad(path, "archive", "no `pairs` member"))?;
    pairs_from_array(arr, &path.join("pairs.npy"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn pairs(n: usize) -> Vec<PosePair> {
        (0..n)
            .map(|k| {
                PosePair::from_rows(&std::array::from_fn(|j| {
                    [k as f64 * 0.5, j as f64 * 0.25, -0.125 * j as f64]
                }))
            })
            .collect()
    }

    fn p() -> &'static Path {
        Path::new("x.npy")
    }

    #[test]
    fn npy_round_trips_and_header_is_aligned() {
        let ps = pairs(3);
        let b = pairs_npy(&ps);
        let hlen = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hlen) % 64, 0);
        assert_eq!(b.len(), 10 + hlen + 3 * 34 * 3 * 4);
        let a = parse_npy(&b, p()).unwrap();
        assert_eq!(a.shape, vec![3, 34, 3]);
        assert_eq!(pairs_from_array(&a, p()).unwrap(), ps);
        let empty = parse_npy(&pairs_npy(&[]), p()).unwrap();
        assert_eq!(empty.shape, vec![0, 34, 3]);
    }

    #[test]
    fn npz_round_trips() {
        let ps = pairs(2);
        let z = pairs_npz(&ps).unwrap();
        let m = parse_npz(&z, Path::new("x.npz")).unwrap();
        let names: Vec<&str> = m.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["pairs", "joint_names", "parents"]);
        assert_eq!(pairs_from_array(&m[0].1, p()).unwrap(), ps);
        assert_eq!(
            m[1].1.data,
            NpyData::Strings(NAMES.iter().map(|s| s.to_string()).collect())
        );
        let NpyData::Numbers(par) = &m[2].1.data else {
            panic!()
        };
        assert_eq!(par[0], -1.0);
        assert_eq!(par[16], 15.0);
    }

    #[test]
    fn deflated_members_are_read() {
        // A member deflated by hand, with its directory patched to method 8.
        let inner = pairs_npy(&pairs(1));
        let mut enc = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::best());
        std::io::Write::write_all(&mut enc, &inner).unwrap();
        let def = enc.finish().unwrap();
        let mut z = zip_stored(&[("pairs.npy", def.clone())]).unwrap();
        let mut c = flate2::Crc::new();
        c.update(&inner);
        let cd = z.len() - 22 - 46 - 9;
        for base in [0usize, cd] {
            let o = if base == 0 { 0 } else { base + 2 };
            z[o + 8..o + 10].copy_from_slice(&8u16.to_le_bytes());
            z[o + 14..o + 18].copy_from_slice(&c.sum().to_le_bytes());
            z[o + 22..o + 26].copy_from_slice(&(inner.len() as u32).to_le_bytes());
        }
        let m = parse_npz(&z, Path::new("c.npz")).unwrap();
        assert_eq!(pairs_from_array(&m[0].1, p()).unwrap(), pairs(1));
    }

    /// `b` with the first `from` replaced by `to` (headers are ASCII after the magic).
    fn edit(b: &[u8], from: &str, to: &str) -> Vec<u8> {
        let i = b
            .windows(from.len())
            .position(|w| w == from.as_bytes())
            .unwrap();
        [&b[..i], to.as_bytes(), &b[i + from.len()..]].concat()
    }

    fn err(b: &[u8]) -> String {
        parse_npy(b, p()).unwrap_err().to_string()
    }

    #[test]
    fn bad_npy_is_refused_with_its_place() {
        assert_eq!(
            err(b"hello"),
            "x.npy: byte 0: not a .npy file (no \\x93NUMPY magic)"
        );
        let good = pairs_npy(&pairs(1));
        let huge = edit(&good, "(1, 34, 3)", "(4000000000, 34, 3)");
        let e = err(&huge);
        assert!(
            e.starts_with(
                "x.npy: data: shape (4000000000, 34, 3) of <f4 needs 1632000000000 bytes"
            ),
            "{e}"
        );
        let over = edit(&good, "(1, 34, 3)", "(99999999999, 99999999999, 3)");
        assert!(err(&over).contains("overflows"), "{}", err(&over));
        let f = edit(&good, "'fortran_order': False", "'fortran_order': True");
        assert!(err(&f).contains("Fortran"));
        let d = edit(&good, "<f4", "<c8");
        assert!(
            err(&d).contains("dtype \"<c8\" is not supported"),
            "{}",
            err(&d)
        );
        let mut long = good.clone();
        long[8..10].copy_from_slice(&60000u16.to_le_bytes());
        assert!(err(&long).contains("header length 60000"));
        assert!(
            err(&good[..good.len() - 1])
                .contains("needs 408 bytes after the header, the file has 407")
        );
        let a = parse_npy(&good, p()).unwrap();
        let wrong = NpyArray {
            shape: vec![2, 17, 3],
            ..a.clone()
        };
        let e = pairs_from_array(&wrong, p()).unwrap_err().to_string();
        assert_eq!(
            e,
            "x.npy: shape: pose-pairs must be [N, 34, 3], found [2, 17, 3]"
        );
        let mut nan = a;
        if let NpyData::Numbers(v) = &mut nan.data {
            v[3 * 20 + 1] = f64::NAN;
        }
        let e = pairs_from_array(&nan, p()).unwrap_err().to_string();
        assert_eq!(
            e,
            "x.npy: pair 0, joint 20, coordinate 1: not a finite number"
        );
    }

    #[test]
    fn bad_npz_is_refused_with_its_place() {
        let q = Path::new("x.npz");
        let z = pairs_npz(&pairs(1)).unwrap();
        let e = parse_npz(b"PK", q).unwrap_err().to_string();
        assert!(e.contains("not a zip archive"), "{e}");
        let mut c = z.clone();
        c[200] ^= 0xff;
        let e = parse_npz(&c, q).unwrap_err().to_string();
        assert!(e.contains("member \"pairs.npy\": CRC-32 mismatch"), "{e}");
        let cut = &z[..z.len() - 30];
        assert!(parse_npz(cut, q).is_err());
        // A directory claiming a 4 GB member: refused without allocating it.
        let mut big = z.clone();
        let cd = u32_at(&big, big.len() - 6).unwrap() as usize;
        big[cd + 20..cd + 28].copy_from_slice(&[0xfe, 0xff, 0xff, 0xff, 0xfe, 0xff, 0xff, 0xff]);
        let e = parse_npz(&big, q).unwrap_err().to_string();
        assert!(e.contains("run past the end of the file"), "{e}");
    }

    proptest! {
        #[test]
        fn npy_never_panics_on_bytes(b in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = parse_npy(&b, p());
        }

        #[test]
        fn npy_never_panics_on_mutations(edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
            let mut b = pairs_npy(&pairs(1));
            for (at, v) in edits {
                let i = at % b.len();
                if v % 5 == 0 { b.truncate(i.max(1)); } else { b[i] = v; }
            }
            if let Ok(a) = parse_npy(&b, p()) {
                let _ = pairs_from_array(&a, p());
            }
        }

        #[test]
        fn npz_never_panics_on_mutations(edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
            let mut b = pairs_npz(&pairs(1)).unwrap();
            for (at, v) in edits {
                let i = at % b.len();
                if v % 7 == 0 { b.truncate(i.max(1)); } else { b[i] = v; }
            }
            let _ = parse_npz(&b, Path::new("x.npz"));
        }

        #[test]
        fn npz_never_panics_on_bytes(b in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = parse_npz(&b, Path::new("x.npz"));
        }
    }
}
