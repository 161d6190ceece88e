//! The project's JSON formats (SPEC 2): `pairlift.annotations2d` and `pairlift.posepairs3d`.

use glam::DVec2;
use pairlift_core::interaction::Seen;
use pairlift_core::knowledge::{Frame, Sequence, TORSO};
use pairlift_core::skeleton::{NJ, NJ2, PosePair};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// A file that could not be read, with the place in it.
#[derive(Debug, thiserror::Error)]
pub enum FormatError {
    #[error("{path}: {err}")]
    /// The file could not be read.
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        err: std::io::Error,
    },
    /// The file is not JSON.
    #[error("{path}: not valid JSON: {err}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde_json's error, with its line and column.
        err: serde_json::Error,
    },
    /// The JSON is not the format.
    #[error("{path}: {at}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Where in the file (a JSON path such as `sequences[2].frames[7]`).
        at: String,
        /// What is wrong there.
        what: String,
    },
}

/// A format error at a place in a file.
pub(crate) fn invalid(path: &Path, at: impl Into<String>, what: impl Into<String>) -> FormatError {
    FormatError::Invalid {
        path: path.to_path_buf(),
        at: at.into(),
        what: what.into(),
    }
}

/// Reads a JSON text file whole (see [`crate::read_text`]) and refuses what serde_json would
/// misread or call by another name: a byte-order mark, and an object with one member twice
/// (serde_json keeps the last in silence). Errors name the file.
fn read_text(path: &Path, expected: &str) -> Result<String, FormatError> {
    let text = crate::read_text(path, expected).map_err(|e| FormatError::Io {
        path: path.into(),
        err: e,
    })?;
    if text.starts_with('\u{feff}') {
        return Err(invalid(
            path,
            "its first bytes",
            "the file starts with a UTF-8 byte-order mark (BOM), which JSON does not allow: \
             save it as UTF-8 without BOM",
        ));
    }
    let mut de = serde_json::Deserializer::from_str(&text);
    // A syntax error is left to the parse that follows, which says it in its own words.
    if let Err(e) = <NoDuplicates as serde::Deserialize>::deserialize(&mut de)
        && e.to_string().starts_with(DUPLICATE)
    {
        return Err(FormatError::Json {
            path: path.into(),
            err: e,
        });
    }
    Ok(text)
}

/// The start of the error for a member given twice.
const DUPLICATE: &str = "the member";

/// A JSON value walked only to find an object with one member twice (keys held one object at a
/// time, values never kept). serde_json has no option for it; serde's visitor is the way.
struct NoDuplicates;

impl<'de> serde::Deserialize<'de> for NoDuplicates {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(NoDuplicates)
    }
}

impl<'de> serde::de::Visitor<'de> for NoDuplicates {
    type Value = NoDuplicates;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("any JSON value")
    }
    fn visit_bool<E>(self, _: bool) -> Result<Self, E> {
        Ok(self)
    }
    fn visit_i64<E>(self, _: i64) -> Result<Self, E> {
        Ok(self)
    }
    fn visit_u64<E>(self, _: u64) -> Result<Self, E> {
        Ok(self)
    }
    fn visit_f64<E>(self, _: f64) -> Result<Self, E> {
        Ok(self)
    }
    fn visit_str<E>(self, _: &str) -> Result<Self, E> {
        Ok(self)
    }
    fn visit_unit<E>(self) -> Result<Self, E> {
        Ok(self)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut a: A) -> Result<Self, A::Error> {
        while a.next_element::<NoDuplicates>()?.is_some() {}
        Ok(self)
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut a: A) -> Result<Self, A::Error> {
        let mut keys = std::collections::HashSet::new();
        while let Some(k) = a.next_key::<String>()? {
            if !keys.insert(k.clone()) {
                return Err(serde::de::Error::custom(format!(
                    "{DUPLICATE} {k:?} appears twice in one object (JSON readers would keep only \
                     one of them): remove one"
                )));
            }
            a.next_value::<NoDuplicates>()?;
        }
        Ok(self)
    }
}

/// Reads and parses a JSON file; errors name it.
pub(crate) fn read_json(path: &Path) -> Result<Value, FormatError> {
    let text = read_text(path, "a JSON file")?;
    serde_json::from_str(&text).map_err(|e| FormatError::Json {
        path: path.into(),
        err: e,
    })
}

