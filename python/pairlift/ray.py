"""A run's chains spread over a Ray cluster (``pip install "pairlift[ray]"``).

:func:`sample` takes the options of :func:`pairlift.sample`, splits the run's chains into
shards, runs each shard as a Ray task into its own run folder beside ``out`` (``OUT.shards/``,
committed block by block like any run), and merges them into ``out``. Each chain's random
stream derives from the run's seed and the chain's index exactly as in ``pairlift sample``, so
the merged folder is bit-identical to a single-process run with the same settings (run.json
apart from timings and the command line), on the same pairlift build and platform.

A task whose worker dies is retried by Ray and continues its shard from the last commit; the
result is still bit-identical. Calling :func:`sample` again after the driver itself died
continues the shards it left (finished ones are kept).

Connect to a cluster first (``ray.init(address="ray://HEAD:10001")`` or ``"auto"``); without
``ray.init``, Ray starts a local one. ``out`` and its shards must be on a filesystem every
worker and the driver see (a shared mount on a real cluster).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import (
    AnnotationsLike,
    PathLike,
    Run,
    _check_options,
    _committed,
    _kept_annotations,
    _native,
    _sample_words,
    _seed_source,
)

__all__ = ["sample", "shard_dirs"]


def _run_shard(meta: str, start: int, end: int, folder: str, annotations: bytes,
               threads: int) -> str:
    """One shard, in a Ray worker (the annotations come from the object store)."""
    with open(folder + ".attempts", "a") as f:  # one line an attempt: the retries are visible
        f.write(f"{os.getpid()}\n")
    return _native.run_shard(meta, start, end, folder, annotations, threads)


def _committed_all(dirs: list[Path]) -> int:
    """Samples the shards have committed so far (each one's commit, read as they run)."""
    return sum(_committed(d) for d in dirs)


def shard_dirs(out: PathLike, shards: list[tuple[int, int]]) -> list[Path]:
    """Where the shards of the run ``out`` are written: ``OUT.shards/chains-A-B``."""
    base = Path(os.fspath(out) + ".shards")
    return [base / f"chains-{a:04d}-{b:04d}" for a, b in shards]


def sample(
    annotations: AnnotationsLike | None = None,
    *,
    out: PathLike,
    seeds: PathLike | np.ndarray | None = None,
    bvh: tuple[PathLike, PathLike] | None = None,
    frame: int | None = None,
    chains: int | None = None,
    steps: int | None = None,
    seed: int | None = None,
    views: int | None = None,
    shards: int | None = None,
    threads_per_shard: int = 1,
    max_retries: int = 3,
    keep_shards: bool = False,
    progress: Callable[[dict[str, Any]], Any] | None = None,
    progress_every: float = 5.0,
    zarr: bool = False,
    **options: Any,
) -> Run:
    """Samples the run :func:`pairlift.sample` would, its chains spread over Ray tasks.

    ``shards`` tasks (default one a chain) of ``threads_per_shard`` rayon threads each (one
    CPU a task in Ray's accounting, so workers do not fight over cores). The annotation file is
    put in Ray's object store once and shared by every task. ``progress(dict(shards=, done=,
    samples=, samples_total=, elapsed_s=))`` is called as shards finish and every
    ``progress_every`` seconds (``samples``: what the shards have committed). The shards are
    removed after the merge unless ``keep_shards``. ``annotations`` as for
    :func:`pairlift.sample` (an array or :class:`pairlift.Annotations` is written beside the
    run folder, as ``OUT.annotations/annotations.json``).
    """
    import ray

    _check_options("sample", options)
    started = time.perf_counter()
    # In memory: written once beside the run folder, which names it (as pairlift.sample).
    annotations = _kept_annotations(annotations, None, out)
    with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
        words = _sample_words(annotations, out, seeds, bvh, frame, chains, steps, seed, views,
                              None, None, False, options, Path(tmp))
        meta = _native.plan(words, _seed_source(seeds))
    m = json.loads(meta)
    n = int(m["settings"]["chains"])
    k = max(1, min(shards or n, n))
    ranges = [(i * n // k, (i + 1) * n // k) for i in range(k)]
    ranges = [r for r in ranges if r[0] < r[1]]
    dirs = shard_dirs(out, ranges)
    dirs[0].parent.mkdir(parents=True, exist_ok=True)
    with open(m["inputs"]["annotations"], "rb") as f:
        ann_ref = ray.put(f.read())
    task = ray.remote(num_cpus=threads_per_shard, max_retries=max_retries)(_run_shard)
    pending = {
        task.remote(meta, a, b, os.fspath(d), ann_ref, threads_per_shard): d
        for (a, b), d in zip(ranges, dirs)
    }
    done = 0
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=progress_every)
            for r in ready:
                ray.get(r)  # raises the shard's PairliftError, or Ray's task error
                pending.pop(r)
                done += 1
            if progress is not None:
                progress({"shards": len(dirs), "done": done, "samples": _committed_all(dirs),
                          "samples_total": n * (int(m["settings"]["steps"]) // int(m["settings"]["thin"])),
                          "elapsed_s": time.perf_counter() - started})
    except BaseException:
        for r in pending:
            ray.cancel(r)
        raise
    command = [sys.executable] + sys.argv
    o = json.loads(_native.merge([os.fspath(d) for d in dirs], os.fspath(out), command,
                                 time.perf_counter() - started))
    run = Run(o["dir"])
    if zarr:
        run.write_zarr()
    if not keep_shards:
        shutil.rmtree(dirs[0].parent)
    return run

