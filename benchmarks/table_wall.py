"""A reproduction table's wall on P cores, from its finished runs' measured walls.

One invocation of ``python -m nsjax.reproduce --only TABLE --procs P`` trains the table's runs
P at a time, the longest expected first (``nsjax.reproduction.schedule.longest_first``), each
pinned to a core. When the runs were trained over several invocations (a 3-hour table does not
fit a session), their walls (summary.json: compile + training, each measured on a core of its
own) are packed here the way that pool packs them: the table's training wall on P cores, beside
the sum (one core) and the longest run (the bound no packing beats).

    python benchmarks/table_wall.py --out /work/runs/generality --only generality --procs 2

A run missing from ``--out`` is named and counted at its ``expected_wall`` (the suite's
estimate), so the figure says how much of it is measured; ``--assume NAME=SECONDS`` puts in a
wall for a run whose measured one is not a core's own (it ran beside more runs than cores),
named as assumed.
"""

from __future__ import annotations

import argparse
import heapq
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nsjax.cli.reproduce import expected_config  # noqa: E402
from nsjax.reproduction import experiments, schedule  # noqa: E402


def pack(walls: list[float], procs: int) -> float:
    """The wall of running ``walls`` in order, each on the first of ``procs`` free slots."""
    free = [0.0] * procs
    for w in walls:
        heapq.heappush(free, heapq.heappop(free) + w)
    return max(free)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, type=Path, help="the runs' directory (--out)")
    p.add_argument("--only", nargs="+", required=True, help="tables or experiments")
    p.add_argument("--procs", type=int, default=2)
    p.add_argument("--assume", nargs="*", default=[], metavar="NAME=SECONDS")
    ns = p.parse_args(argv)
    assumed = {k: float(v) for k, v in (a.split("=") for a in ns.assume)}
    exps = [e for e in experiments.EXPERIMENTS if {e.table, e.name} & set(ns.only)]
    rows = []
    for e in exps:
        flags = experiments.train_flags(e, "full", None, 0, str(ns.out))
        expected = schedule.expected_wall(expected_config(flags, ns.out / e.name))
        summary = ns.out / e.name / "summary.json"
        if e.name in assumed:
            rows.append((e.name, assumed[e.name], expected, "ASSUMED"))
        elif summary.exists():
            s = json.loads(summary.read_text())
            rows.append((e.name, s["compile_seconds"] + s["run_seconds"], expected, "measured"))
        else:
            rows.append((e.name, expected, expected, "ESTIMATED"))
    order = sorted(rows, key=lambda r: -r[2])  # the pool's order: the longest expected first
    walls = [r[1] for r in order]
    for name, wall, _, how in order:
        print(f"{name:28s} {wall:8.0f} s  {how}")
    missing = [r[0] for r in rows if r[3] == "ESTIMATED"]
    n_meas = sum(r[3] == "measured" for r in rows)
    print(
        f"{len(rows)} runs ({n_meas} measured): one core {sum(walls):.0f} s "
        f"({sum(walls) / 3600:.2f} h); packed on {ns.procs} cores {pack(walls, ns.procs):.0f} s "
        f"({pack(walls, ns.procs) / 3600:.2f} h); the longest run {max(walls):.0f} s"
    )
    if missing:
        print("estimated (not in --out): " + ", ".join(missing))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
