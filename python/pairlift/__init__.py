"""pairlift: plausible, closely interacting 3D pose-pairs from 2D annotations, by MCMC.

Lifting by sampling (Yin et al., "A Sampling Approach to Generating Closely Interacting 3D
Pose-pairs from 2D Annotations", IEEE TVCG). Each call runs the code of the ``pairlift``
command of the same name, so it checks and says exactly what the command line says; errors
are :class:`PairliftError` with the command's message.

>>> import pairlift
>>> ann = pairlift.load_annotations("annotations.json")          # doctest: +SKIP
>>> run = pairlift.sample("annotations.json", out="run1",         # doctest: +SKIP
...                       bvh=("60_01.bvh", "61_01.bvh"), frame=1200, chains=2, steps=2000)
>>> run.samples.shape                                              # doctest: +SKIP
(4000, 34, 3)
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from . import _native
from ._native import PairliftError

__version__: str = _native.version()

__all__ = [
    "PairliftError",
    "Annotations",
    "AnnotatedSequence",
    "Run",
    "load_annotations",
    "load_pairs",
    "save_pairs",
    "load_seed",
    "lift_seed",
    "sample",
    "open_run",
    "score",
    "lift",
    "convert",
    "JOINT_NAMES",
    "demo_data",
]

#: The 34 joints of a pose-pair, person A's 17 then person B's (docs/SPEC.md 1).
JOINT_NAMES: tuple[str, ...] = tuple(
    f"{p}_{j}"
    for p in ("a", "b")
    for j in (
        "pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle", "spine",
        "thorax", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder",
        "r_elbow", "r_wrist",
    )
)

PathLike = str | os.PathLike[str]
Progress = Callable[[dict[str, int]], Any]


def _words(options: Mapping[str, Any]) -> list[str]:
    """Keyword arguments as command-line words: ``sigma_l=0.02`` is ``--sigma-l 0.02``,
    ``True`` a bare flag, ``False``/``None`` left out, a list or tuple one word each."""
    out: list[str] = []
    for key, value in options.items():
        if value is None or value is False:
            continue
        flag = "--" + key.rstrip("_").replace("_", "-")
        if value is True:
            out.append(flag)
        elif isinstance(value, (list, tuple)):
            out.append(flag)
            out.extend(os.fspath(v) if isinstance(v, os.PathLike) else str(v) for v in value)
        else:
            # `=` keeps a negative number from reading as a flag.
            out.append(f"{flag}={os.fspath(value) if isinstance(value, os.PathLike) else value}")
    return out


def _pairs_array(data: bytes, n: int) -> np.ndarray:
    """[N, 34, 3] float64 over the extension's bytes (no copy; read-only)."""
    return np.frombuffer(data, dtype="<f8").reshape(n, 34, 3)


@dataclass(frozen=True)
class AnnotatedSequence:
    """One annotated clip: frame numbers, points and which joints are seen."""

    name: str
    #: Video frame numbers, int64 [F].
    frames: np.ndarray
    #: Persons A and B, 17 joints each, pixels (x right, y down), float64 [F, 2, 17, 2];
    #: NaN where a joint is hidden.
    points: np.ndarray
    #: Which joints are seen, bool [F, 2, 17].
    seen: np.ndarray


@dataclass(frozen=True)
class Annotations:
    """2D annotations (the knowledge base's input), as read from ``path``."""

    path: Path
    sequences: list[AnnotatedSequence]

    def __len__(self) -> int:
        """Annotated frames, every sequence together."""
        return sum(len(s.frames) for s in self.sequences)


def load_annotations(
    path: PathLike,
    format: str | None = None,
    *,
    min_confidence: float | None = None,
    tracks: tuple[int, int] | None = None,
    layout: str | None = None,
) -> Annotations:
    """Reads 2D annotations: pairlift.annotations2d, or COCO, PoseTrack or an OpenPose folder
    (converted exactly as ``pairlift convert`` does; ``format`` as its ``--from`` where the
    file does not say it).
    """
    path = Path(path)
    native = format in (None, "annotations") and path.is_file() and _is_native(path)
    if native and min_confidence is None and tracks is None and layout is None:
        return _read_native(path, path)
    with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
        out = Path(tmp) / "annotations.json"
        convert(
            [path], out, from_=format, min_confidence=min_confidence,
            tracks=",".join(map(str, tracks)) if tracks else None, layout=layout,
        )
        return _read_native(out, path)


