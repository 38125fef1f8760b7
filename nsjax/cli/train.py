"""Train PPO with novelty search: ``python train.py --env maze --novelty lstm``.

A thin CLI over ``nsjax.trainer.make_train``: parse the typed config, build the env and the
trainer, compile one vmapped chunk of iterations, run the chunks with a progress bar, and
write the run directory (``nsjax.driver.rundir``). The seeds of a process train side by side
in one vmapped program; on a CPU ``--procs`` (default: one per core) splits them over processes.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import sys
from datetime import datetime
from pathlib import Path

from nsjax.driver.progress import PhaseTicker, SweepPhases


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from nsjax import config as config_lib

    # every help text states its own default, once (the config fields' come from config.py)
    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=config_lib.HelpFormatter
    )
    _add_run_arguments(p)
    _add_control_arguments(p)
    _add_parallel_arguments(p)
    config_lib.add_arguments(p)
    return p.parse_args(argv)


def _add_run_arguments(p: argparse.ArgumentParser) -> None:
    """What is trained and where it is written: --env, --novelty, --out, --quiet."""
    import envs
    from nsjax.novelty import modes

    p.add_argument(
        "--env",
        default="maze",
        help=f"environment: {', '.join(envs.names())}, gym:ID (any Gymnasium id with Box "
        "spaces; gym:module:ID for one a module registers), or module:attr (a factory of a JAX "
        "env; docs/ENVS.md) (default maze)",
    )
    p.add_argument(
        "--novelty",
        default="lstm",
        help=f"novelty mode: {', '.join(modes.names())} (default lstm)",
    )
    p.add_argument(
        "--out",
        default="",
        help="run directory, which must not exist yet (default runs/<env>-<novelty>-<time>)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_control_arguments(p: argparse.ArgumentParser) -> None:
    """How a run goes: pinning, the watchdog, --resume, --config, checkpoints."""
    p.add_argument(
        "--pin",
        type=int,
        nargs="+",
        default=None,
        metavar="CPU",
        help="run on these CPU cores only (like taskset -c); on small CPUs one core is faster "
        "than XLA's threading (docs/BENCHMARKS.md)",
    )
    p.add_argument(
        "--watchdog",
        type=float,
        default=1800.0,
        metavar="SECONDS",
        help="end the run with every thread's stack (written to <run>/hang.txt) when the "
        "compile or a chunk takes longer than this; 0 turns it off (default 1800)",
    )
    p.add_argument(
        "--resume",
        default="",
        metavar="RUN_DIR",
        help="continue a stopped or killed run from its newest whole checkpoint, with its own "
        "config.json (a --procs run: each process from its own)",
    )
    p.add_argument(
        "--config",
        default="",
        metavar="FILE",
        help="train the config of this file (the config.json of a run) instead of the flags; "
        "--out may still be given",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=10,
        metavar="K",
        help="checkpoint the whole training state after the chunk that ends K or more "
        "iterations after the last checkpoint, and at the end of each policy; 0: only at the "
        "end of each policy (default 10)",
    )
    p.add_argument(
        "--keep-checkpoints",
        type=int,
        default=3,
        metavar="N",
        help="keep the newest N training checkpoints (default 3)",
    )


def _add_parallel_arguments(p: argparse.ArgumentParser) -> None:
    """Where the seeds run: --procs, --devices, --distributed."""
    p.add_argument(
        "--procs",
        type=int,
        default=None,
        metavar="P",
        help="train the seeds in P processes, each pinned to its own core with its share of "
        "the seeds, merged into one run directory (default: one per available core on a CPU, "
        "at most one per seed; 1 on an accelerator)",
    )
    p.add_argument(
        "--devices",
        type=int,
        default=0,
        metavar="D",
        help="shard the seeds over D devices of this process (0: all the devices that split "
        "the seeds evenly; default 0)",
    )
    p.add_argument(
        "--distributed",
        action="store_true",
        help="join a multi-process JAX run first (jax.distributed.initialize: set "
        "NSJAX_COORDINATOR, NSJAX_NUM_PROCESSES, NSJAX_PROCESS_ID, or let JAX detect the "
        "cluster); the seeds are sharded over every process's devices (README)",
    )


#: flags that --resume and --config accept: they change how a run goes, not what it trains
RUN_FLAGS = {
    "--resume",
    "--config",
    "--out",
    "--quiet",
    "--pin",
    "--watchdog",
    "--procs",
    "--devices",
    "--distributed",
    "--checkpoint-every",
    "--keep-checkpoints",
    "--host-workers",
}


def _config_flags(argv: list[str]) -> list[str]:
    """The flags of ``argv`` that would change a run's config."""
    given = [a.split("=")[0] for a in argv if a.startswith("--")]
    return [a for a in given if a not in RUN_FLAGS]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ns = parse_args(argv)
    from nsjax import versions

    if versions.check():  # a release outside the tested range: one line, exit 2
        return 2
    from nsjax.driver import malloc

    malloc.tune()  # NSJAX_MALLOC=tuned: before XLA's threads and buffers (off by default)
    if ns.pin:
        try:
            os.sched_setaffinity(0, set(ns.pin))
        except (OSError, ValueError) as e:
            print(f"error: --pin {' '.join(map(str, ns.pin))}: {e}", file=sys.stderr)
            return 2
    if ns.distributed:
        from nsjax.driver import devices

        devices.initialize_distributed()
    from nsjax.cli import exits
    from nsjax.driver import rundir, selection
    from nsjax.novelty.chosen import NONE

    if ns.resume:
        return _resume(ns, argv)
    try:
        cfg = config_from(ns, argv)
        procs = _procs(ns, cfg)
        if procs == 1:  # a bad --devices is refused before anything is written
            import envs
            from nsjax.driver import devices

            devices.choose(cfg.seeds, ns.devices, envs.is_host(cfg.env, cfg.backend))
        env = None if procs > 1 else make_env(cfg)
        _check_spec_env(cfg, env)  # a gym: or module:attr env keeps the contract, or exit 2
        record = _choose(cfg, env)  # --block, --mimic: read and checked, or exit 2
        if _writes_files(ns):
            run_path = rundir.create(cfg.out)
            if record is not None:  # the run's own copy: it resumes and evaluates without
                selection.write(run_path, record)
        else:  # a later process of a --distributed run: process 0 makes the directory
            run_path = Path(cfg.out)
    except Exception as e:  # bad input: exit 2 (nsjax.cli.exits)
        if os.environ.get("NSJAX_TRACEBACK"):
            raise
        return exits.report(e, reading_input=True)
    try:
        if procs > 1:
            result = _sweep(ns, cfg, run_path, procs)
        else:
            chosen = record.chosen if record is not None else NONE
            result = train(cfg, env, run_path, chosen=chosen, **_loop_options(ns))
    except Exception as e:  # Diverged 4, SweepError 1, CheckpointError 2, host env 5
        return exits.report(e, run_path=run_path)
    if result:  # a later process of a --distributed run has nothing to print
        print_summary(result, run_path)
    return 0


