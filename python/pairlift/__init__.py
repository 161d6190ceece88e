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

import difflib
import json
import os
import shutil
import sys
import tempfile
import time
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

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
    "AnnotationsLike",
    "stream",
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
    """2D annotations (the knowledge base's input): read from ``path``, or made from arrays by
    :meth:`Annotations.from_numpy` (``path`` then ``None``). Every verb takes one, an array of
    points, or a file's path."""

    path: Path | None
    sequences: list[AnnotatedSequence]

    def __len__(self) -> int:
        """Annotated frames, every sequence together."""
        return sum(len(s.frames) for s in self.sequences)

    @classmethod
    def from_numpy(
        cls,
        points: np.ndarray | Sequence[np.ndarray],
        seen: np.ndarray | Sequence[np.ndarray] | None = None,
        confidence: np.ndarray | Sequence[np.ndarray] | None = None,
        names: Sequence[str] | None = None,
        *,
        layout: str = "pairlift",
        min_confidence: float = 0.0,
    ) -> "Annotations":
        """Annotations from arrays: one clip as [F, 2, 17, 2] (frames, persons A and B, joints,
        x and y in pixels, x right, y down) or a list of clips. A joint is hidden where its point
        is NaN, where ``seen`` ([F, 2, 17] bool) is False, or where ``confidence`` ([F, 2, 17])
        is 0 or below ``min_confidence``. ``layout="coco"`` takes COCO-17 keypoints as a
        detector gives them ([F, 2, 17, 2], or [F, 2, 17, 3] with the confidence last) and maps
        them to pairlift's joints as ``pairlift convert`` does. ``names`` name the clips
        (``clip-0``, ``clip-1``, ... by default); frames are numbered from 0. Checked as a file
        is (each person's torso must be seen); errors name the clip, frame, person and joint."""
        many = not isinstance(points, np.ndarray)
        clips = [np.asarray(p, dtype=np.float64) for p in points] if many else [np.asarray(points, dtype=np.float64)]
        def per_clip(x: Any, what: str) -> list[Any]:
            if x is None:
                return [None] * len(clips)
            xs = list(x) if many else [x]
            if len(xs) != len(clips):
                raise ValueError(f"{len(clips)} clips of points but {len(xs)} of {what}")
            return xs
        seens, confs = per_clip(seen, "seen"), per_clip(confidence, "confidence")
        if names is None:
            names = [f"clip-{k}" for k in range(len(clips))]
        if len(names) != len(clips):
            raise ValueError(f"{len(clips)} clips but {len(names)} names")
        if layout not in ("pairlift", "coco"):
            raise ValueError(f"layout must be 'pairlift' or 'coco', got {layout!r}")
        seqs = []
        for k, (pts, sn, cf) in enumerate(zip(clips, seens, confs)):
            c = names[k]
            width = (2, 3) if layout == "coco" else (2,)
            if pts.ndim != 4 or pts.shape[1:3] != (2, 17) or pts.shape[3] not in width:
                want = "[F, 2, 17, 2] or [F, 2, 17, 3]" if layout == "coco" else "[F, 2, 17, 2]"
                raise ValueError(f"clip {c!r}: points must have shape {want}, got {list(pts.shape)}")
            f = pts.shape[0]
            if f == 0:
                raise ValueError(f"clip {c!r}: no frames")
            conf = np.ones((f, 2, 17)) if cf is None else np.asarray(cf, dtype=np.float64)
            if layout == "coco" and pts.shape[3] == 3:
                if cf is not None:
                    raise ValueError(f"clip {c!r}: confidence given twice (keypoints' third column and confidence=)")
                conf = pts[..., 2]
            if conf.shape != (f, 2, 17):
                raise ValueError(f"clip {c!r}: confidence must have shape {[f, 2, 17]}, got {list(conf.shape)}")
            ok = np.isfinite(pts[..., :2]).all(axis=-1) & (conf > 0) & (conf >= min_confidence)
            if sn is not None:
                sn = np.asarray(sn, dtype=bool)
                if sn.shape != (f, 2, 17):
                    raise ValueError(f"clip {c!r}: seen must have shape {[f, 2, 17]}, got {list(sn.shape)}")
                ok &= sn
            if layout == "coco":
                kp = np.concatenate([np.where(ok[..., None], pts[..., :2], 0.0), ok[..., None].astype(np.float64)], axis=-1)
                try:
                    data, seen_b = _native.coco_to_joints(np.ascontiguousarray(kp, dtype="<f8").tobytes(), 0.5)
                except PairliftError as e:
                    raise ValueError(f"clip {c!r}: {e}") from None
                xy = np.frombuffer(data, dtype="<f8").reshape(f, 2, 17, 2).copy()
                ok = np.frombuffer(seen_b, dtype=np.uint8).reshape(f, 2, 17).astype(bool)
            else:
                xy = np.where(ok[..., None], pts, np.nan)
            seqs.append(AnnotatedSequence(name=c, frames=np.arange(f, dtype=np.int64), points=xy, seen=ok))
        ann = cls(path=None, sequences=seqs)
        with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
            try:
                ann.write(Path(tmp) / "check.json")  # the library's checks, as a file gets them
            except PairliftError as e:
                raise ValueError(str(e)) from None
        return ann

    def write(self, path: PathLike) -> Path:
        """Writes these annotations as pairlift.annotations2d (whole or not at all); returns the
        path."""
        clips = [
            (s.name, [int(f) for f in s.frames],
             np.ascontiguousarray(np.where(s.seen[..., None], s.points, 0.0), dtype="<f8").tobytes(),
             np.ascontiguousarray(s.seen, dtype=np.uint8).tobytes())
            for s in self.sequences
        ]
        _native.write_annotations(os.fspath(path), clips)
        return Path(path)


