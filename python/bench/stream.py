"""pairlift.stream's draws a second against the command line's on the same run (issue 32's
target: at least 80 %). docs/python.md reports the figures and the command.

    python python/bench/stream.py --annotations ANN.json --seeds SEED.json --chains 4 --steps 5000

Without --annotations it uses the built-in demo. Each figure is the median of --repeat runs,
wall time from the call to the last draw (start-up included), after one warm-up call of each.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


import pairlift


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--annotations")
    p.add_argument("--seeds")
    p.add_argument("--chains", type=int, default=4)
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--cli", default=shutil.which("pairlift") or str(Path(__file__).resolve().parents[2] / "target" / "release" / "pairlift"))
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="pairlift-bench-"))
    try:
        if a.annotations:
            ann, seeds = Path(a.annotations), Path(a.seeds)
        else:
            ann, seed = pairlift.demo_data(tmp / "demo")
            seeds = tmp / "seed.json"
            pairlift.save_pairs(seeds, seed)
        draws = a.chains * a.steps

        def cli() -> float:
            out = tmp / "cli"
            shutil.rmtree(out, ignore_errors=True)
            t = time.perf_counter()
            subprocess.run([a.cli, "sample", "--annotations", os.fspath(ann), "--seeds", os.fspath(seeds),
                            "--chains", str(a.chains), "--steps", str(a.steps), "--out", os.fspath(out)],
                           check=True, capture_output=True)
            return time.perf_counter() - t

        def stream() -> float:
            t = time.perf_counter()
            n = 0
            for b in pairlift.stream(ann, seeds, chains=a.chains, steps=a.steps, batch=a.batch):
                n += len(b)
            assert n == draws, (n, draws)
            return time.perf_counter() - t

        cli(), stream()
        tc = statistics.median(cli() for _ in range(a.repeat))
        ts = statistics.median(stream() for _ in range(a.repeat))
        print(f"{draws} draws ({a.chains} chains x {a.steps} steps, {os.cpu_count()} cores), median of {a.repeat}:")
        print(f"  command line:    {tc:.2f} s, {draws / tc:,.0f} draws/s")
        print(f"  pairlift.stream: {ts:.2f} s, {draws / ts:,.0f} draws/s (batch {a.batch}): {100 * tc / ts:.0f} % of the command line's")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
