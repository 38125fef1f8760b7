"""Reproduce the thesis's tables: ``python -m nsjax.reproduce [--quick] [--only TABLE ...]``.

One table of experiments (``EXPERIMENTS``: the train.py flags of each, the eval.py figure that
gives nsjax's number, the thesis's number and where it comes from: sections 4.3-4.5, 6.4, 7.2
and 8.2, Tables 11-15, SPEC.md's results card), trained into ``--out`` (one run directory per
experiment, ``<out>/<experiment>``), evaluated with ``nsjax.cli.evaluate.evaluate``, and written
as one report: ``docs/REPRODUCTION.md`` and ``docs/REPRODUCTION.json`` beside it. Each row of
the report is one figure: the thesis's value, nsjax's mean over seeds with a 95% percentile
bootstrap interval (``nsjax.analysis.stats``), the seeds, the number of runs, the run's wall
time, the commit and machine, the run directory and its figures.

A run directory that is already finished with the experiment's config is reused; one cut short
(no summary.json, a training checkpoint) is continued with ``train.py --resume``; one that is
damaged (an unreadable config, summary, metrics or trajectories) or holds another config is
reported, moved aside to ``<name>.old<k>`` and trained again. ``--procs P`` trains P
experiments at a time, each a ``train.py --procs 1`` process pinned to its own core; one
persistent XLA compilation cache (``<out>/xla-cache``) serves every run of the suite. Progress
(``Progress``): a line after each run (the runs done and left, the time left), and every
minute one on each run in training, read from the metrics.jsonl that train.py appends after
each chunk (its iteration and policy, the time left for it and for the suite), or, between two
policies, from its phase.json (the archive's collection and AE training, and how long the last
one took; the time left counts the ones to come at the mean of those done).

Profiles: ``full`` (the thesis's sizes, hours on a 2-core CPU), ``--quick`` (smaller sizes,
labelled as such in the report: checks that everything runs) and a hidden ``--tiny`` (the
tests' sizes).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


# ---- the experiments -------------------------------------------------------------------------


def _solved(row: dict) -> float:
    return float(row.get("first_success_train") is not None)


def _solved_eval(row: dict) -> float:
    return float(row.get("first_success_eval") is not None)


def _key(name: str) -> Callable[[dict], float | None]:
    def get(row: dict) -> float | None:
        v = row.get(name)
        return None if v is None else float(v)

    get.__name__ = name
    return get


def _both_paths(row: dict) -> float:
    return float(row.get("distinct_paths_over_training") == 2)


def _above(name: str, level: float) -> Callable[[dict], float | None]:
    def get(row: dict) -> float | None:
        v = row.get(name)
        return None if v is None else float(v >= level)

    return get


@dataclass(frozen=True)
class Figure:
    """One row of the report: what eval.py's per-seed row gives, and the thesis's number."""

    label: str  # "unique trajectories of {k} snapshots": k, eval.json's aggregate.snapshots
    value: Callable[[dict], float | None]  # eval.json's per-seed row -> the seed's value
    thesis: float | None  # the thesis's number (None: the thesis gives none, see thesis_text)
    thesis_text: str  # "8.6 of 10"
    source: str  # "Table 14"
    metric: str  # the eval.json keys it reads, for the reader


@dataclass(frozen=True)
class Experiment:
    """One train.py run of the suite (all its seeds in one run directory)."""

    name: str  # the run directory's name under --out
    table: str  # what --only picks
    title: str
    flags: tuple[str, ...]  # train.py flags of the full profile
    figures: tuple[Figure, ...]
    quick: tuple[str, ...] = ()  # appended for --quick (argparse: the last flag wins)
    seeds: int = 5
    quick_seeds: int = 2
    ik_sampled: int = 0  # eval.py --ik-sampled (UR5)
    threshold: float = 2.5  # eval.py --threshold

    def is_archive(self) -> bool:
        return any(m in self.flags for m in ("ae", "both"))


UNIQUE_CONSEC = "per_seed[].unique_consecutive"
UNIQUE_ALL = "per_seed[].unique_vs_all"
MAZE_Q = ("--iterations", "12", "--chunk", "4", "--n-snapshots", "4")
OPEN_Q = ("--iterations", "12", "--chunk", "4", "--n-snapshots", "10")
ARCHIVE_Q = ("--archive-batches", "15", "--archive-actors", "4")
#: the thesis's code's alpha fitness, reset rule, eq. 15 statistics and AE data (docs/THESIS.md,
#: "The thesis's text, its code, and nsjax's options"): Table 12's recipe, not the default
CODE_ARM = ("--alpha-fitness", "mixed", "--alpha-reset", "code", "--novelty-stats", "per-env")
CODE_ARM += ("--no-archive-sampled", "--no-archive-shuffle")
#: the host envs' (ur5, walker) quick profile: 2 policies of 2 short iterations
HOST_Q = ("--iterations", "2", "--chunk", "2", "--policies", "2", "--n-steps", "128")
HOST_Q += ("--n-envs", "4", "--n-eval-episodes", "2", "--archive-batches", "4")
HOST_Q += ("--archive-actors", "2", "--n-snapshots", "2")


def _unique_row(thesis: float, text: str, source: str, of: str) -> Figure:
    return Figure(
        f"unique trajectories of {of}",
        _key("unique_consecutive"),
        thesis,
        text,
        source,
        UNIQUE_CONSEC,
    )


#: Table 12's count over the models the thesis's code saves (the default's and the code arm's row)
TABLE12_THESIS_MODELS = Figure(
    "distinct successful paths of 2, the thesis's models (each policy's final, best, fastest "
    "and last goal-reaching)",
    _key("distinct_paths_thesis"),
    1.6,
    "1.6 of 2",
    "Table 12, the models the thesis's code saves",
    "per_seed[].distinct_paths_thesis",
)


EXPERIMENTS: tuple[Experiment, ...] = (
    # -- Deceptive Maze: fitness only against the LSTM-AE (section 7.2, figures 30-33)
    Experiment(
        "maze-none",
        "maze-lstm",
        "Deceptive Maze, fitness only",
        ("--env", "maze", "--novelty", "none"),
        (
            Figure(
                "runs solved (a training env reached the goal)",
                _solved,
                0.0,
                "0 of 5",
                "section 7.2, fig. 30",
                "per_seed[].first_success_train",
            ),
            Figure(
                "runs solved by the deterministic policy",
                _solved_eval,
                0.0,
                "0 of 5",
                "section 7.2",
                "per_seed[].first_success_eval",
            ),
        ),
        quick=MAZE_Q,
    ),
    Experiment(
        "maze-lstm",
        "maze-lstm",
        "Deceptive Maze, LSTM-AE",
        ("--env", "maze", "--novelty", "lstm"),
        (
            Figure(
                "runs solved (a training env reached the goal)",
                _solved,
                1.0,
                "every run",
                "section 7.2, fig. 31",
                "per_seed[].first_success_train",
            ),
            Figure(
                "runs solved by the deterministic policy",
                _solved_eval,
                None,
                "(not counted)",
                "section 7.2",
                "per_seed[].first_success_eval",
            ),
            Figure(
                "first success (iteration, solved runs)",
                _key("first_success_train"),
                None,
                "often within 20",
                "section 7.2, fig. 33",
                "per_seed[].first_success_train",
            ),
        ),
        quick=MAZE_Q,
    ),
    # -- Open Maze, unique intermediate trajectories (Table 14, Table 15's on-policy rows)
    Experiment(
        "open-none-fit",
        "open-unique",
        "Open Maze, fitness only",
        ("--env", "open-maze", "--novelty", "none"),
        (_unique_row(3.0, "3.0 of 10", "Tables 14, 15", "{k} snapshots"),),
        quick=OPEN_Q,
    ),
    Experiment(
        "open-lstm-nofit",
        "open-unique",
        "Open Maze, LSTM-AE",
        ("--env", "open-maze", "--novelty", "lstm", "--no-fitness"),
        (_unique_row(8.6, "8.6 of 10", "Tables 14, 15", "{k} snapshots"),),
        quick=OPEN_Q,
    ),
    Experiment(
        "open-lstm-fit",
        "open-unique",
        "Open Maze, LSTM-AE + fitness",
        ("--env", "open-maze", "--novelty", "lstm"),
        (_unique_row(5.4, "5.4 of 10", "Tables 14, 15", "{k} snapshots"),),
        quick=OPEN_Q,
    ),
    # -- Open Maze with the archive, 10 policies (Tables 13, 15)
    *(
        Experiment(
            f"open-{mode}-{'fit' if fit else 'nofit'}-p10",
            "open-archive",
            title,
            ("--env", "open-maze", "--novelty", mode, "--policies", "10")
            + (() if fit else ("--no-fitness",)),
            (
                Figure(
                    "unique final trajectories of {k} policies (vs all)",
                    _key("unique_vs_all"),
                    thesis,
                    f"{thesis} of 10",
                    source,
                    UNIQUE_ALL,
                ),
            ),
            quick=("--iterations", "8", "--chunk", "4", "--policies", "3") + ARCHIVE_Q,
        )
        for mode, fit, title, thesis, source in (
            ("ae", False, "Open Maze, linear-AE archive", 9.6, "Tables 13, 15"),
            ("ae", True, "Open Maze, linear-AE archive + fitness", 9.6, "Tables 13, 15"),
            ("both", False, "Open Maze, archive + LSTM-AE", 9.8, "Table 15"),
            ("both", True, "Open Maze, archive + LSTM-AE + fitness", 8.8, "Table 15"),
        )
    ),
    # -- Deceptive Maze, archive, 5 policies (Table 12)
    Experiment(
        "maze-ae-p5",
        "maze-ae",
        "Deceptive Maze, linear-AE archive, 5 policies",
        ("--env", "maze", "--novelty", "ae", "--policies", "5"),
        (
            Figure(
                "distinct successful paths of 2, the final policies",
                _key("distinct_paths"),
                1.6,
                "1.6 of 2",
                "Table 12",
                "per_seed[].distinct_paths",
            ),
            Figure(
                "distinct successful paths of 2, each policy's best iteration",
                _key("distinct_paths_best"),
                1.6,
                "1.6 of 2",
                "Table 12",
                "per_seed[].distinct_paths_best",
            ),
            TABLE12_THESIS_MODELS,
        ),
        quick=("--iterations", "8", "--chunk", "4", "--policies", "3") + ARCHIVE_Q,
    ),
    # -- the same with the thesis's code's alpha, statistics and AE data (issue 20's code arm)
    Experiment(
        "maze-ae-p5-code",
        "maze-ae",
        "Deceptive Maze, linear-AE archive, 5 policies, the thesis's code's alpha, statistics "
        "and AE data",
        ("--env", "maze", "--novelty", "ae", "--policies", "5") + CODE_ARM,
        (TABLE12_THESIS_MODELS,),
        quick=("--iterations", "8", "--chunk", "4", "--policies", "3") + ARCHIVE_Q,
    ),
    # -- Deceptive Maze, archive + LSTM-AE, 2 policies (section 8.2)
    Experiment(
        "maze-both-p2",
        "maze-both",
        "Deceptive Maze, archive + LSTM-AE, 2 policies",
        ("--env", "maze", "--novelty", "both", "--policies", "2"),
        (
            Figure(
                "runs whose evaluation episodes found both paths",
                _both_paths,
                1.0,
                "all runs",
                "section 8.2, fig. 36",
                "per_seed[].distinct_paths_over_training",
            ),
            Figure(
                "distinct successful paths of 2, the final policies",
                _key("distinct_paths"),
                2.0,
                "both paths in all runs",
                "section 8.2",
                "per_seed[].distinct_paths",
            ),
        ),
        quick=("--iterations", "10", "--chunk", "5") + ARCHIVE_Q,
    ),
    # -- UR5, archive, 8 policies (Table 11)
    Experiment(
        "ur5-ae-p8",
        "ur5",
        "UR5 reach, linear-AE archive, 8 policies",
        # float32: the precision Table 11's 5 h run was made in, before bfloat16 became auto's
        # choice on a CPU with AMX (its config must match for the run to be reused)
        ("--env", "ur5", "--novelty", "ae", "--policies", "8", "--archive-precision", "float32"),
        (
            Figure(
                "IK configurations of 8 reached by the snapshots",
                _key("distinct_ik_configurations"),
                3.8,
                "3.8 of 8",
                "Table 11",
                "per_seed[].distinct_ik_configurations",
            ),
            Figure(
                "IK configurations of 8, with 8 sampled episodes per snapshot",
                _key("distinct_ik_configurations_sampled"),
                None,
                "(not counted)",
                "Table 11",
                "per_seed[].distinct_ik_configurations_sampled",
            ),
        ),
        quick=HOST_Q,
        quick_seeds=1,
        ik_sampled=8,
        threshold=0.25,
    ),
    # -- BipedalWalker, archive, 4 policies (sections 4.1, 6.4 "Bipedal Walker")
    Experiment(
        "walker-ae-p4",
        "walker",
        "BipedalWalker, linear-AE archive, 4 policies",
        ("--env", "walker", "--novelty", "ae", "--policies", "4"),
        (
            Figure(
                "best evaluation return",
                _key("eval_return_best"),
                None,
                "some policies complete the 300 challenge",
                "section 6.4",
                "per_seed[].eval_return_best",
            ),
            Figure(
                "distinct final hull paths of {k} policies (vs all)",
                _key("unique_vs_all"),
                None,
                "a run finds at least 2 novel, up to 9 distinct behaviours",
                "section 6.4",
                UNIQUE_ALL,
            ),
        ),
        seeds=2,
        quick=HOST_Q,
        quick_seeds=1,
    ),
    # -- Swimmer: fitness only, and 4 novel policies after it (section 6.4, fig. 16)
    Experiment(
        "swimmer-none",
        "swimmer",
        "Swimmer, fitness only",
        ("--env", "swimmer", "--novelty", "none"),
        (
            Figure(
                "best evaluation return",
                _key("eval_return_best"),
                100.0,
                "just above 100",
                "section 6.4, fig. 16",
                "per_seed[].eval_return_best",
            ),
        ),
        quick=("--iterations", "10", "--chunk", "5", "--n-snapshots", "2"),
    ),
    Experiment(
        "swimmer-ae-p5",
        "swimmer",
        "Swimmer, linear-AE archive, 5 policies",
        ("--env", "swimmer", "--novelty", "ae", "--policies", "5"),
        (
            Figure(
                "best evaluation return",
                _key("eval_return_best"),
                220.0,
                "about 220 (a novel policy, about 1 run in 4)",
                "section 6.4, fig. 16",
                "per_seed[].eval_return_best",
            ),
            Figure(
                "runs whose best return is 200 or more",
                _above("eval_return_best", 200.0),
                0.25,
                "about 1 in 4",
                "section 6.4",
                "per_seed[].eval_return_best",
            ),
        ),
        quick=("--iterations", "4", "--chunk", "4", "--policies", "2", "--n-snapshots", "2")
        + ARCHIVE_Q,
    ),
)

TABLES: dict[str, str] = {
    "maze-lstm": "Deceptive Maze: fitness only against the LSTM-AE (section 7.2, figures 30-33)",
    "open-unique": "Open Maze: unique intermediate trajectories (Table 14; Table 15's rows)",
    "open-archive": "Open Maze with the between-policy archive, 10 policies (Tables 13, 15)",
    "maze-ae": "Deceptive Maze, archive, 5 policies: distinct successful paths (Table 12)",
    "maze-both": "Deceptive Maze, archive + LSTM-AE, 2 policies: both paths (section 8.2)",
    "ur5": "UR5 reach: inverse-kinematics configurations (Table 11)",
    "walker": "BipedalWalker (sections 4.1, 6.4)",
    "swimmer": "Swimmer (section 6.4, figure 16)",
}

#: the tests' sizes (tests/conftest.py TINY, AE_TINY): seconds of compute per run
TINY = ("--iterations", "4", "--chunk", "2", "--n-envs", "2", "--n-steps", "32")
TINY += ("--n-eval-episodes", "2", "--n-snapshots", "2", "--ae-train-steps", "2")
AE_TINY = ("--policies", "2", "--window", "8", "--archive-hidden", "16", "8")
AE_TINY += ("--archive-batches", "4", "--archive-batch-size", "16", "--archive-actors", "2")


def _groups(flags: Sequence[str]) -> list[list[str]]:
    """``["--a", "1", "--b", "2", "3"]`` -> ``[["--a", "1"], ["--b", "2", "3"]]``."""
    out: list[list[str]] = []
    for f in flags:
        if f.startswith("--") or not out:
            out.append([f])
        else:
            out[-1].append(f)
    return out


def override(flags: Sequence[str], extra: Sequence[str]) -> list[str]:
    """``flags`` with ``extra``'s flags put in: a flag already there takes ``extra``'s values in
    its place (so a command never names a flag twice), a new one is appended."""
    groups = _groups(flags)
    for g in _groups(extra):
        at = [i for i, h in enumerate(groups) if h[0] == g[0]]
        if at:
            groups[at[0]] = g
        else:
            groups.append(g)
    return [f for g in groups for f in g]


def train_flags(exp: Experiment, profile: str, seeds: int | None, seed: int) -> list[str]:
    """The train.py flags of ``exp`` in ``profile`` (without --out)."""
    n = seeds or (exp.quick_seeds if profile in ("quick", "tiny") else exp.seeds)
    flags = list(exp.flags)
    if profile == "quick":
        flags = override(flags, exp.quick)
    elif profile == "tiny":
        flags = override(flags, TINY + (AE_TINY if exp.is_archive() else ()))
    return flags + ["--seeds", str(n), "--seed", str(seed)]


# ---- the run directories: reuse, resume, redo ------------------------------------------------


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


def expected_config(flags: list[str], path: Path) -> dict:
    """The RunConfig dict train.py makes of ``flags`` (``ValueError`` for bad flags)."""
    from nsjax import config as config_lib
    from nsjax.cli import train

    argv = [*flags, "--out", str(path)]
    cfg = train.config_from(train.parse_args(argv), argv)
    return _comparable(config_lib.to_dict(cfg))


def _comparable(d: dict) -> dict:
    return {k: v for k, v in d.items() if k != "out"}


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
    from nsjax import rundir
    from nsjax.driver import checkpoint

    p = job.path
    if not p.exists() or (p.is_dir() and not any(p.iterdir())):
        return "new", ""
    if not p.is_dir():
        return "damaged", f"{p} is a file, not a run directory"
    if not (p / rundir.CONFIG).is_file():
        return "damaged", f"{p} has no {rundir.CONFIG}"
    try:
        cfg = _comparable(config_lib.to_dict(rundir.read_config(p)))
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


def _move_aside(path: Path) -> Path:
    k = 0
    while (aside := path.with_name(f"{path.name}.old{k}")).exists():
        k += 1
    path.rename(aside)
    return aside


def settle(job: Job, say: Callable[[str], None]) -> None:
    """Decide what ``job`` needs; a damaged or stale directory is moved aside (kept)."""
    state, why = inspect(job)
    if state in ("damaged", "stale"):
        aside = _move_aside(job.path)
        say(f"{job.exp.name}: {why}; moved to {aside} and training it again")
        state = "new"
    elif state == "restart":
        say(f"{job.exp.name}: {why}")
        shutil.rmtree(job.path)
        state = "new"
    elif state == "resume":
        say(f"{job.exp.name}: {why}")
    job.state, job.note = state, why


# ---- training ---------------------------------------------------------------------------------


def _train_argv(job: Job) -> list[str]:
    if job.state == "resume":
        return ["--resume", str(job.path), "--quiet"]
    return [*job.flags, "--out", str(job.path), "--quiet", "--procs", "1"]


def _train_here(job: Job) -> int:
    from nsjax.cli import train

    return train.main(_train_argv(job))


def _child_env(cache: Path) -> dict:
    from nsjax.driver import sweep

    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=sweep._pythonpath())
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(cache))
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    return env


#: seconds between the lines on a run in training (``Progress.tick``)
WATCH_S = 60.0

#: the suite's estimate of a run not yet started (``expected_wall``): microseconds per env step
#: of the env, plus those of the novelty, and seconds of compile (the suite's cache shares most).
#: From the walls of the full report of 2026-12-15 (docs/REPRODUCTION.json, the 2-core CPU)
#: over their env steps: the mazes 21-24 us a step with fitness alone, 42-48 with the LSTM-AE,
#: 44-60 with the archive, 57-64 with both; the swimmer 106; the walker and UR5 396 and 463
#: with the archive. ``tests/test_reproduce.py`` holds them to that report within 1.6x.
STEP_US = {"maze": 22.0, "open-maze": 22.0, "swimmer": 100.0, "walker": 370.0, "ur5": 440.0}
NOVELTY_US = {"none": 0.0, "lstm": 23.0, "ae": 28.0, "both": 40.0}
COMPILE_S = 10.0


def expected_wall(config: dict) -> float:
    """Seconds a run of ``config`` (a RunConfig dict) should take on the reference machine,
    before it starts: ``COMPILE_S`` plus its env steps (seeds x iterations x policies x envs x
    steps) at ``STEP_US[env] + NOVELTY_US[novelty]`` microseconds each. ``Progress`` scales it
    by how the runs finished in this invocation compare with their estimates."""
    steps = 1
    for k in ("seeds", "iterations", "policies", "n_envs", "n_steps"):
        steps *= int(config.get(k, 1))
    us = STEP_US.get(config.get("env"), 50.0) + NOVELTY_US.get(config.get("novelty"), 25.0)
    return COMPILE_S + steps * us * 1e-6


def iterations_done(path: Path) -> tuple[int, int] | None:
    """``(iterations done, policy)`` of the run directory ``path`` from the last row of its
    metrics.jsonl (a row per iteration and seed, ``iteration`` counted over the policies, as
    train.py appends them after every chunk); None before the first row."""
    from nsjax import rundir

    try:
        with open(Path(path) / rundir.METRICS, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(f.tell() - 65536, 0))
            tail = f.read().splitlines()
    except OSError:
        return None
    for line in reversed(tail):  # the last whole row (one being written is cut)
        try:
            row = json.loads(line)
            return int(row["iteration"]) + 1, int(row.get("policy", 0))
        except (ValueError, KeyError, TypeError):
            continue
    return None


def _phase(path: Path) -> dict:
    """The run directory's phase.json (``nsjax.rundir.read_phase``), or {} when it has none."""
    from nsjax import rundir

    return rundir.read_phase(path) or {}


