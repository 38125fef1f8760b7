"""Reproduce the thesis's tables: ``python -m nsjax.reproduce [--quick] [--only TABLE ...]``.

Parses the arguments and drives ``nsjax.reproduction``: the experiments of the chosen tables
(``experiments.EXPERIMENTS``: sections 4.3-4.5, 6.4, 7.2 and 8.2, Tables 11-15), their run
directories under ``--out`` (``jobs``: reused, resumed, or moved aside and trained again),
trained ``--procs P`` at a time (``schedule``), evaluated with
``nsjax.analysis.evaluation.evaluate``, and written as one report (``report``):
``<out>/REPRODUCTION.md`` and its JSON (``--publish``: ``docs/REPRODUCTION.md``, whose blocks in
the README and RESULTS are then filled: ``docblocks``). One persistent XLA compilation cache
(``<out>/xla-cache``, ``nsjax.driver.runtime``) serves every run of the suite. SIGTERM ends the
suite's children (each resumable) and exits 143.

Profiles: ``full`` (the thesis's sizes, hours on a 2-core CPU), ``--quick`` (smaller sizes,
labelled as such in the report: checks that everything runs) and a hidden ``--tiny`` (the
tests' sizes). ``--arm thesis-code`` adds to each chosen experiment its thesis-code run
(``experiments.in_arm``: the thesis's code's differences, in ``<out>/<name>-thesis-code``),
in any profile; the report puts the two arms side by side.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from nsjax.driver.provenance import commit, machine
from nsjax.driver.runtime import use_cache
from nsjax.reproduction import docblocks
from nsjax.reproduction.experiments import (
    ARMS,
    EXPERIMENTS,
    TABLES,
    in_arm,
    train_flags,
    with_needs,
)
from nsjax.reproduction.jobs import Job, comparable, move_aside, settle
from nsjax.reproduction.report import ROOT, evaluate_job, figure_rows, write_report
from nsjax.reproduction.schedule import train_all, waves


def expected_config(flags: list[str], path: Path) -> dict:
    """The RunConfig dict train.py makes of ``flags`` (``ValueError`` for bad flags)."""
    from nsjax import config as config_lib
    from nsjax.cli import train

    argv = [*flags, "--out", str(path)]
    cfg = train.config_from(train.parse_args(argv), argv)
    return comparable(config_lib.to_dict(cfg))


def _train_here(argv: list[str]) -> int:
    """Train one run in this process (``--procs 1``): train.py's own ``main``."""
    from nsjax.cli import train

    return train.main(argv)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    _add_what_arguments(p)
    _add_executor_arguments(p)
    p.add_argument("--no-plots", action="store_true", help="skip eval.py's PNG figures")
    p.add_argument("--list", action="store_true", help="print the experiments and exit")
    return p.parse_args(argv)


def _add_what_arguments(p: argparse.ArgumentParser) -> None:
    """What is reproduced and where it goes: tables, seeds, sizes, the run and report paths."""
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
        default="",
        metavar="FILE",
        help="the report; its JSON goes beside it (default <out>/REPRODUCTION.md)",
    )
    p.add_argument(
        "--publish",
        action="store_true",
        help="write the report to docs/REPRODUCTION.md and fill the README's and RESULTS's "
        "tables from it (a full run of every table only)",
    )


