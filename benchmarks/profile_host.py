"""Where a host-env iteration's time goes (issue 19): ``py-spy record --native`` of nsjax
training iterations on the walker or the UR5 (thesis sections 4.3 and 4.5), compile excluded,
split into the simulator, the env's own Python, the host-callback adapter (``envs/host.py``),
JAX's callback glue and XLA.

The iterations are ``benchmarks/compare_sb3.py``'s nsjax side (``run_chunk`` jitted and vmapped
over seeds, as train.py compiles it, host envs in this process). After the compile and one
warm-up call this script starts ``py-spy record --native --pid <itself>`` (raw, collapsed
stacks), times ``--calls`` calls, stops py-spy and prints the split. Each sample goes to the
first group of ``GROUPS`` that one of its frames matches (so the Box2D step called from the
gym env's step counts as Box2D, the gym env's step called from the adapter counts as the env).
py-spy pauses the process for every sample (``--native`` unwinds every thread), so the timed
calls run slower than without it; the split is of samples, not of the undisturbed wall time.

    pip install py-spy
    taskset -c 1 python benchmarks/profile_host.py --env walker --novelty none --out /tmp/walker.txt
    taskset -c 1 python benchmarks/profile_host.py --seconds 300 --out /tmp/walker.txt  # 5 minutes
    python benchmarks/profile_host.py --split /tmp/walker.txt      # the split of a saved profile
"""

from __future__ import annotations

import argparse
import collections
import os
import signal
import subprocess
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

#: (group, substrings of a frame that put a sample in it), first match wins
GROUPS = [
    ("Box2D world.Step (C++)", ("b2World::Step", "_wrap_b2World_Step")),
    ("PyBullet stepSimulation (C++)", ("stepSimulation",)),
    (
        "env reset (gym walker / UR5)",
        ("BipedalWalker.reset", "FreshWorldWalker.reset", "UR5Reach.reset"),
    ),
    (
        "env step, the rest (gym walker's Python and lidar, UR5 queries)",
        ("bipedal_walker.py", "envs/ur5.py"),
    ),
    ("adapter (envs/host.py)", ("envs/host.py",)),
    ("JAX callback glue", ("jax/_src/callback.py", "XlaFfiPythonCpuCallback")),
]
OTHER = "XLA and the rest"
IDLE = "waiting (a thread blocked in a syscall outside the groups above; left out of the %)"
#: leaf frames of a thread that waits rather than works (the timed call's thread waiting for
#: XLA shows up so, where py-spy's own idle detection lets it through)
WAITS = ("syscall", "futex", "pthread_cond_wait", "epoll_wait")


def split(path: str) -> list[tuple[str, int]]:
    """``[(group, samples)]`` of a py-spy raw profile, in ``GROUPS`` order, then ``OTHER`` and
    ``IDLE``."""
    counts: collections.Counter = collections.Counter()
    with open(path) as f:
        for line in f:
            line = line.rstrip("\n")
            if not line:
                continue
            stack, n = line.rsplit(" ", 1)
            frames = stack.split(";")
            group = next(
                (g for g, keys in GROUPS if any(k in fr for fr in frames for k in keys)), OTHER
            )
            if group == OTHER and frames[-1].startswith(WAITS):
                group = IDLE
            counts[group] += int(n)
    return [(g, counts[g]) for g, _ in GROUPS] + [(OTHER, counts[OTHER]), (IDLE, counts[IDLE])]


def print_split(path: str) -> None:
    rows = split(path)
    total = sum(n for g, n in rows if g != IDLE) or 1
    for g, n in rows:
        share = f"{100 * n / total:6.1f}%" if g != IDLE else " " * 7
        print(f"{share}  {n:6d}  {g}")
    print(f"{total} samples at work ({path})")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="walker", choices=["walker", "ur5"])
    p.add_argument("--novelty", default="none")
    p.add_argument("--iterations", type=int, default=1, help="iterations per call")
    p.add_argument("--calls", type=int, default=2, help="profiled calls")
    p.add_argument("--rate", type=int, default=200, help="py-spy samples per second")
    p.add_argument(
        "--seconds",
        type=float,
        default=0.0,
        help="stop py-spy after this many seconds, the calls going on unprofiled (0: the calls)",
    )
    p.add_argument("--out", default="host_profile.txt", help="py-spy raw output")
    p.add_argument("--split", metavar="PROFILE", help="only print the split of a saved profile")
    a = p.parse_args(argv)
    if a.split:
        print_split(a.split)
        return 0
    from compare_sb3 import NSJaxRun

    run = NSJaxRun(a.env, a.novelty, 1, a.iterations)
    print(f"compiled in {run.compile_s:.1f} s; warm-up call {run.call():.1f} s", flush=True)
    cmd = ["py-spy", "record", "--native", "--pid", str(os.getpid()), "--format", "raw"]
    spy = subprocess.Popen(cmd + ["--rate", str(a.rate), "-o", a.out])
    time.sleep(2.0)  # py-spy attached
    times: list[float] = []
    calls = threading.Thread(target=lambda: times.extend(run.call() for _ in range(a.calls)))
    calls.start()
    calls.join(timeout=a.seconds or None)
    spy.send_signal(signal.SIGINT)
    spy.wait()
    calls.join()
    print(f"calls: {', '.join(f'{t:.1f}' for t in times)} s (py-spy slows them)")
    print_split(a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
