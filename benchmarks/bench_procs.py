"""A CPU seed sweep with ``--procs`` (one pinned process per core) against one unpinned process.

Runs ``train.py`` twice, one after the other, with the same config and seeds: once with
``--procs P`` (default: train.py's default, one process per available core) and once with
``--procs 1`` (one process, free to use every core). Prints each one's wall time from start to
merged run directory (imports and compile included: what a user waits for), its training steps
per second (compile excluded, from summary.json) and the ratios.

    python benchmarks/bench_procs.py --env maze --novelty lstm --seeds 10 --iterations 10
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(args: list[str], out: str) -> dict:
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), *args, "--quiet", "--out", out]
    # no inherited cache: the sweep makes its own, cold, under <run>/procs/xla-cache (its
    # process 0 compiles, the others load), the one process compiles as train.py does
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if proc.returncode:
        sys.exit(f"error: {' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-500:]}")
    with open(os.path.join(out, "summary.json")) as fh:
        summary = json.load(fh)
    parts = sorted(glob.glob(os.path.join(out, "procs", "p*", "summary.json")))
    return {
        "parts_compile_s": [json.load(open(f))["compile_seconds"] for f in parts],
        "wall_s": wall,
        "sps": summary["steps_per_second"],
        "compile_s": summary["compile_seconds"],
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="maze")
    p.add_argument("--novelty", default="lstm")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--chunk", type=int, default=5)
    p.add_argument("--procs", type=int, default=0, help="0: train.py's default (one per core)")
    ns = p.parse_args(argv)
    common = ["--env", ns.env, "--novelty", ns.novelty, "--seeds", str(ns.seeds)]
    common += ["--iterations", str(ns.iterations), "--chunk", str(ns.chunk)]
    procs = [] if ns.procs == 0 else ["--procs", str(ns.procs)]
    print(f"cores available: {len(os.sched_getaffinity(0))}; load: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        sweep = run(common + procs, os.path.join(tmp, "procs"))
        with open(os.path.join(tmp, "procs", "summary.json")) as fh:
            n_procs = json.load(fh).get("procs", 1)
        one = run(common + ["--procs", "1"], os.path.join(tmp, "one"))
    print(f"{'':24} {'wall s':>8} {'train steps/s':>14} {'compile s':>10}")
    for name, r in ((f"--procs {n_procs} (pinned)", sweep), ("--procs 1 (unpinned)", one)):
        print(f"{name:24} {r['wall_s']:8.1f} {r['sps']:14,.0f} {r['compile_s']:10.1f}")
    compiles = ", ".join(f"{c:.1f}" for c in sweep["parts_compile_s"])
    print(f"compile s of each sweep process (process 0 first, the others load it): {compiles}")
    print(
        f"ratio (procs / one process): wall {one['wall_s'] / sweep['wall_s']:.2f}x faster, "
        f"training steps/s {sweep['sps'] / one['sps']:.2f}x"
    )


if __name__ == "__main__":
    main()
