"""The report's figures in README.md and docs/RESULTS.md (``python -m nsjax.cli.docblocks``).

``python -m nsjax.reproduce`` (issue 22) writes the figures of the thesis's tables into
``docs/REPRODUCTION.md`` and ``docs/REPRODUCTION.json``. The other documents quote them, not by
hand: each marked block

    <!-- report:TABLE -->
    ...
    <!-- /report -->

(``TABLE`` one of ``nsjax.reproduction.experiments.TABLES``, or ``all``) is filled from the
JSON's rows of that table: the figure, the thesis's value, nsjax's mean with its 95% interval,
the seeds and runs, under a line naming the report's profile, command, date and commit (a table
the thesis did not run, as a matrix: an experiment per row, a figure per column). A block may
name its own report, ``<!-- report:TABLE docs/reports/TABLE.json -->`` (a path from the
repository's root): a table run on its own (``python -m nsjax.reproduce --only TABLE --report
docs/reports/TABLE.md``) is quoted from that report, the rest from the full one. A table
the report does not hold says so, and how to add it; the hand-measured figures beside the block
stay as they are, with their commands. The suite refreshes the blocks whenever it writes the
default report; this command refreshes them from the committed JSON, ``--check`` only says
whether they match it (exit 1 when not: ``tests/test_reproduce.py`` runs it).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REPORT = ROOT / "docs" / "REPRODUCTION.json"
#: the documents that quote the report
DOCS = (ROOT / "README.md", ROOT / "docs" / "RESULTS.md")
BLOCK = re.compile(
    r"(<!-- report:(?P<table>[\w-]+)(?: (?P<src>[\w./-]+\.json))? -->\n)(?P<body>.*?)"
    r"(?P<end><!-- /report -->)",
    re.S,
)


def _ci(r: dict) -> str:
    """A row's mean and interval cell, as the report writes it (``report._ci``)."""
    from nsjax.reproduction.report import _ci as cell

    return cell(r)


def block(report: dict, table: str, md: str = "docs/REPRODUCTION.md") -> str:
    """The markdown of one block: ``table``'s rows of ``report`` (every row for ``all``), whose
    markdown is ``md`` (from the repository's root)."""
    from nsjax.reproduction.experiments import TABLES
    from nsjax.reproduction.report import matrix, own_table, thesis_cell

    if table != "all" and table not in TABLES:
        raise ValueError(f"<!-- report:{table} -->: no such table; choose from all, {list(TABLES)}")
    held = report.get("tables", [])
    rows = [r for r in report["rows"] if table in ("all", r["table"])]
    prof = report["profile"]
    size = (
        "the thesis's sizes"
        if prof == "full"
        else "smaller than the thesis's experiments; it checks that everything runs"
    )
    c = report["commit"]
    source = (
        f"From the report (`{md}`; profile **{prof}**: {size}), written by "
        f"`{report['command']}` on {report['date']}, commit `{c['commit'][:12]}`"
        + (" with uncommitted changes" if c["dirty"] else "")
        + "."
    )
    if not rows:
        return (
            f"Not in the report yet (`{md}` holds "
            + (", ".join(f"`{t}`" for t in held) or "no table")
            + f"; `python -m nsjax.reproduce --only {table}` writes this table's report beside "
            "its runs, and a full `python -m nsjax.reproduce --publish` run of every table adds "
            "it here). The runs measured by hand, with their commands, are beside this block or "
            "in the notes this section links.\n"
        )
    lines = [source, ""]
    if table != "all" and own_table(rows) and len({r.get("arm", "default") for r in rows}) == 1:
        return "\n".join(lines + matrix(rows)) + "\n"
    lines += [
        "| experiment | figure | thesis (source) | nsjax mean [95% interval] | seeds | runs |",
        "|---|---|---|---|---|---:|",
    ]
    for r in rows:
        arm = r.get("arm", "default")
        title = r["title"] + ("" if arm == "default" else f" ({arm} arm)")
        lines.append(
            f"| {title} | {r['figure']} | {thesis_cell(r)} | {_ci(r)} "
            f"| {r['seeds'][0]}-{r['seeds'][-1]} | {r['runs']} |"
        )
    if table != "all":
        lines += [
            "",
            "The runs measured by hand before the report, with their commands: the notes this "
            "section links.",
        ]
    if table == "all":
        missing = [t for t in TABLES if t not in held]
        if missing:
            lines += [
                "",
                "Not in the report yet: " + ", ".join(f"`{t}`" for t in missing) + ".",
            ]
    return "\n".join(lines) + "\n"


def load(src: str) -> dict:
    """The report a block names (a path from the repository's root), or the error that says
    which block names a report that is not there."""
    path = ROOT / src
    if not path.is_file():
        raise ValueError(
            f"<!-- report:... {src} -->: no such report; write it with python -m "
            f"nsjax.reproduce --only TABLE --report {Path(src).with_suffix('.md')}"
        )
    return json.loads(path.read_text())


def fill(text: str, report: dict, named=load) -> str:
    """``text`` with every marked block filled from ``report``, or from the report the block
    names (``named(src)``, read once each)."""
    cache: dict[str, dict] = {}

    def one(m: re.Match) -> str:
        src = m.group("src")
        if src is None:
            rep, md = report, "docs/REPRODUCTION.md"
        else:
            if src not in cache:
                cache[src] = named(src)
            rep = cache[src]
            md = str(Path(src).with_suffix(".md"))
        return m.group(1) + "\n" + block(rep, m.group("table"), md) + "\n" + m.group("end")

    return BLOCK.sub(one, text)


def sources(docs=DOCS) -> set[Path]:
    """Every report a block of ``docs`` quotes: the full one and those blocks name."""
    named = {
        ROOT / m.group("src")
        for doc in docs
        for m in BLOCK.finditer(Path(doc).read_text())
        if m.group("src")
    }
    return {REPORT} | named


def sync(report_path: Path = REPORT, docs=DOCS, check: bool = False) -> list[Path]:
    """Fill the blocks of ``docs`` from the JSON at ``report_path`` (a block that names its
    own report, from that one); returns the documents that changed (``check``: that would
    change, nothing written)."""
    report = json.loads(Path(report_path).read_text())
    changed = []
    for doc in map(Path, docs):
        text = doc.read_text()
        new = fill(text, report)
        if new != text:
            changed.append(doc)
            if not check:
                doc.write_text(new)
    return changed
