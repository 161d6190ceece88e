//! A reader for MATLAB Level-5 MAT-files (the format of `save -v7` and earlier), enough for
//! the Akhter & Black joint-angle model: zlib-compressed variables, numeric arrays of any
//! rank, logical, char, cell and struct arrays.
//!
//! Why hand-written, measured on the model's four files (both model versions, staticPose.mat,
//! testPose.mat; each crate's values compared with this reader's, NaN for NaN): `matfile` 0.5.0
//! (25 dependencies) reads the numeric arrays (`jmp`, `edges`, `chlds`, `prnts`, `a`, `di`, the
//! poses) and silently leaves out the cell arrays `angleSprd`, `sepPlane`, `E2` and `bounds`, and
//! a truncated file parses without error with fewer arrays; `mat5` 0.1.0 (6 dependencies) refuses
//! the model, "unsupported array class 1 (only dense and sparse real arrays)"; `matrw` 0.1.4 (30
//! dependencies) reads every variable of both model versions and of the pose files, the same
//! values as this reader (the 121x61x121x61 logical grid too), but panics on a truncated or
//! corrupt file (`unwrap` of the inflate result in its compressed_array.rs, for any cut of the
//! model after the 128-byte header) instead of returning an error. So this reader stays for its
//! errors on bad input; matrw reads the model and would replace it once it errs instead of
//! panicking. `matio-rs` binds the C library matio, not tried.
//!
//! Hostile input gives a [`MatError`] naming the byte offset, never a panic: every length is
//! checked against the bytes present, array sizes are checked for overflow and against the
//! data actually stored, the inflated size of compressed elements and the number of values
//! produced are capped ([`Limits`]), and so is the nesting depth of cells and structs.
//!
//! Not supported (read as [`MatValue::Unsupported`], so other variables still load): sparse
//! arrays, objects, function handles and opaque classes (MATLAB strings, tables). v7.3 files
//! are HDF5, a different container, and are refused. 64-bit integers above 2^53 lose
//! precision in the conversion to f64.

use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

use flate2::read::ZlibDecoder;

const HEADER_LEN: usize = 128;

// Data types of elements (the MAT-file format reference, table 1-1).
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

// Array classes (table 1-3).
const MX_CELL: u8 = 1;
const MX_STRUCT: u8 = 2;
const MX_CHAR: u8 = 4;

const FLAG_COMPLEX: u32 = 0x0800;
const FLAG_LOGICAL: u32 = 0x0200;

/// Caps that keep hostile files from exhausting memory or the stack.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Total bytes inflated from all compressed elements of a file.
    pub max_inflated: usize,
    /// Total numeric values (f64, 8 bytes each) produced for a file.
    pub max_values: usize,
    /// Deepest nesting of cells and structs.
    pub max_depth: usize,
}

impl Default for Limits {
    /// 256 MiB inflated, 2^27 values (1 GiB of f64), depth 64.
    fn default() -> Self {
        Limits {
            max_inflated: 256 << 20,
            max_values: 1 << 27,
            max_depth: 64,
        }
    }
}

/// Where in a file something went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Loc {
    /// A byte offset in the file.
    File(usize),
    /// A byte offset in the data inflated from the compressed element whose tag is at `element`.
    Inflated {
        /// Byte offset in the file of the compressed element's tag.
        element: usize,
        /// Byte offset in the inflated data.
        offset: usize,
    },
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Loc::File(o) => write!(f, "byte {o}"),
            Loc::Inflated { element, offset } => write!(
                f,
                "byte {offset} of the data inflated from the compressed element at byte {element}"
            ),
        }
    }
}

/// Why a MAT-file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum MatError {
    /// The file could not be read from disk.
    #[error("cannot read {}: {err}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        err: std::io::Error,
    },
    /// A parse error in a named file.
    #[error("{}: {err}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// The parse error, located in it.
        err: Box<MatError>,
    },
    /// The bytes break the format.
    #[error("{at}: {what}")]
    Malformed {
        /// Where.
        at: Loc,
        /// What is wrong.
        what: String,
    },
    /// Valid MAT data this reader does not handle.
    #[error("{at}: unsupported: {what}")]
    Unsupported {
        /// Where.
        at: Loc,
        /// What it is.
        what: String,
    },
    /// A [`Limits`] cap was reached.
    #[error("{at}: {what} exceeds the limit of {limit}")]
    TooLarge {
        /// Where the cap was reached.
        at: Loc,
        /// What was too large, e.g. "the number of values in the file".
        what: &'static str,
        /// The cap of [`Limits`] it exceeded.
        limit: usize,
    },
}

