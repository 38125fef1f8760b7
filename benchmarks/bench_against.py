"""One benchmark script run from this worktree and from another checkout, alternately, in one
invocation: a speed change is measured side by side against its base commit on the same
(shared, loaded) machine.

    git worktree add /tmp/base-speed 93201ba
    taskset -c 1 python benchmarks/bench_against.py --base /tmp/base-speed --rounds 2 -- \\
        bench_train.py --env maze --iterations 2 --seeds 1 --novelty none lstm

Each round runs ``benchmarks/<script> <args>`` once in each tree (as a child process with the
tree's root first on ``PYTHONPATH``; it inherits this process's CPU pinning) and prints its
output; the lines matching ``--keep`` of every run are repeated at the end, tree by tree.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(tree: str, script: str, args: list[str], here: bool = False) -> str:
    """``tree``'s ``benchmarks/<script> <args>`` (``here``: this tree's script, ``tree``'s
    library): its stdout."""
    env = {**os.environ, "PYTHONPATH": tree}
    cmd = [sys.executable, os.path.join(HERE if here else tree, "benchmarks", script), *args]
    out = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, check=False)
    if out.returncode:
        sys.exit(f"{tree}: {script} failed ({out.returncode}):\n{out.stdout}{out.stderr}")
    return out.stdout


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", required=True, help="the other checkout (e.g. a git worktree)")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--keep", default=r"steps/s|/ none|x the plain|per iteration", help="regex")
    p.add_argument(
        "--script-here",
        action="store_true",
        help="run this tree's script in both (for a script that imports nsjax from PYTHONPATH)",
    )
    p.add_argument("script", help="a script in benchmarks/, then its arguments after --")
    p.add_argument("args", nargs=argparse.REMAINDER)
    a = p.parse_args()
    if not os.path.isfile(os.path.join(HERE if a.script_here else a.base, "benchmarks", a.script)):
        sys.exit(f"--base {a.base}: no benchmarks/{a.script} there; pass a checkout of nsjax")
    args = a.args[1:] if a.args[:1] == ["--"] else a.args
    trees = {"this": HERE, "base": os.path.abspath(a.base)}
    kept: dict[str, list[str]] = {name: [] for name in trees}
    for r in range(a.rounds):
        for name, tree in trees.items():
            out = run(tree, a.script, args, a.script_here)
            print(f"--- round {r + 1}, {name} ({tree}) ---\n{out}", flush=True)
            kept[name] += [line for line in out.splitlines() if re.search(a.keep, line)]
    for name, lines in kept.items():
        print(f"=== {name} ===")
        print("\n".join(lines))


if __name__ == "__main__":
    main()
