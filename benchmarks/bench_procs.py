"""A CPU seed sweep with ``--procs`` (one pinned process per core) against one unpinned process.

Runs ``train.py`` with the same config and seeds, one run after the other: once with ``--procs
P`` (default: train.py's default, one process per available core) and once with ``--procs 1``
(one process, free to use every core), each with its own persistent XLA compilation cache,
empty at the start (cold: every program compiled). ``--warm`` then runs both again on their
now filled caches (what a ``--resume``, a second sweep of the same shapes or a later run of
the suite pays: programs loaded, not compiled). Prints each run's wall time from start to
merged run directory (imports and compile included: what a user waits for), its training
steps per second (compile excluded, from summary.json), its compile seconds (each sweep
process's too), the cache entries it wrote, the load average, and the ratios.

    python benchmarks/bench_procs.py --env maze --novelty lstm --seeds 10 --iterations 30 --warm

Any other flag goes to both train.py runs (``--n-envs 2 --n-steps 32``: a quick check).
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
from datetime import UTC, datetime

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(args: list[str], out: str, cache: str) -> dict:
    """One train.py run on the compilation cache folder ``cache`` (a sweep's processes share
    it); its timings."""
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), *args, "--quiet", "--out", out]
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    env.update(
        JAX_COMPILATION_CACHE_DIR=cache,
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
        JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES="0",
    )
    os.makedirs(cache, exist_ok=True)
    entries = len(os.listdir(cache))
    load = os.getloadavg()[0]
    t = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if proc.returncode:
        sys.exit(f"error: {' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-500:]}")
    with open(os.path.join(out, "summary.json")) as fh:
        summary = json.load(fh)
    parts = glob.glob(os.path.join(out, "procs", "p*", "summary.json"))
    parts.sort(key=lambda f: int(os.path.basename(os.path.dirname(f))[1:]))
    return {
        "parts_compile_s": [json.load(open(f))["compile_seconds"] for f in parts],
        "wall_s": wall,
        "sps": summary["steps_per_second"],
        "compile_s": summary["compile_seconds"],
        "procs": summary.get("procs", 1),
        "written": len(os.listdir(cache)) - entries,
        "load": (load, os.getloadavg()[0]),
    }


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="maze")
    p.add_argument("--novelty", default="lstm")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--chunk", type=int, default=5)
    p.add_argument("--procs", type=int, default=0, help="0: train.py's default (one per core)")
    p.add_argument("--warm", action="store_true", help="then both again, on their filled caches")
    ns, extra = p.parse_known_args(argv)  # any other flag goes to train.py as is
    common = ["--env", ns.env, "--novelty", ns.novelty, "--seeds", str(ns.seeds), *extra]
    common += ["--iterations", str(ns.iterations), "--chunk", str(ns.chunk)]
    procs = [] if ns.procs == 0 else ["--procs", str(ns.procs)]
    print(
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC; cores available: "
        f"{len(os.sched_getaffinity(0))}; load average: {os.getloadavg()}; {' '.join(common)}",
        flush=True,
    )
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        rounds = ("cold", "warm") if ns.warm else ("cold",)
        for cache in rounds:
            for name, flags in (("sweep", procs), ("one", ["--procs", "1"])):
                out = os.path.join(tmp, f"{name}-{cache}")
                r = run(common + flags, out, os.path.join(tmp, f"cache-{name}"))
                label = f"--procs {r['procs']} (pinned)" if name == "sweep" else "--procs 1"
                results.append((cache, name, label, r))
                print(f"  {cache} {label}: {r['wall_s']:.1f} s", flush=True)
    print(f"\n{'':8} {'':20} {'wall s':>8} {'steps/s':>9} {'compile s':>10} {'cache +':>8} load")
    for cache, _, label, r in results:
        parts = ", ".join(f"{c:.1f}" for c in r["parts_compile_s"])
        print(
            f"{cache:8} {label:20} {r['wall_s']:8.1f} {r['sps']:9,.0f} {r['compile_s']:10.1f} "
            f"{r['written']:8} {r['load'][0]:.1f}-{r['load'][1]:.1f}"
            + (f"  (each process: {parts})" if parts else "")
        )
    by = {(c, n): r for c, n, _, r in results}
    for cache in rounds:
        sweep, one = by[(cache, "sweep")], by[(cache, "one")]
        print(
            f"{cache}: wall {one['wall_s'] / sweep['wall_s']:.2f}x faster with --procs "
            f"{sweep['procs']}; training steps/s {sweep['sps'] / one['sps']:.2f}x"
        )


if __name__ == "__main__":
    main()
