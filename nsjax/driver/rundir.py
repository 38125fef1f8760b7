"""What a run directory holds, written and read in this one place.

A run directory of ``train.py`` (thesis sections 6.4 and 7.2 read their figures off these)::

    config.json        the full RunConfig (nsjax.config.to_dict)
    metrics.jsonl      one JSON object per (iteration, seed): each key's meaning and unit
                       in docs/REFERENCE.md
    trajectories.npz   behaviour trajectories (planar x, y) of the evaluation episodes:
                         eval_xy            [S, I, T, 2]  evaluation episode 0 of every iteration
                         eval_len           [S, I]        its valid steps (early termination)
                         rollout_final_xy   [S, I, N, 2]  where each training env's first episode
                                                          of the rollout ended (or its last step)
                         snapshot_iterations [K]          iterations of the intermediate policies
                         snapshot_xy        [S, K, T, 2]  their deterministic episodes
                         snapshot_len       [S, K]
                         policy_iterations  [P]           each policy's last iteration
                         policy_xy          [S, P, T, 2]  its deterministic episode (the final
                                                          trajectory of each policy)
                         policy_len         [S, P]
    checkpoints/final      orbax: the final policy and value parameters, seeds stacked [S, ...]
    checkpoints/snapshots  orbax: the K intermediate policies, stacked [S, K, ...]
    checkpoints/best       orbax: each seed's best-evaluated actor, stacked [S, ...]; its
                           iteration and return are in summary.json (best_iteration,
                           best_eval_return; with P > 1 the best of all the policies, and
                           each policy's best in policy_best_*)
    checkpoints/policies   (P > 1) orbax: every policy's last evaluated actor (the one whose
                           episode is policy_xy, as snapshots are), [S, P, ...]
    checkpoints/archive    (P > 1, or --block) orbax: the linear-AE archive, params [S, C, ...],
                           count [S] (--block: its B blocked AEs first, C = P - 1 + B)
    checkpoints/knn_archive  (--novelty knn) orbax: the behaviour archive, behaviours
                           [S, knn_capacity, 2 knn_points], added [S] (behaviours ever added)
    checkpoints/models     orbax: each policy's best, fastest and last goal-reaching evaluated
                           actor (the models the thesis's code saved), {"best", "fastest",
                           "last"} each [S, P, ...]; their iterations are summary.json's
                           policy_best_iteration, policy_fastest_goal_iteration and
                           policy_last_goal_iteration (-1: never reached the goal)
    checkpoints/chosen  (--block, --mimic) orbax: the chosen AEs of an earlier run and their
                       policies' trajectories; chosen.json says which (nsjax.driver.selection)
    checkpoints/train  the training checkpoints a run resumes from (nsjax.driver.checkpoint)
    tb/                TensorBoard scalars, tag seed<s>/<metric> (a --procs run: tb/p<i>/)
    procs/             (--procs P) each process's config p<i>.json, log p<i>.log and run p<i>/
    phase.json         (P > 1, a term with end-of-policy work, e.g. the archive's AE) the
                       work between policies: whether it is under way, for which policy, since
                       when (Unix time), and how long each earlier one took (``write_phase``;
                       progress lines read it while metrics.jsonl does not move)
    summary.json       written last: per-seed results, steps per second, compile time

``summary.json`` is written last, so a directory without it is an unfinished run. S = seeds,
I = iterations of the whole run (policies x iterations per policy; ``iteration`` in
metrics.jsonl counts over the whole run, ``policy`` says whose it is), T = episode length,
N = training envs per seed, K = snapshots (the run's policies' snapshots in turn), P = policies,
C = archive capacity (P - 1).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nsjax import config as config_lib

CONFIG = "config.json"
METRICS = "metrics.jsonl"
PHASE = "phase.json"
TRAJECTORIES = "trajectories.npz"
SUMMARY = "summary.json"
CHECKPOINTS = "checkpoints"

TRAJECTORY_KEYS = (
    "eval_xy",
    "eval_len",
    "rollout_final_xy",
    "snapshot_iterations",
    "snapshot_xy",
    "snapshot_len",
)
#: written by train.py since the multi-policy runs; older run directories lack them
POLICY_KEYS = ("policy_iterations", "policy_xy", "policy_len")


class RunDirError(ValueError):
    """A run directory that is missing, incomplete or corrupt; the message says how to mend it."""


def create(path: str | Path) -> Path:
    """Make a new, empty run directory. Refuses an existing non-empty one (nothing is lost)."""
    p = Path(path)
    if p.exists() and (not p.is_dir() or any(p.iterdir())):
        raise RunDirError(f"run directory {p} already exists; pass a new --out or remove it first")
    p.mkdir(parents=True, exist_ok=True)
    return p


def write_config(path: Path, cfg: config_lib.RunConfig) -> None:
    (path / CONFIG).write_text(json.dumps(config_lib.to_dict(cfg), indent=2) + "\n")


def append_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    """Append rows (one per iteration and seed) to ``metrics.jsonl``."""
    with open(path / METRICS, "a") as fh:
        for row in rows:
            fh.write(json.dumps(row) + "\n")


def write_phase(path: Path, phase: dict[str, Any]) -> None:
    """Write ``phase.json`` (the work between policies; ``read_phase``), through a temporary
    file and a rename, so a reader never sees half of it."""
    tmp = path / (PHASE + ".tmp")
    tmp.write_text(json.dumps(phase) + "\n")
    os.replace(tmp, path / PHASE)


def read_phase(path: Path) -> dict[str, Any] | None:
    """``phase.json`` of the run directory ``path``: ``{"active": bool, "policy": p (0-based,
    the policy that ended), "policies": P, "started": Unix time, "ends": [{"policy", "seconds"},
    ...]}``; None when there is none (or it cannot be read: it is only progress)."""
    try:
        got = json.loads((Path(path) / PHASE).read_text())
    except (OSError, ValueError):
        return None
    return got if isinstance(got, dict) else None


def truncate_metrics(path: Path, iterations: int) -> int:
    """Keep only the rows of iterations ``< iterations`` (a resumed run rewrites the rest);
    written to a temporary file and renamed, so a crash keeps the old file. Returns rows kept."""
    p = path / METRICS
    if not p.exists():
        return 0
    kept = []
    for line in p.read_bytes().split(b"\n"):
        try:
            row = json.loads(line)
        except ValueError:  # an empty line, or the last line cut short by the kill
            continue
        if isinstance(row, dict) and isinstance(row.get("iteration"), int):
            if row["iteration"] < iterations:
                kept.append(line)
    tmp = p.with_suffix(".jsonl.tmp")
    tmp.write_bytes(b"".join(line + b"\n" for line in kept))
    os.replace(tmp, p)
    return len(kept)


def write_trajectories(path: Path, **arrays: np.ndarray) -> None:
    missing = set(TRAJECTORY_KEYS) - set(arrays)
    if missing:
        raise ValueError(f"write_trajectories is missing {sorted(missing)}")
    np.savez_compressed(path / TRAJECTORIES, **arrays)


def checkpointer():
    """An orbax ``StandardCheckpointer`` of this process alone: nsjax gathers whole arrays
    before it saves, and only process 0 of a multi-process run writes (orbax's default would
    wait for every process at its barriers)."""
    import jax
    import orbax.checkpoint as ocp

    me = jax.process_index()
    only_me = ocp.options.MultiprocessingOptions(primary_host=me, active_processes={me})
    return ocp.StandardCheckpointer(multiprocessing_options=only_me)


def save_params(path: Path, name: str, tree: Any) -> None:
    """Save a parameter pytree with orbax under ``checkpoints/<name>``, replacing one a run
    killed between its results and ``summary.json`` left there (``--resume`` writes them
    again)."""

    target = (path / CHECKPOINTS / name).absolute()
    if target.exists():
        import shutil

        shutil.rmtree(target)
    with checkpointer() as ckptr:
        ckptr.save(target, tree)


def load_params(path: Path, name: str, like: Any | None = None) -> Any:
    """Restore ``checkpoints/<name>``; ``like`` (a pytree of the right shapes) if given."""

    target = (Path(path) / CHECKPOINTS / name).absolute()
    if not target.exists():
        raise RunDirError(f"{target} is missing: the run did not finish; train it again")
    if not target.is_dir():
        raise _damaged(target, "not an orbax checkpoint directory")
    try:
        with checkpointer() as ckptr:
            return ckptr.restore(target, like) if like is not None else ckptr.restore(target)
    except Exception as e:  # orbax raises many kinds for a damaged directory
        raise _damaged(target, f"an unreadable orbax checkpoint: {type(e).__name__}: {e}") from e


def write_summary(path: Path, summary: dict[str, Any]) -> None:
    (path / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")


@dataclass(frozen=True)
class Run:
    """A finished run directory, read back."""

    path: Path
    config: config_lib.RunConfig
    metrics: list[dict[str, Any]]
    trajectories: dict[str, np.ndarray]
    summary: dict[str, Any]

    def metric(self, key: str) -> np.ndarray:
        """``[S, I]`` array of one metric (NaN where absent)."""
        s, i = self.config.seeds, config_lib.total_iterations(self.config)
        out = np.full((s, i), np.nan)
        for row in self.metrics:
            if key in row and row[key] is not None:
                out[row["seed"], row["iteration"]] = row[key]
        return out


MEND = "restore it from a copy, or train the run again"


def _damaged(path: Path, what: str, mend: str = MEND) -> RunDirError:
    """The one-line refusal of a damaged file: which file, what is wrong, how to mend it."""
    what = " ".join(str(what).split())  # one line, whatever the reader's message was
    return RunDirError(f"{path} is damaged ({what[:200]}): {mend}")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_bytes())
    except json.JSONDecodeError as e:
        raise _damaged(path, f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}") from e
    except UnicodeDecodeError as e:
        raise _damaged(path, f"not UTF-8 text at byte {e.start}") from e


def read_config(path: Path) -> config_lib.RunConfig:
    """``config.json`` as a ``RunConfig``; ``RunDirError`` when it is not valid JSON or not a
    RunConfig."""
    return read_config_file(Path(path) / CONFIG)


def read_config_file(p: Path) -> config_lib.RunConfig:
    """A config file (a run's ``config.json``) as a ``RunConfig``; ``RunDirError`` if broken."""
    d = _read_json(p)
    try:
        if not isinstance(d, dict):
            raise TypeError(f"a JSON {type(d).__name__}, not an object")
        return config_lib.from_dict(d)
    except (TypeError, ValueError) as e:
        raise _damaged(
            p,
            f"not a RunConfig: {e}",
            "it was written by another nsjax version or edited by hand; restore it from a copy, "
            "or train the run again",
        ) from e


def read_metrics(path: Path, seeds: int, iterations: int) -> list[dict[str, Any]]:
    """The rows of ``metrics.jsonl``; ``RunDirError`` naming the first bad line (a last line cut
    short by a killed write gets its own fix)."""
    p = path / METRICS
    raw = p.read_bytes()
    lines = raw.split(b"\n")
    rows = []
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            if not isinstance(row, dict):
                raise ValueError(f"a JSON {type(row).__name__}, not an object")
            it, seed = row["iteration"], row["seed"]
            if not (isinstance(it, int) and 0 <= it < iterations):
                raise ValueError(f"iteration {it!r} is not in 0..{iterations - 1}")
            if not (isinstance(seed, int) and 0 <= seed < seeds):
                raise ValueError(f"seed {seed!r} is not in 0..{seeds - 1}")
        except (ValueError, KeyError) as e:  # JSONDecodeError and UnicodeDecodeError included
            why = f"missing key {e}" if isinstance(e, KeyError) else str(e)
            if n == len(lines) and not raw.endswith(b"\n"):
                raise _damaged(
                    p,
                    f"its last line, line {n}, is cut short: {why}",
                    f"a write was interrupted; delete that line (sed -i '$d' {p}) and evaluate "
                    "again, or train the run again",
                ) from e
            raise _damaged(
                p, f"line {n} is not a metrics row: {why}", f"remove or repair line {n}, or {MEND}"
            ) from e
        rows.append(row)
    return rows


def read_trajectories(path: Path) -> dict[str, np.ndarray]:
    """The arrays of ``trajectories.npz`` (all of ``TRAJECTORY_KEYS``); ``RunDirError`` when the
    archive is truncated, corrupt or incomplete."""
    p = path / TRAJECTORIES
    try:
        with np.load(p, allow_pickle=False) as z:
            traj = {k: z[k] for k in z.files}
    except OSError:
        raise
    except Exception as e:  # zipfile, zlib, numpy's header parser: each fails its own way
        raise _damaged(p, f"not a readable .npz archive: {type(e).__name__}: {e}") from e
    missing = set(TRAJECTORY_KEYS) - set(traj)
    if missing:
        raise _damaged(p, f"it lacks {sorted(missing)}")
    return traj


def read_summary(path: Path) -> dict[str, Any]:
    p = path / SUMMARY
    summary = _read_json(p)
    if not isinstance(summary, dict):
        raise _damaged(p, f"a JSON {type(summary).__name__}, not an object")
    return summary


def load(path: str | Path) -> Run:
    """Read a finished run directory (reading only: nothing in it is changed); ``RunDirError``
    with one line saying what is wrong and how to mend it when it is missing or broken."""
    p = Path(path)
    if not p.is_dir():
        raise RunDirError(f"run directory {p} does not exist; pass the --out of a train.py run")
    for name in (CONFIG, METRICS, TRAJECTORIES, SUMMARY):
        if not (p / name).is_file():
            raise RunDirError(
                f"{p} has no {name}: it is not a finished train.py run (train it again)"
            )
    try:
        cfg = read_config(p)
        metrics = read_metrics(p, cfg.seeds, config_lib.total_iterations(cfg))
        traj = read_trajectories(p)
        summary = read_summary(p)
    except OSError as e:
        raise RunDirError(f"{p} cannot be read ({e}); check its permissions") from e
    return Run(path=p, config=cfg, metrics=metrics, trajectories=traj, summary=summary)