fn check_header(path: &Path, v: &Value, format: &str, versions: &[u64]) -> Result<(), FormatError> {
    let got = v.get("format");
    if got.and_then(Value::as_str) != Some(format) {
        let found = match got {
            None if !v.is_object() => "the file is not a JSON object".to_string(),
            None => "the file has no \"format\" member".to_string(),
            Some(g) => format!("found {g}"),
        };
        return Err(invalid(
            path,
            "top level",
            format!("not a {format} file: \"format\" must be {format:?}; {found}"),
        ));
    }
    if !v
        .get("version")
        .and_then(Value::as_u64)
        .is_some_and(|n| versions.contains(&n))
    {
        let want = match versions {
            [one] => format!("{one}"),
            _ => format!("one of {versions:?}"),
        };
        return Err(invalid(
            path,
            "top level",
            format!("\"version\" must be {want}"),
        ));
    }
    let sk = v.get("skeleton");
    if sk.and_then(Value::as_str) != Some("h36m17") {
        let found = sk.map_or("none".to_string(), Value::to_string);
        return Err(invalid(
            path,
            "top level",
            format!("\"skeleton\" must be \"h36m17\", found {found}"),
        ));
    }
    Ok(())
}

fn point<const D: usize>(v: &Value) -> Result<[f64; D], String> {
    let a = v
        .as_array()
        .ok_or_else(|| format!("expected [{}], found {v}", ["x", "y", "z"][..D].join(", ")))?;
    if a.len() != D {
        return Err(format!("expected {D} coordinates, found {}", a.len()));
    }
    let mut out = [0.0; D];
    for (o, c) in out.iter_mut().zip(a) {
        *o = c
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("coordinate {c} is not a finite number"))?;
    }
    Ok(out)
}

/// The members a frame of `pairlift.annotations2d` may have.
const FRAME_MEMBERS: [&str; 3] = ["frame", "persons", "confidence"];

/// The largest 2D coordinate an annotation may have, pixels: far beyond any image, and small
/// enough that d_I's squares stay exact (a coordinate near 1e160 px scored as a perfect match).
pub const MAX_PIXELS: f64 = 1e7;

/// Reads a `pairlift.annotations2d` file; a bad frame is refused naming file, sequence and frame.
///
/// Checked by hand rather than by `#[derive(Deserialize)]` with `serde_path_to_error`, measured:
/// for a string coordinate the derive says `sequences[2].frames[7].persons[1][3][1]: invalid
/// type: string "12", expected f64`, and for a third person `trailing characters`; this reader
/// says `sequence "demo-clip-2", frame 67: person 1, joint 3 (r_ankle): coordinate "12" is not a
/// finite number` and `exactly two persons are needed, found 3` (docs/refusals.md).
///
/// The `sequences` list is converted one sequence at a time as it is parsed: a whole file held
/// as one `serde_json::Value` tree took about eight times the file's size (664 MB peak for the
/// 80 MB file of 60,000 annotations).
pub fn read_annotations(path: &Path) -> Result<Vec<Sequence>, FormatError> {
    let text = read_text(path, "pairlift.annotations2d JSON")?;
    parse_annotations(&text, path)
}

/// [`read_annotations`] of a file's text already in memory (a worker given the file's bytes);
/// errors name `path`, where the text came from.
pub fn parse_annotations(text: &str, path: &Path) -> Result<Vec<Sequence>, FormatError> {
    let mut de = serde_json::Deserializer::from_str(text);
    let mut top = Top {
        path,
        header: serde_json::Map::new(),
        sequences: None,
        error: None,
    };
    serde::de::DeserializeSeed::deserialize(&mut top, &mut de)
        .and_then(|_| de.end())
        .map_err(|e| FormatError::Json {
            path: path.into(),
            err: e,
        })?;
    let header = Value::Object(top.header);
    check_header(path, &header, "pairlift.annotations2d", &[1, 2])?;
    if let Some(e) = top.error {
        return Err(e);
    }
    let seqs = top
        .sequences
        .ok_or_else(|| invalid(path, "top level", "\"sequences\" must be a list"))?;
    if header.get("version").and_then(Value::as_u64) == Some(1)
        && let Some((s, f)) = seqs
            .iter()
            .find_map(|s| s.frames.iter().find(|f| f.hidden() > 0).map(|f| (s, f)))
    {
        return Err(invalid(
            path,
            format!("sequence {:?}, frame {}", s.name, f.frame),
            "a hidden joint (null) needs \"version\": 2 (docs/formats.md)",
        ));
    }
    let mut names: std::collections::HashMap<&str, usize> = std::collections::HashMap::new();
    for (k, s) in seqs.iter().enumerate() {
        if let Some(first) = names.insert(&s.name, k) {
            return Err(invalid(
                path,
                format!("sequence #{k}"),
                format!(
                    "the name {:?} is also sequence #{first}'s: sequence names must be unique \
                     (frames of two clips would be read as one clip)",
                    s.name
                ),
            ));
        }
    }
    Ok(seqs)
}

/// The `visit_*` methods of a streaming visitor that take any JSON scalar and keep nothing
/// (the checks after parsing say what was wrong).
macro_rules! ignore_scalars {
    () => {
        fn visit_str<E: serde::de::Error>(self, _: &str) -> Result<(), E> {
            Ok(())
        }
        fn visit_f64<E: serde::de::Error>(self, _: f64) -> Result<(), E> {
            Ok(())
        }
        fn visit_i64<E: serde::de::Error>(self, _: i64) -> Result<(), E> {
            Ok(())
        }
        fn visit_u64<E: serde::de::Error>(self, _: u64) -> Result<(), E> {
            Ok(())
        }
        fn visit_bool<E: serde::de::Error>(self, _: bool) -> Result<(), E> {
            Ok(())
        }
        fn visit_unit<E: serde::de::Error>(self) -> Result<(), E> {
            Ok(())
        }
    };
}

