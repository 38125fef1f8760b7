"""One report of runs trained apart: ``python -m nsjax.reproduce --merge A.json B.json ...
--report OUT.md`` joins the reports of the same experiments' seeds, each trained by its own
command (``--seeds 1 --seed k``), into one with the intervals over all the seeds.

A run longer than a machine is held, the UR5's thesis-code run of Table 11 (about 1.5 h a seed on
2 cores, 9-10 h for five), is trained a seed at a time on different machines or sittings; each
sitting's report (its JSON, ``docs/reports/``) keeps the per-seed values, so the five-seed
figure is regenerated from the committed reports without their run directories. A figure's
rows must come from the same experiment at the same sizes (its policies, iterations, profile
and flags but ``--seed``/``--seeds``/``--out``) and name each (base seed, seed) once; the
merged row keeps each report's part (``parts``: its base seed, seeds, command, run directory,
commit and wall), and its interval is computed anew (``report.recompute_intervals``).
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

from nsjax.driver.provenance import commit
from nsjax.reproduction.experiments import ARMS, TABLES
from nsjax.reproduction.report import recompute_intervals

#: a row's fields that must agree across the reports merged
SAME = ("table", "title", "metric", "policies", "iterations", "profile")
#: the train.py flags that may differ between the parts of one merged figure (with their value)
PER_PART = ("--seed", "--seeds", "--out")


class MergeError(ValueError):
    """Reports that cannot be merged; the message names the report and the fix."""


def _flags(command: str) -> list[str]:
    """A row's train.py command without the flags a part may choose (``PER_PART``)."""
    words, out, skip = command.split(), [], False
    for w in words:
        if skip:
            skip = False
        elif w in PER_PART:
            skip = True
        else:
            out.append(w)
    return out


def _parts(row: dict, path: str) -> list[dict]:
    """The parts a row is made of: its own ``parts`` (an earlier merge) or the row itself."""
    if row.get("parts"):
        return [dict(p) for p in row["parts"]]
    keys = (
        "base_seed",
        "seeds",
        "per_seed",
        "command",
        "run_dir",
        "trained_commit",
        "trained_dirty",
        "wall_s",
    )
    return [{"report": path, **{k: row[k] for k in keys if k in row}}]


def merge_reports(reports: list[tuple[str, dict]], command: str = "") -> dict:
    """One report (a REPRODUCTION.json dict) of ``reports`` (``[(path, report)]``): each
    figure's rows joined, its per-seed values in the reports' order, its interval anew.
    ``MergeError`` when a figure is not in every report, its rows disagree (``SAME``, the
    flags), or a (base seed, seed) is in two reports."""
    if len(reports) < 2:
        raise MergeError("--merge takes two reports or more (their .json files)")
    keyed: dict[tuple, list[tuple[str, dict]]] = {}
    for path, rep in reports:
        for row in rep["rows"]:
            key = (row.get("arm", "default"), row["experiment"], row["figure"])
            keyed.setdefault(key, []).append((path, row))
    rows = []
    for (_, exp, figure), got in keyed.items():
        if len(got) != len(reports):
            have = {p for p, _ in got}
            lacks = next(p for p, _ in reports if p not in have)
            raise MergeError(
                f"{lacks} has no row '{figure}' of {exp}: merge reports of the same experiments"
            )
        first_path, first = got[0]
        for path, row in got[1:]:
            for k in SAME:
                if row.get(k) != first.get(k):
                    raise MergeError(
                        f"{path}: {exp}'s {k} is {row.get(k)!r}, {first_path}'s "
                        f"{first.get(k)!r}: merge runs of the same sizes"
                    )
        parts = [p for path, row in got for p in _parts(row, path)]
        for p in parts[1:]:
            if _flags(p["command"]) != _flags(parts[0]["command"]):
                raise MergeError(
                    f"{p['report']}: {exp} was trained with other flags than in "
                    f"{parts[0]['report']} (only {', '.join(PER_PART)} may differ): merge runs "
                    "of the same experiment"
                )
        seen: dict[tuple, str] = {}  # (base seed, seed) -> the report of its part
        for p in parts:
            for s in p["seeds"]:
                if (p["base_seed"], s) in seen:
                    raise MergeError(
                        f"seed {s} of base seed {p['base_seed']} is in "
                        f"{seen[p['base_seed'], s]} and {p['report']}: merge each seed once"
                    )
                seen[p["base_seed"], s] = p["report"]
        bases = {p["base_seed"] for p in parts}
        rows.append(
            dict(
                first,
                per_seed=[v for p in parts for v in p["per_seed"]],
                seeds=[s for p in parts for s in p["seeds"]],
                base_seed=first["base_seed"] if len(bases) == 1 else None,
                runs=sum(len(p["seeds"]) for p in parts),
                wall_s=sum(p.get("wall_s") or 0.0 for p in parts),
                run_dir=", ".join(p["run_dir"] for p in parts),
                figures=[f for _, row in got for f in row.get("figures", [])],
                command=" ; ".join(dict.fromkeys(p["command"] for p in parts)),
                trained_commit=first.get("trained_commit")
                if len({p.get("trained_commit") for p in parts}) == 1
                else None,
                parts=parts,
            )
        )
    merged = {
        "profile": reports[0][1]["profile"],
        "command": command
        or "python -m nsjax.reproduce --merge " + " ".join(p for p, _ in reports),
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": commit(),
        "machine": reports[0][1]["machine"],
        "out": ", ".join(str(r.get("out", "")) for _, r in reports),
        "wall_s": sum(r.get("wall_s", 0.0) for _, r in reports),
        "runs_trained": sum(r.get("runs_trained", 0) for _, r in reports),
        "runs_reused": sum(r.get("runs_reused", 0) for _, r in reports),
        "runs_failed": [n for _, r in reports for n in r.get("runs_failed", [])],
        "tables": [t for t in TABLES if any(t in r.get("tables", []) for _, r in reports)],
        "arms": [a for a in ARMS if any(a in r.get("arms", ["default"]) for _, r in reports)],
        "rows": rows,
        "table_figures": {},
        "merged_from": [
            {"report": p, "command": r["command"], "date": r["date"], "commit": r["commit"]}
            for p, r in reports
        ],
    }
    recompute_intervals(merged)
    return merged


def read_reports(paths: list[str]) -> list[tuple[str, dict]]:
    """``[(path, report)]`` of the JSON reports at ``paths`` (a ``.md`` path reads the JSON
    beside it); ``MergeError`` for a missing or unreadable one."""
    out = []
    for p in paths:
        path = Path(p).with_suffix(".json")
        try:
            rep = json.loads(path.read_text())
        except FileNotFoundError:
            raise MergeError(f"--merge {p}: no such report ({path})") from None
        except (json.JSONDecodeError, UnicodeDecodeError):
            rep = None
        if not isinstance(rep, dict) or not isinstance(rep.get("rows"), list):
            raise MergeError(
                f"--merge {p}: {path} is not a report's JSON (written by python -m "
                "nsjax.reproduce): give the .json beside a REPRODUCTION.md"
            )
        out.append((str(p), rep))
    return out
