"""Fill the report's blocks in README.md and docs/RESULTS.md from the committed JSON:
``python -m nsjax.cli.docblocks [--check] [--intervals]`` (``nsjax.reproduction.docblocks``;
``--intervals`` first gives every row of the JSON, and its markdown report beside it, the
interval of today's ``nsjax.analysis.stats`` from the row's per-seed values)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nsjax.reproduction import report as report_lib
from nsjax.reproduction.docblocks import REPORT, ROOT, sync


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--report", default=str(REPORT), help="the report's JSON")
    p.add_argument("--check", action="store_true", help="exit 1 if a block differs; write none")
    p.add_argument(
        "--intervals",
        action="store_true",
        help="recompute each row's interval from its per-seed values (exact binomial for rates) "
        "and rewrite the JSON and the markdown report beside it first",
    )
    ns = p.parse_args(argv)
    if ns.intervals and not ns.check:
        try:
            n = report_lib.rewrite_intervals(Path(ns.report))
            print(f"{ns.report}: {n} rows given new intervals")
        except (OSError, ValueError, KeyError) as e:
            print(f"error: {ns.report}: {e}", file=sys.stderr)
            return 2
    try:
        changed = sync(Path(ns.report), check=ns.check)
    except (OSError, ValueError, KeyError) as e:
        print(f"error: {ns.report}: {e}", file=sys.stderr)
        return 2
    for doc in changed:
        verb = "differs from" if ns.check else "filled from"
        print(f"{doc.relative_to(ROOT)}: {verb} {ns.report}")
    return 1 if ns.check and changed else 0


if __name__ == "__main__":
    sys.exit(main())
