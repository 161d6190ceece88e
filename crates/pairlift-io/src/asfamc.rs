//! Acclaim ASF/AMC motion capture (the CMU database's original form): a reader for the skeleton
//! (`.asf`) and its motion (`.amc`), forward kinematics by the ASF/AMC definition, and the SPEC 9
//! mapping of bone ends to the 17-joint skeleton.
//!
//! Forward kinematics: a bone's `axis` angles, in the `axis` order, give its frame C (the first
//! axis listed turns first: `XYZ` is C = Rz Ry Rx); its AMC values, in its `dof` order, give M the
//! same way. The root's world rotation is C M C^-1 (C from `orientation` in the root's `axis`
//! order, M from the AMC root rotations in `order`), its position the AMC root translation. A
//! bone's world rotation is W = W_parent C M C^-1 and its end is its start (the parent's end, or
//! the root's position) plus `length` W `direction`. Units: metres = length units x 0.0254 /
//! `:units length` (SPEC 9: x (1 / 0.45) x 0.0254 for the CMU files); angles as `:units angle`
//! (ASF) and `:DEGREES`/`:RADIANS` (AMC) say, degrees by default.
//!
//! Errors name the 1-based line. Input never makes the reader panic or recurse (the hierarchy
//! is walked breadth first), and memory grows only with the input.

use crate::bvh::{JointMapping, quote};
use glam::{DMat3, DVec3};
use pairlift_core::skeleton::{NAMES, NJ, Person};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Everything that can go wrong reading ASF/AMC or mapping its bones.
#[derive(Debug, thiserror::Error)]
pub enum AsfError {
    /// The text is not ASF/AMC as this reader accepts it; `line` is 1-based.
    #[error("line {line}: {msg}")]
    Parse {
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong there.
        msg: String,
    },
    /// A file could not be read.
    #[error("cannot read {}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// An error in one named file.
    #[error("{}: {error}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The error in it.
        error: Box<AsfError>,
    },
    /// The mapping names a bone the skeleton does not have.
    #[error("the mapping puts {joint} on bone `{name}`, which the ASF does not have")]
    MissingBone {
        /// The skeleton joint (SPEC 1 name).
        joint: &'static str,
        /// The bone name that is missing.
        name: String,
    },
    /// Forward kinematics produced a non-finite position.
    #[error("frame {frame}: joint positions are not finite")]
    NonFinite {
        /// 0-based frame.
        frame: usize,
    },
}

fn perr(line: usize, msg: impl Into<String>) -> AsfError {
    AsfError::Parse {
        line,
        msg: msg.into(),
    }
}

fn number(line: usize, w: &str, what: &str) -> Result<f64, AsfError> {
    match w.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(perr(
            line,
            format!("{what}: {} is not a finite number", quote(w)),
        )),
    }
}

/// A rotation axis of a channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// x.
    X,
    /// y.
    Y,
    /// z.
    Z,
}

impl Axis {
    fn from_letter(c: char) -> Option<Axis> {
        match c.to_ascii_lowercase() {
            'x' => Some(Axis::X),
            'y' => Some(Axis::Y),
            'z' => Some(Axis::Z),
            _ => None,
        }
    }

    fn rotation(self, angle: f64) -> DMat3 {
        match self {
            Axis::X => DMat3::from_rotation_x(angle),
            Axis::Y => DMat3::from_rotation_y(angle),
            Axis::Z => DMat3::from_rotation_z(angle),
        }
    }
}

/// The rotation of angles about axes in order, the first turning first (`XYZ` = Rz Ry Rx).
fn rotation(axes: &[Axis], angles: &[f64]) -> DMat3 {
    axes.iter()
        .zip(angles)
        .fold(DMat3::IDENTITY, |m, (a, &v)| a.rotation(v) * m)
}

/// An axis order such as `XYZ`: each of X, Y, Z once.
fn axis_order(line: usize, w: &str) -> Result<Vec<Axis>, AsfError> {
    let axes: Vec<Axis> = w.chars().filter_map(Axis::from_letter).collect();
    let perm = axes.len() == 3
        && w.len() == 3
        && [Axis::X, Axis::Y, Axis::Z].iter().all(|a| axes.contains(a));
    if perm {
        Ok(axes)
    } else {
        Err(perr(
            line,
            format!("axis order {} is not a permutation of XYZ", quote(w)),
        ))
    }
}