def _iterations(job: Job) -> int:
    """``job``'s iterations over all its policies (as metrics.jsonl counts them)."""
    return int(job.config.get("iterations", 0)) * int(job.config.get("policies", 1))


def _left(job: Job) -> float:
    """The part of ``job``'s iterations still to train: 1 unless it resumes a cut run."""
    total = _iterations(job)
    got = iterations_done(job.path) if job.state == "resume" and total else None
    return 1.0 if got is None else max(1.0 - got[0] / total, 0.0)


@dataclass
class RunWatch:
    """A run in training, watched through its metrics.jsonl (``Progress.tick``)."""

    job: Job
    t0: float  # when this invocation started it
    done0: int  # iterations its metrics.jsonl held then (a resumed run's earlier ones)
    said: int  # iterations done at the last line on it
    ends0: int = 0  # the works between policies its phase.json counted then

    @property
    def total(self) -> int:
        return _iterations(self.job)


class Progress:
    """Runs done and left, and the time left; every ``every_s`` seconds a line on each run in
    training that has trained iterations since its last one (none when nothing moved): its
    iteration and policy, the time left for it (its pace in this invocation, the compile
    included) and for the suite. A run not started counts its ``expected_wall``, scaled by the
    walls of the runs finished so far over their estimates (1 before the first), and the runs
    left share the ``procs`` runs at a time."""

    def __init__(
        self,
        total: int,
        todo: Sequence[Job],
        procs: int,
        say: Callable[[str], None],
        every_s: float = WATCH_S,
    ):
        self.total, self.left, self.procs, self.say = total, len(todo), procs, say
        self.done = total - len(todo)
        # a run to resume: the part its checkpoint has not trained
        self.expected = {j.exp.name: expected_wall(j.config) * _left(j) for j in todo}
        self.waiting = set(self.expected)  # the runs not started yet
        self.walls: list[tuple[float, float]] = []  # (wall, its estimate) of the runs finished
        self.t0 = time.perf_counter()
        self.every_s, self.last_tick = every_s, None
        self.watches: dict[str, RunWatch] = {}
        self.lock = threading.Lock()

    @property
    def scale(self) -> float:
        """The walls of the runs finished so far over their estimates (1 before the first)."""
        if not self.walls:
            return 1.0
        return sum(w for w, _ in self.walls) / max(sum(e for _, e in self.walls), 1e-9)

    def queue_left(self) -> float:
        """Seconds of the runs not started yet, over the runs at a time."""
        return self.scale * sum(self.expected[n] for n in self.waiting) / self.procs

    def started(self, job: Job, now: float | None = None) -> None:
        """``job`` starts training (a resumed run: from the iterations its directory holds)."""
        now = time.perf_counter() if now is None else now
        got = iterations_done(job.path) if job.state == "resume" else None
        done0 = got[0] if got else 0
        ends0 = len(_phase(job.path).get("ends") or []) if job.state == "resume" else 0
        with self.lock:
            self.watches[job.exp.name] = RunWatch(job, now, done0, done0, ends0)
            self.waiting.discard(job.exp.name)
            if self.last_tick is None:
                self.last_tick = now

    def run_line(self, w: RunWatch, now: float) -> str | None:
        """The line on run ``w`` at time ``now``; None when it trained nothing since the last
        and is not between two policies (its phase.json: the archive's collection and AE)."""
        from nsjax.cli import train

        got = iterations_done(w.job.path)
        if got is not None and got[0] < w.done0:  # a resume cut metrics.jsonl to its checkpoint
            w.done0 = w.said = got[0]
        phase = _phase(w.job.path)
        if phase.get("active"):
            return f"{w.job.exp.name}: {train.phase_line(phase)}"
        if got is None or got[0] <= w.said:
            return None
        done, policy = got
        w.said = done
        total, elapsed = w.total, now - w.t0
        pols = int(w.job.config.get("policies", 1))
        where = f"iteration {done}/{total}" + (f", policy {policy + 1}/{pols}" if pols > 1 else "")
        line = f"{w.job.exp.name}: {where}, {train.duration(elapsed)} in"
        if done <= w.done0 or done >= total:
            return line
        ends = phase.get("ends") or []  # the works between policies: timed apart
        between = [float(e["seconds"]) for e in ends]
        pace = max(elapsed - sum(between[w.ends0 :]), 0.0) / (done - w.done0)
        run_left = pace * (total - done)
        if between:  # the works left at the mean of those done (none is known before the first)
            # one after each policy but the last, counted from the policy in training: a run
            # begun before phase.json existed has fewer ends than works done
            run_left += sum(between) / len(between) * max(pols - 1 - policy, 0)
        suite_left = run_left + self.queue_left()
        dur = train.duration
        return f"{line}; about {dur(run_left)} left for it, {dur(suite_left)} for the suite"

    def tick(self, now: float | None = None) -> None:
        """Say ``run_line`` of every run in training, at most once every ``every_s``."""
        now = time.perf_counter() if now is None else now
        with self.lock:
            if self.last_tick is None or now - self.last_tick < self.every_s:
                return
            self.last_tick = now
            lines = [self.run_line(w, now) for w in self.watches.values()]
        for line in lines:
            if line:
                self.say(line)

    @contextlib.contextmanager
    def ticking(self, poll_s: float = 1.0):
        """``tick`` on a thread while the body runs (a run trained in this process)."""
        stop = threading.Event()

        def loop():
            while not stop.wait(poll_s):
                self.tick()

        thread = threading.Thread(target=loop, name="reproduce-progress", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()

    def finished(self, job: Job, ok: bool, now: float | None = None) -> None:
        """``job`` ended: the line [done/total], the runs left and the time left (the runs in
        training at their scaled estimates less the time they have run)."""
        from nsjax.cli import train

        now = time.perf_counter() if now is None else now
        with self.lock:
            self.watches.pop(job.exp.name, None)
            self.waiting.discard(job.exp.name)
        self.done += ok
        self.left -= 1
        if job.wall_s is not None and job.exp.name in self.expected:
            self.walls.append((job.wall_s, self.expected[job.exp.name]))
        eta = ""
        if self.left:
            running = sum(
                max(self.scale * self.expected.get(n, 0.0) - (now - w.t0), 0.0)
                for n, w in self.watches.items()
            )
            left_s = running / self.procs + self.queue_left()
            eta = f", about {train.duration(left_s)} left"
        what = "trained" if ok else "FAILED"
        self.say(
            f"[{self.done}/{self.total}] {job.exp.name}: {what} in {job.wall_s:.0f} s; "
            f"{self.left} runs left{eta}"
        )


def longest_first(todo: Sequence[Job], expected: dict[str, float]) -> list[Job]:
    """``todo`` by estimated wall, the longest first (ties in their order): runs at a time
    then end close together, with no long run started last beside an idle core."""
    return sorted(todo, key=lambda j: -expected.get(j.exp.name, 0.0))


def train_all(jobs: list[Job], procs: int, cache: Path, logs: Path, say) -> list[Job]:
    """Train (or resume) every job that is not done: in this process one after another
    (``procs`` 1), else ``procs`` pinned ``train.py --procs 1`` processes at a time, the
    longest first (``longest_first``). Returns the jobs that failed."""
    todo = [j for j in jobs if j.state != "done"]
    prog = Progress(len(jobs), todo, procs, say)
    failed = []
    if todo:
        say(
            f"{len(jobs) - len(todo)} runs reused, {len(todo)} to train ({procs} at a time; "
            f"a line on each run in training every {prog.every_s:.0f} s)"
        )
    if procs == 1:
        for job in todo:
            say(f"training {job.exp.name}: train.py {' '.join(_train_argv(job))}")
            t = time.perf_counter()
            prog.started(job, t)
            with prog.ticking():
                code = _train_here(job)
            job.wall_s, job.trained = time.perf_counter() - t, code == 0
            if code:
                failed.append(job)
            prog.finished(job, code == 0)
        return failed
    from nsjax.driver import sweep

    pool = sweep.cores()
    logs.mkdir(parents=True, exist_ok=True)
    running: dict[int, tuple[Job, subprocess.Popen, Any, float]] = {}  # slot -> ...
    queue = longest_first(todo, prog.expected)
    try:
        while queue or running:
            for slot in range(procs):
                if slot in running or not queue:
                    continue
                job = queue.pop(0)
                log_path = logs / f"{job.exp.name}.log"
                log = open(log_path, "a")
                cmd = [sys.executable, "-m", "nsjax.cli.train", *_train_argv(job)]
                cmd += ["--pin", str(pool[slot % len(pool)])]
                say(f"training {job.exp.name} on core {pool[slot % len(pool)]} (log {log_path})")
                proc = subprocess.Popen(
                    cmd, stdout=log, stderr=subprocess.STDOUT, env=_child_env(cache)
                )
                running[slot] = (job, proc, log, time.perf_counter())
                prog.started(job)
            time.sleep(0.5)
            prog.tick()
            for slot, (job, proc, log, t) in list(running.items()):
                code = proc.poll()
                if code is None:
                    continue
                log.close()
                del running[slot]
                log_path = logs / f"{job.exp.name}.log"
                job.wall_s, job.trained = time.perf_counter() - t, code == 0
                if code:
                    failed.append(job)
                    say(f"{job.exp.name}: train.py exited with {code}; see {log_path}")
                prog.finished(job, code == 0)
    finally:  # the suite stopped (a kill, ^C): its children stop too, resumable later
        for _job, proc, log, _ in running.values():
            proc.terminate()
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
            log.close()
    return failed


# ---- evaluation and the report -----------------------------------------------------------------


def evaluate_job(job: Job, plots: bool = True) -> dict:
    """eval.py on the job's run directory: eval.json and the figures written into it; returns
    the result (``RunDirError`` when the directory is damaged)."""
    from nsjax import rundir
    from nsjax.cli import evaluate as eval_cli

    run = rundir.load(job.path)
    result = eval_cli.evaluate(run, job.exp.threshold, job.exp.ik_sampled)
    result["figures"] = eval_cli.write_figures(run, result, job.path) if plots else []
    eval_cli.write_json(result, job.path)
    return result


def figure_rows(job: Job, result: dict, profile: str) -> list[dict]:
    """The report's rows of ``job``: one per figure of its experiment."""
    from nsjax.analysis import stats
    from nsjax.summary import Summary

    summary = Summary.from_json(json.loads((job.path / "summary.json").read_text()))
    cfg = json.loads((job.path / "config.json").read_text())
    rows = []
    for fig in job.exp.figures:
        per_seed = [fig.value(r) for r in result["per_seed"]]
        ci = stats.bootstrap_mean(per_seed)
        rows.append(
            {
                "table": job.exp.table,
                "experiment": job.exp.name,
                "title": job.exp.title,
                "figure": fig.label.format(k=result["aggregate"]["snapshots"]),
                "metric": fig.metric,
                "thesis": fig.thesis,
                "thesis_text": fig.thesis_text,
                "source": fig.source,
                "mean": _num(ci.mean),
                "ci_low": _num(ci.low),
                "ci_high": _num(ci.high),
                "values": ci.n,
                "per_seed": per_seed,
                "base_seed": cfg["seed"],
                "seeds": [r["seed"] for r in result["per_seed"]],
                "runs": len(result["per_seed"]),
                "policies": cfg["policies"],
                "iterations": cfg["iterations"],
                "profile": profile,
                "wall_s": summary.compile_seconds + summary.run_seconds,
                "trained_now": job.trained,
                "run_dir": str(job.path),
                "figures": [str(job.path / f) for f in result.get("figures", [])],
                "command": "python train.py " + " ".join(job.flags + ["--out", str(job.path)]),
            }
        )
    return rows


def _num(x: float) -> float | None:
    return None if x != x else round(float(x), 6)


def commit() -> dict:
    def git(*a):
        try:
            return subprocess.run(
                ["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=20
            ).stdout.strip()
        except (OSError, subprocess.TimeoutExpired):
            return ""

    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain"))}


def machine() -> dict:
    import jax

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "host": platform.node(),
        "cpu": cpu,
        "cores_available": len(os.sched_getaffinity(0)),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "python": platform.python_version(),
    }


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.2f}" if abs(x) < 1000 else f"{x:,.0f}"
    return str(x)