/// The top level of an annotations file: small members kept as values, `sequences` streamed.
struct Top<'p> {
    path: &'p Path,
    header: serde_json::Map<String, Value>,
    /// `None` until a `sequences` list is seen.
    sequences: Option<Vec<Sequence>>,
    /// The first bad sequence (the rest of the file is still parsed, so that JSON errors win).
    error: Option<FormatError>,
}

impl<'de> serde::de::DeserializeSeed<'de> for &mut Top<'_> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> serde::de::Visitor<'de> for &mut Top<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a pairlift.annotations2d object")
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        while let Some(key) = map.next_key::<String>()? {
            if key == "sequences" {
                let mut list = SequenceList {
                    path: self.path,
                    out: Vec::new(),
                    error: None,
                    is_list: false,
                };
                map.next_value_seed(&mut list)?;
                if list.is_list {
                    self.sequences = Some(list.out);
                }
                if self.error.is_none() {
                    self.error = list.error;
                }
            } else {
                let v: Value = map.next_value()?;
                self.header.insert(key, v);
            }
        }
        Ok(())
    }
    // Anything but an object has no header: check_header then says what is missing.
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        while seq.next_element::<serde::de::IgnoredAny>()?.is_some() {}
        Ok(())
    }
    ignore_scalars!();
}

/// The `sequences` member, each element parsed as a value, converted and dropped.
struct SequenceList<'p> {
    path: &'p Path,
    out: Vec<Sequence>,
    error: Option<FormatError>,
    is_list: bool,
}

impl<'de> serde::de::DeserializeSeed<'de> for &mut SequenceList<'_> {
    type Value = ();
    fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_any(self)
    }
}

impl<'de> serde::de::Visitor<'de> for &mut SequenceList<'_> {
    type Value = ();
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a list of sequences")
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        self.is_list = true;
        let mut si = 0;
        while let Some(v) = seq.next_element::<Value>()? {
            if self.error.is_none() {
                match sequence_from_value(self.path, si, &v) {
                    Ok(s) => self.out.push(s),
                    Err(e) => self.error = Some(e),
                }
            }
            si += 1;
        }
        Ok(())
    }
    // Not a list: read_annotations says so.
    fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        while map
            .next_entry::<serde::de::IgnoredAny, serde::de::IgnoredAny>()?
            .is_some()
        {}
        Ok(())
    }
    ignore_scalars!();
}

