"""pairlift.ray on a local Ray cluster this test starts on loopback and stops (pytest).

Bounded in time: each test has a deadline (faulthandler ends a hung run), and the cluster is
shut down whatever happens. It prints what it started and stopped.
"""

from __future__ import annotations

import faulthandler
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import pairlift

# Ray picks the machine's routable address even when asked for 127.0.0.1; in its single-node
# mode (what it uses on macOS and Windows) every part of the cluster is on loopback.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
if os.environ.get("PAIRLIFT_REQUIRE_RAY"):
    import ray  # CI: Ray must be there
else:
    ray = pytest.importorskip("ray", reason="skipped: Ray is not installed (pip install 'pairlift[ray]')")
import pairlift.ray as pray  # noqa: E402
from conftest import same_run  # noqa: E402

DEADLINE_S = 300


@pytest.fixture(scope="module")
def cluster():
    faulthandler.dump_traceback_later(DEADLINE_S, exit=True)
    info = ray.init(
        num_cpus=2,
        _node_ip_address="127.0.0.1",
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
    )
    gcs = info.address_info["gcs_address"]
    print(f"\nstarted a local Ray cluster on loopback: {gcs}, node "
          f"{info.address_info['node_ip_address']}, session {info.address_info['session_dir']}")
    assert gcs.startswith("127.0.0.1:") and info.address_info["node_ip_address"] == "127.0.0.1"
    try:
        yield info
    finally:
        ray.shutdown()
        faulthandler.cancel_dump_traceback_later()
        print(f"stopped the Ray cluster {info.address_info['gcs_address']}")


def test_ray_run_is_the_single_process_run(cluster, demo, tmp_path):
    ann, seed = demo
    opts = dict(seeds=np.stack([seed, seed]), chains=3, steps=300, seed=5, views=2, block=50)
    one = pairlift.sample(ann, out=tmp_path / "one", **opts)
    done = []
    puts = []
    real_put = ray.put

    def counting_put(x, *a, **k):
        puts.append(len(x) if isinstance(x, (bytes, bytearray)) else type(x).__name__)
        return real_put(x, *a, **k)

    ray.put = counting_put
    try:
        run = pray.sample(ann, out=tmp_path / "ray", shards=3, progress=done.append, **opts)
    finally:
        ray.put = real_put
    assert puts == [os.path.getsize(ann)], f"the annotations go to the object store once: {puts}"
    assert [d["done"] for d in done][-1] == 3 and done[-1]["samples"] == done[-1]["samples_total"] == 900
    assert all(a["samples"] <= b["samples"] for a, b in zip(done, done[1:])), "progress only grows"
    same_run(one.path, run.path)
    assert not (tmp_path / "ray.shards").exists(), "the shards are removed after the merge"
    assert run.meta["command"][0].endswith("python") or "python" in run.meta["command"][0]


def test_a_killed_worker_is_retried_from_its_checkpoint(cluster, demo, tmp_path):
    ann, seed = demo
    opts = dict(seeds=seed, chains=2, steps=20_000, seed=9, views=2, block=100, warmup=200)
    one = pairlift.sample(ann, out=tmp_path / "one", **opts)
    shards = tmp_path / "ray.shards"
    killed: list[int] = []

    def killer():
        # Kill shard 1's worker once it has committed samples (a worker lost mid-run).
        target = shards / "chains-0001-0002"
        end = time.time() + 120
        while time.time() < end and not killed:
            attempts = target.with_name(target.name + ".attempts")
            commit = target / "checkpoint" / "commit.json"
            if attempts.exists() and commit.exists() and json.loads(commit.read_text())["rows"] > 0:
                pid = int(attempts.read_text().split()[0])
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                print(f"killed worker process {pid} of shard {target.name}")
            time.sleep(0.05)

    t = threading.Thread(target=killer)
    t.start()
    seen = []
    run = pray.sample(ann, out=tmp_path / "ray", keep_shards=True, progress=seen.append,
                      progress_every=0.5, **opts)
    assert any(0 < d["samples"] < seen[-1]["samples"] for d in seen), "reports as shards go"
    t.join()
    assert killed, "the worker was killed mid-run"
    attempts = (shards / "chains-0001-0002.attempts").read_text().split()
    assert len(attempts) == 2 and attempts[0] != attempts[1], f"retried in a new worker: {attempts}"
    # The retry continued from the commit: the killed attempt's samples were kept, not redone.
    same_run(one.path, run.path)


def test_a_merge_refuses_what_is_not_one_run(cluster, demo, tmp_path):
    ann, seed = demo
    run = pray.sample(ann, out=tmp_path / "r", seeds=seed, chains=2, steps=100, views=2,
                      keep_shards=True)
    shards = sorted((tmp_path / "r.shards").glob("chains-*[0-9]"))
    with pytest.raises(pairlift.PairliftError, match=r"chains 1\.\.2 are in no shard"):
        pairlift._native.merge([str(shards[0])], str(tmp_path / "m"), [], None)
    with pytest.raises(pairlift.PairliftError, match=r"holds a run already"):
        pairlift._native.merge([str(s) for s in shards], str(run.path), [], None)


def test_ray_takes_annotations_in_memory(cluster, demo, tmp_path):
    ann, seed = demo
    clips = [s.points for s in pairlift.load_annotations(ann).sequences]
    opts = dict(seeds=seed, chains=2, steps=100, seed=2, block=50)
    one = pairlift.sample(clips, out=tmp_path / "one", **opts)
    run = pray.sample(clips, out=tmp_path / "ray", shards=2, **opts)
    assert (np.asarray(one.samples) == np.asarray(run.samples)).all()
    assert Path(run.meta["inputs"]["annotations"]).parent == tmp_path / "ray.annotations"
    with pytest.raises(TypeError, match="'chain'"):
        pray.sample(clips, out=tmp_path / "bad", chain=2, seeds=seed)
