"""Reproduce the thesis's tables: ``python -m nsjax.reproduce [--quick] [--only TABLE ...]``.

Parses the arguments and drives ``nsjax.reproduction``: the experiments of the chosen tables
(``experiments.EXPERIMENTS``: sections 4.3-4.5, 6.4, 7.2 and 8.2, Tables 11-15), their run
directories under ``--out`` (``jobs``: reused, resumed, or moved aside and trained again), and
``suite.run``: trained ``--procs P`` at a time (``schedule``), evaluated with
``nsjax.analysis.evaluation.evaluate``, and written as one report (``report``):
``<out>/REPRODUCTION.md`` and its JSON (``--publish``: ``docs/REPRODUCTION.md``, whose blocks in
the README and RESULTS are then filled: ``docblocks``). One persistent XLA compilation cache
(``<out>/xla-cache``, ``nsjax.driver.runtime``) serves every run of the suite. SIGTERM ends the
suite's children (each resumable) and exits 143 (``suite.term_as_exit``).

Profiles: ``full`` (the thesis's sizes, hours on a 2-core CPU), ``--quick`` (smaller sizes,
labelled as such in the report: checks that everything runs) and a hidden ``--tiny`` (the
tests' sizes). ``--arm thesis-code`` adds to each chosen experiment its thesis-code run
(``experiments.in_arm``: the thesis's code's differences, in ``<out>/<name>-thesis-code``), and
``--arm code-stats archive-stream lstm-window lstm-adam`` its runs with one difference each, in
any profile; the report puts the arms side by side.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from nsjax.driver.runtime import use_cache
from nsjax.reproduction import docblocks, schedule, suite
from nsjax.reproduction.experiments import (
    ARMS,
    EXPERIMENTS,
    TABLES,
    arm_experiments,
    in_arm,
    train_flags,
    with_needs,
)
from nsjax.reproduction.jobs import Job, comparable, settle
from nsjax.reproduction.report import ROOT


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
    p.add_argument(
        "--watchdog",
        type=float,
        default=None,
        metavar="S",
        help="passed to every train.py it starts or resumes: end a run when no chunk finishes "
        "for S seconds (0: off; default train.py's). Raise it for a run starved of CPU (a low "
        "nice beside busy processes)",
    )
    p.add_argument("--list", action="store_true", help="print the experiments and exit")
    p.add_argument(
        "--merge",
        nargs="+",
        default=None,
        metavar="REPORT",
        help="train nothing: join these reports (their JSON) of the same experiments' seeds, "
        "each trained apart (--seeds 1 --seed k, on other machines or days), into the one "
        "--report, each figure's interval over all their seeds (nsjax.reproduction.merge)",
    )
    return p.parse_args(argv)


def _merge(ns: argparse.Namespace, argv: list[str]) -> int:
    """``--merge``: the reports read, joined and written to ``--report``; 2 and one line for
    a missing, unreadable or unmergeable report."""
    from nsjax.reproduction import merge, report

    if not ns.report:
        return _bad("--merge writes a new report: give its path with --report OUT.md")
    out = Path(ns.report).with_suffix(".json").resolve()
    if any(Path(p).with_suffix(".json").resolve() == out for p in ns.merge):
        return _bad(f"--report {ns.report} is one of the reports merged: give a new path")
    try:
        merged = merge.merge_reports(
            merge.read_reports(ns.merge), "python -m nsjax.reproduce " + " ".join(argv)
        )
    except merge.MergeError as e:
        return _bad(str(e))
    js = report.write_report(merged, Path(ns.report))
    seeds = max((r["runs"] for r in merged["rows"]), default=0)
    print(
        f"reproduce: wrote {ns.report} and {js}: {len(merged['rows'])} figures over {seeds} "
        f"seeds of {len(ns.merge)} reports",
        file=sys.stderr,
    )
    return 0


def _add_what_arguments(p: argparse.ArgumentParser) -> None:
    """What is reproduced and where it goes: tables, seeds, sizes, the run and report paths."""
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="TABLE",
        help=f"run these tables only: {', '.join(TABLES)}; or experiments by name (--list; "
        "<name>-<arm>: that arm's run alone, without the default's); default all",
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
        nargs="+",
        choices=ARMS,
        default=["default"],
        metavar="ARM",
        help="default: the experiments as listed; thesis-code: each also with the thesis's "
        "code's differences (issue 20's code arm, --archive-windows stream, --lstm-score-window "
        "thesis, --lstm-optimizer fresh, the UR5's --ur5-base thesis and "
        "--ur5-collision-penalty 500; those that apply to its mode and env); code-stats, "
        "archive-stream, lstm-window, lstm-adam: each with one of them alone (where it applies). "
        "Several arms at once; each arm's run in a directory of its own (<name>-<arm>), the "
        "report showing the arms side by side (docs/THESIS.md)",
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
    if ns.merge:
        return _merge(ns, argv)
    profile = "tiny" if ns.tiny else "quick" if ns.quick else "full"
    out = Path(ns.out or ("runs/reproduce" if profile == "full" else f"runs/reproduce-{profile}"))
    chosen = [e for e in EXPERIMENTS if ns.only is None or {e.table, e.name} & set(ns.only)]
    chosen = with_needs(chosen)  # and the runs they read (a selection run's source)
    exps = list(chosen)
    arms = [a for a in dict.fromkeys(ns.arm) if a != "default"]
    if arms:  # each experiment, then its run in each other arm where it has one
        exps = [x for e in chosen for x in (e, *(in_arm(e, a) for a in arms)) if x is not None]
    armed = arm_experiments()  # --only NAME-ARM: that arm's run alone
    exps += [armed[t] for t in dict.fromkeys(ns.only or []) if t in armed and armed[t] not in exps]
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
    pool = schedule.pool(ns.executor, ns.procs, len(exps), cache, ns.address, ns.ray_gpus)
    if isinstance(pool, str):
        return _bad(pool)
    procs, make_pool = pool

    def say(line: str) -> None:
        print(f"reproduce: {line}", file=sys.stderr, flush=True)

    # how each run goes, not what it is: not in its config, so reuse is unchanged
    how = [] if ns.watchdog is None else ["--watchdog", f"{ns.watchdog:g}"]
    jobs = []
    try:
        for e in exps:
            flags = train_flags(e, profile, ns.seeds, ns.seed, out)
            path = out / e.name
            jobs.append(Job(e, path, flags, expected_config(flags, path), how=list(how)))
    except ValueError as e:
        return _bad(str(e))
    out.mkdir(parents=True, exist_ok=True)
    for job in jobs:
        settle(job, say)
    with suite.term_as_exit():
        return suite.run(
            jobs,
            procs,
            profile,
            out,
            cache,
            say,
            _train_here,
            make_pool,
            plots=not ns.no_plots,
            report_path=Path(ns.report),
            command="python -m nsjax.reproduce " + " ".join(argv),
            t0=t0,
        )


def _bad_args(ns: argparse.Namespace) -> str | None:
    """The one-line fix for the first bad flag, or None."""
    names = {e.name for e in EXPERIMENTS} | set(arm_experiments())
    unknown = [t for t in ns.only or [] if t not in TABLES and t not in names]
    if unknown:
        return (
            f"--only {unknown[0]}: no such table; choose tables from {', '.join(TABLES)} (or "
            "experiments, an arm's as <name>-<arm>: python -m nsjax.reproduce --list --arm ARM)"
        )
    if ns.seeds is not None and ns.seeds < 1:
        return f"--seeds {ns.seeds}: give at least 1 seed per experiment"
    if ns.procs is not None and ns.procs < 1:
        return f"--procs {ns.procs}: give at least 1"
    if ns.watchdog is not None and ns.watchdog < 0:
        return f"--watchdog {ns.watchdog:g}: give seconds, or 0 to turn it off"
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
