"""pairlift.ray throughput against the number of shards on this machine's cores, with a shard's
start-up and the merge timed apart (docs/python.md reports the figures and the command).

    python python/bench/ray_scaling.py --annotations ANN.json --bvh A.bvh B.bvh --frame 1200 \
        --chains 4 --steps 2000 --shards 1,2,4

Each setting runs once into a fresh folder; the single-process `pairlift.sample` of the same run
is timed first as the reference, and every Ray run is checked bit-identical to it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import ray

import pairlift
import pairlift.ray as pray


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--annotations")
    p.add_argument("--bvh", nargs=2)
    p.add_argument("--frame", type=int)
    p.add_argument("--chains", type=int, default=4)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--views", type=int, default=None)
    p.add_argument("--shards", default="1,2,4")
    p.add_argument("--cpus", type=int, default=os.cpu_count())
    a = p.parse_args()
    work = Path(tempfile.mkdtemp(prefix="pairlift-raybench-"))
    if a.annotations is None:
        ann, seed = pairlift.demo_data(work / "demo")
        seeds = dict(seeds=seed)
    else:
        ann = a.annotations
        seeds = dict(bvh=tuple(a.bvh), frame=a.frame)
    opts = dict(chains=a.chains, steps=a.steps, seed=1, views=a.views, **seeds)
    t = time.perf_counter()
    one = pairlift.sample(ann, out=work / "one", **opts)
    single = time.perf_counter() - t
    draws = a.chains * a.steps
    rows = [("pairlift.sample (one process, all cores)", "-", single, draws / single)]
    ray.init(num_cpus=a.cpus, _node_ip_address="127.0.0.1", include_dashboard=False,
             log_to_driver=False)
    # A shard's start-up: one chain, one step, no warm-up (knowledge base, reference, pool).
    t = time.perf_counter()
    pray.sample(ann, out=work / "startup", **{**opts, "chains": 1, "steps": 1, "warmup": 0})
    startup = time.perf_counter() - t
    for k in [int(x) for x in a.shards.split(",")]:
        out = work / f"ray-{k}"
        t = time.perf_counter()
        run = pray.sample(ann, out=out, shards=k, keep_shards=True, **opts)
        took = time.perf_counter() - t
        for f in ("samples.npy", "samples.csv", "checkpoint/commit.json"):
            assert (one.path / f).read_bytes() == (run.path / f).read_bytes(), f
        shards = sorted(str(d) for d in Path(str(out) + ".shards").glob("chains-*[0-9]"))
        t = time.perf_counter()
        pairlift._native.merge(shards, str(work / f"merge-{k}"), [], None)
        merge = time.perf_counter() - t
        rows.append((f"pairlift.ray.sample, {k} shards", f"{merge:.2f}", took, draws / took))
    ray.shutdown()
    print(f"{a.chains} chains x {a.steps} steps ({draws} draws), {a.cpus} CPUs for Ray; "
          f"a 1-chain, 1-step Ray run (start-up) {startup:.2f} s")
    print("| run | merge alone (s) | wall time (s) | draws/s |")
    print("|---|---|---|---|")
    for name, merge, took, rate in rows:
        print(f"| {name} | {merge} | {took:.1f} | {rate:.0f} |")
    shutil.rmtree(work)


if __name__ == "__main__":
    main()
