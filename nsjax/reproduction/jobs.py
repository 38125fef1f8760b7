"""One experiment's run directory (``Job``): whether it is done, to be continued, or to be moved
aside and trained again (``inspect``, ``settle``), and the train.py process that trains it.

A run directory that is already finished with the experiment's config is reused; one cut short
(no summary.json, a training checkpoint) is continued with ``train.py --resume``; one that is
damaged (an unreadable config, summary, metrics or trajectories) or holds another config is
reported, moved aside to ``<name>.old<k>`` and trained again.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from nsjax.reproduction.experiments import Experiment


@dataclass
class Job:
    """One experiment's run in this invocation."""

    exp: Experiment
    path: Path
    flags: list[str]
    config: dict  # the RunConfig (to_dict) it must hold, "out" left out
    state: str = "new"  # new | done | resume | redo
    note: str = ""
    trained: bool = False
    wall_s: float | None = None  # this invocation's training wall time
    log: list[str] = field(default_factory=list)
    how: list[str] = field(default_factory=list)  # train.py flags of how it runs (--watchdog S)


#: config fields that say where a run was made, not what it is: left out when a run directory
#: is compared with the config it must hold (``env_path``: the checkout a ``gym:`` or
#: ``module:attr`` run started in, so a finished run is reused from another checkout)
WHERE = ("out", "env_path")


def comparable(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in WHERE}


def _differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
            out += _differences(a[k], b[k], f"{prefix}{k}.")
        elif a.get(k) != b.get(k):
            out.append(f"{prefix}{k} {b.get(k)!r} (expected {a.get(k)!r})")
    return out


def inspect(job: Job) -> tuple[str, str]:
    """``(state, why)`` of the run directory: new, done (finished with this config), resume
    (cut short after a checkpoint), restart (cut before its first one), damaged or stale
    (another config)."""
    from nsjax import config as config_lib
    from nsjax.driver import checkpoint, rundir

    p = job.path
    if not p.exists() or (p.is_dir() and not any(p.iterdir())):
        return "new", ""
    if not p.is_dir():
        return "damaged", f"{p} is a file, not a run directory"
    if not (p / rundir.CONFIG).is_file():
        return "damaged", f"{p} has no {rundir.CONFIG}"
    try:
        cfg = comparable(config_lib.to_dict(rundir.read_config(p)))
    except rundir.RunDirError as e:
        return "damaged", str(e)
    diff = _differences(job.config, cfg)
    if diff:
        return "stale", f"{p} holds another config: {'; '.join(diff[:3])}"
    if (p / rundir.SUMMARY).exists():
        try:
            rundir.load(p)
        except rundir.RunDirError as e:
            return "damaged", str(e)
        return "done", ""
    if checkpoint.steps(p):
        return "resume", f"{p} was cut short (no {rundir.SUMMARY}); resuming it"
    return "restart", f"{p} stopped before its first checkpoint; training it again"


def move_aside(path: Path) -> Path:
    k = 0
    while (aside := path.with_name(f"{path.name}.old{k}")).exists():
        k += 1
    path.rename(aside)
    return aside


def settle(job: Job, say: Callable[[str], None]) -> None:
    """Decide what ``job`` needs; a damaged or stale directory is moved aside (kept)."""
    state, why = inspect(job)
    if state in ("damaged", "stale"):
        aside = move_aside(job.path)
        say(f"{job.exp.name}: {why}; moved to {aside} and training it again")
        state = "new"
    elif state == "restart":
        say(f"{job.exp.name}: {why}")
        shutil.rmtree(job.path)
        state = "new"
    elif state == "resume":
        say(f"{job.exp.name}: {why}")
    job.state, job.note = state, why


def train_argv(job: Job) -> list[str]:
    """train.py's arguments for ``job``: its flags, or ``--resume`` of its cut run; then how
    it runs (``job.how``)."""
    if job.state == "resume":
        return ["--resume", str(job.path), "--quiet", *job.how]
    return [*job.flags, "--out", str(job.path), "--quiet", "--procs", "1", *job.how]