/// The numeric class an array was stored as (its values are converted to f64).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NumClass {
    /// IEEE double (`mxDOUBLE_CLASS`).
    Double,
    /// IEEE single (`mxSINGLE_CLASS`).
    Single,
    /// Signed 8-bit integer (`mxINT8_CLASS`).
    Int8,
    /// Unsigned 8-bit integer (`mxUINT8_CLASS`).
    UInt8,
    /// Signed 16-bit integer (`mxINT16_CLASS`).
    Int16,
    /// Unsigned 16-bit integer (`mxUINT16_CLASS`).
    UInt16,
    /// Signed 32-bit integer (`mxINT32_CLASS`).
    Int32,
    /// Unsigned 32-bit integer (`mxUINT32_CLASS`).
    UInt32,
    /// Signed 64-bit integer (`mxINT64_CLASS`; values past 2^53 lose precision in f64).
    Int64,
    /// Unsigned 64-bit integer (`mxUINT64_CLASS`; values past 2^53 lose precision in f64).
    UInt64,
    /// A logical array (stored as uint8 with the logical flag); values are 0 or 1.
    Logical,
}

impl NumClass {
    fn from_class(class: u8) -> Option<NumClass> {
        Some(match class {
            6 => NumClass::Double,
            7 => NumClass::Single,
            8 => NumClass::Int8,
            9 => NumClass::UInt8,
            10 => NumClass::Int16,
            11 => NumClass::UInt16,
            12 => NumClass::Int32,
            13 => NumClass::UInt32,
            14 => NumClass::Int64,
            15 => NumClass::UInt64,
            _ => return None,
        })
    }
}

/// One MATLAB value. Arrays are column-major (first index fastest), as MATLAB stores them.
#[derive(Clone, Debug, PartialEq)]
pub enum MatValue {
    /// A numeric or logical array; `imag` holds the imaginary parts of a complex array.
    Numeric {
        /// Its storage class.
        class: NumClass,
        /// Dimensions, as the file gives them.
        dims: Vec<usize>,
        /// The real parts, column-major, converted to f64.
        data: Vec<f64>,
        /// The imaginary parts of a complex array, same layout.
        imag: Option<Vec<f64>>,
    },
    /// A char array; the rows of a multi-row array are joined with `'\n'`.
    Char(String),
    /// A cell array, items column-major.
    Cell {
        /// Dimensions of the cell array.
        dims: Vec<usize>,
        /// The cells, column-major.
        items: Vec<MatValue>,
    },
    /// A struct array: `values[e * fields.len() + f]` is field `f` of element `e` (column-major).
    Struct {
        /// Dimensions of the struct array.
        dims: Vec<usize>,
        /// The field names, in file order.
        fields: Vec<String>,
        /// The field values, element-major (see above).
        values: Vec<MatValue>,
    },
    /// A class this reader skips (sparse, object, function handle, opaque), by MATLAB class number.
    Unsupported {
        /// MATLAB's class number (e.g. 5 sparse, 16 object).
        class: u8,
    },
}

impl MatValue {
    /// The dimensions of a numeric, cell or struct array.
    pub fn dims(&self) -> Option<&[usize]> {
        match self {
            MatValue::Numeric { dims, .. }
            | MatValue::Cell { dims, .. }
            | MatValue::Struct { dims, .. } => Some(dims),
            _ => None,
        }
    }

    /// The dimensions and real values of a numeric array.
    pub fn as_numeric(&self) -> Option<(&[usize], &[f64])> {
        match self {
            MatValue::Numeric { dims, data, .. } => Some((dims, data)),
            _ => None,
        }
    }

    /// The only value of a 1x1 numeric array.
    pub fn scalar(&self) -> Option<f64> {
        match self.as_numeric() {
            Some((_, [x])) => Some(*x),
            _ => None,
        }
    }