def write_report(report: dict, md_path: Path) -> Path:
    """``REPRODUCTION.md`` and the JSON beside it (same name, ``.json``); returns the JSON."""
    md_path.parent.mkdir(parents=True, exist_ok=True)
    js = md_path.with_suffix(".json")
    js.write_text(json.dumps(report, indent=1) + "\n")
    prof = report["profile"]
    lines = ["# Reproduction of the thesis's tables", ""]
    if prof != "full":
        lines += [
            f"**Profile `{prof}`: smaller sizes than the thesis's experiments (see each command); "
            "it checks that every experiment runs. Its numbers are not the thesis's "
            "experiments.**",
            "",
        ]
    m, c = report["machine"], report["commit"]
    lines += [
        f"Written by `{report['command']}` ({report['date']}), commit `{c['commit'][:12]}`"
        + (" (with uncommitted changes)" if c["dirty"] else "")
        + f"; {m['cpu']}, {m['cores_available']} cores available, jax {m['jax']} on "
        f"{m['backend']}, load average {' / '.join(map(str, m['load_average']))} at the start. "
        f"Suite wall time {report['wall_s']:.0f} s ({report['runs_trained']} runs trained, "
        f"{report['runs_reused']} reused). The JSON beside this file holds every row.",
        "",
        "Tables in this report: "
        + (", ".join(f"`{t}`" for t in report.get("tables", [])) or "none")
        + "; not run by this command: "
        + (", ".join(f"`{t}`" for t in TABLES if t not in report.get("tables", [])) or "none")
        + " (`--only`).",
        "",
    ]
    ran = {r["experiment"] for r in report["rows"]}
    left = [
        e.name for e in EXPERIMENTS if e.table in report.get("tables", []) and e.name not in ran
    ]
    if left:  # an --only of experiments by name: the rest of their tables' rows are missing
        lines += [
            "Experiments of these tables not in this report: "
            + ", ".join(f"`{n}`" for n in left)
            + " (not run by this command, or they failed: see its output).",
            "",
        ]
    lines += [
        "nsjax: the mean over seeds with a 95% percentile bootstrap interval over the seeds "
        "(10,000 resamples, fixed RNG seed; `nsjax.analysis.stats.bootstrap_mean`). Wall: the "
        "run's compile + training seconds (summary.json).",
        "",
    ]
    for table, heading in TABLES.items():
        rows = [r for r in report["rows"] if r["table"] == table]
        if not rows:
            continue
        lines += [
            f"## {heading}",
            "",
            "| experiment | figure | thesis (source) | nsjax mean "
            "[95% interval] | per seed | seeds (base) | runs | wall s | run |",
            "|---|---|---|---|---|---|---:|---:|---|",
        ]
        for r in rows:
            ci = (
                f"**{_fmt(r['mean'])}** [{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]"
                if r["mean"] is not None
                else "-"
            )
            if r["values"] != r["runs"]:
                ci += f" ({r['values']} of {r['runs']} runs)"
            seeds = f"{r['seeds'][0]}-{r['seeds'][-1]} ({r['base_seed']})"
            per = ", ".join(_fmt(v) for v in r["per_seed"])
            lines.append(
                f"| {r['title']} | {r['figure']} | {r['thesis_text']} ({r['source']}) | {ci} "
                f"| {per} | {seeds} | {r['runs']} | {r['wall_s']:.0f} | `{r['run_dir']}` |"
            )
        lines.append("")
        for cmd in dict.fromkeys(r["command"] for r in rows):
            lines.append(f"    {cmd}")
        lines.append("")
        for exp, path, figs in dict.fromkeys(
            (r["experiment"], r["run_dir"], tuple(r["figures"])) for r in rows
        ):
            names = ", ".join(Path(f).name for f in figs) or "none (--no-plots)"
            lines.append(f"- `{exp}`: `{path}/eval.json`; figures: {names}")
        lines.append("")
    md_path.write_text("\n".join(lines).rstrip() + "\n")
    return js


