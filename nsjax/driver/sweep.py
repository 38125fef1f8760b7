"""CPU sweeps over processes: ``train.py --procs P`` trains the seeds in P processes, each
pinned to its own core with its own slice of the seeds, and merges their run directories.

On a small CPU one JAX process free to use every core is slower than one pinned to a core
(docs/BENCHMARKS.md): XLA's intra-op threads split small kernels and wait on each other. So a
sweep gives each core its own process. Seed ``s`` of the sweep is trained by the process whose
slice holds it, with ``first_seed`` set so that it gets the keys of seed ``s``
(``nsjax.keys.seed_keys``); per-seed results do not depend on ``P``.
::

    <run>/config.json        the sweep's config (all seeds)
    <run>/procs/p<i>.json    process i's config: seeds first_seed .. first_seed + seeds - 1
    <run>/procs/p<i>/        process i's own run directory, with its checkpoints
    <run>/procs/p<i>.log     its stdout and stderr
    <run>/...                the merged run: metrics.jsonl, trajectories.npz, checkpoints/
                             (final, best, snapshots, policies, archive), tb/p<i>, summary.json

``eval.py`` reads the merged run as if one process had trained every seed. ``train.py --resume
<run>`` resumes each unfinished process from its own checkpoints, then merges.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from nsjax import config as config_lib
from nsjax.driver import procs as procs_lib
from nsjax.driver import rundir
from nsjax.driver.summary import Summary

PROCS = "procs"


class SweepError(RuntimeError):
    """A process of a sweep failed; the message names it, its log, and how to continue."""


LOG = "log.txt"
#: trajectories.npz arrays without a seed axis
UNSTACKED = ("snapshot_iterations", "policy_iterations")
#: the per-seed checkpoints of a part whose summary.json predates its ``saved`` list (an older
#: nsjax); a current part names its own, the novelty terms' among them
OLD_PARAMS = ("final", "best", "snapshots", "policies", "archive", "models")
#: the sweep's persistent XLA compilation cache, ``procs/xla-cache`` (unless
#: JAX_COMPILATION_CACHE_DIR names one): a --resume or a later sweep of the same shapes loads
#: the programs its processes compiled (``stages``)
CACHE = "xla-cache"
#: the file a train.py process touches once its programs are compiled (``nsjax.driver.launch``):
#: ``procs/p<i>.compiled``
COMPILED_ENV = "NSJAX_COMPILED_MARKER"


def cores() -> list[int]:
    """The CPU cores this process may run on."""
    return sorted(os.sched_getaffinity(0))


def default_procs(seeds: int, platform: str) -> int:
    """One process per available core on a CPU (at most one per seed); one on an accelerator."""
    return 1 if platform != "cpu" else max(1, min(len(cores()), seeds))


def split(seeds: int, procs: int) -> list[tuple[int, int]]:
    """``[(first_seed, seeds)]`` per process: as even as can be, the larger slices first."""
    if not 1 <= procs <= seeds:
        raise ValueError(f"--procs {procs} must be between 1 and --seeds ({seeds})")
    base, extra = divmod(seeds, procs)
    out, first = [], 0
    for i in range(procs):
        n = base + (i < extra)
        out.append((first, n))
        first += n
    return out


def stages(seeds: dict[int, int], n_cores: int) -> dict[int, int]:
    """Which processes of a sweep wait for another's compile: ``{i: the process i waits for}``,
    from ``seeds`` (process -> its number of seeds) and the cores they share.

    With a core for every process none waits: each compiles its own programs on its own core
    at the same time as the others, and waiting for another's compile would cost a process that
    whole compile and save it nothing, the core being there. (The cache is filled by whichever
    finishes first, for a ``--resume`` or a later sweep of the same shapes.) Where processes
    outnumber the cores, they would share cores anyway: the first process of each number of
    seeds (each number of seeds is another program: the arrays are ``[seeds, ...]``) compiles,
    the others with its number of seeds start once it has, and load its programs."""
    if len(seeds) <= n_cores:
        return {}
    first: dict[int, int] = {}  # number of seeds -> the process that compiles its programs
    waits = {}
    for i in sorted(seeds):
        if seeds[i] in first:
            waits[i] = first[seeds[i]]
        else:
            first[seeds[i]] = i
    return waits


def part_dirs(run_path: Path) -> list[Path]:
    """The process run directories of a sweep, in order (empty for a one-process run)."""
    d = Path(run_path) / PROCS
    if not d.is_dir():
        return []
    parts = [p for p in d.iterdir() if p.is_dir() and p.name[:1] == "p" and p.name[1:].isdigit()]
    return sorted(parts, key=lambda p: int(p.name[1:]))  # not procs/xla-cache


def prepare(cfg: config_lib.RunConfig, run_path: Path, procs: int) -> list[Path]:
    """Write each process's config (``procs/p<i>.json``); returns the config files."""
    d = Path(run_path) / PROCS
    d.mkdir(parents=True, exist_ok=True)
    files = []
    for i, (first, n) in enumerate(split(cfg.seeds, procs)):
        part = config_lib.dataclasses.replace(cfg, seeds=n, first_seed=first, out=str(d / f"p{i}"))
        f = d / f"p{i}.json"
        f.write_text(json.dumps(config_lib.to_dict(part), indent=2) + "\n")
        files.append(f)
    return files