/// One bone of the skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Bone {
    /// Its name, unique.
    pub name: String,
    /// Index of its parent bone in [`Asf::bones`]; `None` where the parent is the root.
    pub parent: Option<usize>,
    /// Unit direction at rest, in the world frame.
    pub direction: DVec3,
    /// Length, ASF length units.
    pub length: f64,
    /// Its frame C (from `axis`).
    pub axis: DMat3,
    /// Its rotation channels, in AMC order.
    pub dof: Vec<Axis>,
}

/// A parsed ASF skeleton; bones are in breadth-first order from the root (parents first).
#[derive(Clone, Debug, PartialEq)]
pub struct Asf {
    bones: Vec<Bone>,
    by_name: HashMap<String, usize>,
    /// Root channels: `Some(axis)` a translation (TX..), `None`+axis index a rotation.
    root_order: Vec<(bool, Axis)>,
    root_axis: DMat3,
    length_unit: f64,
    radians: bool,
}

/// The motion of an AMC file: one row of channel values a frame, in [`Asf`] channel order.
#[derive(Clone, Debug, PartialEq)]
pub struct Amc {
    channels: usize,
    values: Vec<f64>,
    numbers: Vec<i64>,
    radians: bool,
}

#[derive(Default)]
struct RawBone {
    line: usize,
    name: Option<String>,
    direction: Option<DVec3>,
    length: Option<f64>,
    axis: Option<([f64; 3], Vec<Axis>)>,
    dof: Vec<Axis>,
}

/// Splits a text into (1-based line, words) with comments (`#` ...) and blank lines dropped.
fn lines(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.split('#').next().unwrap_or("");
        let w: Vec<&str> = l.split_ascii_whitespace().collect();
        (!w.is_empty()).then_some((i + 1, w))
    })
}

fn three(line: usize, w: &[&str], what: &str) -> Result<[f64; 3], AsfError> {
    if w.len() < 4 {
        return Err(perr(line, format!("{what} needs three numbers")));
    }
    Ok([
        number(line, w[1], what)?,
        number(line, w[2], what)?,
        number(line, w[3], what)?,
    ])
}

/// Parses ASF text.
pub fn parse_asf(text: &str) -> Result<Asf, AsfError> {
    let t = AsfText::read(text)?;
    let root_order = t.root_order.unwrap_or_else(|| {
        [true, true, true, false, false, false]
            .into_iter()
            .zip([Axis::X, Axis::Y, Axis::Z, Axis::X, Axis::Y, Axis::Z])
            .collect()
    });
    // Bones in file order, then the tree.
    let (file_bones, names) = file_bones(t.raw, t.radians)?;
    let parent_of = parents(&t.hierarchy, &names, file_bones.len())?;
    let order = breadth_first(&parent_of, &file_bones, t.last_line)?;
    let bones = in_tree_order(&order, &parent_of, &file_bones);
    let by_name = bones
        .iter()
        .enumerate()
        .map(|(i, b)| (b.name.clone(), i))
        .collect();
    Ok(Asf {
        bones,
        by_name,
        root_order,
        root_axis: frame(&t.root_axis_order, t.root_orientation, t.radians),
        length_unit: t.length_unit,
        radians: t.radians,
    })
}

/// What an ASF's sections say, gathered line by line; the bones are checked and put in tree
/// order afterwards.
struct AsfText {
    /// The section being read (`units`, `root`, `bonedata`, `hierarchy`, ...).
    section: String,
    length_unit: f64,
    radians: bool,
    root_order: Option<Vec<(bool, Axis)>>,
    root_axis_order: Vec<Axis>,
    root_orientation: [f64; 3],
    raw: Vec<RawBone>,
    in_bone: bool,
    hierarchy: Vec<(usize, Vec<String>)>,
    in_hier: bool,
    saw_hier: bool,
    last_line: usize,
}