# ---- the CLI ----------------------------------------------------------------------------------


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="TABLE",
        help=f"run these tables only: {', '.join(TABLES)}; or experiments by name (--list); "
        "default all",
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        metavar="N",
        help="seeds per experiment (default: the thesis's, 5 (walker 2); --quick 2)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="S", help="base seed (default 0)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="smaller sizes, to check that everything runs (labelled in the report)",
    )
    p.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # the tests' sizes
    p.add_argument(
        "--out",
        default="",
        metavar="DIR",
        help="where the runs go (default runs/reproduce, --quick runs/reproduce-quick)",
    )
    p.add_argument(
        "--report",
        default="docs/REPRODUCTION.md",
        metavar="FILE",
        help="the report; its JSON goes beside it (default docs/REPRODUCTION.md)",
    )
    p.add_argument(
        "--procs",
        type=int,
        default=None,
        metavar="P",
        help="train P experiments at a time, each pinned to its own core (default: "
        "one per available core on a CPU, 1 on an accelerator; 1 trains in this "
        "process)",
    )
    p.add_argument("--no-plots", action="store_true", help="skip eval.py's PNG figures")
    p.add_argument("--list", action="store_true", help="print the experiments and exit")
    return p.parse_args(argv)


def _bad(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ns = parse_args(argv)
    from nsjax import versions

    if versions.check():  # a release outside the tested range: one line, exit 2
        return 2
    names = {e.name for e in EXPERIMENTS}
    unknown = [t for t in ns.only or [] if t not in TABLES and t not in names]
    if unknown:
        return _bad(
            f"--only {unknown[0]}: no such table; choose tables from {', '.join(TABLES)} (or "
            "experiments: python -m nsjax.reproduce --list)"
        )
    if ns.seeds is not None and ns.seeds < 1:
        return _bad(f"--seeds {ns.seeds}: give at least 1 seed per experiment")
    if ns.procs is not None and ns.procs < 1:
        return _bad(f"--procs {ns.procs}: give at least 1")
    if ns.quick and ns.tiny:
        return _bad("--quick and --tiny are two profiles: pick one")
    profile = "tiny" if ns.tiny else "quick" if ns.quick else "full"
    out = Path(ns.out or ("runs/reproduce" if profile == "full" else f"runs/reproduce-{profile}"))
    exps = [e for e in EXPERIMENTS if ns.only is None or {e.table, e.name} & set(ns.only)]
    if ns.list:
        for e in exps:
            flags = " ".join(train_flags(e, profile, ns.seeds, ns.seed))
            print(f"{e.table:13} {e.name:22} train.py {flags}")
        return 0
    t0 = time.perf_counter()
    cache = (out / "xla-cache").absolute()
    use_cache(cache)

    import jax

    procs = ns.procs or (1 if jax.default_backend() != "cpu" else len(os.sched_getaffinity(0)))
    procs = min(procs, len(exps))

    def say(line: str) -> None:
        print(f"reproduce: {line}", file=sys.stderr, flush=True)

    jobs = []
    try:
        for e in exps:
            flags = train_flags(e, profile, ns.seeds, ns.seed)
            path = out / e.name
            jobs.append(Job(e, path, flags, expected_config(flags, path)))
    except ValueError as e:
        return _bad(str(e))
    out.mkdir(parents=True, exist_ok=True)
    for job in jobs:
        settle(job, say)
    with _term_as_exit():
        return _run(ns, argv, jobs, procs, profile, out, cache, t0, say)


#: set once SIGTERM arrived (``_term_as_exit``)
_TERMINATED = threading.Event()


def _on_term(*_) -> None:
    _TERMINATED.set()
    sys.exit(143)


@contextlib.contextmanager
def _term_as_exit():
    """SIGTERM raises SystemExit while the suite trains, so its ``finally`` stops the
    children (each resumable); the previous handler comes back after. A run trained in this
    process on a host env (``--procs 1``) takes the signal inside a host callback, whose
    SystemExit JAX raises as its runtime error: once SIGTERM arrived, any error leaving the
    suite is that exit (143), said in one line, not a traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _TERMINATED.clear()
    old = signal.signal(signal.SIGTERM, _on_term)
    try:
        yield
    except BaseException:
        if not _TERMINATED.is_set():
            raise
        print(
            "reproduce: stopped by SIGTERM; the same command goes on (finished runs reused, "
            "the cut one resumed from its last checkpoint)",
            file=sys.stderr,
            flush=True,
        )
        raise SystemExit(143) from None
    finally:
        signal.signal(signal.SIGTERM, old)


def _run(ns, argv, jobs, procs, profile, out, cache, t0, say) -> int:
    """Train, evaluate and report the settled ``jobs``; the exit code."""
    failed = train_all(jobs, procs, cache, out / "logs", say)
    # a resume that failed (no whole checkpoint after all): the run is trained from the start
    retry = [j for j in failed if j.state == "resume"]
    for job in retry:
        say(f"{job.exp.name}: --resume failed; moved to {_move_aside(job.path)}, training again")
        job.state = "new"
    if retry:
        failed = [j for j in failed if j not in retry] + train_all(
            retry, procs, cache, out / "logs", say
        )
    rows, done = [], []
    for job in jobs:
        if job in failed:
            continue
        result = _evaluate_or_redo(job, not ns.no_plots, cache, out / "logs", say)
        if result is None:
            failed.append(job)
            continue
        rows += figure_rows(job, result, profile)
        done.append(job)
    report = {
        "profile": profile,
        "command": "python -m nsjax.reproduce " + " ".join(argv),
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit(),
        "machine": machine(),
        "out": str(out),
        "wall_s": time.perf_counter() - t0,
        "runs_trained": sum(j.trained for j in jobs),
        "runs_reused": sum(j.state == "done" and not j.trained for j in jobs),
        "runs_failed": [j.exp.name for j in failed],
        "tables": sorted({j.exp.table for j in jobs}, key=list(TABLES).index),
        "rows": rows,
    }
    js = write_report(report, Path(ns.report))
    say(
        f"wrote {ns.report} and {js}: {len(rows)} figures of {len(done)} runs "
        f"in {report['wall_s']:.0f} s"
    )
    from nsjax.cli import docblocks

    if js.resolve() == docblocks.REPORT.resolve():  # the committed report: its quotes too
        for doc in docblocks.sync(js):
            say(f"filled {doc.relative_to(ROOT)}'s report blocks from {js}")
    if failed:
        say(f"failed: {', '.join(j.exp.name for j in failed)} (their logs say why)")
        return 1
    return 0


def _evaluate_or_redo(job: Job, plots: bool, cache: Path, logs: Path, say) -> dict | None:
    """eval.py's result of the job's run; a run directory that cannot be read is damaged: it is
    moved aside and trained again, once. None (reported) when the run cannot be evaluated."""
    from nsjax import rundir

    for attempt in (0, 1):
        try:
            return evaluate_job(job, plots)
        except rundir.RunDirError as err:
            if attempt:
                say(f"{job.exp.name}: {err}; not evaluated")
                return None
            say(f"{job.exp.name}: {err}; moved to {_move_aside(job.path)}, training it again")
            job.state = "new"
            if train_all([job], 1, cache, logs, say):
                return None
        except Exception as err:  # eval.py failing on a finished run: the others go on
            if _TERMINATED.is_set():  # (SIGTERM in one of its host callbacks: the suite stops)
                raise
            say(f"{job.exp.name}: evaluation failed: {type(err).__name__}: {err}")
            return None
    return None


def use_cache(cache: Path) -> None:
    """One persistent XLA compilation cache for this process and its children (an existing
    JAX_COMPILATION_CACHE_DIR is kept); before the first compile."""
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(cache))
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs",
        float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
    )
    jax.config.update(
        "jax_persistent_cache_min_entry_size_bytes",
        int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"]),
    )