def _is_native(path: Path) -> bool:
    """Whether a file says it is pairlift.annotations2d (else ``convert`` sniffs it)."""
    try:
        with open(path, "rb") as f:
            return b"pairlift.annotations2d" in f.read(4096)
    except OSError:
        return True  # the reader says what is wrong, naming the file


def _read_native(path: Path, shown: Path) -> Annotations:
    seqs = []
    for name, frames, points, seen in _native.read_annotations(os.fspath(path)):
        f = len(frames)
        seqs.append(
            AnnotatedSequence(
                name=name,
                frames=np.asarray(frames, dtype=np.int64),
                points=np.frombuffer(points, dtype="<f8").reshape(f, 2, 17, 2),
                seen=np.frombuffer(seen, dtype=np.uint8).reshape(f, 2, 17).astype(bool),
            )
        )
    return Annotations(path=shown, sequences=seqs)


def demo_data(directory: PathLike, seed: int = 1) -> tuple[Path, np.ndarray]:
    """The built-in demo: writes its 2D annotations (8 clips of 30 frames of the demo couple,
    views drawn from ``seed``) to ``directory/annotations.json`` and returns that path with the
    demo seed pose-pair, float64 [34, 3] metres (what ``pairlift demo`` samples from)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / "annotations.json"
    data = _native.demo_data(os.fspath(path), seed)
    return path, _pairs_array(data, 1)[0]


def load_pairs(path: PathLike) -> np.ndarray:
    """Reads pose-pairs (pairlift.posepairs3d JSON, .npy or .npz as ``convert`` writes them, or
    a run folder's samples): float64 [N, 34, 3], metres."""
    p = Path(path)
    if p.is_dir():
        return np.asarray(open_run(p).samples, dtype=np.float64)
    data, n = _native.read_pairs(os.fspath(p))
    return _pairs_array(data, n)


def save_pairs(path: PathLike, pairs: np.ndarray) -> None:
    """Writes pose-pairs (float [N, 34, 3] or [34, 3], metres) as pairlift.posepairs3d JSON,
    whole or not at all; a coordinate that is not finite is refused, naming pair and joint."""
    a = np.asarray(pairs, dtype="<f8")
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (34, 3):
        raise PairliftError(f"pose-pairs must have shape [N, 34, 3] or [34, 3], got {list(a.shape)}")
    _native.write_pairs(os.fspath(path), np.ascontiguousarray(a).tobytes())


def load_seed(
    bvh: tuple[PathLike, PathLike] | None = None,
    frame: int | None = None,
    *,
    mapping: str | None = None,
    posepairs: PathLike | None = None,
    index: int = 0,
) -> np.ndarray:
    """A seed pose-pair, float64 [34, 3] metres: frame ``frame`` of a BVH pair of takes
    (person A's file, person B's; ``mapping`` as ``sample --mapping``), or pair ``index`` of a
    pose-pair file."""
    if posepairs is not None:
        pairs = load_pairs(posepairs)
        if not 0 <= index < len(pairs):
            raise PairliftError(f"{posepairs}: pair {index} asked for, the file has {len(pairs)}")
        return pairs[index]
    if bvh is None or frame is None:
        raise PairliftError("give bvh=(A.bvh, B.bvh) with frame=F, or posepairs=FILE")
    data, n = _native.read_bvh_pairs(os.fspath(bvh[0]), os.fspath(bvh[1]), mapping)
    if not 0 <= frame < n:
        raise PairliftError(f"{bvh[0]}: frame {frame} asked for, the takes have {n} frames")
    return _pairs_array(data, n)[frame].copy()


def lift_seed(
    annotations: PathLike,
    *,
    sequence: str | None = None,
    frame: int | None = None,
    best: int | None = None,
    max_penetration: float | None = None,
    out: PathLike | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Lifts one annotation (``sequence`` and ``frame``, or the best fit of ``best`` spread over
    the file) to a seed pose-pair, as ``pairlift seed``: returns it (float64 [34, 3]) and the
    command's report; written to ``out`` too where given."""
    with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
        dest = Path(out) if out is not None else Path(tmp) / "seed.json"
        words = [f"--annotations={os.fspath(annotations)}", f"--out={dest}"] + _words(
            dict(sequence=sequence, frame=frame, best=best, max_penetration=max_penetration)
        )
        report = json.loads(_native.command("seed", words))
        return load_pairs(dest)[0].copy(), report


class Run:
    """A run folder: its run.json, samples (no copy) and per-step table."""

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        if not (self.path / "run.json").is_file():
            raise PairliftError(f"{self.path}: no run here (a run folder holds run.json, samples.npy, samples.csv and checkpoint/)")

    def __repr__(self) -> str:
        m = self.meta
        return f"Run({str(self.path)!r}: {m['samples']} samples, {m['settings']['chains']} chains, {m['status']})"

    @property
    def meta(self) -> dict[str, Any]:
        """run.json: settings, inputs, seeds, chain statistics and diagnostics."""
        with open(self.path / "run.json") as f:
            return json.load(f)

    @property
    def chains(self) -> int:
        """Chains of the run."""
        return int(self.meta["settings"]["chains"])

    @property
    def samples(self) -> np.ndarray:
        """Every committed sample, float32 [N, 34, 3] metres in person A's root frame, rows step
        by step, chain by chain within a step: a read-only memory map of samples.npy (no copy)."""
        return np.load(self.path / "samples.npy", mmap_mode="r")

    def chain(self, k: int) -> np.ndarray:
        """Chain ``k``'s samples in step order, float32 [N / chains, 34, 3]: a strided view of
        :attr:`samples` (no copy)."""
        s, n = self.samples, self.chains
        if not 0 <= k < n:
            raise PairliftError(f"{self.path}: chain {k} asked for, the run has chains 0..{n}")
        return s[: len(s) // n * n].reshape(-1, n, 34, 3)[:, k]

    @property
    def table(self) -> dict[str, np.ndarray]:
        """samples.csv as columns: chain, step, accepted, log_prior, log_likelihood,
        log_posterior, and for the latent target (the default) annotation, sequence, frame,
        view_psi, view_phi (one row a sample, in samples.npy's order)."""
        path = self.path / "samples.csv"
        with open(path) as f:
            names = f.readline().strip().split(",")
        t = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2).reshape(-1, len(names))
        ints = {"chain", "step", "accepted", "annotation", "sequence", "frame"}
        return {n: t[:, k].astype(np.int64) if n in ints else t[:, k] for k, n in enumerate(names)}

    def write_zarr(self) -> Path:
        """Writes RUN/run.zarr from the committed samples (as ``sample --zarr``): the store
        ArviZ and xarray open (docs/formats.md). Returns its path."""
        _native.write_run_zarr(os.fspath(self.path))
        return self.path / "run.zarr"

    def to_arviz(self) -> Any:
        """The run as an ``arviz.InferenceData`` (posterior: joints and the diagnostic
        summaries; sample_stats), loaded into memory from RUN/run.zarr, which is written first
        where it is missing or older than the samples. Needs ``pip install "pairlift[arviz]"``."""
        import arviz as az
        import xarray as xr
        import zarr

        store = self.path / "run.zarr"
        commit = self.path / "checkpoint" / "commit.json"
        if not store.exists() or store.stat().st_mtime < commit.stat().st_mtime:
            self.write_zarr()
        if int(zarr.__version__.split(".")[0]) >= 3:
            idata = az.from_datatree(xr.open_datatree(store, engine="zarr"))
        else:
            idata = az.from_zarr(os.fspath(store))
        return idata.load()


def open_run(path: PathLike) -> Run:
    """Opens a run folder written by :func:`sample` or ``pairlift sample``."""
    return Run(path)


def sample(
    annotations: PathLike | None = None,
    *,
    out: PathLike | None = None,
    seeds: PathLike | np.ndarray | None = None,
    bvh: tuple[PathLike, PathLike] | None = None,
    frame: int | None = None,
    chains: int | None = None,
    steps: int | None = None,
    seed: int | None = None,
    views: int | None = None,
    threads: int | None = None,
    resume: PathLike | None = None,
    progress: Progress | None = None,
    zarr: bool = False,
    **options: Any,
) -> Run:
    """Samples pose-pairs into the run folder ``out``, as ``pairlift sample``.

    Seeds: a pose-pair file or array (``seeds``, [K, 34, 3] or [34, 3] metres; chain k starts
    from seed k mod K), or ``bvh=(A.bvh, B.bvh)`` with ``frame``. Every other option of
    ``pairlift sample`` is a keyword (``sigma_l=0.02`` for ``--sigma-l 0.02``). ``resume=DIR``
    continues an interrupted run (with ``steps`` it extends a finished one).

    The GIL is released while it samples; ``progress(dict(steps=, total=, accepted=))`` is
    called after each block. Ctrl-C stops the run after its block and raises
    KeyboardInterrupt (an exception raised by ``progress`` stops it the same way and is
    raised): the folder is consistent and ``resume`` continues it, bit-identically.
    """
    with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
        words = _sample_words(annotations, out, seeds, bvh, frame, chains, steps, seed,
                              views, threads, resume, zarr, options, Path(tmp))
        o = json.loads(_native.sample(words, progress, _seed_source(seeds)))
    return Run(o["dir"])


def _seed_source(seeds: Any) -> str | None:
    """run.json's name for seeds given as an array (they are in its seed_pairs)."""
    if isinstance(seeds, np.ndarray):
        return json.dumps({"array": list(np.shape(seeds)), "from": "pairlift (Python)"})
    return None


def _sample_words(annotations, out, seeds, bvh, frame, chains, steps, seed, views, threads,
                  resume, zarr, options, tmp: Path) -> list[str]:
    """``pairlift sample``'s words for :func:`sample`'s arguments (an array of seeds is
    written to a pose-pair file in ``tmp`` first)."""
    if isinstance(seeds, np.ndarray):
        path = tmp / "seeds.json"
        save_pairs(path, seeds)
        seeds = path
    return _words(dict(
        resume=resume, annotations=annotations, seeds=seeds, bvh=bvh, frame=frame, out=out,
        chains=chains, steps=steps, seed=seed, views=views, threads=threads, zarr=zarr,
        **options,
    ))


def score(
    annotations: PathLike,
    pairs: PathLike | np.ndarray,
    views: Iterable[tuple[float, float]],
    *,
    exact: bool = False,
    akhter_black: PathLike | None = None,
) -> list[dict[str, Any]]:
    """The prior and likelihood of pose-pairs under views (psi, phi radians), as ``pairlift
    score``: one dict a pair, in order (log_prior, n_invalid_joints, penetration,
    log_likelihood, each view's best annotation). A pair of density zero has an "error" and a
    warning says how many."""
    with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
        if not isinstance(pairs, (str, os.PathLike)):
            p = Path(tmp) / "pairs.json"
            save_pairs(p, np.asarray(pairs))
            pairs = p
        words = [f"--annotations={os.fspath(annotations)}", f"--pairs={os.fspath(pairs)}"]
        words += [f"--view={float(psi)!r},{float(phi)!r}" for psi, phi in views]
        words += _words(dict(exact=exact, akhter_black=akhter_black))
        r = json.loads(_native.command("score", words))
    if r["zero"]:
        import warnings

        warnings.warn(r["zero"], stacklevel=2)
    return r["lines"]


def lift(run: PathLike, annotations: PathLike, out: PathLike, **options: Any) -> np.ndarray:
    """Lifts every annotated frame by retrieval from a run's samples, as ``pairlift lift``
    (options as its flags: ``top=3``, ``bvh_out=DIR``, ...); writes ``out``
    (pairlift.posepairs3d with its "lift" section) and returns its pose-pairs, float64."""
    words = [f"--run={os.fspath(run)}", f"--annotations={os.fspath(annotations)}", f"--out={os.fspath(out)}"]
    _native.command("lift", words + _words(options))
    return load_pairs(out)


def convert(inputs: Sequence[PathLike] | PathLike, out: Sequence[PathLike] | PathLike,
            **options: Any) -> None:
    """Converts between formats, as ``pairlift convert`` (options as its flags; ``from_`` for
    ``--from``): pose-pairs (JSON, .npy, .npz, BVH, ASF/AMC) and 2D keypoints (COCO, PoseTrack,
    OpenPose) in, JSON, .npy, .npz, BVH, or a run folder's run.zarr (ArviZ) out."""
    ins = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    outs = [out] if isinstance(out, (str, os.PathLike)) else list(out)
    words = [os.fspath(p) for p in ins]
    for o in outs:
        words.append(f"--out={os.fspath(o)}")
    _native.command("convert", words + _words(options))
