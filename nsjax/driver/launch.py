"""Launching a run of ``train.py``: in this process (``train``: the runner of
``nsjax.driver.runner`` with its progress bar, watchdog and prompt stop) or as a ``--procs``
sweep of pinned processes merged into one run directory (``sweep``, ``nsjax.driver.sweep``),
new or resumed from a run directory (``resumable``: what ``--resume`` continues).

Before anything is written the run's inputs are checked here: a ``gym:`` or ``module:attr``
env against the env contract (``check_spec_env``) and the AEs ``--block`` and ``--mimic``
chose (``choose``, thesis section 9.3).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

from nsjax.driver import progress as progress_lib


def check_spec_env(cfg, env) -> None:
    """``envs.check.check_env`` on a ``gym:`` or ``module:attr`` env (the registered envs are
    held to the contract by the tests): one jitted reset and step, seconds, before anything is
    written. ``env``: the run's, or None (a ``--procs`` parent builds one to check)."""
    import envs
    from envs.check import check_env
    from nsjax import config as config_lib

    if cfg.env in envs.names() or not envs.spec.is_spec(cfg.env):
        return
    probe = env if env is not None else config_lib.make_env(cfg, workers=0)
    try:
        check_env(probe, cfg.env)
    finally:
        if env is None and hasattr(probe, "close"):
            probe.close()


def choose(cfg, env):
    """The AEs of ``--block`` and ``--mimic`` (``nsjax.driver.selection.choose``), checked
    against the env's observation size (``env``: the run's, or None: a ``--procs`` parent
    builds one in this process to read it); None when the run chooses none."""
    from nsjax import config as config_lib
    from nsjax.driver import selection

    if not selection.wanted(cfg):
        return None
    probe = env if env is not None else config_lib.make_env(cfg, workers=0)
    try:
        return selection.choose(cfg, probe.observation_size)
    finally:
        if env is None and hasattr(probe, "close"):
            probe.close()


def resumable(run_path: Path) -> tuple:
    """What ``--resume run_path`` continues: ``(cfg, procs, env, chosen)``, the run's own
    config, its number of processes (1: a one-process run, whose ``env`` is built and whose
    ``chosen`` AEs are its own copy; a sweep's are None). ``RunDirError`` (one line) for a
    directory that is no run, or a finished one; ``CheckpointError`` for a one-process run
    without a training checkpoint."""
    from nsjax import config as config_lib
    from nsjax.driver import checkpoint, rundir, selection, sweep

    if not (run_path / rundir.CONFIG).is_file():
        raise rundir.RunDirError(
            f"{run_path} is not a run directory (no {rundir.CONFIG}); pass the --out of a "
            "train.py run"
        )
    if (run_path / rundir.SUMMARY).is_file():
        raise rundir.RunDirError(
            f"{run_path} is finished ({rundir.SUMMARY} is written): nothing to resume"
        )
    cfg = rundir.read_config(run_path)
    parts = sweep.part_dirs(run_path)
    procs = (
        len(list((run_path / sweep.PROCS).glob("p*.json")))
        if parts or (run_path / sweep.PROCS).is_dir()
        else 1
    )
    env = chosen = None
    if procs <= 1:
        env = config_lib.make_env(cfg)
        if not checkpoint.steps(run_path):
            raise checkpoint.CheckpointError(
                f"{run_path} has no training checkpoint to resume from (it stopped before "
                "its first one); train it again with a new --out"
            )
        chosen = selection.chosen_of(cfg, run_path)  # its own copy, not the source
    return cfg, procs, env, chosen


def _child_flags(watchdog_s: float, checkpoint_every: int, keep_checkpoints: int) -> list[str]:
    return [
        "--quiet",
        "--watchdog",
        str(watchdog_s),
        "--checkpoint-every",
        str(checkpoint_every),
        "--keep-checkpoints",
        str(keep_checkpoints),
    ]