/// One sequence of an annotations file (element `si` of `sequences`), checked.
fn sequence_from_value(path: &Path, si: usize, s: &Value) -> Result<Sequence, FormatError> {
    let name = s
        .get("name")
        .and_then(Value::as_str)
        .ok_or_else(|| invalid(path, format!("sequence #{si}"), "\"name\" must be a string"))?
        .to_string();
    let frames = s.get("frames").and_then(Value::as_array).ok_or_else(|| {
        invalid(
            path,
            format!("sequence {name:?}"),
            "\"frames\" must be a list",
        )
    })?;
    let mut fs = Vec::with_capacity(frames.len());
    let mut prev: Option<i64> = None;
    for (fi, f) in frames.iter().enumerate() {
        let entry = format!("sequence {name:?}, frame entry #{fi}");
        if let Some(o) = f.as_object()
            && let Some(k) = o.keys().find(|k| !FRAME_MEMBERS.contains(&k.as_str()))
        {
            return Err(invalid(
                path,
                &entry,
                format!(
                    "unknown member {k:?}{}: a frame has \"frame\", \"persons\" and \
                     \"confidence\" only (docs/formats.md)",
                    if k.to_lowercase().starts_with("conf") {
                        " (did you mean \"confidence\"?)"
                    } else {
                        ""
                    }
                ),
            ));
        }
        let n = f.get("frame").and_then(Value::as_i64).ok_or_else(|| {
            let what = match f.get("frame") {
                Some(Value::Number(x)) => format!(
                    "\"frame\" must be a whole number from {} to {}, found {x}",
                    i64::MIN,
                    i64::MAX
                ),
                _ => "\"frame\" must be a whole number".to_string(),
            };
            invalid(path, &entry, what)
        })?;
        let at = format!("sequence {name:?}, frame {n}");
        if let Some(p) = prev
            && n <= p
        {
            return Err(invalid(
                path,
                at,
                format!("follows frame {p}; frames must be in time order"),
            ));
        }
        prev = Some(n);
        let persons = f
            .get("persons")
            .and_then(Value::as_array)
            .ok_or_else(|| invalid(path, &at, "\"persons\" must be a list"))?;
        if persons.len() != 2 {
            return Err(invalid(
                path,
                &at,
                format!("exactly two persons are needed, found {}", persons.len()),
            ));
        }
        let mut pp = [[DVec2::ZERO; NJ]; 2];
        let mut seen = [[true; NJ]; 2];
        for (pi, person) in persons.iter().enumerate() {
            let pts = person.as_array().ok_or_else(|| {
                invalid(
                    path,
                    &at,
                    format!("person {pi} must be a list of 17 points"),
                )
            })?;
            if pts.len() != NJ {
                return Err(invalid(
                    path,
                    &at,
                    format!("person {pi} has {} points, 17 are needed", pts.len()),
                ));
            }
            for (j, q) in pts.iter().enumerate() {
                if q.is_null() {
                    seen[pi][j] = false;
                    pp[pi][j] = DVec2::ZERO;
                    continue;
                }
                let [x, y] = point::<2>(q).map_err(|e| {
                    invalid(
                        path,
                        &at,
                        format!(
                            "person {pi}, joint {j} ({}): {e}",
                            pairlift_core::skeleton::NAMES[j]
                        ),
                    )
                })?;
                if x.abs().max(y.abs()) > MAX_PIXELS {
                    return Err(invalid(
                        path,
                        &at,
                        format!(
                            "person {pi}, joint {j} ({}): coordinate {} px is beyond {MAX_PIXELS} \
                             px: not an image coordinate (the file's units should be pixels)",
                            pairlift_core::skeleton::NAMES[j],
                            if x.abs() > y.abs() { x } else { y }
                        ),
                    ));
                }
                pp[pi][j] = DVec2::new(x, y);
            }
        }
        if let Some(c) = f.get("confidence") {
            read_confidence(path, &at, c, &mut seen)?;
        }
        for (pi, s) in seen.iter().enumerate() {
            if !s.iter().any(|x| *x) {
                let what = if seen.iter().flatten().any(|x| *x) {
                    format!("person {pi} is hidden whole (every joint null or of confidence 0)")
                } else {
                    "every joint is hidden (null or of confidence 0)".to_string()
                };
                return Err(invalid(path, &at, what));
            }
        }
        if pp[0] == pp[1] {
            return Err(invalid(
                path,
                &at,
                "persons A and B have the same 17 points: two different persons are needed",
            ));
        }
        fs.push(Frame {
            frame: n,
            persons: pp,
            seen,
        });
    }
    Ok(Sequence { name, frames: fs })
}

/// A frame's optional `"confidence"` (version 2): two lists of 17 numbers in [0, 1], one a
/// person; a joint of confidence 0 is hidden.
fn read_confidence(
    path: &Path,
    at: &str,
    c: &Value,
    seen: &mut [[bool; NJ]; 2],
) -> Result<(), FormatError> {
    let shape = || {
        invalid(
            path,
            at,
            "\"confidence\" must be two lists of 17 numbers in [0, 1], one a person",
        )
    };
    let lists = c.as_array().filter(|a| a.len() == 2).ok_or_else(shape)?;
    for (pi, l) in lists.iter().enumerate() {
        let l = l.as_array().filter(|a| a.len() == NJ).ok_or_else(shape)?;
        for (j, x) in l.iter().enumerate() {
            let x = x.as_f64().ok_or_else(shape)?;
            if !(0.0..=1.0).contains(&x) {
                return Err(invalid(
                    path,
                    at,
                    format!(
                        "person {pi}, joint {j} ({}): confidence {x} is outside [0, 1]",
                        pairlift_core::skeleton::NAMES[j]
                    ),
                ));
            }
            if x == 0.0 {
                seen[pi][j] = false;
            }
        }
    }
    Ok(())
}

/// Reads a `pairlift.posepairs3d` file of complete pairs (version 1, or version 2 without a
/// missing joint); a missing joint is refused, pointing to `pairlift complete`.
pub fn read_posepairs(path: &Path) -> Result<Vec<PosePair>, FormatError> {
    let read = read_posepairs_seen(path)?;
    if let Some((k, j)) = read
        .iter()
        .enumerate()
        .find_map(|(k, (_, seen))| seen.iter().position(|s| !*s).map(|j| (k, j)))
    {
        return Err(invalid(
            path,
            format!("pair #{k}"),
            format!(
                "{} is missing (null): this command needs complete pairs; fill the missing \
                 joints from a run's samples with `pairlift complete --pairs` first",
                joint_label(j)
            ),
        ));
    }
    Ok(read.into_iter().map(|(p, _)| p).collect())
}

/// Joint `j` of a pair (0-33) as messages name it: `joint 20 (person B's l_hip)`.
fn joint_label(j: usize) -> String {
    format!(
        "joint {j} (person {}'s {})",
        ["A", "B"][j / NJ],
        pairlift_core::skeleton::NAMES[j % NJ]
    )
}

