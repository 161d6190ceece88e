//! The BVH reader: words with their lines, the joint tree, the motion rows.

use super::*;

/// Words of the text, each with its 1-based line, with one word of look-ahead.
struct Cursor<'a> {
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    words: std::str::SplitAsciiWhitespace<'a>,
    line: usize,
    peeked: Option<(usize, &'a str)>,
}

impl<'a> Cursor<'a> {
    fn new(text: &'a str) -> Self {
        Cursor {
            lines: text.lines().enumerate(),
            words: "".split_ascii_whitespace(),
            line: 1,
            peeked: None,
        }
    }

    fn next(&mut self) -> Option<(usize, &'a str)> {
        if let Some(p) = self.peeked.take() {
            return Some(p);
        }
        loop {
            if let Some(w) = self.words.next() {
                return Some((self.line, w));
            }
            let (i, l) = self.lines.next()?;
            self.line = i + 1;
            self.words = l.split_ascii_whitespace();
        }
    }

    fn peek(&mut self) -> Option<(usize, &'a str)> {
        if self.peeked.is_none() {
            self.peeked = self.next();
        }
        self.peeked
    }

    /// The next word, or an error at the end of the text saying what was expected.
    fn want(&mut self, what: &str) -> Result<(usize, &'a str), BvhError> {
        self.next().ok_or_else(|| {
            perr(
                self.line,
                format!("the file ends where {what} was expected"),
            )
        })
    }

    /// Requires the next word to be `word`.
    fn require(&mut self, word: &str, context: &str) -> Result<usize, BvhError> {
        let (line, w) = self.want(&format!("`{word}` {context}"))?;
        if w == word {
            Ok(line)
        } else {
            Err(perr(
                line,
                format!("expected `{word}` {context}, found {}", quote(w)),
            ))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, BvhError> {
        let (line, w) = self.want(what)?;
        finite(w).map_err(|why| perr(line, format!("{what}: {} {why}", quote(w))))
    }
}

/// A finite number, or why the word is not one.
fn finite(w: &str) -> Result<f64, &'static str> {
    match w.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) if v.is_nan() => Err("is NaN, not a finite number"),
        Ok(_) => Err("is infinite, not a finite number"),
        Err(_) => Err("is not a number"),
    }
}

#[derive(Default)]
struct Builder {
    joints: Vec<Joint>,
    by_name: HashMap<String, usize>,
    channels: usize,
}

impl Builder {
    /// Reads `name { OFFSET x y z [CHANNELS ..]` after `ROOT`/`JOINT`; returns the joint's index.
    fn open_joint(
        &mut self,
        cur: &mut Cursor<'_>,
        parent: Option<usize>,
    ) -> Result<usize, BvhError> {
        let (line, name) = cur.want("a joint name")?;
        if name == "{" || name == "}" {
            return Err(perr(line, format!("expected a joint name, found `{name}`")));
        }
        if self.by_name.contains_key(name) {
            return Err(perr(line, format!("duplicate joint name {}", quote(name))));
        }
        let ctx = format!("after joint name {}", quote(name));
        cur.require("{", &ctx)?;
        cur.require("OFFSET", &format!("to open joint {}", quote(name)))?;
        let mut offset = DVec3::ZERO;
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            offset[k] = cur.number(&format!("OFFSET {axis} of joint {}", quote(name)))?;
        }
        let first_channel = self.channels;
        let mut channels = Vec::new();
        if let Some((_, "CHANNELS")) = cur.peek() {
            cur.next();
            let (line, w) = cur.want("the channel count")?;
            let n = match w.parse::<usize>() {
                Ok(n) if n <= 6 => n,
                _ => {
                    return Err(perr(
                        line,
                        format!(
                            "CHANNELS of joint {}: {} is not a channel count 0..=6",
                            quote(name),
                            quote(w)
                        ),
                    ));
                }
            };
            for _ in 0..n {
                let (line, w) = cur.want("a channel name")?;
                let ch = Channel::from_name(w).ok_or_else(|| {
                    perr(
                        line,
                        format!(
                            "joint {}: {} is not a channel name (Xposition, Yposition, \
                             Zposition, Xrotation, Yrotation, Zrotation)",
                            quote(name),
                            quote(w)
                        ),
                    )
                })?;
                if channels.contains(&ch) {
                    return Err(perr(
                        line,
                        format!("joint {}: channel {ch} listed twice", quote(name)),
                    ));
                }
                channels.push(ch);
            }
            self.channels += n;
        }
        let index = self.joints.len();
        self.by_name.insert(name.to_owned(), index);
        self.joints.push(Joint {
            name: name.to_owned(),
            parent,
            offset,
            channels,
            first_channel,
            end_sites: Vec::new(),
        });
        Ok(index)
    }

    /// The joint and channel of a row's channel index, for messages.
    fn channel_label(&self, c: usize) -> String {
        for j in &self.joints {
            if c >= j.first_channel && c < j.first_channel + j.channels.len() {
                return format!("{} {}", j.name, j.channels[c - j.first_channel]);
            }
        }
        "?".into()
    }
}