impl AsfText {
    /// Reads every line into its section, then checks the file did not end inside a bone and
    /// has a hierarchy.
    fn read(text: &str) -> Result<AsfText, AsfError> {
        let mut t = AsfText {
            section: String::new(),
            length_unit: 1.0,
            radians: false,
            root_order: None,
            root_axis_order: vec![Axis::X, Axis::Y, Axis::Z],
            root_orientation: [0.0; 3],
            raw: Vec::new(),
            in_bone: false,
            hierarchy: Vec::new(),
            in_hier: false,
            saw_hier: false,
            last_line: 1,
        };
        for (line, w) in lines(text) {
            t.last_line = line;
            t.line(line, &w)?;
        }
        if t.in_bone {
            return Err(perr(
                t.last_line,
                "the file ends inside a bone: `end` is missing",
            ));
        }
        if !t.saw_hier {
            return Err(perr(t.last_line, "the file has no :hierarchy section"));
        }
        Ok(t)
    }

    /// One line: a `:section` keyword starts a section, any other line goes to its section.
    fn line(&mut self, line: usize, w: &[&str]) -> Result<(), AsfError> {
        if let Some(s) = w[0].strip_prefix(':') {
            if self.in_bone {
                return Err(perr(
                    line,
                    format!("section :{s} inside a bone's begin/end"),
                ));
            }
            self.section = s.to_owned();
            self.in_hier = false;
            if s == "hierarchy" {
                self.saw_hier = true;
            }
            return Ok(());
        }
        match self.section.as_str() {
            "units" => self.units(line, w),
            "root" => self.root(line, w),
            "bonedata" => self.bonedata(line, w),
            "hierarchy" => self.hierarchy(line, w),
            _ => Ok(()), // :version, :name, :documentation and unknown sections
        }
    }

    /// A `:units` line: `length` (positive) and `angle` (deg or rad); others (mass) ignored.
    fn units(&mut self, line: usize, w: &[&str]) -> Result<(), AsfError> {
        match w[0] {
            "length" if w.len() > 1 => {
                self.length_unit = number(line, w[1], "units length")?;
                if self.length_unit <= 0.0 {
                    return Err(perr(line, "units length must be positive"));
                }
            }
            "angle" if w.len() > 1 => match w[1] {
                "deg" => self.radians = false,
                "rad" => self.radians = true,
                other => {
                    return Err(perr(
                        line,
                        format!("units angle {} is not deg or rad", quote(other)),
                    ));
                }
            },
            _ => {}
        }
        Ok(())
    }

    /// A `:root` line: its channel `order`, its `axis` order and its `orientation`.
    fn root(&mut self, line: usize, w: &[&str]) -> Result<(), AsfError> {
        match w[0] {
            "order" => self.root_order = Some(root_order(line, &w[1..])?),
            "axis" if w.len() > 1 => self.root_axis_order = axis_order(line, w[1])?,
            "orientation" => self.root_orientation = three(line, w, "root orientation")?,
            _ => {}
        }
        Ok(())
    }

    /// A `:bonedata` line: `begin`/`end` of a bone, or one of its fields.
    fn bonedata(&mut self, line: usize, w: &[&str]) -> Result<(), AsfError> {
        let key = w[0];
        match key {
            "begin" => {
                if self.in_bone {
                    return Err(perr(line, "`begin` inside a bone: `end` is missing"));
                }
                self.in_bone = true;
                self.raw.push(RawBone {
                    line,
                    ..Default::default()
                });
            }
            "end" => {
                if !self.in_bone {
                    return Err(perr(line, "`end` without `begin`"));
                }
                self.in_bone = false;
            }
            _ if !self.in_bone => {
                return Err(perr(
                    line,
                    format!("expected `begin`, found {}", quote(key)),
                ));
            }
            "name" if w.len() > 1 => self.bone().name = Some(w[1].into()),
            "direction" => {
                let d = DVec3::from_array(three(line, w, "direction")?);
                self.bone().direction = Some(d);
            }
            "length" if w.len() > 1 => {
                let l = number(line, w[1], "length")?;
                if l < 0.0 {
                    return Err(perr(line, "length must not be negative"));
                }
                self.bone().length = Some(l);
            }
            "axis" => {
                let a = three(line, w, "axis")?;
                let order = axis_order(line, w.get(4).copied().unwrap_or(""))?;
                self.bone().axis = Some((a, order));
            }
            "dof" => self.bone().dof = dof(line, &w[1..])?,
            _ => {} // id, limits and their continuation lines, bodymass, cofmass
        }
        Ok(())
    }

    /// The bone being read (between `begin` and `end`).
    fn bone(&mut self) -> &mut RawBone {
        self.raw.last_mut().expect("in a bone")
    }

