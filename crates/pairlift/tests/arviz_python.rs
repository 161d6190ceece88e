//! ArviZ from PyPI reads what `pairlift convert RUN_DIR -o run.zarr` writes: the groups, dims
//! and coordinates; `arviz.rhat` (rank, ArviZ's default) and `arviz.ess` (bulk, tail) on the
//! diagnostic summaries agree with run.json's figures on the same draws (a run short enough
//! that run.json's diagnostics are not thinned); a trace plot renders to PNG (matplotlib Agg).
//! zarr-python is the oracle for the hand-written Zarr v2 (pairlift_io::zarr). Where python3
//! or a package is missing the test prints SKIPPED, unless `PAIRLIFT_REQUIRE_PYTHON=1` (set by
//! `.ci/run`), which makes that a failure.

mod common;

use pairlift_io::data::python;
use std::path::{Path, PathBuf};
use std::process::Command;

const MODULES: &str = "numpy, arviz, xarray, zarr, matplotlib";

/// Relative agreement asked of ArviZ's R-hat and ESS with run.json's: both compute in f64 from
/// the same f32 samples, so only the order of floating-point sums differs.
const TOLERANCE: f64 = 1e-9;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("pairlift-arvizpy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const CHECK: &str = r#"
import json, sys, warnings
import numpy as np
import arviz as az
import xarray as xr
import zarr
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

run, store, png, tol = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
print("versions: arviz", az.__version__, "xarray", xr.__version__, "zarr", zarr.__version__)
assert int(az.__version__.split(".")[0]) == 0, "this check is written for ArviZ 0.x"
# Opening must not warn (a missing consolidated .zmetadata, an unknown dtype, ...).
with warnings.catch_warnings():
    warnings.simplefilter("error")
    if int(zarr.__version__.split(".")[0]) >= 3:
        # ArviZ 0.x's from_zarr needs zarr-python < 3; with 3 it reads xarray's DataTree.
        idata = az.from_datatree(xr.open_datatree(store, engine="zarr"))
    else:
        idata = az.from_zarr(store)
    idata.load()
assert set(idata.groups()) == {"posterior", "sample_stats"}, idata.groups()
with open(run + "/run.json") as f:
    meta = json.load(f)
k = meta["settings"]["chains"]
samples = np.load(run + "/samples.npy")
d = samples.shape[0] // k
assert meta["diagnostics"]["thinned_every"] == [1] * k, meta["diagnostics"]["thinned_every"]

post, stats = idata.posterior, idata.sample_stats
j = post["joints"]
assert j.dims == ("chain", "draw", "joint", "xyz"), j.dims
assert j.dtype == np.float32
assert post.chain.values.tolist() == list(range(k))
assert post.draw.values.tolist() == list(range(d))
names = post.joint.values.tolist()
assert len(names) == 34 and names[0] == "a_pelvis" and names[17] == "b_pelvis", names
assert names[10] == "a_head" and names[33] == "b_r_wrist", names
assert post.xyz.values.tolist() == ["x", "y", "z"]
want = samples.reshape(d, k, 34, 3).transpose(1, 0, 2, 3)
assert np.array_equal(j.values, want), "joints differ from samples.npy"
for g in (post, stats):
    assert g.attrs["inference_library"] == "pairlift", g.attrs
    assert g.attrs["inference_library_version"], g.attrs
    np.datetime64(g.attrs["created_at"].rstrip("Z"))
for v in ("lp", "log_prior", "log_likelihood", "log_posterior", "distance_from_seed", "accepted"):
    assert stats[v].dims == ("chain", "draw"), (v, stats[v].dims)
assert stats["accepted"].dtype == bool
assert stats["move_proposed"].dims == ("chain", "move")
moves = [m["move"] for m in meta["chains"][0]["moves"]]
assert stats.move.values.tolist() == moves, (stats.move.values, moves)
for c in range(k):
    assert stats["move_accepted"].values[c].tolist() == [m["accepted"] for m in meta["chains"][c]["moves"]]
assert bool((stats.lp <= stats.log_posterior).all())
for c in range(k):
    assert stats["move_moved_far"].values[c].tolist() == [m["moved_far"] for m in meta["chains"][c]["moves"]]

# D_C from each chain's seed, by numpy's SVD (Kabsch, no reflection), against the store and
# run.json's travel.
def d_c(g, s):
    g, s = g - g.mean(0), s - s.mean(0)
    u, _, vt = np.linalg.svd(s.T @ g)
    e = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, e]) @ u.T
    return np.linalg.norm(g - s @ r.T, axis=1).mean()
seeds = np.array(meta["seed_pairs"])
travel = meta["diagnostics"]["distance_from_seed_m"]
for c in range(k):
    dist = np.array([d_c(seeds[c % len(seeds)], want[c, t].astype(np.float64)) for t in range(d)])
    got = stats["distance_from_seed"].values[c]
    assert np.allclose(got, dist, atol=1e-9), (c, np.abs(got - dist).max())
    assert abs(travel[c]["d_c_last"] - dist[-1]) < 1e-9, (travel[c], dist[-1])
    assert abs(travel[c]["d_c_max"] - dist.max()) < 1e-9, (travel[c], dist.max())
print("distance_from_seed agrees with numpy's Kabsch")

worst = 0.0
for n in ("root_distance", "a_l_knee_angle", "b_r_elbow_angle", "a_b_head_distance"):
    assert post[n].dims == ("chain", "draw"), post[n].dims
    got = {
        "rhat": float(az.rhat(post, var_names=[n])[n]),
        "bulk_ess": float(az.ess(post, var_names=[n], method="bulk")[n]),
        "tail_ess": float(az.ess(post, var_names=[n], method="tail")[n]),
    }
    for key, g in got.items():
        r = meta["diagnostics"][n][key]
        rel = abs(g - r) / abs(r)
        worst = max(worst, rel)
        print(f"{n} {key}: arviz {g:.12g} run.json {r:.12g} rel {rel:.2e}")
        assert rel <= tol, (n, key, g, r)
print(f"worst relative difference {worst:.2e} (tolerance {tol:g})")

az.plot_trace(idata, var_names=["root_distance", "a_l_knee_angle"])
plt.savefig(png, dpi=60)
with open(png, "rb") as f:
    head = f.read(8)
assert head == b"\x89PNG\r\n\x1a\n", head
print("trace plot", png)
"#;

#[test]
fn arviz_reads_the_store_and_agrees_with_run_json() {
    let dir = tmp("check");
    let (ann, seed) = common::demo_inputs(&dir);
    let run = dir.join("run");
    let o = common::sample_cmd(&ann, &seed, &run)
        .args([
            "--chains", "4", "--steps", "400", "--warmup", "50", "--views", "4",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let store = dir.join("run.zarr");
    let o = Command::new(env!("CARGO_BIN_EXE_pairlift"))
        .arg("convert")
        .arg(&run)
        .arg("-o")
        .arg(&store)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let png = dir.join("trace.png");
    let tol = TOLERANCE.to_string();
    if let Some(out) = python(MODULES, CHECK, &[&run, &store, &png, Path::new(&tol)]) {
        eprintln!("{out}");
        assert!(out.contains("worst relative difference"), "{out}");
        assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