def config_from(ns: argparse.Namespace, argv: list[str]):
    """The run's config: from ``--config FILE`` (a run's config.json), else from the flags."""
    import envs
    from nsjax import config as config_lib
    from nsjax.driver import rundir
    from nsjax.novelty import modes

    if ns.config:
        extra = _config_flags(argv)
        if extra:
            raise ValueError(
                f"--config takes every setting from {ns.config}; {extra[0]} cannot change it "
                "(edit a copy of the file instead)"
            )
        path = Path(ns.config)
        if not path.is_file():
            raise ValueError(f"--config {path}: no such file; pass the config.json of a run")
        cfg = rundir.read_config_file(path)
        if ns.out:
            cfg = config_lib.dataclasses.replace(cfg, out=ns.out)
    else:
        if ns.env not in envs.names() and not envs.spec.is_spec(ns.env):
            raise ValueError(
                f"unknown env {ns.env!r}; choose one of: {', '.join(envs.names())}, or gym:ID "
                "(a Gymnasium id) or module:attr (a factory of a JAX env)"
            )
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", ns.env).strip("-")
        out = ns.out or os.path.join(
            "runs", f"{slug}-{ns.novelty}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
        )
        extra = {}
        if envs.spec.is_spec(ns.env) and ns.env not in envs.names():
            # where the user's modules import from, for --procs children, --resume and eval.py
            dirs = [d for d in os.environ.get("PYTHONPATH", "").split(os.pathsep) if d]
            extra["env_path"] = tuple(dict.fromkeys([os.getcwd(), *map(os.path.abspath, dirs)]))
        cfg = config_lib.from_arguments(ns, ns.env, ns.novelty, out, **extra)
    modes.validate(cfg)
    if cfg.backend != "native":
        envs.require(cfg.env)  # before a --procs parent writes anything
    if ns.checkpoint_every < 0 or ns.keep_checkpoints < 1:
        raise ValueError("--checkpoint-every must be >= 0 and --keep-checkpoints >= 1")
    return cfg