    /// A `:hierarchy` line: `begin`, `end`, or a parent and its children between them.
    fn hierarchy(&mut self, line: usize, w: &[&str]) -> Result<(), AsfError> {
        match w[0] {
            "begin" => self.in_hier = true,
            "end" => self.in_hier = false,
            _ if self.in_hier => self
                .hierarchy
                .push((line, w.iter().map(|s| s.to_string()).collect())),
            key => {
                return Err(perr(
                    line,
                    format!("expected `begin`, found {}", quote(key)),
                ));
            }
        }
        Ok(())
    }
}

/// The root's channels (`order TX TY TZ RX RY RZ`): each a translation or rotation about an
/// axis, none twice.
fn root_order(line: usize, words: &[&str]) -> Result<Vec<(bool, Axis)>, AsfError> {
    channels(
        line,
        words,
        |c| {
            let u = c.to_ascii_uppercase();
            let ax = u.chars().nth(1).and_then(Axis::from_letter);
            match (u.chars().next(), ax, u.len()) {
                (Some('T'), Some(a), 2) => Some((true, a)),
                (Some('R'), Some(a), 2) => Some((false, a)),
                _ => None,
            }
        },
        |q| format!("root order: {q} is not TX..TZ or RX..RZ"),
        |q| format!("root order lists {q} twice"),
    )
}

/// A bone's rotation channels (`dof rx ry rz`): rotations only, none twice.
fn dof(line: usize, words: &[&str]) -> Result<Vec<Axis>, AsfError> {
    channels(
        line,
        words,
        |d| match d {
            "rx" => Some(Axis::X),
            "ry" => Some(Axis::Y),
            "rz" => Some(Axis::Z),
            _ => None,
        },
        |q| format!("dof {q} is not supported (only rx, ry, rz)"),
        |q| format!("dof {q} listed twice"),
    )
}

/// Channels, one a word as `channel` reads it, none twice; `unknown` and `twice` word the
/// error about a word (given quoted) that is not a channel or repeats one.
fn channels<T: PartialEq>(
    line: usize,
    words: &[&str],
    channel: impl Fn(&str) -> Option<T>,
    unknown: impl Fn(String) -> String,
    twice: impl Fn(String) -> String,
) -> Result<Vec<T>, AsfError> {
    let mut out = Vec::new();
    for w in words {
        let c = channel(w).ok_or_else(|| perr(line, unknown(quote(w))))?;
        if out.contains(&c) {
            return Err(perr(line, twice(quote(w))));
        }
        out.push(c);
    }
    Ok(out)
}

/// The frame of three angles (`axis`, `orientation`; degrees unless `radians`) turned in `order`.
fn frame(order: &[Axis], angles: [f64; 3], radians: bool) -> DMat3 {
    let angle = |v: f64| if radians { v } else { v.to_radians() };
    // The three numbers are the angles about x, y and z; the order says which turns first.
    rotation(
        order,
        &order
            .iter()
            .map(|&ax| angle(angles[ax as usize]))
            .collect::<Vec<_>>(),
    )
}

/// The bones in file order, checked (a name not `root` nor taken, a direction not zero, a
/// length), with each name's index; their parents are set from the hierarchy later.
fn file_bones(
    raw: Vec<RawBone>,
    radians: bool,
) -> Result<(Vec<Bone>, HashMap<String, usize>), AsfError> {
    let mut names: HashMap<String, usize> = HashMap::new();
    let mut file_bones = Vec::with_capacity(raw.len());
    for r in raw {
        let name = r.name.ok_or_else(|| perr(r.line, "the bone has no name"))?;
        if name == "root" || names.contains_key(&name) {
            return Err(perr(
                r.line,
                format!("duplicate bone name {}", quote(&name)),
            ));
        }
        let direction = r
            .direction
            .ok_or_else(|| perr(r.line, format!("bone {} has no direction", quote(&name))))?;
        let n = direction.length();
        if !(n > 1e-12 && n.is_finite()) {
            return Err(perr(
                r.line,
                format!("bone {}: direction is zero", quote(&name)),
            ));
        }
        let length = r
            .length
            .ok_or_else(|| perr(r.line, format!("bone {} has no length", quote(&name))))?;
        let (a, order) = r
            .axis
            .unwrap_or(([0.0; 3], vec![Axis::X, Axis::Y, Axis::Z]));
        names.insert(name.clone(), file_bones.len());
        file_bones.push(Bone {
            name,
            parent: None,
            direction: direction / n,
            length,
            axis: frame(&order, a, radians),
            dof: r.dof,
        });
    }
    Ok((file_bones, names))
}

