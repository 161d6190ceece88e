//! The ArviZ export (`pairlift convert RUN_DIR -o run.zarr`, `pairlift sample --zarr`): the
//! store's layout, read back here with a small Zarr v2 reader of its own and compared with the
//! run folder (samples.npy, samples.csv, run.json, the commit). What ArviZ makes of it is
//! tests/arviz_python.rs. Built-in demo data, so it needs no data set.

mod common;

use common::demo_inputs as inputs;
use pairlift_core::posterior::Truncation;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pairlift"))
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-arviz-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn ok(o: Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "failed: {err}");
    err
}

fn fails(o: Output) -> String {
    assert!(!o.status.success(), "should have failed");
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn sample(ann: &Path, seed: &Path, out: &Path, chains: usize, steps: u64, extra: &[&str]) {
    ok(common::sample_cmd(ann, seed, out)
        .args([
            "--chains",
            &chains.to_string(),
            "--steps",
            &steps.to_string(),
        ])
        .args([
            "--warmup", "20", "--views", "4", "--seed", "3", "--block", "50",
        ])
        .args(extra)
        .output()
        .unwrap());
}

/// One array of a Zarr v2 store, all its chunks put together (C order).
struct Array {
    shape: Vec<usize>,
    dtype: String,
    dims: Vec<String>,
    attrs: Value,
    bytes: Vec<u8>,
}

impl Array {
    fn f64s(&self) -> Vec<f64> {
        assert_eq!(self.dtype, "<f8");
        self.bytes
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }
    fn i64s(&self) -> Vec<i64> {
        assert_eq!(self.dtype, "<i8");
        self.bytes
            .chunks_exact(8)
            .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
            .collect()
    }
    fn strings(&self) -> Vec<String> {
        let n: usize = self.dtype.strip_prefix("<U").unwrap().parse().unwrap();
        self.bytes
            .chunks_exact(4 * n)
            .map(|s| {
                s.chunks_exact(4)
                    .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
                    .take_while(|&c| c != 0)
                    .map(|c| char::from_u32(c).unwrap())
                    .collect()
            })
            .collect()
    }
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn read_array(store: &Path, path: &str) -> Array {
    let dir = store.join(path);
    let z = json(&dir.join(".zarray"));
    let attrs = json(&dir.join(".zattrs"));
    assert_eq!(z["zarr_format"], 2);
    assert_eq!(z["compressor"], Value::Null);
    assert_eq!(z["order"], "C");
    let shape: Vec<usize> = serde_json::from_value(z["shape"].clone()).unwrap();
    let chunks: Vec<usize> = serde_json::from_value(z["chunks"].clone()).unwrap();
    let dtype = z["dtype"].as_str().unwrap().to_string();
    let size = match dtype.as_str() {
        "<f4" => 4,
        "<f8" | "<i8" => 8,
        "|b1" => 1,
        u => 4 * u.strip_prefix("<U").unwrap().parse::<usize>().unwrap(),
    };
    let n: usize = shape.iter().product();
    let mut bytes = vec![0u8; n * size];
    let grid: Vec<usize> = shape
        .iter()
        .zip(&chunks)
        .map(|(s, c)| s.div_ceil(*c))
        .collect();
    let per_chunk: usize = chunks.iter().product();
    let mut g = vec![0usize; shape.len()];
    loop {
        let key: Vec<String> = g.iter().map(usize::to_string).collect();
        let data = std::fs::read(dir.join(key.join("."))).unwrap();
        assert_eq!(data.len(), per_chunk * size, "{path} chunk {key:?}");
        for e in 0..per_chunk {
            let (mut rest, mut flat, mut inside) = (e, 0usize, true);
            let mut local = vec![0usize; shape.len()];
            for d in (0..shape.len()).rev() {
                local[d] = rest % chunks[d];
                rest /= chunks[d];
            }
            for d in 0..shape.len() {
                let i = g[d] * chunks[d] + local[d];
                inside &= i < shape[d];
                flat = flat * shape[d] + i;
            }
            if inside {
                bytes[flat * size..(flat + 1) * size]
                    .copy_from_slice(&data[e * size..(e + 1) * size]);
            }
        }
        // Next chunk of the grid.
        let mut d = shape.len();
        loop {
            if d == 0 {
                return Array {
                    shape,
                    dtype,
                    dims: serde_json::from_value(attrs["_ARRAY_DIMENSIONS"].clone()).unwrap(),
                    attrs,
                    bytes,
                };
            }
            d -= 1;
            g[d] += 1;
            if g[d] < grid[d] {
                break;
            }
            g[d] = 0;
        }
    }
}

/// The run folder's CSV rows: (chain, accepted, log prior, log likelihood, log posterior).
fn csv_rows(run: &Path) -> Vec<(usize, bool, f64, f64, f64)> {
    std::fs::read_to_string(run.join("samples.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[2] == "1",
                f[3].parse().unwrap(),
                f[4].parse().unwrap(),
                f[5].parse().unwrap(),
            )
        })
        .collect()
}

/// Checks every array of `store` against the run folder `run`.
fn check_store(store: &Path, run: &Path) {
    let meta = pairlift_io::run::read_meta(run).unwrap();
    let commit = pairlift_io::run::read_commit(run).unwrap();
    let k = meta.settings.chains;
    let draws = commit.rows as usize / k;
    assert!(draws > 0);
    // The groups, their attributes, and the consolidated metadata xarray reads first.
    let zmeta = json(&store.join(".zmetadata"));
    for g in ["", "posterior/", "sample_stats/"] {
        let attrs = json(&store.join(format!("{g}.zattrs")));
        assert_eq!(attrs["inference_library"], "pairlift", "{g}");
        assert_eq!(
            attrs["inference_library_version"],
            env!("CARGO_PKG_VERSION")
        );
        let at = attrs["created_at"].as_str().unwrap();
        assert!(
            at.len() == 20 && at.ends_with('Z') && at.as_bytes()[10] == b'T',
            "{at}"
        );
        assert_eq!(zmeta["metadata"][format!("{g}.zattrs")], attrs);
        assert_eq!(json(&store.join(format!("{g}.zgroup")))["zarr_format"], 2);
    }
    for g in ["posterior", "sample_stats"] {
        let c = read_array(store, &format!("{g}/chain"));
        assert_eq!(c.i64s(), (0..k as i64).collect::<Vec<_>>());
        let d = read_array(store, &format!("{g}/draw"));
        assert_eq!(d.i64s(), (0..draws as i64).collect::<Vec<_>>());
        assert_eq!(
            zmeta["metadata"][format!("{g}/draw/.zarray")]["shape"][0],
            draws
        );
    }
    let names = read_array(store, "posterior/joint").strings();
    assert_eq!(names.len(), 34);
    assert_eq!(
        (names[0].as_str(), names[16].as_str()),
        ("a_pelvis", "a_r_wrist")
    );
    assert_eq!(
        (names[17].as_str(), names[27].as_str()),
        ("b_pelvis", "b_head")
    );
    assert_eq!(
        read_array(store, "posterior/xyz").strings(),
        ["x", "y", "z"]
    );

    // The joints: samples.npy's committed rows, regrouped chain by chain.
    let joints = read_array(store, "posterior/joints");
    assert_eq!(joints.shape, [k, draws, 34, 3]);
    assert_eq!(joints.dims, ["chain", "draw", "joint", "xyz"]);
    assert_eq!(
        (joints.dtype.as_str(), &joints.attrs["units"]),
        ("<f4", &"m".into())
    );
    let npy = std::fs::read(run.join("samples.npy")).unwrap();
    let row = 34 * 3 * 4;
    let mut summaries = vec![Vec::new(); 4];
    for r in 0..draws * k {
        let (d, c) = (r / k, r % k);
        let want = &npy[128 + r * row..128 + (r + 1) * row];
        let at = (c * draws + d) * row;
        assert_eq!(&joints.bytes[at..at + row], want, "sample {r}");
        let mut j = [[0f32; 3]; 34];
        for (q, b) in want.chunks_exact(4).enumerate() {
            j[q / 3][q % 3] = f32::from_le_bytes(b.try_into().unwrap());
        }
        for (s, v) in summaries.iter_mut().zip(pairlift::run::summaries(&j)) {
            s.push((c, d, v));
        }
    }
    for (name, s) in pairlift::run::SUMMARY_NAMES.iter().zip(&summaries) {
        let a = read_array(store, &format!("posterior/{name}"));
        assert_eq!(a.shape, [k, draws]);
        assert_eq!(a.dims, ["chain", "draw"], "{name}");
        let v = a.f64s();
        for &(c, d, want) in s {
            assert_eq!(
                v[c * draws + d].to_bits(),
                want.to_bits(),
                "{name} ({c}, {d})"
            );
        }
    }

    // sample_stats: the CSV's columns, lp truncated as the sampler truncates.
    let rows = csv_rows(run);
    let get = |n: &str| read_array(store, &format!("sample_stats/{n}"));
    let (lp, lpr, lli, lpo) = (
        get("lp").f64s(),
        get("log_prior").f64s(),
        get("log_likelihood").f64s(),
        get("log_posterior").f64s(),
    );
    let acc = get("accepted");
    assert_eq!(
        (acc.dtype.as_str(), acc.shape.as_slice()),
        ("|b1", &[k, draws][..])
    );
    assert_eq!(acc.dims, ["chain", "draw"]);
    let mut clamped = 0;
    for (r, &(chain, accepted, pr, li, po)) in rows.iter().take(draws * k).enumerate() {
        let (d, c) = (r / k, r % k);
        assert_eq!(chain, c);
        let i = c * draws + d;
        assert_eq!((lpr[i], lli[i], lpo[i]), (pr, li, po), "row {r}");
        assert_eq!(acc.bytes[i] == 1, accepted, "row {r}");
        let t = Truncation::new(commit.chains[c].log_f0, meta.settings.c);
        assert_eq!(lp[i], t.apply(po), "row {r}");
        assert!(lp[i] <= po && lp[i].is_finite());
        clamped += usize::from(lp[i] < po);
    }
    eprintln!(
        "{clamped} of {} draws have lp clamped below log_posterior",
        draws * k
    );
    // Move totals: the commit's, as run.json reports them.
    let moves = get("move").strings();
    assert!(moves.len() >= 2, "{moves:?}");
    let (prop, accd) = (get("move_proposed"), get("move_accepted"));
    assert_eq!(prop.dims, ["chain", "move"]);
    for c in 0..k {
        for (m, mv) in meta.chains[c].moves.iter().enumerate() {
            assert_eq!(mv.name, moves[m]);
            assert_eq!(prop.i64s()[c * moves.len() + m], mv.proposed as i64);
            assert_eq!(accd.i64s()[c * moves.len() + m], mv.accepted as i64);
        }
    }
}

#[test]
fn convert_writes_a_store_that_matches_the_run() {
    let dir = tmp("convert");
    let (ann, seed) = inputs(&dir);
    let run = dir.join("run");
    sample(&ann, &seed, &run, 3, 120, &[]);
    let store = dir.join("run.zarr");
    let err = ok(bin()
        .arg("convert")
        .arg(&run)
        .arg("-o")
        .arg(&store)
        .output()
        .unwrap());
    assert!(err.contains("3 chains x 120 draws"), "{err}");
    check_store(&store, &run);
    // No temporaries left beside it.
    let left: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");

    // An existing store is replaced only with --force; a folder of other files never.
    let again = || {
        bin()
            .arg("convert")
            .arg(&run)
            .arg("-o")
            .arg(&store)
            .output()
            .unwrap()
    };
    let e = fails(again());
    assert!(e.contains("--force"), "{e}");
    ok(bin()
        .arg("convert")
        .arg(&run)
        .arg("-o")
        .arg(&store)
        .arg("--force")
        .output()
        .unwrap());
    check_store(&store, &run);
    let other = dir.join("notes.zarr");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("mine.txt"), "mine").unwrap();
    let e = fails(
        bin()
            .arg("convert")
            .arg(&run)
            .arg("-o")
            .arg(&other)
            .arg("--force")
            .output()
            .unwrap(),
    );
    assert!(e.contains("not a Zarr store"), "{e}");
    assert!(other.join("mine.txt").is_file());
    // Never into the run folder; never from something that is not a run folder.
    let e = fails(
        bin()
            .arg("convert")
            .arg(&run)
            .arg("-o")
            .arg(run.join("x.zarr"))
            .output()
            .unwrap(),
    );
    assert!(e.contains("inside the run folder"), "{e}");
    let e = fails(
        bin()
            .arg("convert")
            .arg(&seed)
            .arg("-o")
            .arg(dir.join("s.zarr"))
            .output()
            .unwrap(),
    );
    assert!(e.contains("from a run folder"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sample_zarr_follows_the_commits_of_each_session() {
    let dir = tmp("session");
    let (ann, seed) = inputs(&dir);
    let run = dir.join("run");
    // Interrupted after three blocks (the first one of warm-up): the store holds the committed draws (exit code 130).
    let o = common::sample_cmd(&ann, &seed, &run)
        .args([
            "--chains", "2", "--steps", "300", "--warmup", "20", "--views", "4",
        ])
        .args(["--block", "50", "--zarr", "--interrupt-after-blocks", "3"])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let store = run.join("run.zarr");
    let rows = pairlift_io::run::read_commit(&run).unwrap().rows;
    assert!(rows > 0 && rows < 600, "{rows}");
    check_store(&store, &run);
    // The next session removes it before its first commit and writes it afresh at its end.
    let err = ok(bin()
        .arg("sample")
        .arg("--resume")
        .arg(&run)
        .arg("--zarr")
        .output()
        .unwrap());
    assert!(err.contains("2 chains x 300 draws"), "{err}");
    check_store(&store, &run);
    // A session without --zarr leaves no store that would disagree with its samples.
    ok(bin()
        .args(["sample", "--steps", "350", "--resume"])
        .arg(&run)
        .output()
        .unwrap());
    assert!(!store.exists(), "a stale run.zarr was left");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn long_chains_are_cut_into_chunks_with_padded_edges() {
    let dir = tmp("chunks");
    let (ann, seed) = inputs(&dir);
    let run = dir.join("run");
    // One chain of 4,500 draws: two draw chunks of 4,096, the second padded.
    sample(&ann, &seed, &run, 1, 4500, &["--zarr"]);
    let store = run.join("run.zarr");
    let z = json(&store.join("posterior/joints/.zarray"));
    assert_eq!(z["chunks"], serde_json::json!([1, 4096, 34, 3]));
    assert!(store.join("posterior/joints/0.1.0.0").is_file());
    check_store(&store, &run);
    let _ = std::fs::remove_dir_all(&dir);
}
