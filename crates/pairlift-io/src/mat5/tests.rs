//! Tests of the MAT-5 reader: hand-built files, the Akhter & Black files in place, fuzzing.

use super::*;
use std::io::Write;

/// A tiny encoder for Level-5 elements, enough to build test files.
mod enc {
    use std::io::Write;

    pub fn tag(big: bool, ty: u32, n: usize) -> Vec<u8> {
        let mut v = Vec::new();
        let (a, b) = (ty, n as u32);
        if big {
            v.extend(a.to_be_bytes());
            v.extend(b.to_be_bytes());
        } else {
            v.extend(a.to_le_bytes());
            v.extend(b.to_le_bytes());
        }
        v
    }

    /// A full-format element, padded to 8 bytes.
    pub fn elem(big: bool, ty: u32, data: &[u8]) -> Vec<u8> {
        let mut v = tag(big, ty, data.len());
        v.extend(data);
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
        v
    }

    /// A small-format element (at most 4 bytes of data).
    pub fn small(big: bool, ty: u32, data: &[u8]) -> Vec<u8> {
        assert!(data.len() <= 4);
        let w = ((data.len() as u32) << 16) | ty;
        let mut v = if big {
            w.to_be_bytes().to_vec()
        } else {
            w.to_le_bytes().to_vec()
        };
        v.extend(data);
        v.resize(8, 0);
        v
    }