def _check_spec_env(cfg, env) -> None:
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


def _choose(cfg, env):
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


def make_env(cfg):
    """The env of ``cfg`` (``nsjax.config.make_env``)."""
    from nsjax import config as config_lib

    return config_lib.make_env(cfg)


def _procs(ns: argparse.Namespace, cfg) -> int:
    import jax

    from nsjax.driver import sweep

    if ns.procs is None:
        if ns.distributed:
            return 1
        return sweep.default_procs(cfg.seeds, jax.default_backend())
    if ns.distributed and ns.procs != 1:
        raise ValueError("--distributed runs one process per host: drop --procs")
    if not 1 <= ns.procs <= cfg.seeds:
        raise ValueError(f"--procs {ns.procs} must be between 1 and --seeds ({cfg.seeds})")
    return ns.procs


def _writes_files(ns: argparse.Namespace) -> bool:
    """Whether this process writes the run directory (not a later process of --distributed)."""
    if not ns.distributed:
        return True
    from nsjax.driver import devices

    return devices.writes_files()


def _loop_options(ns: argparse.Namespace) -> dict:
    return {
        "progress": not ns.quiet,
        "watchdog_s": ns.watchdog,
        "checkpoint_every": ns.checkpoint_every,
        "keep_checkpoints": ns.keep_checkpoints,
        "devices": ns.devices,
    }


def _child_flags(ns: argparse.Namespace) -> list[str]:
    return [
        "--quiet",
        "--watchdog",
        str(ns.watchdog),
        "--checkpoint-every",
        str(ns.checkpoint_every),
        "--keep-checkpoints",
        str(ns.keep_checkpoints),
    ]


def _sweep(ns: argparse.Namespace, cfg, run_path: Path, procs: int, resume: bool = False):
    """Train ``cfg`` in ``procs`` pinned processes (``nsjax.driver.sweep``) and merge their runs."""
    import shutil

    from nsjax.driver import checkpoint, rundir, selection, sweep

    if not resume:
        rundir.write_config(run_path, cfg)
        parts_cfg = cfg
        if selection.wanted(cfg):  # each process reads the sweep's copy of the chosen AEs
            copied = dataclasses.replace(cfg.selection, copied=str(run_path.absolute()))
            parts_cfg = dataclasses.replace(cfg, selection=copied)
        sweep.prepare(parts_cfg, run_path, procs)
    args: dict[int, list[str]] = {}  # process i -> its train.py flags (those left to run)
    for i in range(procs):
        part_cfg = run_path / sweep.PROCS / f"p{i}.json"
        part = run_path / sweep.PROCS / f"p{i}"
        if (part / rundir.SUMMARY).is_file():
            continue  # finished before the interruption
        if resume and checkpoint.steps(part):
            args[i] = ["--resume", str(part)]
        else:  # not started, or stopped before its first checkpoint: start it over
            shutil.rmtree(part, ignore_errors=True)
            args[i] = ["--config", str(part_cfg), "--out", str(part)]
        args[i] += _child_flags(ns)
    bar = _bar(ns, cfg)
    last = [0]

    say = _sayer(bar, quiet=ns.quiet)
    phases = SweepPhases([run_path / sweep.PROCS / f"p{i}" for i in range(procs)], say)

    def report(done: int, total: int) -> None:
        if done > last[0]:
            bar.update(done - last[0])
            last[0] = done
            _log_line(ns, bar, done, total, {"procs": str(procs)})
        phases.poll()

    if args:
        sweep.launch(run_path, args, pin=ns.pin, report=report)
    bar.close()
    return sweep.merge(run_path)


def _resume(ns: argparse.Namespace, argv: list[str]) -> int:
    from nsjax.cli import exits
    from nsjax.driver import checkpoint, rundir, selection, sweep

    extra = [a for a in _config_flags(argv) if a != "--out"]
    if extra or "--out" in [a.split("=")[0] for a in argv]:
        bad = extra[0] if extra else "--out"
        print(
            f"error: --resume continues {ns.resume} with its own config.json; {bad} cannot change "
            "it (drop it, or train a new run with another --out)",
            file=sys.stderr,
        )
        return 2
    run_path = Path(ns.resume)
    try:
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
        if procs <= 1:
            env = make_env(cfg)
            if not checkpoint.steps(run_path):
                raise checkpoint.CheckpointError(
                    f"{run_path} has no training checkpoint to resume from (it stopped before "
                    "its first one); train it again with a new --out"
                )
            chosen = selection.chosen_of(cfg, run_path)  # its own copy, not the source
    except Exception as e:  # bad input: exit 2 (nsjax.cli.exits)
        return exits.report(e, reading_input=True)
    try:
        if procs > 1:
            result = _sweep(ns, cfg, run_path, procs, resume=True)
        else:
            result = train(cfg, env, run_path, resume=True, chosen=chosen, **_loop_options(ns))
    except Exception as e:  # Diverged 4, SweepError 1, CheckpointError 2, host env 5
        return exits.report(e, run_path=run_path)
    if result:  # a later process of a --distributed run has nothing to print
        print_summary(result, run_path)
    return 0


