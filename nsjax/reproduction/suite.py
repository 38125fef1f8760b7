"""The reproduction suite run: the settled jobs of the chosen experiments (thesis sections
4.3-4.5, 6.4, 7.2 and 8.2, Tables 11-15) trained (``nsjax.reproduction.schedule``), evaluated
(``nsjax.reproduction.report.evaluate_job``; a damaged run moved aside and trained again, once)
and written as one report with its JSON (``report.write_report``; the committed one also fills
its blocks in the README and RESULTS: ``docblocks``). ``term_as_exit``: SIGTERM ends the suite's
children (each resumable) and exits 143 in one line.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from nsjax.driver.provenance import commit, machine
from nsjax.reproduction import docblocks
from nsjax.reproduction.experiments import ARMS, TABLES
from nsjax.reproduction.jobs import Job, move_aside
from nsjax.reproduction.report import (
    ROOT,
    coverage_figures,
    evaluate_job,
    figure_rows,
    write_report,
)
from nsjax.reproduction.schedule import train_all, waves

#: set once SIGTERM arrived (``term_as_exit``)
_TERMINATED = threading.Event()


def _on_term(*_) -> None:
    _TERMINATED.set()
    sys.exit(143)


@contextlib.contextmanager
def term_as_exit():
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


def run(
    jobs: list[Job],
    procs: int,
    profile: str,
    out: Path,
    cache: Path,
    say: Callable[[str], None],
    train_here: Callable[[list[str]], int],
    make_pool: Callable[[], Any] | None = None,
    plots: bool = True,
    report_path: Path = Path("REPRODUCTION.md"),
    command: str = "python -m nsjax.reproduce",
    t0: float | None = None,
) -> int:
    """Train, evaluate and report the settled ``jobs`` (``train_here``: train.py's ``main``,
    for a run trained in this process; ``make_pool``: ``schedule.train_all``'s); the report
    goes to ``report_path`` (``command`` and the wall since ``t0`` in it). Returns the exit
    code: 1 when a run failed."""
    t0 = time.perf_counter() if t0 is None else t0
    failed: list[Job] = []
    for wave in waves(jobs):  # a run after the runs it reads (Experiment.needs)
        blocked = [j for j in wave if set(j.exp.needs) & {f.exp.name for f in failed}]
        for job in blocked:
            say(f"{job.exp.name}: not trained, a run it reads failed ({', '.join(job.exp.needs)})")
        wave = [j for j in wave if j not in blocked]
        failed += blocked
        if wave:
            failed += train_all(wave, procs, cache, out / "logs", say, train_here, make_pool)
    # a resume that failed (no whole checkpoint after all): the run is trained from the start
    retry = [j for j in failed if j.state == "resume"]
    for job in retry:
        say(f"{job.exp.name}: --resume failed; moved to {move_aside(job.path)}, training again")
        job.state = "new"
    if retry:
        failed = [j for j in failed if j not in retry] + train_all(
            retry, procs, cache, out / "logs", say, train_here, make_pool
        )
    rows, done, results = [], [], []
    for job in jobs:
        if job in failed:
            continue
        result = evaluate_or_redo(job, plots, cache, out / "logs", say, train_here)
        if result is None:
            failed.append(job)
            continue
        rows += figure_rows(job, result, profile)
        done.append(job)
        if job.exp.coverage_figure:  # kept for its table's figure only
            results.append((job, result))
    table_figures = coverage_figures(results, out) if plots else {}
    for path in (p for ps in table_figures.values() for p in ps):
        say(f"wrote {path}")
    report = {
        "profile": profile,
        "command": command,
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
        "table_figures": table_figures,  # each table's comparison figures (coverage)
    }
    js = write_report(report, Path(report_path))
    say(
        f"wrote {report_path} and {js}: {len(rows)} figures of {len(done)} runs "
        f"in {report['wall_s']:.0f} s"
    )
    if js.resolve() in {p.resolve() for p in docblocks.sources()}:  # a quoted report: its quotes
        for doc in docblocks.sync():
            say(f"filled {doc.relative_to(ROOT)}'s report blocks from {js}")
    if failed:
        say(f"failed: {', '.join(j.exp.name for j in failed)} (their logs say why)")
        return 1
    return 0


def evaluate_or_redo(
    job: Job, plots: bool, cache: Path, logs: Path, say, train_here: Callable[[list[str]], int]
) -> dict | None:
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
            if train_all([job], 1, cache, logs, say, train_here):
                return None
        except Exception as err:  # eval.py failing on a finished run: the others go on
            if _TERMINATED.is_set():  # (SIGTERM in one of its host callbacks: the suite stops)
                raise
            say(f"{job.exp.name}: evaluation failed: {type(err).__name__}: {err}")
            return None
    return None