/// Parses BVH text (see the module doc for what is accepted).
pub fn parse(text: &str) -> Result<Bvh, BvhError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut cur = Cursor::new(text);
    cur.require("HIERARCHY", "at the start of the file")?;
    cur.require("ROOT", "after HIERARCHY")?;
    let mut b = Builder::default();
    let root = b.open_joint(&mut cur, None)?;
    let mut stack = vec![root];
    while let Some(&top) = stack.last() {
        let Some((line, w)) = cur.next() else {
            return Err(perr(
                cur.line,
                format!(
                    "the file ends inside joint {}; expected `}}`",
                    quote(&b.joints[top].name)
                ),
            ));
        };
        match w {
            "JOINT" => {
                if stack.len() >= MAX_DEPTH {
                    return Err(perr(line, format!("joints nest deeper than {MAX_DEPTH}")));
                }
                let j = b.open_joint(&mut cur, Some(top))?;
                stack.push(j);
            }
            "End" => {
                cur.require("Site", "after `End`")?;
                cur.require("{", "after `End Site`")?;
                cur.require("OFFSET", "in End Site")?;
                let mut o = DVec3::ZERO;
                for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                    o[k] = cur.number(&format!(
                        "End Site OFFSET {axis} of joint {}",
                        quote(&b.joints[top].name)
                    ))?;
                }
                cur.require("}", "to close End Site")?;
                b.joints[top].end_sites.push(o);
            }
            "}" => {
                stack.pop();
            }
            _ => {
                return Err(perr(
                    line,
                    format!(
                        "expected JOINT, End Site or `}}` in joint {}, found {}",
                        quote(&b.joints[top].name),
                        quote(w)
                    ),
                ));
            }
        }
    }
    match cur.next() {
        Some((_, "MOTION")) => {}
        Some((line, "ROOT")) => {
            return Err(perr(line, "a second ROOT: only one is supported"));
        }
        Some((line, w)) => {
            return Err(perr(
                line,
                format!("expected MOTION after the hierarchy, found {}", quote(w)),
            ));
        }
        None => {
            return Err(perr(
                cur.line,
                "the file ends after the hierarchy: MOTION is missing",
            ));
        }
    }
    if b.channels == 0 {
        return Err(perr(cur.line, "the hierarchy declares no channels"));
    }
    let frames_line = cur.require("Frames:", "after MOTION")?;
    let (line, w) = cur.want("the frame count")?;
    let frames: usize = w
        .parse()
        .map_err(|_| perr(line, format!("Frames: {} is not a frame count", quote(w))))?;
    cur.require("Frame", "after the frame count")?;
    cur.require("Time:", "after `Frame`")?;
    let (line, w) = cur.want("the frame time")?;
    let frame_time = match finite(w) {
        Ok(t) if t >= 0.0 => t,
        Ok(_) => return Err(perr(line, format!("Frame Time: {} is negative", quote(w)))),
        Err(why) => return Err(perr(line, format!("Frame Time: {} {why}", quote(w)))),
    };
    if let Some(w) = cur.words.next() {
        return Err(perr(
            line,
            format!("unexpected {} after the frame time", quote(w)),
        ));
    }

    let c = b.channels;
    // The header count is not trusted for allocation: each number takes at least two bytes.
    let mut motion = Vec::with_capacity(frames.saturating_mul(c).min(text.len() / 2 + 1));
    let mut read = 0usize;
    let mut last_line = cur.line;
    for (i, l) in cur.lines.by_ref() {
        let line = i + 1;
        last_line = line;
        let mut words = l.split_ascii_whitespace().peekable();
        if words.peek().is_none() {
            continue;
        }
        if read == frames {
            return Err(perr(
                line,
                format!(
                    "more frames than the {frames} that `Frames:` (line {frames_line}) announces"
                ),
            ));
        }
        let mut found = 0usize;
        for w in words {
            if found < c {
                let v = finite(w).map_err(|why| {
                    perr(
                        line,
                        format!(
                            "frame {read}, number {} ({}): {} {why}",
                            found + 1,
                            b.channel_label(found),
                            quote(w)
                        ),
                    )
                })?;
                motion.push(v);
            }
            found += 1;
        }
        if found != c {
            return Err(perr(
                line,
                format!("expected {c} numbers in frame {read}, found {found}"),
            ));
        }
        read += 1;
    }
    if read < frames {
        return Err(perr(
            last_line,
            format!(
                "the file ends after {read} frames; `Frames:` (line {frames_line}) says {frames}"
            ),
        ));
    }
    Ok(Bvh {
        joints: b.joints,
        by_name: b.by_name,
        channels: c,
        frame_time,
        motion,
        path: None,
    })
}

/// Reads and parses a BVH file; errors name the file.
pub fn read(path: impl AsRef<Path>) -> Result<Bvh, BvhError> {
    let path = path.as_ref();
    let text = crate::read_text(path, "a BVH file").map_err(|error| BvhError::Io {
        path: path.to_owned(),
        error,
    })?;
    let mut bvh = parse(&text).map_err(|e| BvhError::File {
        path: path.to_owned(),
        error: Box::new(e),
    })?;
    bvh.path = Some(path.to_owned());
    Ok(bvh)
}