/// Reads a `pairlift.posepairs3d` file whose pairs may miss joints (version 2: a point may be
/// `null`, e.g. from a depth sensor), with each pair's observed joints; version 1 files read
/// with every joint seen. Missing points hold 0. Each person's torso
/// ([`pairlift_core::knowledge::TORSO`]) must be observed: it fixes the alignment.
pub fn read_posepairs_seen(path: &Path) -> Result<Vec<(PosePair, Seen)>, FormatError> {
    let v = read_json(path)?;
    check_header(path, &v, "pairlift.posepairs3d", &[1, 2])?;
    let version = v.get("version").and_then(Value::as_u64);
    if v.get("pairs").is_none() {
        let other = if v.get("sequences").is_some() {
            " (it has \"sequences\": 2D annotations, pairlift.annotations2d?)"
        } else {
            ""
        };
        return Err(invalid(
            path,
            "top level",
            format!("not pose-pairs: no \"pairs\" list{other}"),
        ));
    }
    if v.get("units").and_then(Value::as_str) != Some("m") {
        let found = v.get("units").map_or("none".to_string(), Value::to_string);
        return Err(invalid(
            path,
            "top level",
            format!("\"units\" must be \"m\" (coordinates in metres), found {found}"),
        ));
    }
    let pairs = v
        .get("pairs")
        .and_then(Value::as_array)
        .ok_or_else(|| invalid(path, "top level", "\"pairs\" must be a list"))?;
    let mut out = Vec::with_capacity(pairs.len());
    for (k, p) in pairs.iter().enumerate() {
        let at = format!("pair #{k}");
        let joints = p
            .as_array()
            .ok_or_else(|| invalid(path, &at, "must be a list of 34 points"))?;
        if joints.len() != NJ2 {
            return Err(invalid(
                path,
                &at,
                format!("has {} points, 34 are needed", joints.len()),
            ));
        }
        let mut rows = [[0.0; 3]; NJ2];
        let mut seen: Seen = [true; NJ2];
        for (j, q) in joints.iter().enumerate() {
            if q.is_null() {
                if version == Some(1) {
                    return Err(invalid(
                        path,
                        &at,
                        format!(
                            "{}: a missing joint (null) needs \"version\": 2 (docs/formats.md)",
                            joint_label(j)
                        ),
                    ));
                }
                seen[j] = false;
                continue;
            }
            rows[j] = point::<3>(q).map_err(|e| invalid(path, &at, format!("joint {j}: {e}")))?;
        }
        if seen.iter().all(|s| !*s) {
            return Err(invalid(path, &at, "every joint is missing (null)"));
        }
        for pi in 0..2 {
            if seen[pi * NJ..(pi + 1) * NJ].iter().all(|s| !*s) {
                return Err(invalid(
                    path,
                    &at,
                    format!(
                        "person {} is missing whole (every joint null): both persons are needed",
                        ["A", "B"][pi]
                    ),
                ));
            }
        }
        if let Some(j) = (0..2)
            .flat_map(|pi| TORSO.iter().map(move |t| pi * NJ + t))
            .find(|&j| !seen[j])
        {
            return Err(invalid(
                path,
                &at,
                format!(
                    "{} is missing: the torso (pelvis, hips, thorax, shoulders) of both persons \
                     must be observed, it fixes the alignment",
                    joint_label(j)
                ),
            ));
        }
        out.push((PosePair::from_rows(&rows), seen));
    }
    Ok(out)
}