def launch(
    run_path: Path,
    children: dict[int, list[str]],
    pin: list[int] | None = None,
    report=lambda done, total: None,
    poll_s: float = 1.0,
) -> None:
    """Run ``train.py`` once per entry of ``children``: process ``i`` (its config
    ``procs/p<i>.json``, its run ``procs/p<i>``) -> its train.py arguments. A ``--resume`` passes
    only the processes left to run, so the keys need not be ``0 .. k-1``: each process's log
    (``procs/p<i>.log``), config and progress are its own, by its number ``i``; the cores of
    ``pin`` (default every available core) go to the processes in turn, in order of ``i``.
    Compiles are paid once: every process uses one persistent XLA compilation cache
    (``CACHE``); with a core per process all start at once, else those that share a program
    start when its first process has compiled (``stages``; it touches ``procs/p<i>.compiled``)
    and load its programs. Report ``(iterations done by the slowest, total)`` as they go.
    ``SweepError`` (one line) when a process fails: the others are stopped, every file they
    wrote is kept."""
    pool = pin or cores()
    logs_dir = Path(run_path) / PROCS
    ids = sorted(children)
    cfgs = {i: json.loads((logs_dir / f"p{i}.json").read_text()) for i in ids}
    total = config_lib.total_iterations(config_lib.from_dict(cfgs[ids[0]]))
    marker = {i: logs_dir / f"p{i}.compiled" for i in ids}
    for m in marker.values():
        m.unlink(missing_ok=True)
    waits = stages({i: cfgs[i]["seeds"] for i in ids}, len(set(pool)))
    core = {i: pool[k % len(pool)] for k, i in enumerate(ids)}
    running = procs_lib.TrainProcs(logs_dir / CACHE, grace_s=10.0)

    def start(i: int) -> None:
        argv = [*children[i], "--pin", str(core[i]), "--procs", "1"]
        running.start(i, argv, logs_dir / f"p{i}.log", **{COMPILED_ENV: str(marker[i])})

    waiting = sorted(waits)
    term = _exit_on_term()
    try:
        for i in ids:
            if i not in waits:
                start(i)
        while True:
            for i in list(waiting):
                j = waits[i]
                if marker[j].exists() or running.poll(j) == 0:
                    start(i)
                    waiting.remove(i)
            codes = {i: running.poll(i) for i in ids}
            _raise_on_failure(codes, cfgs, logs_dir, run_path)
            done = min(_rows(Path(c["out"])) // c["seeds"] for c in cfgs.values())
            report(done, total)
            if not waiting and all(code == 0 for code in codes.values()):
                return
            time.sleep(poll_s)
    finally:  # the processes still running stop (each resumable from its last checkpoint)
        running.stop()
        if term is not None:
            signal.signal(signal.SIGTERM, term)


def _exit_on_term() -> object:
    """SIGTERM (a kill, a scheduler) ends the sweep through ``launch``'s ``finally``, which
    stops the processes (each resumable), instead of leaving them to train on unseen; returns
    the previous handler (None off the main thread: nothing installed)."""
    if threading.current_thread() is threading.main_thread():
        return signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    return None


def _raise_on_failure(
    codes: dict[int, int | None], cfgs: dict[int, dict], logs_dir: Path, run_path: Path
) -> None:
    """``SweepError`` (one line: its seeds, its log's last line, how to resume) for the first
    process that exited with an error."""
    for i, code in codes.items():
        if code not in (None, 0):
            c = cfgs[i]
            last = _last_line(logs_dir / f"p{i}.log")
            raise SweepError(
                f"process {i} (seeds {c['first_seed']}..{c['first_seed'] + c['seeds'] - 1}"
                f") failed with exit code {code}: {last} (its log: {logs_dir}/p{i}.log); "
                f"mend the cause, then `python train.py --resume {run_path}` continues "
                "every process from its last checkpoint"
            )


def _rows(part: Path) -> int:
    try:
        return (part / rundir.METRICS).read_bytes().count(b"\n")
    except OSError:
        return 0


def _last_line(path: Path) -> str:
    try:
        lines = [x for x in path.read_text(errors="replace").splitlines() if x.strip()]
    except OSError:
        return "no log"
    return lines[-1][:300] if lines else "no output"


def merge(run_path: Path) -> dict:
    """Merge the finished process runs of ``<run>/procs`` into ``<run>`` and return the merged
    summary (seeds renumbered to the sweep's; timings: the slowest process's)."""
    run_path = Path(run_path)
    parts = [rundir.load(p) for p in part_dirs(run_path)]
    firsts = [r.config.first_seed for r in parts]
    rows = [
        dict(row, seed=row["seed"] + first)
        for r, first in zip(parts, firsts, strict=True)
        for row in r.metrics
    ]
    rows.sort(key=lambda row: (row["iteration"], row["seed"]))
    tmp = run_path / (rundir.METRICS + ".tmp")
    tmp.write_text("".join(json.dumps(row) + "\n" for row in rows))
    os.replace(tmp, run_path / rundir.METRICS)
    traj = {}
    for k in parts[0].trajectories:
        if k in UNSTACKED:
            traj[k] = parts[0].trajectories[k]
        else:
            traj[k] = np.concatenate([r.trajectories[k] for r in parts], axis=0)
    rundir.write_trajectories(run_path, **traj)
    import jax

    saved = parts[0].summary.get("saved") or OLD_PARAMS
    for name in saved:
        if not (parts[0].path / rundir.CHECKPOINTS / name).exists():
            continue
        trees = [rundir.load_params(r.path, name) for r in parts]
        merged = jax.tree.map(lambda *xs: np.concatenate(xs, axis=0), *trees)
        target = run_path / rundir.CHECKPOINTS / name
        if target.exists():
            shutil.rmtree(target)
        rundir.save_params(run_path, name, merged)
    for i, r in enumerate(parts):
        if (r.path / "tb").is_dir():
            shutil.copytree(r.path / "tb", run_path / "tb" / f"p{i}", dirs_exist_ok=True)
    parts_summary = [Summary.from_json(r.summary) for r in parts]
    summary = Summary.merge(parts_summary, list(firsts)).to_json()
    rundir.write_summary(run_path, summary)
    return summary
