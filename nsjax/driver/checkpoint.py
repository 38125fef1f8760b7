"""Training checkpoints: the whole state of a run, written atomically and verified on load.

A checkpoint is what ``nsjax.driver.runner`` needs to continue a stopped or killed run exactly
where it
was (every seed's ``TrainState``: parameters, optimiser states, env states, novelty-term states
with the archive and the LSTM-AE, alpha's history, iteration counters; and the host-side record
of the run so far: trajectories, metrics, snapshots, each finished policy). PRNG keys are not
stored: every key derives from the config's seed and the iteration (``nsjax.trainer``).
::

    checkpoints/train/step_<k>/     k = events of the run's schedule done
    (nsjax.driver.runner.schedule)
        arrays/        orbax (StandardCheckpointer): {group: {name: array}}
        meta.json      counters, timings, what each finished policy reported
        manifest.json  size and sha256 of every file above; written last

A checkpoint is written into ``.tmp-step_<k>`` and renamed into place when complete, so a run
killed while saving leaves the previous checkpoints intact and no half-written one under a
step name. ``load`` checks the manifest before orbax reads anything: a truncated, edited or
missing file is refused (``CheckpointError``, one line), never read as zeros. The newest
``keep`` checkpoints are kept.

Orbax refuses zero-size arrays (MJX's data has some): they are left out and rebuilt from the
template given to ``load``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from nsjax.driver import rundir
from nsjax.driver.rundir import CHECKPOINTS, RunDirError

TRAIN = "train"
PREFIX = "step_"
MANIFEST = "manifest.json"


class CheckpointError(RunDirError):
    """A training checkpoint that is missing, incomplete or damaged."""


def root(run_path: Path) -> Path:
    return Path(run_path) / CHECKPOINTS / TRAIN


def steps(run_path: Path) -> list[int]:
    """The steps of the complete-looking checkpoints of a run, oldest first."""
    r = root(run_path)
    if not r.is_dir():
        return []
    out = []
    for p in r.iterdir():
        if p.is_dir() and p.name.startswith(PREFIX) and p.name[len(PREFIX) :].isdigit():
            out.append(int(p.name[len(PREFIX) :]))
    return sorted(out)


def _path(run_path: Path, step: int) -> Path:
    return root(run_path) / f"{PREFIX}{step:06d}"


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files(folder: Path) -> dict[str, dict[str, Any]]:
    return {
        str(p.relative_to(folder)): {"size": p.stat().st_size, "sha256": _digest(p)}
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != MANIFEST
    }


def save(
    run_path: Path, step: int, arrays: dict[str, dict[str, np.ndarray]], meta: dict, keep: int
) -> Path:
    """Write checkpoint ``step`` (``arrays``: groups of named NumPy arrays; ``meta``: JSON) and
    delete all but the newest ``keep``. Returns its folder."""

    r = root(run_path)
    r.mkdir(parents=True, exist_ok=True)
    final = _path(run_path, step)
    for stale in r.glob(".tmp-*"):  # left by a run killed while it saved
        shutil.rmtree(stale, ignore_errors=True)
    tmp = r / f".tmp-{final.name}"
    tmp.mkdir()
    kept = {
        g: {k: np.asarray(v) for k, v in d.items() if np.asarray(v).size} for g, d in arrays.items()
    }
    with rundir.checkpointer() as ckptr:
        ckptr.save((tmp / "arrays").absolute(), kept)
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    manifest = {"step": step, "files": _files(tmp)}
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    if final.exists():  # a checkpoint of the same step from before a resume: replace it
        shutil.rmtree(final)
    os.replace(tmp, final)
    for old in steps(run_path)[:-keep] if keep > 0 else []:
        shutil.rmtree(_path(run_path, old), ignore_errors=True)
    return final


def verify(folder: Path) -> None:
    """``CheckpointError`` unless every file of the manifest is there, whole and unchanged."""
    m = folder / MANIFEST
    if not m.is_file():
        raise CheckpointError(f"{folder} has no {MANIFEST}: it was not written to the end")
    try:
        manifest = json.loads(m.read_bytes())
        files = manifest["files"]
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{m} is damaged (not a manifest: {e})") from e
    for name, want in files.items():
        p = folder / name
        if not p.is_file():
            raise CheckpointError(f"{folder} is damaged: {name} is missing")
        if p.stat().st_size != want["size"]:
            raise CheckpointError(
                f"{folder} is damaged: {name} has {p.stat().st_size} bytes, not {want['size']}"
            )
        if _digest(p) != want["sha256"]:
            raise CheckpointError(f"{folder} is damaged: {name} differs from when it was written")


def load(
    run_path: Path, step: int, like: dict[str, dict[str, Any]]
) -> tuple[dict[str, dict[str, np.ndarray]], dict]:
    """Checkpoint ``step`` as ``(arrays, meta)``; ``like`` gives every array's shape and dtype
    (arrays or ``jax.ShapeDtypeStruct``), so a checkpoint of another config is refused too."""

    folder = _path(run_path, step)
    if not folder.is_dir():
        raise CheckpointError(f"{folder} does not exist")
    verify(folder)
    try:
        with rundir.checkpointer() as ckptr:
            got = ckptr.restore((folder / "arrays").absolute())
        meta = json.loads((folder / "meta.json").read_text())
    except Exception as e:  # orbax raises many kinds for a damaged directory
        what = " ".join(f"{type(e).__name__}: {e}".split())[:200]
        raise CheckpointError(f"{folder} is damaged (unreadable: {what})") from e
    out: dict[str, dict[str, np.ndarray]] = {}
    for group, names in like.items():
        out[group] = {}
        for name, ref in names.items():
            shape, dtype = tuple(ref.shape), np.dtype(ref.dtype)
            if int(np.prod(shape)) == 0:
                out[group][name] = np.zeros(shape, dtype)
                continue
            v = got.get(group, {}).get(name)
            if v is None or tuple(np.shape(v)) != shape or np.asarray(v).dtype != dtype:
                have = "missing" if v is None else f"{np.asarray(v).dtype}{list(np.shape(v))}"
                raise CheckpointError(
                    f"{folder} does not fit this run: {group}/{name} is {have}, not "
                    f"{dtype}{list(shape)} (was it written by another config or nsjax version?)"
                )
            out[group][name] = np.array(v)  # a writable copy
    return out, meta


def latest(
    run_path: Path, like: dict[str, dict[str, Any]], warn=None
) -> tuple[int, dict[str, dict[str, np.ndarray]], dict]:
    """The newest checkpoint that loads, as ``(step, arrays, meta)``. Each damaged one is
    skipped with ``warn(line)``; ``CheckpointError`` when none loads."""
    found = steps(run_path)
    if not found:
        raise CheckpointError(
            f"{run_path} has no training checkpoint to resume from ({root(run_path)} is empty "
            "or missing); train it again with a new --out"
        )
    errors = []
    for step in reversed(found):
        try:
            arrays, meta = load(run_path, step, like)
            return step, arrays, meta
        except CheckpointError as e:
            errors.append(str(e))
            if warn is not None:
                warn(f"warning: {e}; trying an older checkpoint")
    raise CheckpointError(
        f"none of the {len(found)} checkpoints of {run_path} loads (newest: {errors[0]}); "
        "train the run again with a new --out"
    )