    /// The dimensions and items of a cell array.
    pub fn as_cell(&self) -> Option<(&[usize], &[MatValue])> {
        match self {
            MatValue::Cell { dims, items } => Some((dims, items)),
            _ => None,
        }
    }

    /// The text of a char array.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            MatValue::Char(s) => Some(s),
            _ => None,
        }
    }

    /// Field `name` of element `elem` of a struct array.
    pub fn field(&self, elem: usize, name: &str) -> Option<&MatValue> {
        match self {
            MatValue::Struct { fields, values, .. } => {
                let f = fields.iter().position(|n| n == name)?;
                values.get(elem.checked_mul(fields.len())?.checked_add(f)?)
            }
            _ => None,
        }
    }
}

/// The variables of a MAT-file, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct MatFile {
    /// The descriptive text of the header (e.g. "MATLAB 5.0 MAT-file, Platform: ...").
    pub header: String,
    /// Whether the file is big-endian ("MI").
    pub big_endian: bool,
    /// The variables as (name, value).
    pub vars: Vec<(String, MatValue)>,
}

impl MatFile {
    /// The variable called `name`, if present.
    pub fn get(&self, name: &str) -> Option<&MatValue> {
        self.vars.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    /// The variable names, in file order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.vars.iter().map(|(n, _)| n.as_str())
    }
}

/// Reads and parses a MAT-file with the default [`Limits`].
pub fn read(path: impl AsRef<Path>) -> Result<MatFile, MatError> {
    let path = path.as_ref();
    let bytes = std::fs::read(path).map_err(|err| MatError::Io {
        path: path.to_path_buf(),
        err,
    })?;
    parse(&bytes).map_err(|e| MatError::InFile {
        path: path.to_path_buf(),
        err: Box::new(e),
    })
}

/// Parses the bytes of a MAT-file with the default [`Limits`].
pub fn parse(bytes: &[u8]) -> Result<MatFile, MatError> {
    parse_with_limits(bytes, Limits::default())
}

/// Parses the bytes of a MAT-file under the given caps.
pub fn parse_with_limits(bytes: &[u8], limits: Limits) -> Result<MatFile, MatError> {
    if bytes.len() < HEADER_LEN {
        return Err(MatError::Malformed {
            at: Loc::File(bytes.len()),
            what: format!(
                "file of {} bytes is shorter than the 128-byte header",
                bytes.len()
            ),
        });
    }
    let big = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        _ => {
            return Err(MatError::Malformed {
                at: Loc::File(126),
                what: "no endian indicator (\"IM\" or \"MI\"): not a Level-5 MAT-file".into(),
            });
        }
    };
    let version = if big {
        u16::from_be_bytes([bytes[124], bytes[125]])
    } else {
        u16::from_le_bytes([bytes[124], bytes[125]])
    };
    if version == 0x0200 {
        return Err(MatError::Unsupported {
            at: Loc::File(124),
            what: "a v7.3 MAT-file (HDF5); save with -v7 to read it here".into(),
        });
    }
    let header = String::from_utf8_lossy(&bytes[..116])
        .trim_end_matches(['\0', ' '])
        .to_string();

    let mut p = Parser {
        big,
        limits,
        inflated_left: limits.max_inflated,
        values_left: limits.max_values,
    };
    let mut vars = Vec::new();
    let mut cur = Cursor {
        buf: bytes,
        pos: HEADER_LEN,
        origin: 0,
        stream: Stream::File,
    };
    while cur.remaining() > 0 {
        if cur.remaining() < 8 && cur.rest().iter().all(|&b| b == 0) {
            break; // trailing padding
        }
        let el = cur.element(&p, false)?;
        match el.ty {
            MI_MATRIX => {
                cur.skip_padding(el.data.len());
                vars.push(p.matrix(&el, 0)?);
            }
            MI_COMPRESSED => {
                let inflated = p.inflate(&el)?;
                let mut inner = Cursor {
                    buf: &inflated,
                    pos: 0,
                    origin: 0,
                    stream: Stream::Inflated(el.at.offset()),
                };
                while inner.remaining() > 0 {
                    if inner.remaining() < 8 && inner.rest().iter().all(|&b| b == 0) {
                        break;
                    }
                    let m = inner.element(&p, true)?;
                    if m.ty != MI_MATRIX {
                        return Err(MatError::Malformed {
                            at: m.at,
                            what: format!(
                                "compressed data hold an element of type {}, not miMATRIX",
                                m.ty
                            ),
                        });
                    }
                    vars.push(p.matrix(&m, 0)?);
                }
            }
            t => {
                return Err(MatError::Malformed {
                    at: el.at,
                    what: format!(
                        "top-level element of type {t}; only miMATRIX (14) and \
                         miCOMPRESSED (15) may appear here"
                    ),
                });
            }
        }
    }
    Ok(MatFile {
        header,
        big_endian: big,
        vars,
    })
}

