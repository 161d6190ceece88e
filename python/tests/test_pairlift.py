"""The Python package against the command line's own outputs and messages (pytest)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import pairlift
from conftest import same_run

DATA = Path(os.environ.get("PAIRLIFT_DATA", Path(__file__).resolve().parents[2] / ".." / "shared" / "data"))


def test_annotations_read_as_numpy(demo):
    ann, seed = demo
    a = pairlift.load_annotations(ann)
    assert len(a) == 300 and len(a.sequences) == 10
    s = a.sequences[0]
    assert s.points.shape == (30, 2, 17, 2) and s.points.dtype == np.float64
    # The demo's detector misses an extremity for 3 to 8 frames a clip: NaN where hidden.
    assert s.seen.shape == (30, 2, 17) and 3 <= (~s.seen).sum() <= 8
    assert np.isnan(s.points[~s.seen]).all() and np.isfinite(s.points[s.seen]).all()
    assert seed.shape == (34, 3)


def test_posetrack_fixture_converts_as_the_cli_does(tmp_path):
    src = DATA / "posetrack18-mmpose-testdata"
    files = sorted(src.rglob("*.json")) if src.is_dir() else []
    if not files:
        if os.environ.get("PAIRLIFT_REQUIRE_DATA"):
            pytest.fail(f"{src}: the PoseTrack fixture is required here")
        pytest.skip(f"skipped: {src} is absent (set PAIRLIFT_DATA)")
    f = next(p for p in files if "012834" in p.name)
    a = pairlift.load_annotations(f, tracks=(1, 3))
    assert len(a) >= 1
    hidden = ~a.sequences[0].seen
    assert hidden.any(), "the fixture's hidden ankle reads as hidden"
    assert np.isnan(a.sequences[0].points[hidden]).all()


def test_sample_then_resume_is_bit_identical_to_one_go(demo, tmp_path):
    ann, seed = demo
    opts = dict(seeds=seed, chains=2, steps=600, seed=3, views=2, block=100)
    whole = pairlift.sample(ann, out=tmp_path / "whole", **opts)
    assert whole.samples.shape == (1200, 34, 3) and whole.samples.dtype == np.float32
    for view in (whole.samples, whole.chain(1)):
        assert isinstance(view, np.memmap) and not view.flags.owndata, "a memory map, not a copy"
    assert np.array_equal(whole.chain(1)[5], whole.samples[11])
    seen = []

    def stop_after_two(p):
        seen.append(p)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt, match="resume="):
        pairlift.sample(ann, out=tmp_path / "part", progress=stop_after_two, **opts)
    assert seen[0]["total"] == 2 * (600 + pairlift.open_run(tmp_path / "part").meta["settings"]["warmup"])
    assert pairlift.open_run(tmp_path / "part").meta["status"] == "interrupted"
    again = pairlift.sample(resume=tmp_path / "part")
    same_run(whole.path, again.path)
    # Extending with resume and steps.
    longer = pairlift.sample(resume=tmp_path / "part", steps=700)
    assert len(longer.samples) == 1400
    t = longer.table
    assert t["step"][-1] == 700 and set(t) >= {"chain", "accepted", "log_posterior"}


def test_ctrl_c_stops_after_the_block_and_leaves_a_resumable_run(demo, tmp_path):
    """SIGINT from outside (as a terminal's Ctrl-C) reaches Python's own handler."""
    ann, seed = demo
    script = f"""
import pairlift, numpy as np, sys
seed = pairlift.load_pairs({str(tmp_path / 'seed.json')!r})[0]
try:
    pairlift.sample({str(ann)!r}, out={str(tmp_path / 'run')!r}, seeds=seed, chains=1,
                    steps=2_000_000, views=2, warmup=0,
                    progress=lambda p: print('block', flush=True))
except KeyboardInterrupt as e:
    print('interrupted:', e, flush=True)
    sys.exit(130)
"""
    pairlift.save_pairs(tmp_path / "seed.json", seed)
    # As from a terminal: SIGINT at its default, so that Python installs its own handler (a
    # shell running the tests as a background job would otherwise pass SIGINT ignored on).
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert p.stdout.readline().strip() == "block"
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 130, out
    assert "is consistent" in out
    run = pairlift.open_run(tmp_path / "run")
    assert run.meta["status"] == "interrupted" and len(run.samples) > 0


def test_the_gil_is_released_while_sampling(demo, tmp_path):
    ann, seed = demo
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.01)

    t = threading.Thread(target=tick)
    t.start()
    start = time.perf_counter()
    pairlift.sample(ann, out=tmp_path / "r", seeds=seed, chains=1, steps=3000, views=2)
    took = time.perf_counter() - start
    stop.set()
    t.join()
    assert took > 0.3, "long enough to tell"
    assert len(ticks) > 0.5 * took / 0.01, "the Python thread ran while the run sampled"


def test_errors_carry_the_command_lines_messages(demo, tmp_path):
    ann, seed = demo
    with pytest.raises(pairlift.PairliftError, match=r"invalid value '0' for '--chains"):
        pairlift.sample(ann, out=tmp_path / "a", seeds=seed, chains=0)
    with pytest.raises(pairlift.PairliftError, match=r"no such file"):
        pairlift.sample(tmp_path / "missing.json", out=tmp_path / "a", seeds=seed)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "pairlift.annotations2d", "version": 1, "sequences": [{"name": "x", "frames": [{"frame": 0, "persons": [[[0, "12"]]]}]}]}')
    with pytest.raises(pairlift.PairliftError, match=r"bad.json"):
        pairlift.load_annotations(bad)
    nan = seed.copy()
    nan[3, 1] = np.nan
    with pytest.raises(pairlift.PairliftError, match=r"joint 3: a coordinate that is not a finite number"):
        pairlift.save_pairs(tmp_path / "nan.json", nan)
    assert not (tmp_path / "nan.json").exists(), "nothing half-written"
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'no_such_option'"):
        pairlift.sample(ann, out=tmp_path / "a", seeds=seed, no_such_option=1)
    assert not (tmp_path / "a").exists(), "an unknown keyword is refused before anything runs"


def cli_binary() -> str:
    """The pairlift command line to compare with (on PATH, or this checkout's release build)."""
    cli = shutil.which("pairlift") or str(Path(__file__).resolve().parents[2] / "target" / "release" / "pairlift")
    if not Path(cli).exists():
        if os.environ.get("PAIRLIFT_REQUIRE_DATA"):
            pytest.fail(f"no pairlift binary at {cli} (cargo build --release)")
        pytest.skip(f"skipped: no pairlift binary at {cli} to compare with")
    return cli


def test_a_refusal_is_word_for_word_the_cli(demo, tmp_path):
    ann, seed = demo
    pairlift.save_pairs(tmp_path / "seed.json", seed)
    pairlift.sample(ann, out=tmp_path / "run", seeds=tmp_path / "seed.json", chains=1, steps=5, warmup=0)
    for words in (["--chains", "2"], ["--thin", "9"]):
        r = subprocess.run([cli_binary(), "sample", "--annotations", str(ann), "--seeds", str(tmp_path / "seed.json"),
                            "--out", str(tmp_path / "run"), "--steps", "5", *words], capture_output=True, text=True)
        assert r.returncode == 2
        said = r.stderr.strip().removeprefix("error: ")
        kw = {words[0][2:]: int(words[1])}
        with pytest.raises(pairlift.PairliftError) as e:
            pairlift.sample(ann, out=tmp_path / "run", seeds=tmp_path / "seed.json", steps=5, **kw)
        assert str(e.value) == said


def test_score_equals_the_cli(demo, tmp_path):
    ann, seed = demo
    pairs = np.stack([seed, seed + [0.0, 0.01, 0.0]])
    got = pairlift.score(ann, pairs, [(0.1, 1.5), (-2.0, 1.4)], exact=True)
    pairlift.save_pairs(tmp_path / "p.json", pairs)
    out = subprocess.run([cli_binary(), "score", "--annotations", str(ann), "--pairs", str(tmp_path / "p.json"),
                          "--view", "0.1,1.5", "--view=-2.0,1.4", "--exact"],
                         capture_output=True, text=True, check=True).stdout
    assert got == [json.loads(line) for line in out.splitlines()]


def test_seed_lift_and_convert(demo, tmp_path):
    ann, _ = demo
    seed, report = pairlift.lift_seed(ann, best=4)
    assert seed.shape == (34, 3) and report["tried"] == 4
    pairlift.save_pairs(tmp_path / "s.json", seed)
    pairlift.convert(tmp_path / "s.json", tmp_path / "s.npy")
    assert np.allclose(np.load(tmp_path / "s.npy")[0], seed, atol=1e-6)
    with pytest.raises(pairlift.PairliftError, match="exists"):
        pairlift.convert(tmp_path / "s.json", tmp_path / "s.npy")


def test_arviz_reads_a_run(demo, tmp_path):
    az = pytest.importorskip("arviz", reason="skipped: ArviZ is not installed (pip install 'pairlift[arviz]')")
    ann, seed = demo
    run = pairlift.sample(ann, out=tmp_path / "r", seeds=seed, chains=2, steps=300, views=2)
    idata = run.to_arviz()
    j = idata.posterior["joints"]
    assert j.shape == (2, 300, 34, 3)
    assert np.array_equal(j.values[1], run.chain(1))
    s = az.summary(idata, var_names=["root_distance"])
    assert np.isfinite(s["r_hat"]).all()


def test_the_readme_script_runs(tmp_path):
    """The README's Python script, as a user copies it: samples, ArviZ, a trace plot."""
    pytest.importorskip("arviz", reason="skipped: ArviZ is not installed (pip install 'pairlift[arviz]')")
    pytest.importorskip("matplotlib", reason="skipped: matplotlib is not installed")
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    script = readme.split("## Python", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "trace.py").write_text(script)
    r = subprocess.run([sys.executable, "trace.py"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "root_distance" in r.stdout and (tmp_path / "demo" / "trace.png").stat().st_size > 10_000


def test_a_seed_from_the_salsa_takes_as_sample_reads_them(tmp_path):
    takes = DATA / "cmu-salsa"
    a, b = takes / "60" / "60_01_scaled.bvh", takes / "61" / "61_01_scaled.bvh"
    if not a.exists():
        if os.environ.get("PAIRLIFT_REQUIRE_DATA"):
            pytest.fail(f"{a}: the salsa takes are required here")
        pytest.skip(f"skipped: {a} is absent (set PAIRLIFT_DATA)")
    seed = pairlift.load_seed(bvh=(a, b), frame=1200)  # the mapping found from the joint names
    pairlift.convert([a, b], tmp_path / "take.npy", mapping="salsa")
    assert np.allclose(seed, np.load(tmp_path / "take.npy")[1200], atol=1e-6)
    with pytest.raises(pairlift.PairliftError, match="frame 99999 asked for"):
        pairlift.load_seed(bvh=(a, b), frame=99999)


def test_lift_by_retrieval_equals_the_cli(demo, tmp_path):
    ann, seed = demo
    run = pairlift.sample(ann, out=tmp_path / "run", seeds=seed, chains=2, steps=200, views=2, warmup=0)
    got = pairlift.lift(run.path, ann, tmp_path / "py.json", views=16)
    assert got.shape == (300, 34, 3)
    r = subprocess.run([cli_binary(), "lift", "--run", str(run.path), "--annotations", str(ann),
                        "--out", str(tmp_path / "cli.json"), "--views", "16"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "py.json").read_bytes() == (tmp_path / "cli.json").read_bytes()


def test_sample_from_numpy_into_a_temporary_run(demo, tmp_path, monkeypatch):
    ann, seed = demo
    monkeypatch.chdir(tmp_path)
    before = set(tempfile_names())
    points = pairlift.load_annotations(ann).sequences[0].points  # [30, 2, 17, 2], NaN where hidden
    with pairlift.sample(points, seeds=seed, chains=2, steps=300, warmup=50) as run:
        assert run.temporary and len(run.samples) == 600
        assert run.meta["settings"]["target"] == "latent"
        path = run.path
        assert path.is_dir() and Path(tempfile.gettempdir()) in path.parents
    assert not path.exists() and not path.parent.exists(), "closing the run removes its folder"
    assert list(tmp_path.iterdir()) == [], "nothing written outside a temporary folder"
    assert set(tempfile_names()) <= before | set(), "no temporary folder left behind"
    # An unknown keyword is a TypeError naming it, with the nearest option.
    with pytest.raises(TypeError, match=r"'chain'.*'chains'"):
        pairlift.sample(points, seeds=seed, chain=2)
    # With out=, the run stays; in-memory annotations are kept beside it for a resume.
    run = pairlift.sample(points, out=tmp_path / "kept", seeds=seed, chains=1, steps=20, warmup=0)
    assert not run.temporary and run.path.is_dir()
    assert Path(run.meta["inputs"]["annotations"]).parent == tmp_path / "kept.annotations"
    longer = pairlift.sample(resume=run.path, steps=40)
    assert len(longer.samples) == 40


def tempfile_names():
    return [p.name for p in Path(tempfile.gettempdir()).iterdir() if p.name.startswith("pairlift-run-")]


def test_annotations_from_numpy(demo, tmp_path):
    ann, _ = demo
    a = pairlift.load_annotations(ann)
    pts = [s.points for s in a.sequences]
    b = pairlift.Annotations.from_numpy(pts, names=[s.name for s in a.sequences])
    assert b.path is None and len(b) == len(a)
    for x, y in zip(a.sequences, b.sequences):
        assert (x.seen == y.seen).all() and np.allclose(x.points[x.seen], y.points[y.seen])
    # Round trip through a file: the same clips, bit for bit.
    c = pairlift.load_annotations(b.write(tmp_path / "b.json"))
    for x, y in zip(b.sequences, c.sequences):
        assert (x.seen == y.seen).all() and (x.points[x.seen] == y.points[y.seen]).all()
    # seen= and confidence= hide joints; a hidden torso is refused, naming where.
    p = pts[0].copy()
    seen = np.ones(p.shape[:3], dtype=bool)
    seen[0, 1, 16] = False
    conf = np.ones(p.shape[:3])
    conf[1, 0, 13] = 0.0
    d = pairlift.Annotations.from_numpy(p, seen=seen, confidence=conf)
    assert not d.sequences[0].seen[0, 1, 16] and not d.sequences[0].seen[1, 0, 13]
    assert np.isnan(d.sequences[0].points[0, 1, 16]).all()
    seen[2, 0, 0] = False  # person A's pelvis, in frame 2
    with pytest.raises(ValueError, match=r"frame 2.*pelvis"):
        pairlift.Annotations.from_numpy(p, seen=seen)
    with pytest.raises(ValueError, match=r"\[F, 2, 17, 2\]"):
        pairlift.Annotations.from_numpy(p[:, 0])
    # COCO-17 keypoints as a detector gives them: mapped as `pairlift convert` maps them.
    coco = np.zeros((3, 2, 17, 3))
    rng = np.random.default_rng(0)
    coco[..., :2] = 500 + 100 * rng.standard_normal((3, 2, 17, 2))
    coco[..., 2] = 0.9
    coco[0, 1, 9, 2] = 0.0  # a left wrist not detected
    e = pairlift.Annotations.from_numpy(coco, layout="coco")
    s = e.sequences[0]
    assert s.points.shape == (3, 2, 17, 2)
    l_shoulder, r_shoulder, l_hip, r_hip = coco[..., 5, :2], coco[..., 6, :2], coco[..., 11, :2], coco[..., 12, :2]
    assert np.allclose(s.points[:, :, 0], (l_hip + r_hip) / 2), "the pelvis is the hips' midpoint"
    assert np.allclose(s.points[:, :, 8], (l_shoulder + r_shoulder) / 2), "the thorax the shoulders'"
    assert not s.seen[0, 1, 13] and s.seen[1, 1, 13], "an undetected wrist is hidden"
    coco[1, 0, 11, 2] = 0.0  # a hip missing: the torso must be seen
    with pytest.raises(ValueError, match=r"frame 1, person A"):
        pairlift.Annotations.from_numpy(coco, layout="coco")


def test_stream_yields_the_runs_draws_as_they_are_committed(demo, tmp_path):
    ann, seed = demo
    opts = dict(chains=2, steps=300, warmup=50, block=50, seed=3)
    batches = list(pairlift.stream(ann, seed, batch=128, **opts))
    assert [len(b) for b in batches] == [128, 128, 128, 128, 88]
    assert all(b.dtype == np.float32 and b.shape[1:] == (34, 3) for b in batches)
    one = pairlift.sample(ann, out=tmp_path / "one", seeds=seed, **opts)
    assert (np.concatenate(batches) == np.asarray(one.samples)).all(), "the same draws, in order"
    # Closing it early stops the run and removes its folder.
    it = pairlift.stream(ann, seed, batch=10, chains=1, steps=100000, block=20)
    first = next(it)
    assert first.shape == (10, 34, 3)
    left = [p for p in Path(tempfile.gettempdir()).iterdir() if p.name.startswith("pairlift-stream-")]
    it.close()
    assert not any(p.exists() for p in left), "the stream's folder is removed when it is closed"
    with pytest.raises(TypeError, match="'out'"):
        next(pairlift.stream(ann, seed, out=tmp_path / "x"))
