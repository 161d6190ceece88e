"""What the Python tests share: the demo data and a bit-for-bit comparison of run folders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import pairlift


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """The built-in demo's annotations file and seed pose-pair."""
    return pairlift.demo_data(tmp_path_factory.mktemp("demo"))


def comparable(run: Path) -> dict:
    """run.json without what differs between two runs of the same settings: timings and the
    command line."""
    m = json.loads((run / "run.json").read_text())
    for k in ("command", "elapsed_s", "steps_per_s", "accepted_per_s"):
        m.pop(k, None)
    for s in m.get("diagnostics", {}).values():
        if isinstance(s, dict):
            s.pop("ess_per_s", None)
    return m


def same_run(a: Path, b: Path) -> None:
    """The two run folders hold the same run: samples, checkpoints and run.json, bit for bit."""
    for f in ("samples.npy", "samples.csv", "checkpoint/commit.json"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f"{f} differs"
    assert comparable(a) == comparable(b)