#[derive(Clone, Copy)]
enum Stream {
    File,
    Inflated(usize),
}

impl Loc {
    fn offset(&self) -> usize {
        match self {
            Loc::File(o) => *o,
            Loc::Inflated { offset, .. } => *offset,
        }
    }
}

/// A position in a byte slice, which starts at `origin` of its stream.
struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    origin: usize,
    stream: Stream,
}

/// One data element: its type, its data bytes, where its tag and data start.
struct Element<'a> {
    ty: u32,
    data: &'a [u8],
    at: Loc,
    data_at: Loc,
}

impl<'a> Element<'a> {
    /// The same bytes read as another type (UTF-16 text as uint16 code units).
    fn retyped(&self, ty: u32) -> Element<'a> {
        Element {
            ty,
            data: self.data,
            at: self.at,
            data_at: self.data_at,
        }
    }
}

impl<'a> Cursor<'a> {
    fn remaining(&self) -> usize {
        self.buf.len().saturating_sub(self.pos)
    }

    fn rest(&self) -> &'a [u8] {
        self.buf.get(self.pos..).unwrap_or(&[])
    }

    fn loc(&self, pos: usize) -> Loc {
        let offset = self.origin.saturating_add(pos);
        match self.stream {
            Stream::File => Loc::File(offset),
            Stream::Inflated(element) => Loc::Inflated { element, offset },
        }
    }

    /// A cursor over the data of `el`.
    fn over(el: &Element<'a>) -> Cursor<'a> {
        let (origin, stream) = match el.data_at {
            Loc::File(o) => (o, Stream::File),
            Loc::Inflated { element, offset } => (offset, Stream::Inflated(element)),
        };
        Cursor {
            buf: el.data,
            pos: 0,
            origin,
            stream,
        }
    }

    fn skip_padding(&mut self, n: usize) {
        let pad = (8 - n % 8) % 8;
        self.pos = self.pos.saturating_add(pad).min(self.buf.len());
    }

    /// Reads the next element; `pad` skips the padding to 8 bytes after its data.
    fn element(&mut self, p: &Parser, pad: bool) -> Result<Element<'a>, MatError> {
        let at = self.loc(self.pos);
        let rest = self.rest();
        if rest.len() < 8 {
            return Err(MatError::Malformed {
                at,
                what: format!(
                    "truncated element tag: 8 bytes needed, {} present",
                    rest.len()
                ),
            });
        }
        let w0 = p.u32(&rest[0..4]);
        if w0 >> 16 != 0 {
            // Small data element: type and length packed in the first word, data in the second.
            let ty = w0 & 0xffff;
            let n = (w0 >> 16) as usize;
            if n > 4 {
                return Err(MatError::Malformed {
                    at,
                    what: format!("small data element claims {n} bytes; at most 4 fit"),
                });
            }
            let data = &rest[4..4 + n];
            let data_at = self.loc(self.pos + 4);
            self.pos += 8;
            return Ok(Element {
                ty,
                data,
                at,
                data_at,
            });
        }
        let ty = w0;
        let n = p.u32(&rest[4..8]) as usize;
        if n > rest.len() - 8 {
            return Err(MatError::Malformed {
                at,
                what: format!(
                    "element of type {ty} claims {n} bytes but only {} remain",
                    rest.len() - 8
                ),
            });
        }
        let data = &rest[8..8 + n];
        let data_at = self.loc(self.pos + 8);
        self.pos += 8 + n;
        if pad {
            self.skip_padding(n);
        }
        Ok(Element {
            ty,
            data,
            at,
            data_at,
        })
    }
}

