"""Training a suite of experiments on this machine's cores, and its progress.

``train_all`` trains ``--procs P`` experiments at a time, each a ``train.py --procs 1`` process
pinned to its own core, longest first (``expected_wall``). ``Progress``: a line after each run
(the runs done and left, the time left), and every minute one on each run in training, read from
the metrics.jsonl that train.py appends after each chunk (its iteration and policy, the time left
for it and for the suite), or, between two policies, from its phase.json (the archive's
collection and AE training, and how long the last one took; the time left counts the ones to
come at the mean of those done).
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from nsjax.driver import procs as procs_lib
from nsjax.reproduction.experiments import COMPILE_S, NOVELTY_US, STEP_US
from nsjax.reproduction.jobs import Job, train_argv

#: seconds between the lines on a run in training (``Progress.tick``)
WATCH_S = 60.0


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
    from nsjax.driver import rundir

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
    """The run directory's phase.json (``nsjax.driver.rundir.read_phase``), or {} when it has
    none."""
    from nsjax.driver import rundir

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
        from nsjax.driver import progress

        got = iterations_done(w.job.path)
        if got is not None and got[0] < w.done0:  # a resume cut metrics.jsonl to its checkpoint
            w.done0 = w.said = got[0]
        phase = _phase(w.job.path)
        if phase.get("active"):
            return f"{w.job.exp.name}: {progress.phase_line(phase)}"
        if got is None or got[0] <= w.said:
            return None
        done, policy = got
        w.said = done
        total, elapsed = w.total, now - w.t0
        pols = int(w.job.config.get("policies", 1))
        where = f"iteration {done}/{total}" + (f", policy {policy + 1}/{pols}" if pols > 1 else "")
        line = f"{w.job.exp.name}: {where}, {progress.duration(elapsed)} in"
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
        dur = progress.duration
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
        from nsjax.driver import progress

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
            eta = f", about {progress.duration(left_s)} left"
        what = "trained" if ok else "FAILED"
        self.say(
            f"[{self.done}/{self.total}] {job.exp.name}: {what} in {job.wall_s:.0f} s; "
            f"{self.left} runs left{eta}"
        )


def waves(jobs: Sequence[Job]) -> list[list[Job]]:
    """``jobs`` in waves: each after the waves that hold the runs it needs
    (``Experiment.needs``), so a run is trained after the runs it reads."""
    by_name = {j.exp.name: j for j in jobs}
    depth: dict[str, int] = {}

    def level(job: Job) -> int:
        if job.exp.name not in depth:
            needs = [by_name[n] for n in job.exp.needs if n in by_name]
            depth[job.exp.name] = 1 + max((level(n) for n in needs), default=-1)
        return depth[job.exp.name]

    out: list[list[Job]] = []
    for job in jobs:
        k = level(job)
        out += [[] for _ in range(k + 1 - len(out))]
        out[k].append(job)
    return out


def longest_first(todo: Sequence[Job], expected: dict[str, float]) -> list[Job]:
    """``todo`` by estimated wall, the longest first (ties in their order): runs at a time
    then end close together, with no long run started last beside an idle core."""
    return sorted(todo, key=lambda j: -expected.get(j.exp.name, 0.0))


def train_all(
    jobs: list[Job],
    procs: int,
    cache: Path,
    logs: Path,
    say,
    train_here: Callable[[list[str]], int],
    make_pool: Callable[[], Any] | None = None,
) -> list[Job]:
    """Train (or resume) every job that is not done: in this process one after another
    (``procs`` 1), else ``procs`` pinned ``train.py --procs 1`` processes at a time, the
    longest first (``longest_first``); with ``make_pool`` (``nsjax.driver.ray_procs.RayProcs``)
    ``procs`` at a time in the pool it makes, unpinned (its scheduler places them). Returns the
    jobs that failed."""
    todo = [j for j in jobs if j.state != "done"]
    prog = Progress(len(jobs), todo, procs, say)
    if todo:
        say(
            f"{len(jobs) - len(todo)} runs reused, {len(todo)} to train ({procs} at a time; "
            f"a line on each run in training every {prog.every_s:.0f} s)"
        )
    if procs == 1 and make_pool is None:
        return _train_here_in_turn(todo, prog, say, train_here)
    from nsjax.driver import sweep

    cores = sweep.cores() if make_pool is None else None  # the local pool: a core per slot
    logs.mkdir(parents=True, exist_ok=True)
    queue = longest_first(todo, prog.expected)
    # the suite stopped (a kill, ^C): leaving the pool stops its children, resumable later
    pool_cm = make_pool() if make_pool else procs_lib.TrainProcs(cache, grace_s=30.0)
    failed: list[Job] = []
    slots: dict[int, tuple[Job, float]] = {}  # slot -> (its job, when it started)
    with pool_cm as running:
        while queue or slots:
            _start_free_slots(running, slots, queue, procs, logs, say, prog, cores)
            time.sleep(0.5)
            prog.tick()
            failed += _collect_ended(running, slots, logs, say, prog)
    return failed


def _train_here_in_turn(todo: list[Job], prog: Progress, say, train_here) -> list[Job]:
    """``procs`` 1: each job in this process, one after another; returns those that failed."""
    failed = []
    for job in todo:
        say(f"training {job.exp.name}: train.py {' '.join(train_argv(job))}")
        t = time.perf_counter()
        prog.started(job, t)
        with prog.ticking():
            code = train_here(train_argv(job))
        job.wall_s, job.trained = time.perf_counter() - t, code == 0
        if code:
            failed.append(job)
        prog.finished(job, code == 0)
    return failed


def _start_free_slots(
    running, slots: dict, queue: list[Job], procs: int, logs: Path, say, prog, cores
) -> None:
    """The next queued jobs started in the free slots (``cores``: the local pool's, a core per
    slot; None: a task of the pool, placed by its scheduler)."""
    for slot in range(procs):
        if slot in slots or not queue:
            continue
        job = queue.pop(0)
        log_path = logs / f"{job.exp.name}.log"
        if cores is not None:
            core = cores[slot % len(cores)]
            say(f"training {job.exp.name} on core {core} (log {log_path})")
            argv = [*train_argv(job), "--pin", str(core)]
        else:
            say(f"training {job.exp.name} as a task of the pool (log {log_path})")
            argv = train_argv(job)
        running.start(slot, argv, log_path, mode="a")
        slots[slot] = (job, time.perf_counter())
        prog.started(job)


def _collect_ended(running, slots: dict, logs: Path, say, prog) -> list[Job]:
    """The slots whose run ended freed, their jobs' walls recorded; returns those that failed."""
    failed = []
    for slot, (job, t) in list(slots.items()):
        code = running.poll(slot)
        if code is None:
            continue
        running.finish(slot)
        del slots[slot]
        job.wall_s, job.trained = time.perf_counter() - t, code == 0
        if code:
            failed.append(job)
            log_path = logs / f"{job.exp.name}.log"
            say(f"{job.exp.name}: train.py exited with {code}; see {log_path}")
        prog.finished(job, code == 0)
    return failed


def pool(
    executor: str, procs: int | None, n_exps: int, cache: Path, address: str = "", gpus: float = 0
) -> tuple[int, Any] | str:
    """``(runs at a time, make_pool)`` of ``--executor`` (``make_pool`` None: the local pool,
    ``procs`` default one per available core on a CPU, 1 on an accelerator; ``ray``: a
    ``nsjax.driver.ray_procs.RayProcs`` on the cluster at ``address``, ``procs`` default
    ``n_exps``), or the fix when ``--executor ray`` has no Ray."""
    import jax

    make_pool = None
    if executor == "ray":
        from nsjax.driver import ray_procs

        try:
            ray_procs.require_ray()
        except ray_procs.MissingRay as e:
            return str(e)
        at_a_time = min(procs or n_exps, n_exps)

        def make_pool():
            return ray_procs.RayProcs(cache, address or None, num_cpus=procs, gpus=gpus)
    else:
        at_a_time = procs or (1 if jax.default_backend() != "cpu" else len(os.sched_getaffinity(0)))
        at_a_time = min(at_a_time, n_exps)
    return at_a_time, make_pool
