"""Progress of a run in training: its bar (a tqdm bar on a terminal, a plain line per chunk in a
log file, nothing when quiet), durations, and the lines on the work between two policies of an
archive run (thesis section 6: the archive's data collection and AE training), which the
compiled program itself does not report (read from phase.json,
``nsjax.driver.rundir.read_phase``)."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

#: seconds between the lines on the work between two policies (``PhaseTicker``)
PHASE_EVERY_S = 60.0


def bar(cfg, quiet: bool):
    """The run's progress bar over ``nsjax.config.total_iterations(cfg)``: drawn on a terminal
    unless ``quiet``."""
    from tqdm import tqdm

    from nsjax import config as config_lib

    return tqdm(
        total=config_lib.total_iterations(cfg),
        disable=not (not quiet and sys.stderr.isatty()),
        unit="it",
        desc=f"{cfg.env}/{cfg.novelty}",
    )


def log_line(bar, done: int, total: int, status: dict, quiet: bool) -> None:
    """``status`` after the chunk that brought the run to ``done`` of ``total`` iterations: on
    the bar, and in a log file (stderr no terminal) one plain line, unless ``quiet``."""
    bar.set_postfix(status)
    if not quiet and not sys.stderr.isatty():  # a log file: one plain line per chunk
        line = " ".join(f"{k}={v}" for k, v in status.items())
        print(f"iteration {done}/{total} {line}", flush=True)


def sayer(bar, quiet: bool):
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


def duration(s: float) -> str:
    """``s`` seconds for a progress line: "45 s", "12 min", "2.5 h"."""
    if s < 90:
        return f"{s:.0f} s"
    if s < 2 * 3600:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


def phase_line(info: dict, now: float | None = None) -> str:
    """One line on the work between two policies, from phase.json's ``info``
    (``nsjax.driver.rundir.read_phase``) at Unix time ``now``: which policy ended, how long the work
    has run, and how long the last one took (an estimate; the first has none)."""
    now = time.time() if now is None else now
    p, n = int(info["policy"]), int(info["policies"])
    line = (
        f"policy {p + 1}/{n} done; before policy {p + 2}: collecting the archive's data and "
        f"training its AE, {duration(max(now - float(info['started']), 0.0))} in"
    )
    ends = info.get("ends") or []
    if ends:
        last = ends[-1]
        line += f" (policy {int(last['policy']) + 1}'s took {duration(float(last['seconds']))})"
    return line


class PhaseTicker:
    """Says ``phase_line`` when the work between two policies starts and every ``every_s``
    while it runs (the runner's ``phase`` hook; the compiled work itself reports nothing)."""

    def __init__(self, say, every_s: float = PHASE_EVERY_S):
        self.say, self.every_s = say, every_s
        self.stop: threading.Event | None = None
        self.thread: threading.Thread | None = None

    def __call__(self, info: dict | None) -> None:
        if self.stop is not None:  # the work ended (or a new one starts)
            self.stop.set()
            self.thread.join()
            self.stop = self.thread = None
        if info is None:
            return
        self.say(phase_line(info))
        stop = self.stop = threading.Event()

        def loop():
            while not stop.wait(self.every_s):
                self.say(phase_line(info))

        self.thread = threading.Thread(target=loop, name="nsjax-phase", daemon=True)
        self.thread.start()


class SweepPhases:
    """The ``--procs`` parent's lines on its processes' work between policies: each process
    writes its own phase.json (``procs/p<i>``); ``poll`` says ``phase_line`` of the one furthest
    behind when a process's work starts and every ``every_s`` while any runs."""

    def __init__(self, parts: list[Path], say, every_s: float = PHASE_EVERY_S):
        self.parts, self.say, self.every_s = list(parts), say, every_s
        self.seen: set[tuple[str, float]] = set()
        self.last = float("-inf")

    def poll(self, now: float | None = None) -> str | None:
        from nsjax.driver import rundir

        now = time.time() if now is None else now
        active = {}
        for part in self.parts:
            info = rundir.read_phase(part)
            if info and info.get("active"):
                active[str(part)] = info
        if not active:
            return None
        new = {(k, float(v["started"])) for k, v in active.items()} - self.seen
        if not new and now - self.last < self.every_s:
            return None
        self.seen |= new
        self.last = now
        info = min(active.values(), key=lambda v: (int(v["policy"]), float(v["started"])))
        line = phase_line(info, now)
        if len(self.parts) > 1:
            line += f" ({len(active)} of {len(self.parts)} processes in this work)"
        self.say(line)
        return line