struct Parser {
    big: bool,
    limits: Limits,
    inflated_left: usize,
    values_left: usize,
}

fn elem_size(ty: u32) -> Option<usize> {
    Some(match ty {
        MI_INT8 | MI_UINT8 | MI_UTF8 => 1,
        MI_INT16 | MI_UINT16 | MI_UTF16 => 2,
        MI_INT32 | MI_UINT32 | MI_SINGLE | MI_UTF32 => 4,
        MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
        _ => return None,
    })
}

impl Parser {
    fn u32(&self, b: &[u8]) -> u32 {
        let a = [b[0], b[1], b[2], b[3]];
        if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    }

    fn inflate(&mut self, el: &Element<'_>) -> Result<Vec<u8>, MatError> {
        let cap = self.inflated_left;
        let mut out = Vec::new();
        let mut dec = ZlibDecoder::new(el.data).take(cap as u64 + 1);
        dec.read_to_end(&mut out).map_err(|e| MatError::Malformed {
            at: el.at,
            what: format!("bad zlib data in compressed element: {e}"),
        })?;
        if out.len() > cap {
            return Err(MatError::TooLarge {
                at: el.at,
                what: "the inflated size of the compressed elements",
                limit: self.limits.max_inflated,
            });
        }
        self.inflated_left -= out.len();
        Ok(out)
    }