/// Parent of each of `count` bones in file order from the hierarchy's lines: None unassigned,
/// Some(None) the root.
fn parents(
    hierarchy: &[(usize, Vec<String>)],
    names: &HashMap<String, usize>,
    count: usize,
) -> Result<Vec<Option<Option<usize>>>, AsfError> {
    let mut parent_of: Vec<Option<Option<usize>>> = vec![None; count];
    for (line, w) in hierarchy {
        let p =
            match w[0].as_str() {
                "root" => None,
                n => Some(*names.get(n).ok_or_else(|| {
                    perr(*line, format!("hierarchy: {} is not a bone", quote(n)))
                })?),
            };
        for c in &w[1..] {
            let ci = *names
                .get(c)
                .ok_or_else(|| perr(*line, format!("hierarchy: {} is not a bone", quote(c))))?;
            if parent_of[ci].is_some() {
                return Err(perr(
                    *line,
                    format!("hierarchy: bone {} has two parents", quote(c)),
                ));
            }
            parent_of[ci] = Some(p);
        }
    }
    Ok(parent_of)
}

/// The file-order indices of the bones breadth first from the root: an error names the first
/// bone the root does not reach.
fn breadth_first(
    parent_of: &[Option<Option<usize>>],
    file_bones: &[Bone],
    last_line: usize,
) -> Result<Vec<usize>, AsfError> {
    // Breadth first from the root: parents before children, cycles and orphans left out.
    let mut children: HashMap<Option<usize>, Vec<usize>> = HashMap::new();
    for (i, q) in parent_of.iter().enumerate() {
        if let Some(p) = q {
            children.entry(*p).or_default().push(i);
        }
    }
    let mut order: Vec<usize> = Vec::with_capacity(file_bones.len());
    let mut queue: std::collections::VecDeque<Option<usize>> = [None].into();
    while let Some(p) = queue.pop_front() {
        for &c in children.get(&p).map_or(&[][..], |v| v.as_slice()) {
            order.push(c);
            queue.push_back(Some(c));
        }
    }
    if order.len() != file_bones.len() {
        let mut reached = vec![false; file_bones.len()];
        order.iter().for_each(|&i| reached[i] = true);
        let lost = reached.iter().position(|r| !r).expect("one is missing");
        return Err(perr(
            last_line,
            format!(
                "bone {} is not reached from the root in the hierarchy",
                quote(&file_bones[lost].name)
            ),
        ));
    }
    Ok(order)
}

/// The bones in `order` (file-order indices), each parent given as its index in that order.
fn in_tree_order(
    order: &[usize],
    parent_of: &[Option<Option<usize>>],
    file_bones: &[Bone],
) -> Vec<Bone> {
    let mut new_index = vec![0; file_bones.len()];
    for (k, &i) in order.iter().enumerate() {
        new_index[i] = k;
    }
    order
        .iter()
        .map(|&i| Bone {
            parent: parent_of[i].flatten().map(|p| new_index[p]),
            ..file_bones[i].clone()
        })
        .collect()
}

impl Asf {
    /// The bones, parents before children.
    pub fn bones(&self) -> &[Bone] {
        &self.bones
    }

    /// Index of the bone called `name`.
    pub fn bone_index(&self, name: &str) -> Option<usize> {
        self.by_name.get(name).copied()
    }

    /// `:units length` (the CMU files: 0.45).
    pub fn length_unit(&self) -> f64 {
        self.length_unit
    }

    /// Metres a length unit: 0.0254 / `:units length` (SPEC 9).
    pub fn metres_per_unit(&self) -> f64 {
        0.0254 / self.length_unit
    }

    /// Values a frame: the root's, then each bone's dof, in bone order.
    pub fn channel_count(&self) -> usize {
        self.root_order.len() + self.bones.iter().map(|b| b.dof.len()).sum::<usize>()
    }