def _add_executor_arguments(p: argparse.ArgumentParser) -> None:
    """How the runs are trained: --procs, --arm, the local pool or Ray."""
    p.add_argument(
        "--procs",
        type=int,
        default=None,
        metavar="P",
        help="train P experiments at a time, each pinned to its own core (default: "
        "one per available core on a CPU, 1 on an accelerator; 1 trains in this "
        "process)",
    )
    p.add_argument(
        "--arm",
        choices=ARMS,
        default="default",
        help="default: the experiments as listed; thesis-code: each also with the thesis's "
        "code's differences (issue 20's code arm, --archive-windows stream, --lstm-score-window "
        "thesis, --lstm-optimizer fresh, the UR5's --ur5-base thesis and "
        "--ur5-collision-penalty 500; those that apply to its mode and env), in a run "
        "directory of its own (<name>-thesis-code), the report showing the two arms side by "
        "side (docs/THESIS.md)",
    )
    p.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: this machine's pool of pinned processes (--procs); ray: one Ray task per "
        "run, each with 1 CPU (a GPU with --ray-gpus 1), results written where the local pool "
        "writes them (a file system every node sees) and reused and resumed the same way; "
        "--procs is then the runs submitted at a time (default all); needs nsjax's [ray] "
        "extra",
    )
    p.add_argument(
        "--address",
        default="",
        metavar="ADDR",
        help="--executor ray: the cluster to join (ray.init(address=ADDR); 'auto': this "
        "machine's); default: a local cluster of this machine's cores (or --procs)",
    )
    p.add_argument(
        "--ray-gpus",
        type=float,
        default=0.0,
        metavar="G",
        help="--executor ray: GPUs each run's task asks for (default 0)",
    )