def _bar(ns: argparse.Namespace, cfg):
    from tqdm import tqdm

    from nsjax import config as config_lib

    return tqdm(
        total=config_lib.total_iterations(cfg),
        disable=not (not ns.quiet and sys.stderr.isatty()),
        unit="it",
        desc=f"{cfg.env}/{cfg.novelty}",
    )


def _log_line(ns, bar, done: int, total: int, status: dict) -> None:
    bar.set_postfix(status)
    if not ns.quiet and not sys.stderr.isatty():  # a log file: one plain line per chunk
        line = " ".join(f"{k}={v}" for k, v in status.items())
        print(f"iteration {done}/{total} {line}", flush=True)


def _sayer(bar, quiet: bool):
    """A progress line's printer: above the bar on a terminal, a plain line in a log file,
    nothing when ``quiet``."""

    def say(line: str) -> None:
        if quiet:
            return
        if sys.stderr.isatty():
            bar.write(line)
        else:
            print(line, flush=True)

    return say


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
    from nsjax.cli import exits
    from nsjax.driver import devices as devices_lib
    from nsjax.driver import rundir
    from nsjax.driver import runner as loop
    from nsjax.driver.watchdog import Watchdog
    from nsjax.novelty.chosen import NONE

    if not resume and devices_lib.writes_files():
        rundir.write_config(run_path, cfg)
    quiet = argparse.Namespace(quiet=not progress)
    bar = _bar(quiet, cfg)

    def report(p: loop.Progress) -> None:
        bar.n = p.iteration
        bar.refresh()
        _log_line(quiet, bar, p.iteration, p.total, p.status)

    ticker = PhaseTicker(_sayer(bar, quiet=not progress))

    try:
        with Watchdog(watchdog_s, run_path) as dog, exits.stop_promptly(run_path):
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


def print_summary(summary_json: dict, run_path: Path) -> None:
    """The end of a run: its steps per second and each seed's returns (``summary_json``:
    summary.json's content, which ``runner.run`` and ``sweep.merge`` return)."""
    from nsjax.driver.summary import Summary

    summary = Summary.from_json(summary_json)
    print(f"\nrun directory: {run_path}")
    if summary.policies > 1:
        print(f"{summary.policies} policies of {summary.iterations} iterations each")
    print(
        f"{summary.env_steps:,} training env steps in {summary.run_seconds:.1f} s: "
        f"{summary.steps_per_second:,.0f} steps/s (compile {summary.compile_seconds:.1f} s, "
        "excluded)"
    )
    succ = summary.has_success
    head = f"{'seed':>4}  {'final eval':>11}  {'best eval':>10}  {'at iter':>7}"
    if succ:
        head += f"  {'best at goal':>12}  {'first success (train / eval)':>29}"
    print(head)
    dash = lambda v: "-" if v is None else str(v)
    for s in summary.seeds:
        line = (
            f"{s.seed:>4}  {s.final_eval_return:>11.2f}  {s.best_eval_return:>10.2f}"
            f"  {s.best_iteration:>7}"
        )
        if succ:
            at_goal = "yes" if s.best_eval_success > 0 else "no"
            a, b = dash(s.first_success_iteration), dash(s.first_eval_success_iteration)
            line += f"  {at_goal:>12}  {a:>14} / {b:<12}"
        if summary.policies > 1:
            line += "  per policy: " + " ".join(f"{r:.1f}" for r in s.policy_eval_return)
        print(line)
    if succ:
        n = len(summary.seeds)
        solved = sum(s.first_success_iteration is not None for s in summary.seeds)
        best_ok = sum(s.best_eval_success > 0 for s in summary.seeds)
        final_ok = sum(s.final_eval_success > 0 for s in summary.seeds)
        print(f"goal reached during training in {solved} of {n} seeds")
        print(
            f"the best policy reaches the goal in {best_ok} of {n} seeds "
            f"(the final one in {final_ok})"
        )


if __name__ == "__main__":
    sys.exit(main())