    /// The root position and each bone's end at one frame's row, ASF length units.
    pub fn bone_ends(&self, row: &[f64], radians: bool) -> (DVec3, Vec<DVec3>) {
        let ang = |v: f64| if radians { v } else { v.to_radians() };
        let mut t = DVec3::ZERO;
        let mut raxes = Vec::new();
        let mut rvals = Vec::new();
        for (&(trans, a), &v) in self.root_order.iter().zip(row) {
            if trans {
                t[a as usize] = v;
            } else {
                raxes.push(a);
                rvals.push(ang(v));
            }
        }
        let c = self.root_axis;
        let w_root = c * rotation(&raxes, &rvals) * c.transpose();
        let mut k = self.root_order.len();
        let mut world = Vec::with_capacity(self.bones.len());
        let mut ends = Vec::with_capacity(self.bones.len());
        for b in &self.bones {
            let vals: Vec<f64> = row[k..k + b.dof.len()].iter().map(|&v| ang(v)).collect();
            k += b.dof.len();
            let (wp, start) = match b.parent {
                Some(p) => (world[p], ends[p]),
                None => (w_root, t),
            };
            let w: DMat3 = wp * b.axis * rotation(&b.dof, &vals) * b.axis.transpose();
            ends.push(start + w * (b.direction * b.length));
            world.push(w);
        }
        (t, ends)
    }

    /// One [`Person`] a frame in metres: each joint the mean of its bones' ends (`root` the root).
    pub fn persons(&self, amc: &Amc, mapping: &JointMapping) -> Result<Vec<Person>, AsfError> {
        let mut idx: [Vec<Option<usize>>; NJ] = Default::default();
        for (k, ids) in idx.iter_mut().enumerate() {
            for n in mapping.names(k) {
                ids.push(match n.as_str() {
                    "root" => None,
                    _ => Some(self.bone_index(n).ok_or_else(|| AsfError::MissingBone {
                        joint: NAMES[k],
                        name: n.clone(),
                    })?),
                });
            }
        }
        let mut out = Vec::with_capacity(amc.frame_count());
        for f in 0..amc.frame_count() {
            let (root, ends) = self.bone_ends(amc.frame(f), amc.radians);
            let p: Person = std::array::from_fn(|j| {
                let s: DVec3 = idx[j].iter().map(|i| i.map_or(root, |i| ends[i])).sum();
                s / idx[j].len() as f64 * mapping.scale()
            });
            if !p.iter().all(|v| v.is_finite()) {
                return Err(AsfError::NonFinite { frame: f });
            }
            out.push(p);
        }
        Ok(out)
    }
}

/// The SPEC 9 mapping of CMU bones to the 17 joints, in metres for this skeleton's units.
pub fn cmu_mapping(asf: &Asf) -> JointMapping {
    let names = [
        "root",
        "rhipjoint",
        "rfemur",
        "rtibia",
        "lhipjoint",
        "lfemur",
        "ltibia",
        "upperback",
        "thorax",
        "upperneck",
        "head",
        "lclavicle",
        "lhumerus",
        "lradius",
        "rclavicle",
        "rhumerus",
        "rradius",
    ];
    JointMapping::new(asf.metres_per_unit(), names.map(|n| vec![n.to_owned()]))
        .expect("a valid mapping")
}