AnnotationsLike = Annotations | np.ndarray | Sequence[np.ndarray] | str | os.PathLike[str]


def _kept_annotations(annotations: AnnotationsLike | None, owned: Path | None,
                      out: PathLike | None) -> AnnotationsLike | None:
    """Annotations for the run ``out``: a path (or none) as given, else written once where
    it outlives the call, since the run folder names the file: in the run's own temporary
    folder ``owned``, or beside the run folder as ``OUT.annotations/``."""
    if annotations is None or isinstance(annotations, (str, os.PathLike)):
        return annotations
    directory = owned if owned is not None else Path(os.fspath(out) + ".annotations")
    directory.mkdir(parents=True, exist_ok=True)
    return _annotations_file(annotations, directory)


def _annotations_file(annotations: AnnotationsLike, directory: Path) -> str:
    """A file of these annotations: a path as given, an :class:`Annotations` read from a file
    that file, else written to ``directory/annotations.json``."""
    if isinstance(annotations, (str, os.PathLike)):
        return os.fspath(annotations)
    if isinstance(annotations, Annotations):
        if annotations.path is not None and _is_native(annotations.path):
            return os.fspath(annotations.path)
        ann = annotations
    else:
        ann = Annotations.from_numpy(annotations)
    return os.fspath(ann.write(directory / "annotations.json"))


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
    """The built-in demo: writes its 2D annotations (10 clips of 30 frames of the demo couple's
    routine, views and detector noise drawn from ``seed``) to ``directory/annotations.json`` and
    returns that path with the demo seed pose-pair, float64 [34, 3] metres (what ``pairlift
    demo`` samples from)."""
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
    annotations: AnnotationsLike,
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
        ann = _annotations_file(annotations, Path(tmp))
        words = [f"--annotations={ann}", f"--out={dest}"] + _words(
            dict(sequence=sequence, frame=frame, best=best, max_penetration=max_penetration)
        )
        report = json.loads(_native.command("seed", words))
        return load_pairs(dest)[0].copy(), report


class Run:
    """A run folder: its run.json, samples (no copy) and per-step table. A run that
    :func:`sample` made without ``out`` lives in a temporary folder that the Run owns: closing
    it (``run.close()``, the end of a ``with`` block, or the Run's collection) removes it."""

    def __init__(self, path: PathLike, *, owned: PathLike | None = None) -> None:
        self.path = Path(path)
        self._owned = Path(owned) if owned is not None else None
        self._finalizer = (
            weakref.finalize(self, shutil.rmtree, os.fspath(self._owned), True)
            if self._owned is not None else None
        )
        if not (self.path / "run.json").is_file():
            self.close()
            raise PairliftError(f"{self.path}: no run here (a run folder holds run.json, samples.npy, samples.csv and checkpoint/)")

    def close(self) -> None:
        """Removes the run's temporary folder, where it owns one (``out=None``); else nothing."""
        if self._finalizer is not None:
            self._finalizer()

    @property
    def temporary(self) -> bool:
        """Whether the run lives in a temporary folder that closing it removes."""
        return self._finalizer is not None and self._finalizer.alive

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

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


