"""Train PPO with novelty search: ``python train.py --env maze --novelty lstm``.

Parses the flags into the typed config (``nsjax.config``), turns bad input into one line and
exit 2 (``nsjax.cli.exits``), launches the run (``nsjax.driver.launch``: in this process, or
``--procs`` processes merged into one run directory, new or ``--resume``d) and prints its
summary. The seeds of a process train side by side in one vmapped program; on a CPU
``--procs`` (default: one per core) splits them over processes.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from datetime import datetime
from pathlib import Path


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
    from nsjax import config as config_lib
    from nsjax.cli import exits
    from nsjax.driver import launch, rundir, selection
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
        env = None if procs > 1 else config_lib.make_env(cfg)
        launch.check_spec_env(cfg, env)  # a gym: or module:attr env keeps the contract, or 2
        record = launch.choose(cfg, env)  # --block, --mimic: read and checked, or exit 2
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
            result = launch.sweep(cfg, run_path, procs, **_sweep_options(ns))
        else:
            chosen = record.chosen if record is not None else NONE
            result = launch.train(cfg, env, run_path, chosen=chosen, **_loop_options(ns))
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


def _run_options(ns: argparse.Namespace) -> dict:
    """The options ``nsjax.driver.launch.sweep`` and ``train`` share, from the flags."""
    return {
        "progress": not ns.quiet,
        "watchdog_s": ns.watchdog,
        "checkpoint_every": ns.checkpoint_every,
        "keep_checkpoints": ns.keep_checkpoints,
    }


def _sweep_options(ns: argparse.Namespace) -> dict:
    """``nsjax.driver.launch.sweep``'s options from the flags."""
    return {**_run_options(ns), "pin": ns.pin}


def _loop_options(ns: argparse.Namespace) -> dict:
    """``nsjax.driver.launch.train``'s options from the flags."""
    return {**_run_options(ns), "devices": ns.devices}


def _resume(ns: argparse.Namespace, argv: list[str]) -> int:
    from nsjax.cli import exits
    from nsjax.driver import launch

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
        cfg, procs, env, chosen = launch.resumable(run_path)
    except Exception as e:  # bad input: exit 2 (nsjax.cli.exits)
        return exits.report(e, reading_input=True)
    try:
        if procs > 1:
            result = launch.sweep(cfg, run_path, procs, resume=True, **_sweep_options(ns))
        else:
            result = launch.train(
                cfg, env, run_path, resume=True, chosen=chosen, **_loop_options(ns)
            )
    except Exception as e:  # Diverged 4, SweepError 1, CheckpointError 2, host env 5
        return exits.report(e, run_path=run_path)
    if result:  # a later process of a --distributed run has nothing to print
        print_summary(result, run_path)
    return 0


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