    pub fn i32s(big: bool, xs: &[i32]) -> Vec<u8> {
        xs.iter()
            .flat_map(|x| {
                if big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }

    pub fn u16s(big: bool, xs: &[u16]) -> Vec<u8> {
        xs.iter()
            .flat_map(|x| {
                if big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }

    pub fn f64s(big: bool, xs: &[f64]) -> Vec<u8> {
        xs.iter()
            .flat_map(|x| {
                if big {
                    x.to_be_bytes()
                } else {
                    x.to_le_bytes()
                }
            })
            .collect()
    }

    /// An miMATRIX element: flags, dims, name, then the given body sub-elements.
    pub fn matrix(
        big: bool,
        class: u8,
        flags: u32,
        dims: &[i32],
        name: &str,
        body: &[Vec<u8>],
    ) -> Vec<u8> {
        let mut inner = Vec::new();
        let mut fl = Vec::new();
        let w = flags | class as u32;
        fl.extend(if big {
            w.to_be_bytes()
        } else {
            w.to_le_bytes()
        });
        fl.extend([0u8; 4]);
        inner.extend(elem(big, 6, &fl));
        inner.extend(elem(big, 5, &i32s(big, dims)));
        if name.len() <= 4 {
            inner.extend(small(big, 1, name.as_bytes()));
        } else {
            inner.extend(elem(big, 1, name.as_bytes()));
        }
        for b in body {
            inner.extend(b);
        }
        let mut v = tag(big, 14, inner.len());
        v.extend(inner);
        v
    }

    pub fn double(big: bool, dims: &[i32], name: &str, data: &[f64]) -> Vec<u8> {
        matrix(big, 6, 0, dims, name, &[elem(big, 9, &f64s(big, data))])
    }

    pub fn header(big: bool) -> Vec<u8> {
        let mut h = b"MATLAB 5.0 MAT-file, written by the pairlift test encoder".to_vec();
        h.resize(116, b' ');
        h.extend([0u8; 8]);
        if big {
            h.extend([0x01, 0x00, b'M', b'I']);
        } else {
            h.extend([0x00, 0x01, b'I', b'M']);
        }
        h
    }

    pub fn file(big: bool, elems: &[Vec<u8>]) -> Vec<u8> {
        let mut f = header(big);
        for e in elems {
            f.extend(e);
        }
        f
    }

    pub fn compressed(big: bool, element: &[u8]) -> Vec<u8> {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(element).unwrap();
        let c = z.finish().unwrap();
        let mut v = tag(big, 15, c.len());
        v.extend(c);
        v
    }
}

fn sample_file(big: bool) -> Vec<u8> {
    use enc::*;
    let cell = matrix(
        big,
        1,
        0,
        &[1, 2],
        "c",
        &[
            double(big, &[1, 1], "", &[7.0]),
            matrix(
                big,
                4,
                0,
                &[1, 2],
                "",
                &[elem(big, 4, &u16s(big, &[b'h' as u16, b'i' as u16]))],
            ),
        ],
    );
    file(
        big,
        &[
            double(big, &[2, 3], "m", &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            cell,
            compressed(
                big,
                &double(big, &[2, 1, 2], "cube", &[1.5, -2.5, 0.0, f64::NAN]),
            ),
        ],
    )
}

#[test]
fn mat5_reads_hand_built_numeric_cell_char_and_compressed() {
    for big in [false, true] {
        let f = parse(&sample_file(big)).expect("parses");
        assert_eq!(f.big_endian, big);
        assert!(f.header.starts_with("MATLAB 5.0 MAT-file"));
        assert_eq!(f.names().collect::<Vec<_>>(), ["m", "c", "cube"]);
        let (d, x) = f.get("m").and_then(MatValue::as_numeric).unwrap();
        assert_eq!(d, [2, 3]);
        assert_eq!(x, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let (d, items) = f.get("c").and_then(MatValue::as_cell).unwrap();
        assert_eq!(d, [1, 2]);
        assert_eq!(items[0].scalar(), Some(7.0));
        assert_eq!(items[1].as_str(), Some("hi"));
        let (d, x) = f.get("cube").and_then(MatValue::as_numeric).unwrap();
        assert_eq!(d, [2, 1, 2]);
        assert_eq!(&x[..3], [1.5, -2.5, 0.0]);
        assert!(x[3].is_nan());
        assert!(f.get("nope").is_none());
    }
}

#[test]
fn mat5_converts_narrow_storage_types_and_small_elements() {
    use enc::*;
    let big = false;
    // A double array stored as miINT8 in a small element, one as miUINT16, one as miINT16.
    let a = matrix(big, 6, 0, &[1, 3], "a", &[small(big, 1, &[0xff, 2, 0x80])]);
    let b = matrix(
        big,
        6,
        0,
        &[1, 2],
        "b",
        &[elem(big, 4, &[0x34, 0x12, 0xff, 0xff])],
    );
    let c = matrix(
        big,
        10,
        0,
        &[2, 1],
        "c",
        &[small(big, 3, &[0xfe, 0xff, 0x05, 0x00])],
    );
    // single, uint32, int64
    let s = matrix(
        big,
        7,
        0,
        &[1, 1],
        "s",
        &[small(big, 7, &0.5f32.to_le_bytes())],
    );
    let u = matrix(
        big,
        13,
        0,
        &[1, 1],
        "u",
        &[small(big, 6, &4_000_000_000u32.to_le_bytes())],
    );
    let l = matrix(
        big,
        14,
        0,
        &[1, 1],
        "l",
        &[elem(big, 12, &(-3i64).to_le_bytes())],
    );
    // logical
    let g = matrix(
        big,
        9,
        FLAG_LOGICAL,
        &[1, 3],
        "g",
        &[small(big, 2, &[1, 0, 1])],
    );
    // complex
    let z = matrix(
        big,
        6,
        FLAG_COMPLEX,
        &[1, 1],
        "z",
        &[
            elem(big, 9, &f64s(big, &[1.0])),
            elem(big, 9, &f64s(big, &[-1.0])),
        ],
    );
    let f = parse(&file(big, &[a, b, c, s, u, l, g, z])).unwrap();
    assert_eq!(
        f.get("a").unwrap().as_numeric().unwrap().1,
        [-1.0, 2.0, -128.0]
    );
    assert_eq!(
        f.get("b").unwrap().as_numeric().unwrap().1,
        [4660.0, 65535.0]
    );
    assert_eq!(f.get("c").unwrap().as_numeric().unwrap().1, [-2.0, 5.0]);
    assert_eq!(f.get("s").unwrap().scalar(), Some(0.5));
    assert_eq!(f.get("u").unwrap().scalar(), Some(4e9));
    assert_eq!(f.get("l").unwrap().scalar(), Some(-3.0));
    match f.get("g").unwrap() {
        MatValue::Numeric { class, data, .. } => {
            assert_eq!(*class, NumClass::Logical);
            assert_eq!(data, &[1.0, 0.0, 1.0]);
        }
        v => panic!("{v:?}"),
    }
    match f.get("z").unwrap() {
        MatValue::Numeric { data, imag, .. } => {
            assert_eq!(data, &[1.0]);
            assert_eq!(imag.as_deref(), Some(&[-1.0][..]));
        }
        v => panic!("{v:?}"),
    }
}

#[test]
fn mat5_reads_structs_char_matrices_and_empties() {
    use enc::*;
    let big = false;
    let mut names = b"alpha".to_vec();
    names.resize(8, 0);
    names.extend(b"b");
    names.resize(16, 0);
    let st = matrix(
        big,
        2,
        0,
        &[1, 2],
        "st",
        &[
            small(big, 5, &8i32.to_le_bytes()),
            elem(big, 1, &names),
            double(big, &[1, 1], "", &[1.0]),
            tag(big, 14, 0), // an empty field value
            double(big, &[1, 1], "", &[3.0]),
            double(big, &[1, 1], "", &[4.0]),
        ],
    );
    // 2x3 char array "abc" / "def", column-major, as uint16.
    let chars: Vec<u8> = "adbecf".bytes().flat_map(|c| [c, 0]).collect();
    let ch = matrix(big, 4, 0, &[2, 3], "ch", &[elem(big, 4, &chars)]);
    let utf = matrix(big, 4, 0, &[1, 2], "utf", &[elem(big, 16, "é!".as_bytes())]);
    let empty = double(big, &[0, 0], "e", &[]);
    let f = parse(&file(big, &[st, ch, utf, empty])).unwrap();
    let st = f.get("st").unwrap();
    assert_eq!(st.dims(), Some(&[1, 2][..]));
    assert_eq!(st.field(0, "alpha").and_then(MatValue::scalar), Some(1.0));
    assert_eq!(st.field(0, "b").and_then(MatValue::dims), Some(&[0, 0][..]));
    assert_eq!(st.field(1, "alpha").and_then(MatValue::scalar), Some(3.0));
    assert_eq!(st.field(1, "b").and_then(MatValue::scalar), Some(4.0));
    assert!(st.field(2, "b").is_none());
    assert_eq!(f.get("ch").unwrap().as_str(), Some("abc\ndef"));
    assert_eq!(f.get("utf").unwrap().as_str(), Some("é!"));
    assert_eq!(
        f.get("e").unwrap().as_numeric().unwrap(),
        (&[0, 0][..], &[][..])
    );
}

#[test]
fn mat5_skips_unsupported_classes_but_keeps_the_rest() {
    use enc::*;
    let big = false;
    // A sparse array (class 5): body not decoded.
    let sp = matrix(
        big,
        5,
        0,
        &[2, 2],
        "sp",
        &[
            elem(big, 5, &i32s(big, &[0])),
            elem(big, 5, &i32s(big, &[0, 1, 1])),
        ],
    );
    let f = parse(&file(big, &[sp, double(big, &[1, 1], "x", &[2.0])])).unwrap();
    assert_eq!(f.get("sp"), Some(&MatValue::Unsupported { class: 5 }));
    assert_eq!(f.get("x").unwrap().scalar(), Some(2.0));
}

fn err_of(bytes: &[u8]) -> MatError {
    match parse(bytes) {
        Ok(f) => panic!("expected an error, parsed {f:?}"),
        Err(e) => e,
    }
}

#[test]
fn mat5_refuses_bad_headers() {
    let e = err_of(b"MATLAB");
    assert!(
        e.to_string().contains("shorter than the 128-byte header"),
        "{e}"
    );
    let mut h = enc::header(false);
    h[126] = b'X';
    assert!(err_of(&h).to_string().contains("byte 126"));
    let mut h = enc::header(false);
    h[124] = 0x00;
    h[125] = 0x02;
    assert!(matches!(err_of(&h), MatError::Unsupported { .. }));
    // A bare header is a valid, empty file.
    assert!(parse(&enc::header(false)).unwrap().vars.is_empty());
}

#[test]
fn mat5_truncation_anywhere_is_a_clean_error() {
    let full = sample_file(false);
    for n in 129..full.len() {
        // Cutting inside an element must fail; cutting exactly between elements may succeed.
        if let Err(e) = parse(&full[..n]) {
            let s = e.to_string();
            assert!(s.contains("byte "), "no offset in {s}");
        }
    }
    let e = err_of(&full[..full.len() - 3]);
    assert!(
        matches!(e, MatError::Malformed { .. } | MatError::InFile { .. }),
        "{e}"
    );
}

#[test]
fn mat5_length_beyond_buffer_names_its_offset() {
    use enc::*;
    let mut f = file(false, &[double(false, &[1, 1], "x", &[1.0])]);
    // The miMATRIX length at byte 132: claim far more than present.
    f[132..136].copy_from_slice(&1_000_000u32.to_le_bytes());
    let e = err_of(&f);
    assert_eq!(
        e.to_string(),
        format!(
            "byte 128: element of type 14 claims 1000000 bytes but only {} remain",
            f.len() - 136
        )
    );
}

#[test]
fn mat5_absurd_dims_are_refused() {
    use enc::*;
    // Product overflows usize.
    let f = file(
        false,
        &[double(
            false,
            &[i32::MAX, i32::MAX, i32::MAX, i32::MAX, 4],
            "x",
            &[1.0],
        )],
    );
    assert!(err_of(&f).to_string().contains("overflows"));
    // Larger than the data present.
    let f = file(false, &[double(false, &[100_000, 100_000], "x", &[1.0])]);
    assert!(err_of(&f).to_string().contains("needs 10000000000 values"));
    // A cell claiming a billion items in a few bytes.
    let f = file(false, &[matrix(false, 1, 0, &[1_000_000_000, 1], "c", &[])]);
    assert!(
        err_of(&f)
            .to_string()
            .contains("cell of 1000000000 elements")
    );
    // Negative dims.
    let f = file(false, &[double(false, &[-1, 1], "x", &[])]);
    assert!(err_of(&f).to_string().contains("negative"));
    // Empty struct arrays with many elements need no bytes and no memory.
    let names = b"f\0\0\0\0\0\0\0".to_vec();
    let st = matrix(
        false,
        2,
        0,
        &[1_000_000_000, 0],
        "s",
        &[small(false, 5, &8i32.to_le_bytes()), elem(false, 1, &names)],
    );
    assert!(parse(&file(false, &[st])).is_ok());
}

#[test]
fn mat5_deep_nesting_is_capped() {
    use enc::*;
    let mut v = double(false, &[1, 1], "", &[1.0]);
    for _ in 0..200 {
        v = matrix(false, 1, 0, &[1, 1], "", &[v]);
    }
    let e = err_of(&file(false, &[v]));
    assert!(e.to_string().contains("nesting depth"), "{e}");
}

/// A compressed element holding `n` zero bytes, written in chunks so the test stays light.
fn zero_bomb(n: usize) -> Vec<u8> {
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::best());
    let chunk = vec![0u8; 1 << 20];
    let mut left = n;
    while left > 0 {
        let k = left.min(chunk.len());
        z.write_all(&chunk[..k]).unwrap();
        left -= k;
    }
    let c = z.finish().unwrap();
    let mut v = enc::tag(false, 15, c.len());
    v.extend(c);
    enc::file(false, &[v])
}

#[test]
fn mat5_zlib_bomb_is_capped() {
    let limits = Limits {
        max_inflated: 1 << 20,
        ..Limits::default()
    };
    let e = parse_with_limits(&zero_bomb(4 << 20), limits).unwrap_err();
    assert!(
        matches!(
            e,
            MatError::TooLarge {
                at: Loc::File(128),
                ..
            }
        ),
        "{e}"
    );
    // The default cap, 256 MiB, on a 300 MiB bomb of about 300 KB.
    let bomb = zero_bomb(300 << 20);
    assert!(bomb.len() < 400_000);
    let e = parse(&bomb).unwrap_err();
    assert!(
        e.to_string().contains("exceeds the limit of 268435456"),
        "{e}"
    );
}

#[test]
fn mat5_bad_zlib_and_bad_inner_elements() {
    use enc::*;
    let mut bad = tag(false, 15, 6);
    bad.extend([0x78, 0x9c, 0xff, 0xff, 0xff, 0xff]);
    let e = err_of(&file(false, &[bad]));
    assert!(e.to_string().starts_with("byte 128: bad zlib data"), "{e}");
    // Valid zlib holding a truncated miMATRIX: the error names the inflated offset.
    let m = double(false, &[2, 2], "x", &[1.0, 2.0, 3.0, 4.0]);
    let e = err_of(&file(false, &[compressed(false, &m[..m.len() - 8])]));
    match e {
        MatError::Malformed {
            at: Loc::Inflated {
                element: 128,
                offset,
            },
            ..
        } => assert_eq!(offset, 0, "the miMATRIX tag claims more than was inflated"),
        e => panic!("{e}"),
    }
}

#[test]
fn mat5_value_limit_caps_conversion() {
    let limits = Limits {
        max_values: 3,
        ..Limits::default()
    };
    let e = parse_with_limits(&sample_file(false), limits).unwrap_err();
    assert!(matches!(e, MatError::TooLarge { .. }), "{e}");
}

// ---- the real files, read in place (research-only licence: nothing is copied) ----

fn akhter_dir() -> Option<std::path::PathBuf> {
    crate::data::test_data("akhter-black-poseprior")
}

fn dims_of<'a>(f: &'a MatFile, name: &str) -> &'a [usize] {
    f.get(name)
        .and_then(MatValue::dims)
        .unwrap_or_else(|| panic!("variable {name} missing or not an array"))
}

fn ints(f: &MatFile, name: &str) -> Vec<i64> {
    let (_, x) = f.get(name).and_then(MatValue::as_numeric).unwrap();
    x.iter().map(|&v| v as i64).collect()
}

#[test]
fn mat5_reads_the_four_akhter_black_files() {
    let Some(dir) = akhter_dir() else { return };
    for name in [
        "jointAngleModel.mat",
        "jointAngleModel_v2.mat",
        "staticPose.mat",
        "testPose.mat",
    ] {
        let f = read(dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert!(!f.vars.is_empty(), "{name}");
        assert!(!f.big_endian);
        eprintln!("{name}: {:?}", f.names().collect::<Vec<_>>());
    }
}

#[test]
fn mat5_joint_angle_model_v2_has_the_documented_contents() {
    let Some(dir) = akhter_dir() else { return };
    let f = read(dir.join("jointAngleModel_v2.mat")).unwrap();
    assert_eq!(f.get("jmp").and_then(MatValue::scalar), Some(3.0));
    assert_eq!(ints(&f, "chlds"), [3, 4, 6, 7, 8, 10, 11, 12, 14, 15, 16]);
    assert_eq!(ints(&f, "prnts"), [2, 3, 5, 6, 2, 9, 10, 11, 13, 14, 15]);
    assert_eq!(dims_of(&f, "a"), [3, 1]);
    assert_eq!(dims_of(&f, "di"), [3, 16]);
    assert_eq!(dims_of(&f, "edges"), [16, 2]);
    let torso_children = [0usize, 2, 4, 5, 8];
    for cell in ["angleSprd", "sepPlane", "E2", "bounds", "boundries"] {
        let (d, items) = f.get(cell).and_then(MatValue::as_cell).unwrap();
        // `boundries` stops at 10 cells: the 11th (the left foot) was never set in MATLAB.
        let n = if cell == "boundries" { 10 } else { 11 };
        assert_eq!(d, [1, n], "{cell}");
        assert_eq!(items.len(), n);
        for (i, it) in items.iter().enumerate() {
            let d = it.dims().unwrap();
            match cell {
                "angleSprd" if torso_children.contains(&i) => {
                    assert_eq!(d, [121, 61], "{cell}{{{i}}}")
                }
                "sepPlane" | "bounds" if !torso_children.contains(&i) => {
                    assert_eq!(d, [121, 61, 4], "{cell}{{{i}}}")
                }
                "E2" if !torso_children.contains(&i) => {
                    assert_eq!(d, [121, 61, 3], "{cell}{{{i}}}")
                }
                "boundries" if torso_children.contains(&i) => assert_eq!(d[0], 2, "{cell}{{{i}}}"),
                _ => {}
            }
        }
    }
}

#[test]
fn mat5_static_and_test_poses() {
    let Some(dir) = akhter_dir() else { return };
    let s = read(dir.join("staticPose.mat")).unwrap();
    assert_eq!(dims_of(&s, "Si"), [3, 17]);
    assert_eq!(dims_of(&s, "di"), [3, 16]);
    assert_eq!(dims_of(&s, "avgBone_Lengths"), [1, 16]);
    let t = read(dir.join("testPose.mat")).unwrap();
    assert_eq!(dims_of(&t, "S1"), [3, 17]);
    assert!(
        t.get("S1")
            .unwrap()
            .as_numeric()
            .unwrap()
            .1
            .iter()
            .all(|x| x.is_finite())
    );
}

// ---- fuzzing: no input makes the reader panic ----

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    fn small_limits() -> Limits {
        Limits {
            max_inflated: 1 << 20,
            max_values: 1 << 16,
            max_depth: 16,
        }
    }

    fn seeds() -> Vec<Vec<u8>> {
        let mut v = vec![sample_file(false), sample_file(true)];
        // The same variables, each compressed: mutations then reach the inflated parser too.
        let plain = sample_file(false);
        let mut z = enc::header(false);
        let mut c = Cursor {
            buf: &plain,
            pos: HEADER_LEN,
            origin: 0,
            stream: Stream::File,
        };
        let p = Parser {
            big: false,
            limits: Limits::default(),
            inflated_left: 0,
            values_left: 0,
        };
        while c.remaining() > 0 {
            let start = c.pos;
            let el = c.element(&p, true).unwrap();
            if el.ty == MI_MATRIX {
                z.extend(enc::compressed(false, &plain[start..c.pos]));
            } else {
                z.extend(&plain[start..c.pos]);
            }
        }
        v.push(z);
        v
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        #[test]
        fn mat5_arbitrary_bytes_never_panic(
            body in proptest::collection::vec(any::<u8>(), 0..600),
            big in any::<bool>(),
        ) {
            let mut f = enc::header(big);
            f.extend(body);
            let _ = parse_with_limits(&f, small_limits());
        }

        #[test]
        fn mat5_mutated_files_never_panic(
            seed in 0usize..3,
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            cut in any::<prop::sample::Index>(),
            do_cut in any::<bool>(),
        ) {
            let mut f = seeds()[seed].clone();
            for (i, b) in edits {
                let k = HEADER_LEN + i.index(f.len() - HEADER_LEN);
                f[k] = b;
            }
            if do_cut {
                f.truncate(cut.index(f.len() + 1));
            }
            let _ = parse_with_limits(&f, small_limits());
        }

        #[test]
        fn mat5_mutated_inflated_data_never_panic(
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
            cut in any::<prop::sample::Index>(),
        ) {
            // Mutate the payload before compressing it, so the zlib stream stays valid.
            let plain = sample_file(false);
            let mut inner = plain[HEADER_LEN..].to_vec();
            for (i, b) in edits {
                let k = i.index(inner.len());
                inner[k] = b;
            }
            inner.truncate(cut.index(inner.len() + 1));
            let f = enc::file(false, &[enc::compressed(false, &inner)]);
            let _ = parse_with_limits(&f, small_limits());
        }
    }
}