    /// Numbers of any numeric element type, as f64.
    fn numbers(&mut self, el: &Element<'_>, what: &str) -> Result<Vec<f64>, MatError> {
        let Some(size) =
            elem_size(el.ty).filter(|_| !matches!(el.ty, MI_UTF8 | MI_UTF16 | MI_UTF32))
        else {
            return Err(MatError::Malformed {
                at: el.at,
                what: format!("{what}: element type {} is not numeric", el.ty),
            });
        };
        if !el.data.len().is_multiple_of(size) {
            return Err(MatError::Malformed {
                at: el.at,
                what: format!(
                    "{what}: {} bytes is not a whole number of {size}-byte values",
                    el.data.len()
                ),
            });
        }
        let n = el.data.len() / size;
        if n > self.values_left {
            return Err(MatError::TooLarge {
                at: el.at,
                what: "the number of values in the file",
                limit: self.limits.max_values,
            });
        }
        self.values_left -= n;
        let big = self.big;
        let mut out = Vec::with_capacity(n);
        for c in el.data.chunks_exact(size) {
            let v = match (el.ty, size) {
                (MI_INT8, _) => c[0] as i8 as f64,
                (MI_UINT8, _) => c[0] as f64,
                (_, 2) => {
                    let a = [c[0], c[1]];
                    let bits = if big {
                        u16::from_be_bytes(a)
                    } else {
                        u16::from_le_bytes(a)
                    };
                    if el.ty == MI_INT16 {
                        bits as i16 as f64
                    } else {
                        bits as f64
                    }
                }
                (_, 4) => {
                    let a = [c[0], c[1], c[2], c[3]];
                    let bits = if big {
                        u32::from_be_bytes(a)
                    } else {
                        u32::from_le_bytes(a)
                    };
                    match el.ty {
                        MI_INT32 => bits as i32 as f64,
                        MI_SINGLE => f32::from_bits(bits) as f64,
                        _ => bits as f64,
                    }
                }
                _ => {
                    let a = [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]];
                    let bits = if big {
                        u64::from_be_bytes(a)
                    } else {
                        u64::from_le_bytes(a)
                    };
                    match el.ty {
                        MI_DOUBLE => f64::from_bits(bits),
                        MI_INT64 => bits as i64 as f64,
                        _ => bits as f64,
                    }
                }
            };
            out.push(v);
        }
        Ok(out)
    }

    /// Parses the body of an miMATRIX element into (name, value).
    fn matrix(&mut self, el: &Element<'_>, depth: usize) -> Result<(String, MatValue), MatError> {
        if depth > self.limits.max_depth {
            return Err(MatError::TooLarge {
                at: el.at,
                what: "the nesting depth of cells and structs",
                limit: self.limits.max_depth,
            });
        }
        if el.data.is_empty() {
            // MATLAB writes an empty array inside a cell or struct as a bare tag.
            return Ok((
                String::new(),
                MatValue::Numeric {
                    class: NumClass::Double,
                    dims: vec![0, 0],
                    data: Vec::new(),
                    imag: None,
                },
            ));
        }
        let mut cur = Cursor::over(el);

        let flags_el = cur.element(self, true)?;
        if flags_el.ty != MI_UINT32 || flags_el.data.len() < 4 {
            return Err(MatError::Malformed {
                at: flags_el.at,
                what: format!(
                    "array flags: expected miUINT32 of 8 bytes, found type {} of {} bytes",
                    flags_el.ty,
                    flags_el.data.len()
                ),
            });
        }
        let flags = self.u32(flags_el.data);
        let class = (flags & 0xff) as u8;
        let complex = flags & FLAG_COMPLEX != 0;
        let logical = flags & FLAG_LOGICAL != 0;

        let known =
            matches!(class, MX_CELL | MX_STRUCT | MX_CHAR) || NumClass::from_class(class).is_some();
        if !known {
            // Sparse, object, function, opaque: keep the name where the usual layout holds.
            let name = self
                .dims_and_name(&mut cur)
                .map(|(_, n, _)| n)
                .unwrap_or_default();
            return Ok((name, MatValue::Unsupported { class }));
        }
        let (dims, name, count) = self.dims_and_name(&mut cur)?;

        let value = match class {
            MX_CELL => {
                let items = self.children(&mut cur, count, depth, "cell")?;
                MatValue::Cell { dims, items }
            }
            MX_STRUCT => {
                let len_el = cur.element(self, true)?;
                let len = self.numbers(&len_el, "field name length")?;
                let len = match len.as_slice() {
                    [l] if *l >= 1.0 && *l <= 1e6 => *l as usize,
                    _ => {
                        return Err(MatError::Malformed {
                            at: len_el.at,
                            what: "field name length: expected one positive number".into(),
                        });
                    }
                };
                let names_el = cur.element(self, true)?;
                if !names_el.data.len().is_multiple_of(len) {
                    return Err(MatError::Malformed {
                        at: names_el.at,
                        what: format!(
                            "field names: {} bytes is not a multiple of the name length {len}",
                            names_el.data.len()
                        ),
                    });
                }
                let fields: Vec<String> = names_el.data.chunks_exact(len).map(c_string).collect();
                let n = count
                    .checked_mul(fields.len())
                    .ok_or_else(|| MatError::Malformed {
                        at: names_el.at,
                        what: "struct array size overflows".into(),
                    })?;
                let values = self.children(&mut cur, n, depth, "struct")?;
                MatValue::Struct {
                    dims,
                    fields,
                    values,
                }
            }
            MX_CHAR => {
                let data_el = cur.element(self, true)?;
                MatValue::Char(self.chars(&data_el, &dims, count)?)
            }
            _ => {
                let class = if logical {
                    NumClass::Logical
                } else {
                    NumClass::from_class(class).unwrap_or(NumClass::Double)
                };
                let real_el = cur.element(self, true)?;
                let data = self.numbers(&real_el, "real part")?;
                if data.len() != count {
                    return Err(MatError::Malformed {
                        at: real_el.at,
                        what: format!(
                            "array of {dims:?} needs {count} values, the data hold {}",
                            data.len()
                        ),
                    });
                }
                let imag = if complex {
                    let imag_el = cur.element(self, true)?;
                    let im = self.numbers(&imag_el, "imaginary part")?;
                    if im.len() != count {
                        return Err(MatError::Malformed {
                            at: imag_el.at,
                            what: format!(
                                "imaginary part holds {} values, {count} needed",
                                im.len()
                            ),
                        });
                    }
                    Some(im)
                } else {
                    None
                };
                MatValue::Numeric {
                    class,
                    dims,
                    data,
                    imag,
                }
            }
        };
        Ok((name, value))
    }

    /// The dimensions and name sub-elements; also the number of elements the dims make.
    fn dims_and_name(
        &mut self,
        cur: &mut Cursor<'_>,
    ) -> Result<(Vec<usize>, String, usize), MatError> {
        let dims_el = cur.element(self, true)?;
        if !matches!(
            dims_el.ty,
            MI_INT32 | MI_UINT32 | MI_INT16 | MI_UINT16 | MI_INT8 | MI_UINT8
        ) {
            return Err(MatError::Malformed {
                at: dims_el.at,
                what: format!("dimensions: expected miINT32, found type {}", dims_el.ty),
            });
        }
        let raw = self.numbers(&dims_el, "dimensions")?;
        if raw.is_empty() {
            return Err(MatError::Malformed {
                at: dims_el.at,
                what: "dimensions: none given".into(),
            });
        }
        let mut dims = Vec::with_capacity(raw.len());
        let mut count: usize = 1;
        for &d in &raw {
            if d < 0.0 {
                return Err(MatError::Malformed {
                    at: dims_el.at,
                    what: format!("dimensions: negative size {d}"),
                });
            }
            let d = d as usize;
            count = count.checked_mul(d).ok_or_else(|| MatError::Malformed {
                at: dims_el.at,
                what: format!("dimensions {raw:?}: the number of elements overflows"),
            })?;
            dims.push(d);
        }
        let name_el = cur.element(self, true)?;
        if !matches!(name_el.ty, MI_INT8 | MI_UINT8 | MI_UTF8) {
            return Err(MatError::Malformed {
                at: name_el.at,
                what: format!("array name: expected miINT8, found type {}", name_el.ty),
            });
        }
        Ok((dims, c_string(name_el.data), count))
    }

    /// `n` miMATRIX children (cell items or struct fields).
    fn children(
        &mut self,
        cur: &mut Cursor<'_>,
        n: usize,
        depth: usize,
        what: &str,
    ) -> Result<Vec<MatValue>, MatError> {
        // Each child takes at least an 8-byte tag: refuse sizes the bytes cannot hold.
        if n > cur.remaining() / 8 {
            return Err(MatError::Malformed {
                at: cur.loc(cur.pos),
                what: format!(
                    "{what} of {n} elements, but only {} bytes remain",
                    cur.remaining()
                ),
            });
        }
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let el = cur.element(self, true)?;
            if el.ty != MI_MATRIX {
                return Err(MatError::Malformed {
                    at: el.at,
                    what: format!("{what} element of type {}, not miMATRIX", el.ty),
                });
            }
            out.push(self.matrix(&el, depth + 1)?.1);
        }
        Ok(out)
    }

    /// The text of a char array, rows joined by newlines.
    fn chars(
        &mut self,
        el: &Element<'_>,
        dims: &[usize],
        count: usize,
    ) -> Result<String, MatError> {
        let units: Vec<char> = match el.ty {
            MI_UTF8 | MI_UINT8 | MI_INT8 => String::from_utf8_lossy(el.data).chars().collect(),
            MI_UTF16 | MI_UINT16 | MI_INT16 => {
                let v = self.numbers(&el.retyped(MI_UINT16), "char data")?;
                char::decode_utf16(v.iter().map(|&u| u as u16))
                    .map(|c| c.unwrap_or(char::REPLACEMENT_CHARACTER))
                    .collect()
            }
            MI_UTF32 | MI_UINT32 | MI_INT32 => {
                let v = self.numbers(&el.retyped(MI_UINT32), "char data")?;
                v.iter()
                    .map(|&u| char::from_u32(u as u32).unwrap_or(char::REPLACEMENT_CHARACTER))
                    .collect()
            }
            t => {
                return Err(MatError::Malformed {
                    at: el.at,
                    what: format!("char data of type {t}"),
                });
            }
        };
        let rows = dims.first().copied().unwrap_or(1);
        if rows <= 1 || units.len() != count {
            return Ok(units.into_iter().collect());
        }
        let cols = count / rows;
        let mut s = String::with_capacity(count + rows);
        for r in 0..rows {
            if r > 0 {
                s.push('\n');
            }
            for c in 0..cols {
                s.push(units[r + rows * c]);
            }
        }
        Ok(s)
    }
}

/// Bytes up to the first NUL, as text.
fn c_string(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

#[cfg(test)]
mod tests;