def _bad(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ns = parse_args(argv)
    from nsjax import versions

    if versions.check():  # a release outside the tested range: one line, exit 2
        return 2
    bad = _bad_args(ns)
    if bad:
        return _bad(bad)
    profile = "tiny" if ns.tiny else "quick" if ns.quick else "full"
    out = Path(ns.out or ("runs/reproduce" if profile == "full" else f"runs/reproduce-{profile}"))
    chosen = [e for e in EXPERIMENTS if ns.only is None or {e.table, e.name} & set(ns.only)]
    chosen = with_needs(chosen)  # and the runs they read (a selection run's source)
    exps = list(chosen)
    if ns.arm != "default":  # each experiment, then its run in the other arm where it has one
        exps = [x for e in chosen for x in (e, in_arm(e, ns.arm)) if x is not None]
    bad = _set_report(ns, out, profile, chosen)
    if bad:
        return _bad(bad)
    if ns.list:
        for e in exps:
            flags = " ".join(train_flags(e, profile, ns.seeds, ns.seed, out))
            print(f"{e.table:13} {e.name:34} train.py {flags}")
        return 0
    t0 = time.perf_counter()
    cache = (out / "xla-cache").absolute()
    use_cache(cache)
    pool = _pool(ns, len(exps), cache)
    if isinstance(pool, str):
        return _bad(pool)
    procs, make_pool = pool

    def say(line: str) -> None:
        print(f"reproduce: {line}", file=sys.stderr, flush=True)

    jobs = []
    try:
        for e in exps:
            flags = train_flags(e, profile, ns.seeds, ns.seed, out)
            path = out / e.name
            jobs.append(Job(e, path, flags, expected_config(flags, path)))
    except ValueError as e:
        return _bad(str(e))
    out.mkdir(parents=True, exist_ok=True)
    for job in jobs:
        settle(job, say)
    with _term_as_exit():
        return _run(ns, argv, jobs, procs, profile, out, cache, t0, say, make_pool)


def _bad_args(ns: argparse.Namespace) -> str | None:
    """The one-line fix for the first bad flag, or None."""
    names = {e.name for e in EXPERIMENTS}
    unknown = [t for t in ns.only or [] if t not in TABLES and t not in names]
    if unknown:
        return (
            f"--only {unknown[0]}: no such table; choose tables from {', '.join(TABLES)} (or "
            "experiments: python -m nsjax.reproduce --list)"
        )
    if ns.seeds is not None and ns.seeds < 1:
        return f"--seeds {ns.seeds}: give at least 1 seed per experiment"
    if ns.procs is not None and ns.procs < 1:
        return f"--procs {ns.procs}: give at least 1"
    if ns.quick and ns.tiny:
        return "--quick and --tiny are two profiles: pick one"
    return None


def _set_report(ns: argparse.Namespace, out: Path, profile: str, chosen: list) -> str | None:
    """``ns.report`` set to the report's path; the fix when a partial run would publish."""
    published = docblocks.REPORT.with_suffix(".md")
    report_path = published if ns.publish else Path(ns.report or out / "REPRODUCTION.md")
    partial = profile != "full" or len(chosen) < len(EXPERIMENTS) or ns.seeds or ns.seed != 0
    if report_path.resolve() == published.resolve() and partial and not ns.list:
        return (
            f"{published.relative_to(ROOT)} and the README's and RESULTS's tables hold the full "
            "report: --publish (or --report there) takes a full run of every table (no --quick, "
            "--seeds or --seed, every table); drop it to write the report beside the runs"
        )
    ns.report = str(report_path)
    return None


def _pool(ns: argparse.Namespace, n_exps: int, cache: Path) -> tuple[int, Any] | str:
    """``(runs at a time, make_pool)`` (``make_pool`` None: the local pool), or the fix when
    ``--executor ray`` has no Ray."""
    import jax

    make_pool = None
    if ns.executor == "ray":
        from nsjax.driver import ray_procs

        try:
            ray_procs.require_ray()
        except ray_procs.MissingRay as e:
            return str(e)
        procs = min(ns.procs or n_exps, n_exps)

        def make_pool():
            return ray_procs.RayProcs(
                cache, ns.address or None, num_cpus=ns.procs, gpus=ns.ray_gpus
            )
    else:
        procs = ns.procs or (1 if jax.default_backend() != "cpu" else len(os.sched_getaffinity(0)))
        procs = min(procs, n_exps)
    return procs, make_pool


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


def _run(ns, argv, jobs, procs, profile, out, cache, t0, say, make_pool=None) -> int:
    """Train, evaluate and report the settled ``jobs``; the exit code."""
    failed: list = []
    for wave in waves(jobs):  # a run after the runs it reads (Experiment.needs)
        blocked = [j for j in wave if set(j.exp.needs) & {f.exp.name for f in failed}]
        for job in blocked:
            say(f"{job.exp.name}: not trained, a run it reads failed ({', '.join(job.exp.needs)})")
        wave = [j for j in wave if j not in blocked]
        failed += blocked
        if wave:
            failed += train_all(wave, procs, cache, out / "logs", say, _train_here, make_pool)
    # a resume that failed (no whole checkpoint after all): the run is trained from the start
    retry = [j for j in failed if j.state == "resume"]
    for job in retry:
        say(f"{job.exp.name}: --resume failed; moved to {move_aside(job.path)}, training again")
        job.state = "new"
    if retry:
        failed = [j for j in failed if j not in retry] + train_all(
            retry, procs, cache, out / "logs", say, _train_here, make_pool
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
        "arms": sorted({j.exp.arm for j in jobs}, key=list(ARMS).index),
        "rows": rows,
    }
    js = write_report(report, Path(ns.report))
    say(
        f"wrote {ns.report} and {js}: {len(rows)} figures of {len(done)} runs "
        f"in {report['wall_s']:.0f} s"
    )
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
    from nsjax.driver import rundir
    from nsjax.driver.selection import AgainstError

    for attempt in (0, 1):
        try:
            return evaluate_job(job, plots)
        except AgainstError as err:  # the source's fault: training the run again cannot mend it
            say(f"{job.exp.name}: {err}; not evaluated")
            return None
        except rundir.RunDirError as err:
            if attempt:
                say(f"{job.exp.name}: {err}; not evaluated")
                return None
            say(f"{job.exp.name}: {err}; moved to {move_aside(job.path)}, training it again")
            job.state = "new"
            if train_all([job], 1, cache, logs, say, _train_here):
                return None
        except Exception as err:  # eval.py failing on a finished run: the others go on
            if _TERMINATED.is_set():  # (SIGTERM in one of its host callbacks: the suite stops)
                raise
            say(f"{job.exp.name}: evaluation failed: {type(err).__name__}: {err}")
            return None
    return None