/// Writes a file whole or not at all: to a temporary beside it, then renamed into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FormatError> {
    let io = |e| FormatError::Io {
        path: path.into(),
        err: e,
    };
    crate::replaceable(path).map_err(io)?;
    let tmp = path.with_extension(format!(
        "{}.tmp{}",
        path.extension().and_then(|e| e.to_str()).unwrap_or(""),
        std::process::id()
    ));
    // Synced before the rename, so that after a crash the name holds the old or the new
    // bytes, never a file of the new length with unwritten blocks.
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        std::io::Write::write_all(&mut f, bytes)?;
        f.sync_all()
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(e)
    })?;
    // The rename itself reaches the disk with the folder's entry (best effort: not every
    // platform can open a folder to sync it).
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty())
        && let Ok(d) = std::fs::File::open(parent)
    {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The `pairlift.annotations2d` text of some sequences.
pub fn annotations_json(seqs: &[Sequence]) -> String {
    let seqs_hidden = seqs.iter().flat_map(|s| &s.frames).any(|f| f.hidden() > 0);
    let seqs: Vec<Value> = seqs
        .iter()
        .map(|s| {
            let frames: Vec<Value> = s
                .frames
                .iter()
                .map(|f| {
                    let persons: Vec<Value> = f
                        .persons
                        .iter()
                        .zip(&f.seen)
                        .map(|(p, seen)| {
                            Value::from(
                                p.iter()
                                    .zip(seen)
                                    .map(|(q, s)| {
                                        if *s {
                                            Value::from(vec![q.x, q.y])
                                        } else {
                                            Value::Null
                                        }
                                    })
                                    .collect::<Vec<_>>(),
                            )
                        })
                        .collect();
                    serde_json::json!({"frame": f.frame, "persons": persons})
                })
                .collect();
            serde_json::json!({"name": s.name, "frames": frames})
        })
        .collect();
    // Version 1 where nothing is hidden, so that such files stay readable by pairlift 0.1.
    let version = if seqs_hidden { 2 } else { 1 };
    serde_json::json!({"format": "pairlift.annotations2d", "version": version, "skeleton": "h36m17", "sequences": seqs})
        .to_string()
}

/// The `pairlift.posepairs3d` text of some pose-pairs.
pub fn posepairs_json(pairs: &[PosePair]) -> String {
    let pairs: Vec<Value> = pairs
        .iter()
        .map(|p| {
            Value::from(
                p.to_rows()
                    .iter()
                    .map(|r| Value::from(r.to_vec()))
                    .collect::<Vec<_>>(),
            )
        })
        .collect();
    serde_json::json!({"format": "pairlift.posepairs3d", "version": 1, "skeleton": "h36m17", "units": "m", "pairs": pairs})
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("pairlift-json-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn person(x0: f64) -> String {
        let pts: Vec<String> = (0..NJ)
            .map(|k| format!("[{}, {}]", x0 + k as f64, 100 + 3 * k))
            .collect();
        format!("[{}]", pts.join(","))
    }

    fn file(frames: &str) -> String {
        format!(
            r#"{{"format": "pairlift.annotations2d", "version": 1, "skeleton": "h36m17",
            "sequences": [{{"name": "clip-07", "frames": [{frames}]}}]}}"#
        )
    }

    #[test]
    fn annotations_round_trip() {
        let f = file(&format!(
            r#"{{"frame": 41, "persons": [{}, {}]}}"#,
            person(0.0),
            person(50.0)
        ));
        let seqs = read_annotations(&tmp("a.json", &f)).unwrap();
        assert_eq!(seqs[0].name, "clip-07");
        assert_eq!(seqs[0].frames[0].frame, 41);
        let again = read_annotations(&tmp("b.json", &annotations_json(&seqs))).unwrap();
        assert_eq!(seqs, again);
    }

    #[test]
    fn bad_frames_are_refused_with_file_sequence_and_frame() {
        let cases = [
            (
                format!(r#"{{"frame": 41, "persons": [{}]}}"#, person(0.0)),
                "exactly two persons are needed, found 1",
            ),
            (
                format!(
                    r#"{{"frame": 41, "persons": [{0}, {0}, {0}]}}"#,
                    person(0.0)
                ),
                "found 3",
            ),
            (
                format!(r#"{{"frame": 41, "persons": [{}, [[1,2]]]}}"#, person(0.0)),
                "person 1 has 1 points",
            ),
            (
                format!(
                    r#"{{"frame": 41, "persons": [{}, {}]}}"#,
                    person(0.0),
                    person(1.0).replacen("[1, 100]", "[null, 100]", 1)
                ),
                "joint 0 (pelvis)",
            ),
            (
                format!(
                    r#"{{"frame": 41, "persons": [{0}, {1}]}}, {{"frame": 40, "persons": [{0}, {1}]}}"#,
                    person(0.0),
                    person(1.0)
                ),
                "time order",
            ),
            (
                format!(r#"{{"frame": 41, "persons": [{0}, {0}]}}"#, person(0.0)),
                "persons A and B have the same 17 points",
            ),
        ];
        for (frames, want) in cases {
            let p = tmp("bad.json", &file(&frames));
            let err = read_annotations(&p).unwrap_err().to_string();
            assert!(
                err.contains("bad.json") && err.contains("clip-07") && err.contains(want),
                "{err}"
            );
        }
        let err = read_annotations(&tmp("c.json", "{\"format\": \"x\""))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("c.json") && err.contains("not valid JSON") && err.contains("line 1"),
            "{err}"
        );
        let err = read_annotations(&tmp("d.json", r#"{"format": "pairlift.posepairs3d"}"#))
            .unwrap_err()
            .to_string();
        assert!(err.contains("must be \"pairlift.annotations2d\""), "{err}");
    }

    #[test]
    fn posepairs_round_trip_and_refuse_bad_pairs() {
        let pair = PosePair::from_rows(&std::array::from_fn(|k| [k as f64 * 0.1, 1.0, -0.5]));
        let p = tmp("p.json", &posepairs_json(&[pair, pair]));
        assert_eq!(read_posepairs(&p).unwrap(), vec![pair, pair]);
        let short = posepairs_json(&[pair]).replacen("[0.0,1.0,-0.5],", "", 1);
        let err = read_posepairs(&tmp("q.json", &short))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("pair #0") && err.contains("33 points"),
            "{err}"
        );
    }

    /// A posepairs3d text of one pair whose joints `missing` are null.
    fn with_missing(version: u64, missing: &[usize]) -> String {
        let pair = PosePair::from_rows(&std::array::from_fn(|k| [k as f64 * 0.1, 1.0, -0.5]));
        let mut v: Value = serde_json::from_str(&posepairs_json(&[pair])).unwrap();
        v["version"] = version.into();
        for &j in missing {
            v["pairs"][0][j] = Value::Null;
        }
        v.to_string()
    }

    #[test]
    fn posepairs_seen_reads_version_1_and_2() {
        let pair = PosePair::from_rows(&std::array::from_fn(|k| [k as f64 * 0.1, 1.0, -0.5]));
        let v1 = read_posepairs_seen(&tmp("s1.json", &posepairs_json(&[pair]))).unwrap();
        assert_eq!(v1, vec![(pair, [true; NJ2])]);
        // Version 2: person A's right elbow and wrist and B's right knee are missing; they read
        // as 0 and unseen.
        let missing = [15, 16, NJ + 2];
        let v2 = read_posepairs_seen(&tmp("s2.json", &with_missing(2, &missing))).unwrap();
        assert_eq!(v2.len(), 1);
        let (p, seen) = &v2[0];
        for (j, s) in seen.iter().enumerate() {
            assert_eq!(*s, !missing.contains(&j), "joint {j}");
            let want = if *s { pair.0[j] } else { glam::DVec3::ZERO };
            assert_eq!(p.0[j], want, "joint {j}");
        }
        // Version 2 without a null is complete: both readers take it.
        let full = tmp("s3.json", &with_missing(2, &[]));
        assert_eq!(read_posepairs(&full).unwrap(), vec![pair]);
    }

    #[test]
    fn posepairs_seen_refusals_name_file_pair_and_joint() {
        let torso_a = pairlift_core::knowledge::TORSO;
        let all: Vec<usize> = (0..NJ2).collect();
        let person_b: Vec<usize> = (NJ..NJ2).collect();
        let cases: [(u64, Vec<usize>, &[&str]); 4] = [
            (
                1,
                vec![15],
                &["pair #0", "joint 15", "needs \"version\": 2"],
            ),
            (2, all, &["pair #0", "every joint is missing"]),
            (2, person_b, &["pair #0", "person B is missing whole"]),
            (
                2,
                vec![NJ + torso_a[4]],
                &["pair #0", "joint 28 (person B's l_shoulder)", "torso"],
            ),
        ];
        for (version, missing, want) in cases {
            let err = read_posepairs_seen(&tmp("bad3.json", &with_missing(version, &missing)))
                .unwrap_err()
                .to_string();
            assert!(err.contains("bad3.json"), "{err}");
            for w in want {
                assert!(err.contains(w), "{w:?} not in {err}");
            }
        }
        for j in torso_a {
            let err = read_posepairs_seen(&tmp("bad4.json", &with_missing(2, &[j])))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(pairlift_core::skeleton::NAMES[j]) && err.contains("torso"),
                "{err}"
            );
        }
        // The complete-pairs reader refuses a version-2 null, pointing to `pairlift complete`,
        // and a version-1 null as before.
        let err = read_posepairs(&tmp("bad5.json", &with_missing(2, &[16])))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("bad5.json")
                && err.contains("pair #0")
                && err.contains("r_wrist")
                && err.contains("pairlift complete"),
            "{err}"
        );
        let err = read_posepairs(&tmp("bad6.json", &with_missing(1, &[16])))
            .unwrap_err()
            .to_string();
        assert!(err.contains("needs \"version\": 2"), "{err}");
    }

    #[test]
    fn atomic_writes_leave_no_partial_file() {
        let dir = std::env::temp_dir().join(format!("pairlift-atomic-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("out.json");
        write_atomic(&p, b"{}").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"{}");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        assert!(write_atomic(&dir.join("missing/out.json"), b"{}").is_err());
    }
}

/// The bone names of a `pairlift.skeleton` file: each non-root joint names the bone that ends
/// at it.
fn bone_names() -> impl Iterator<Item = (usize, &'static str)> {
    pairlift_core::skeleton::NAMES
        .iter()
        .copied()
        .enumerate()
        .skip(1)
}

/// A skeleton as `pairlift.skeleton` JSON: `{"format": "pairlift.skeleton", "version": 1,
/// "units": "m", "persons": [{"r_hip": 0.09, ...}, {...}]}`, each bone named by the joint it
/// ends at. run.json's "skeleton" is this object, so a run's skeleton can be given to another.
pub fn skeleton_value(sk: &pairlift_core::pose::Skeleton) -> Value {
    let persons: Vec<Value> = sk
        .lengths
        .iter()
        .map(|l| {
            Value::Object(
                bone_names()
                    .map(|(c, n)| (n.to_string(), serde_json::json!(l[c])))
                    .collect(),
            )
        })
        .collect();
    serde_json::json!({"format": "pairlift.skeleton", "version": 1, "units": "m", "persons": persons})
}

/// Reads a `pairlift.skeleton` file (see [`skeleton_value`]); every bone of both persons must
/// be given, finite and between 1 mm and 2 m.
pub fn read_skeleton(path: &Path) -> Result<pairlift_core::pose::Skeleton, FormatError> {
    let v = read_json(path)?;
    skeleton_from_value(path, &v)
}

/// Parses a `pairlift.skeleton` object; errors name `path` and the place.
pub fn skeleton_from_value(
    path: &Path,
    v: &Value,
) -> Result<pairlift_core::pose::Skeleton, FormatError> {
    let got = v.get("format").and_then(Value::as_str);
    if got != Some("pairlift.skeleton") {
        let found = match got {
            None if !v.is_object() => "the file is not a JSON object".to_string(),
            None => "the file has no \"format\" member".to_string(),
            Some("pairlift.run") => "it is a run's run.json, whose \"skeletons\" list holds one \
                                     a seed: copy one of those into a file of its own"
                .to_string(),
            Some(g) => format!("found \"{g}\""),
        };
        return Err(invalid(
            path,
            "top level",
            format!(
                "not a pairlift.skeleton file: \"format\" must be \"pairlift.skeleton\"; {found}"
            ),
        ));
    }
    if v.get("version").and_then(Value::as_u64) != Some(1) {
        return Err(invalid(path, "top level", "\"version\" must be 1"));
    }
    if v.get("units").and_then(Value::as_str) != Some("m") {
        return Err(invalid(
            path,
            "top level",
            "\"units\" must be \"m\" (bone lengths in metres)",
        ));
    }
    let persons = v.get("persons").and_then(Value::as_array).ok_or_else(|| {
        invalid(
            path,
            "top level",
            "\"persons\" must be a list of two objects",
        )
    })?;
    if persons.len() != 2 {
        return Err(invalid(
            path,
            "\"persons\"",
            format!("two persons needed (A, then B), found {}", persons.len()),
        ));
    }
    let mut lengths = [[0.0; NJ]; 2];
    for (p, obj) in persons.iter().enumerate() {
        let at = format!("persons[{p}]");
        let obj = obj
            .as_object()
            .ok_or_else(|| invalid(path, &at, "must be an object of bone lengths"))?;
        for key in obj.keys() {
            if !bone_names().any(|(_, n)| n == key) {
                return Err(invalid(
                    path,
                    &at,
                    format!(
                        "unknown bone {key:?} (bones are named by the joint they end at: r_hip ... r_wrist; the pelvis has none)"
                    ),
                ));
            }
        }
        for (c, n) in bone_names() {
            let x = obj
                .get(n)
                .ok_or_else(|| invalid(path, &at, format!("bone {n:?} is missing")))?
                .as_f64()
                .ok_or_else(|| invalid(path, &at, format!("bone {n:?} must be a number")))?;
            if !(0.001..=2.0).contains(&x) {
                return Err(invalid(
                    path,
                    &at,
                    format!(
                        "bone {n:?} is {x} m: lengths must be between 0.001 and 2 m (is the file in metres?)"
                    ),
                ));
            }
            lengths[p][c] = x;
        }
    }
    Ok(pairlift_core::pose::Skeleton { lengths })
}

#[cfg(test)]
mod skeleton_tests {
    use super::*;

    fn demo_skeleton() -> pairlift_core::pose::Skeleton {
        let theta = pairlift_core::pose::gauge_params(&pairlift_core::demo::couple(0.0));
        pairlift_core::pose::Skeleton::of(&theta)
    }

    #[test]
    fn skeleton_round_trips_and_bad_files_are_named() {
        let sk = demo_skeleton();
        let dir = std::env::temp_dir().join(format!("pairlift-sk-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("sk.json");
        let v = skeleton_value(&sk);
        std::fs::write(&p, v.to_string()).unwrap();
        assert_eq!(read_skeleton(&p).unwrap(), sk);
        let mut bad = v.clone();
        bad["persons"][1].as_object_mut().unwrap().remove("l_elbow");
        let e = skeleton_from_value(&p, &bad).unwrap_err().to_string();
        assert!(
            e.contains("sk.json") && e.contains("persons[1]") && e.contains("l_elbow"),
            "{e}"
        );
        let mut cm = v.clone();
        cm["persons"][0]["r_knee"] = serde_json::json!(43.0);
        let e = skeleton_from_value(&p, &cm).unwrap_err().to_string();
        assert!(e.contains("metres"), "{e}");
        let mut extra = v;
        extra["persons"][0]["tail"] = serde_json::json!(0.3);
        let e = skeleton_from_value(&p, &extra).unwrap_err().to_string();
        assert!(e.contains("unknown bone \"tail\""), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