def _check_options(command: str, options: Mapping[str, Any], taken: Iterable[str] = ()) -> None:
    """A keyword that is no option of ``pairlift COMMAND`` is a TypeError naming it (with the
    nearest option's name), before anything runs."""
    known = {name.replace("-", "_") for name, _, _, _ in _options(command)} | set(taken)
    for key in options:
        if key.rstrip("_") not in known:
            near = difflib.get_close_matches(key, sorted(known), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise TypeError(f"{command}() got an unexpected keyword argument {key!r}{hint}")


_OPTIONS: dict[str, list[tuple[str, str, str | None, bool]]] = {}


def _options(command: str) -> list[tuple[str, str, str | None, bool]]:
    """``pairlift COMMAND``'s options as the command line defines them (cached)."""
    if command not in _OPTIONS:
        _OPTIONS[command] = _native.options(command)
    return _OPTIONS[command]


def _options_doc(command: str, skip: Iterable[str] = ()) -> str:
    """The keyword options of ``pairlift COMMAND``, their defaults and help, for a docstring."""
    skip = set(skip)
    lines = [f"Keyword options (those of ``pairlift {command}``; defaults as the command line's):", ""]
    for name, help_, default, takes in _options(command):
        key = name.replace("-", "_")
        if key in skip or name in ("help",):
            continue
        d = f" = {default}" if default is not None and takes else (" (flag)" if not takes else "")
        first = help_.strip().splitlines()[0] if help_.strip() else ""
        lines.append(f"    {key}{d}: {first}")
    return "\n".join(lines)


def sample(
    annotations: AnnotationsLike | None = None,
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
    """Samples pose-pairs, as ``pairlift sample``, and returns the run.

    ``annotations``: an :class:`Annotations`, an array of points ([F, 2, 17, 2] pixels, or a
    list of clips: see :meth:`Annotations.from_numpy`) or a file's path. ``out``: the run
    folder; without it the run goes to a temporary folder that the returned :class:`Run` owns
    and removes when closed (use it in a ``with`` block). Seeds: a pose-pair file or array
    (``seeds``, [K, 34, 3] or [34, 3] metres; chain k starts from seed k mod K), or
    ``bvh=(A.bvh, B.bvh)`` with ``frame``. ``resume=DIR`` continues an interrupted run (with
    ``steps`` it extends a finished one). Every other option of ``pairlift sample`` is a
    keyword (listed below); an unknown keyword is a TypeError.

    The GIL is released while it samples; ``progress(dict(steps=, total=, accepted=))`` is
    called after each block. Ctrl-C stops the run after its block and raises
    KeyboardInterrupt (an exception raised by ``progress`` stops it the same way and is
    raised): the folder is consistent and ``resume`` continues it, bit-identically.
    """
    _check_options("sample", options)
    owned = None
    if out is None and resume is None:
        owned = Path(tempfile.mkdtemp(prefix="pairlift-run-"))
        out = owned / "run"
    try:
        with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
            annotations = _kept_annotations(annotations, owned, out)
            words = _sample_words(annotations, out, seeds, bvh, frame, chains, steps, seed,
                                  views, threads, resume, zarr, options, Path(tmp))
            o = json.loads(_native.sample(words, progress, _seed_source(seeds)))
        return Run(o["dir"], owned=owned)
    except KeyboardInterrupt:
        if owned is None:
            raise
        shutil.rmtree(owned, ignore_errors=True)
        raise KeyboardInterrupt(
            "interrupted: the run was temporary (no out=) and is removed; give out=DIR to keep "
            "a run that can be resumed") from None
    except BaseException:
        if owned is not None:
            shutil.rmtree(owned, ignore_errors=True)
        raise


sample.__doc__ = (sample.__doc__ or "") + "\n" + _options_doc(
    "sample", skip=("annotations", "out", "seeds", "bvh", "frame", "chains", "steps", "seed",
                    "views", "threads", "resume", "zarr"))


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


class _Stopped(Exception):
    """Raised from a stream's progress callback to stop its run after the block."""


def _committed(run_dir: Path) -> int:
    """Rows committed in a run folder so far (0 before its first commit)."""
    try:
        with open(run_dir / "checkpoint" / "commit.json") as f:
            return int(json.load(f)["rows"])
    except (OSError, ValueError, KeyError):
        return 0


def stream(
    annotations: AnnotationsLike,
    seeds: PathLike | np.ndarray,
    *,
    chains: int | None = None,
    steps: int | None = None,
    batch: int = 256,
    poll_s: float = 0.02,
    **options: Any,
) -> Iterator[np.ndarray]:
    """Samples as :func:`sample` does (without ``out``) and yields the draws as they are
    committed, float32 [batch, 34, 3] arrays of copies (the last may be shorter), in the run's
    row order: for a training loop or a PyTorch ``DataLoader`` over an ``IterableDataset``.
    The run samples on a thread of its own, the GIL released; its temporary folder is removed
    when the iterator ends or is closed. Ctrl-C (or closing the iterator early) stops the run
    after its block. Keywords as for :func:`sample`; ``block`` sets how many steps a commit
    holds (100 by default), which bounds how soon draws arrive."""
    import threading

    if batch < 1:
        raise ValueError(f"batch must be at least 1, got {batch}")
    for k in ("out", "resume", "progress"):
        if k in options:
            raise TypeError(f"stream() takes no {k!r}: it owns its run")
    _check_options("sample", options)
    owned = Path(tempfile.mkdtemp(prefix="pairlift-stream-"))
    run_dir = owned / "run"
    stop = threading.Event()
    outcome: dict[str, BaseException] = {}

    def progress(_: dict[str, int]) -> None:
        if stop.is_set():
            raise _Stopped()

    def work() -> None:
        try:
            sample(annotations, out=run_dir, seeds=seeds, chains=chains, steps=steps,
                   progress=progress, **options)
        except _Stopped:
            pass
        except BaseException as e:  # raised in the consumer's thread below
            outcome["error"] = e

    thread = threading.Thread(target=work, name="pairlift-stream", daemon=True)
    thread.start()
    sent = 0
    row = 34 * 3 * 4
    try:
        while True:
            finished = not thread.is_alive()
            n = _committed(run_dir)
            while n - sent >= batch or (finished and n > sent):
                k = min(batch, n - sent)
                with open(run_dir / "samples.npy", "rb") as f:
                    f.seek(128 + sent * row)
                    data = f.read(k * row)
                yield np.frombuffer(data, dtype="<f4").reshape(k, 34, 3).copy()
                sent += k
            if finished:
                break
            time.sleep(poll_s)
        if "error" in outcome:
            raise outcome["error"]
    finally:
        stop.set()
        thread.join()
        shutil.rmtree(owned, ignore_errors=True)


def score(
    annotations: AnnotationsLike,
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
        ann = _annotations_file(annotations, Path(tmp))
        words = [f"--annotations={ann}", f"--pairs={os.fspath(pairs)}"]
        words += [f"--view={float(psi)!r},{float(phi)!r}" for psi, phi in views]
        words += _words(dict(exact=exact, akhter_black=akhter_black))
        r = json.loads(_native.command("score", words))
    if r["zero"]:
        import warnings

        warnings.warn(r["zero"], stacklevel=2)
    return r["lines"]


def lift(run: PathLike | Run, annotations: AnnotationsLike, out: PathLike, **options: Any) -> np.ndarray:
    """Lifts every annotated frame by retrieval from a run's samples, as ``pairlift lift``
    (options as its flags: ``top=3``, ``bvh_out=DIR``, ...; an unknown one is a TypeError);
    writes ``out`` (pairlift.posepairs3d with its "lift" section) and returns its pose-pairs,
    float64. ``annotations`` as for :func:`sample`."""
    _check_options("lift", options)
    run = run.path if isinstance(run, Run) else run
    with tempfile.TemporaryDirectory(prefix="pairlift-") as tmp:
        ann = _annotations_file(annotations, Path(tmp))
        words = [f"--run={os.fspath(run)}", f"--annotations={ann}", f"--out={os.fspath(out)}"]
        _native.command("lift", words + _words(options))
    return load_pairs(out)


def convert(inputs: Sequence[PathLike] | PathLike, out: Sequence[PathLike] | PathLike,
            **options: Any) -> None:
    """Converts between formats, as ``pairlift convert`` (options as its flags; ``from_`` for
    ``--from``): pose-pairs (JSON, .npy, .npz, BVH, ASF/AMC) and 2D keypoints (COCO, PoseTrack,
    OpenPose) in, JSON, .npy, .npz, BVH, or a run folder's run.zarr (ArviZ) out."""
    _check_options("convert", options)
    ins = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    outs = [out] if isinstance(out, (str, os.PathLike)) else list(out)
    words = [os.fspath(p) for p in ins]
    for o in outs:
        words.append(f"--out={os.fspath(o)}")
    _native.command("convert", words + _words(options))