def sweep(
    cfg,
    run_path: Path,
    procs: int,
    resume: bool = False,
    progress: bool = True,
    pin: list[int] | None = None,
    watchdog_s: float = 1800.0,
    checkpoint_every: int = 10,
    keep_checkpoints: int = 3,
) -> dict:
    """Train ``cfg`` in ``procs`` pinned processes (``nsjax.driver.sweep``; the cores of
    ``pin``, default every available one) and merge their runs; ``resume``: the processes
    left to run continue from their checkpoints. Returns the merged summary."""
    from nsjax.driver import checkpoint, rundir, selection
    from nsjax.driver import sweep as sweep_lib

    if not resume:
        rundir.write_config(run_path, cfg)
        parts_cfg = cfg
        if selection.wanted(cfg):  # each process reads the sweep's copy of the chosen AEs
            copied = dataclasses.replace(cfg.selection, copied=str(run_path.absolute()))
            parts_cfg = dataclasses.replace(cfg, selection=copied)
        sweep_lib.prepare(parts_cfg, run_path, procs)
    args: dict[int, list[str]] = {}  # process i -> its train.py flags (those left to run)
    for i in range(procs):
        part_cfg = run_path / sweep_lib.PROCS / f"p{i}.json"
        part = run_path / sweep_lib.PROCS / f"p{i}"
        if (part / rundir.SUMMARY).is_file():
            continue  # finished before the interruption
        if resume and checkpoint.steps(part):
            args[i] = ["--resume", str(part)]
        else:  # not started, or stopped before its first checkpoint: start it over
            shutil.rmtree(part, ignore_errors=True)
            args[i] = ["--config", str(part_cfg), "--out", str(part)]
        args[i] += _child_flags(watchdog_s, checkpoint_every, keep_checkpoints)
    quiet = not progress
    bar = progress_lib.bar(cfg, quiet)
    last = [0]

    say = progress_lib.sayer(bar, quiet=quiet)
    phases = progress_lib.SweepPhases(
        [run_path / sweep_lib.PROCS / f"p{i}" for i in range(procs)], say
    )

    def report(done: int, total: int) -> None:
        if done > last[0]:
            bar.update(done - last[0])
            last[0] = done
            progress_lib.log_line(bar, done, total, {"procs": str(procs)}, quiet)
        phases.poll()

    if args:
        sweep_lib.launch(run_path, args, pin=pin, report=report)
    bar.close()
    return sweep_lib.merge(run_path)


def train(
    cfg,
    env,
    run_path: Path,
    progress: bool = True,
    watchdog_s: float = 0.0,
    resume: bool = False,
    checkpoint_every: int = 10,
    keep_checkpoints: int = 3,
    devices: int = 0,
    chosen=None,
) -> dict:
    """Train ``cfg.seeds`` seeds in one vmapped program into ``run_path``
    (``nsjax.driver.runner.run``,
    with a progress bar); a compile or chunk that takes longer than ``watchdog_s`` ends the
    process (``nsjax.driver.watchdog``). ``chosen``: the AEs of ``--block`` and ``--mimic``
    (``nsjax.novelty.chosen.Chosen``; None: none)."""
    from nsjax.driver import devices as devices_lib
    from nsjax.driver import rundir
    from nsjax.driver import runner as loop
    from nsjax.driver.stop import stop_promptly
    from nsjax.driver.watchdog import Watchdog
    from nsjax.novelty.chosen import NONE

    if not resume and devices_lib.writes_files():
        rundir.write_config(run_path, cfg)
    quiet = not progress
    bar = progress_lib.bar(cfg, quiet)

    def report(p: loop.Progress) -> None:
        bar.n = p.iteration
        bar.refresh()
        progress_lib.log_line(bar, p.iteration, p.total, p.status, quiet)

    ticker = progress_lib.PhaseTicker(progress_lib.sayer(bar, quiet=quiet))

    try:
        with Watchdog(watchdog_s, run_path) as dog, stop_promptly(run_path):
            kick = _compiled_marker(dog.kick)
            return loop.run(
                cfg,
                env,
                run_path,
                resume=resume,
                checkpoint_every=checkpoint_every,
                keep_checkpoints=keep_checkpoints,
                devices=devices,
                kick=kick,
                report=report,
                phase=ticker,
                chosen=NONE if chosen is None else chosen,
            )
    finally:
        ticker(None)
        bar.close()


def _compiled_marker(kick):
    """``kick``, which also touches the file named by ``$NSJAX_COMPILED_MARKER`` on its first
    call (the runner's first kick comes when every program is compiled): a ``--procs`` sweep
    starts its other processes then, to load the programs from the compilation cache."""
    marker = os.environ.get("NSJAX_COMPILED_MARKER")
    if not marker:
        return kick
    first = [True]

    def kick_and_mark() -> None:
        if first[0]:
            first[0] = False
            Path(marker).touch()
        kick()

    return kick_and_mark