/// Parses AMC text for the skeleton `asf`.
pub fn parse_amc(text: &str, asf: &Asf) -> Result<Amc, AsfError> {
    let channels = asf.channel_count();
    // Where each bone's values go in a row; the root is `usize::MAX`.
    let mut slot: HashMap<&str, (usize, usize, usize)> = HashMap::new();
    slot.insert("root", (usize::MAX, 0, asf.root_order.len()));
    let mut k = asf.root_order.len();
    for (i, b) in asf.bones.iter().enumerate() {
        slot.insert(&b.name, (i, k, b.dof.len()));
        k += b.dof.len();
    }
    let mut radians = asf.radians;
    let mut values: Vec<f64> = Vec::new();
    let mut numbers: Vec<i64> = Vec::new();
    let mut seen = vec![false; asf.bones.len() + 1];
    let mut frame_line = 0;
    // At a frame's end, every bone with channels (and the root) must have been given.
    let finish = |seen: &mut [bool], frame_line: usize, numbers: &[i64]| {
        if let Some(&n) = numbers.last()
            && let Some(i) = seen.iter().position(|s| !s)
        {
            let name = asf.bones.get(i).map_or("root", |b| b.name.as_str());
            return Err(perr(
                frame_line,
                format!("frame {n}: bone {} is missing", quote(name)),
            ));
        }
        seen.iter_mut().for_each(|s| *s = false);
        Ok(())
    };
    for (line, w) in lines(text) {
        let key = w[0];
        if let Some(s) = key.strip_prefix(':') {
            match s {
                "DEGREES" | "degrees" => radians = false,
                "RADIANS" | "radians" => radians = true,
                _ => {}
            }
            continue;
        }
        if w.len() == 1
            && let Ok(n) = key.parse::<i64>()
        {
            finish(&mut seen, frame_line, &numbers)?;
            // Every bone without channels counts as seen.
            for (i, b) in asf.bones.iter().enumerate() {
                seen[i] = b.dof.is_empty();
            }
            if let Some(&p) = numbers.last()
                && n <= p
            {
                return Err(perr(line, format!("frame {n} follows frame {p}")));
            }
            numbers.push(n);
            values.resize(values.len() + channels, 0.0);
            frame_line = line;
            continue;
        }
        if numbers.is_empty() {
            return Err(perr(
                line,
                format!("expected a frame number, found {}", quote(key)),
            ));
        }
        let &(i, at, n) = slot.get(key).ok_or_else(|| {
            perr(
                line,
                format!("{} is not a bone of the skeleton", quote(key)),
            )
        })?;
        let si = if i == usize::MAX { asf.bones.len() } else { i };
        if seen[si] && !(si < asf.bones.len() && asf.bones[si].dof.is_empty()) {
            return Err(perr(
                line,
                format!("bone {} appears twice in the frame", quote(key)),
            ));
        }
        seen[si] = true;
        if w.len() - 1 != n {
            return Err(perr(
                line,
                format!(
                    "bone {} needs {n} values, found {}",
                    quote(key),
                    w.len() - 1
                ),
            ));
        }
        let row = values.len() - channels;
        for (j, v) in w[1..].iter().enumerate() {
            values[row + at + j] = number(line, v, &format!("bone {}", quote(key)))?;
        }
    }
    finish(&mut seen, frame_line, &numbers)?;
    Ok(Amc {
        channels,
        values,
        numbers,
        radians,
    })
}

impl Amc {
    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.numbers.len()
    }

    /// The frame numbers as written.
    pub fn frame_numbers(&self) -> &[i64] {
        &self.numbers
    }

    /// The channel values of frame `f` (root, then bones in [`Asf::bones`] order).
    ///
    /// # Panics
    /// If `f >= self.frame_count()`.
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.values[f * self.channels..(f + 1) * self.channels]
    }
}

fn read_text(path: &Path) -> Result<String, AsfError> {
    crate::read_text(path, "an ASF or AMC text file").map_err(|error| AsfError::Io {
        path: path.to_owned(),
        error,
    })
}

fn in_file(path: &Path) -> impl FnOnce(AsfError) -> AsfError + '_ {
    |e| AsfError::File {
        path: path.to_owned(),
        error: Box::new(e),
    }
}

/// Reads an ASF file; errors name the file.
pub fn read_asf(path: impl AsRef<Path>) -> Result<Asf, AsfError> {
    let path = path.as_ref();
    parse_asf(&read_text(path)?).map_err(in_file(path))
}

/// Reads an AMC file for `asf`; errors name the file.
pub fn read_amc(path: impl AsRef<Path>, asf: &Asf) -> Result<Amc, AsfError> {
    let path = path.as_ref();
    parse_amc(&read_text(path)?, asf).map_err(in_file(path))
}

/// Reads an ASF/AMC take as one person a frame, under `mapping` (default: [`cmu_mapping`]).
pub fn load_persons(
    asf: impl AsRef<Path>,
    amc: impl AsRef<Path>,
    mapping: Option<&JointMapping>,
) -> Result<Vec<Person>, AsfError> {
    let skel = read_asf(asf)?;
    let motion = read_amc(amc.as_ref(), &skel)?;
    let m = mapping.cloned().unwrap_or_else(|| cmu_mapping(&skel));
    skel.persons(&motion, &m).map_err(in_file(amc.as_ref()))
}

#[cfg(test)]
mod tests;
