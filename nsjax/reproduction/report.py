"""The reproduction report: each experiment's figures beside the thesis's, in
``docs/REPRODUCTION.md`` and ``docs/REPRODUCTION.json``.

Each row of the report is one figure: the thesis's value, nsjax's figure over seeds with a 95%
interval (``nsjax.analysis.stats``: exact binomial for rates, BCa bootstrap for means), the
seeds, the number of runs, the run's wall time, the commit and machine, the run directory and
its figures. A report of two arms (``--arm thesis-code``) puts each figure's two runs side by
side in one line.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from nsjax.reproduction.experiments import ARM_SUFFIX, EXPERIMENTS, TABLES
from nsjax.reproduction.jobs import Job

ROOT = Path(__file__).resolve().parents[2]


def figure_link(fig: str, md_path: Path, docs: Path = ROOT / "docs") -> str:
    """The link a report at ``md_path`` gives its table figure ``fig`` (drawn beside the runs):
    a report inside ``docs`` copies it into ``docs/figures`` and links the copy relative to
    itself, so that the committed report shows it in any checkout (the copy alone where the
    runs are not on this machine); a report elsewhere links the figure where it was drawn."""
    md_dir = Path(md_path).resolve().parent
    if not md_dir.is_relative_to(Path(docs).resolve()):
        return fig
    src, dest = Path(fig), Path(docs) / "figures" / Path(fig).name
    if src.is_file() and src.resolve() != dest.resolve():
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dest)
    return os.path.relpath(dest.resolve(), md_dir) if dest.is_file() else fig


def evaluate_job(job: Job, plots: bool = True) -> dict:
    """eval.py on the job's run directory: eval.json and the figures written into it; returns
    the result (``RunDirError`` when the directory is damaged)."""
    from nsjax.analysis import evaluation, figures, policy, robust
    from nsjax.driver import rundir

    run = rundir.load(job.path)
    against = job.exp.against.replace("{out}", str(job.path.parent))
    result = evaluation.evaluate(
        run, job.exp.threshold, job.exp.ik_sampled, against, job.exp.against_seed
    )
    if job.exp.robust and robust.applies(policy.run_facts(run.config)):  # eval.py --robust N
        robust.robust(run, result, job.exp.robust, robust.DEFAULT_SCALE, "uniform")
    result["figures"] = figures.write_figures(run, result, job.path) if plots else []
    evaluation.write_json(result, job.path)
    return result


def coverage_figures(results: list[tuple[Job, dict]], out: Path) -> dict[str, list[str]]:
    """The suite's comparison figures: for each ``Experiment.coverage_figure`` name, the
    evaluation-trajectory coverage against iterations of its runs (``results``: each job with
    eval.py's result), a mode each (``plots.plot_coverage_comparison``), written to
    ``out/<name>.png``; returns the paths written, by table."""
    from nsjax.analysis import plots
    from nsjax.reproduction.experiments import mode_label

    groups: dict[tuple[str, str, str], dict[str, Any]] = {}
    for job, result in results:
        rows = result["per_seed"]
        if job.exp.coverage_figure and rows and "coverage_trajectories_curve" in rows[0]:
            curves = [r["coverage_trajectories_curve"] for r in rows]
            task = job.exp.title.rsplit(", ", 1)[0]  # "<task>, <mode>"
            key = (job.exp.table, job.exp.coverage_figure, task)
            groups.setdefault(key, {})[mode_label(job.exp)] = curves
    paths: dict[str, list[str]] = {}
    for (table, name, task), curves in groups.items():
        path = out / f"{name}.png"
        plots.plot_coverage_comparison(curves, path=path, task=task)
        paths.setdefault(table, []).append(str(path))
    return paths


def seed_rows(result: dict) -> list[dict]:
    """eval.py's per-seed rows, each with its seed's selection row (``--block``, ``--mimic``,
    ``--against``: ``nsjax.analysis.selection``) under ``"selection"`` where the run has one."""
    sel = (result.get("selection") or {}).get("per_seed")
    if not sel:
        return list(result["per_seed"])
    return [{**r, "selection": s} for r, s in zip(result["per_seed"], sel, strict=True)]


def figure_rows(job: Job, result: dict, profile: str) -> list[dict]:
    """The report's rows of ``job``: one per figure of its experiment."""
    from nsjax.driver.summary import Summary

    summary = Summary.from_json(json.loads((job.path / "summary.json").read_text()))
    cfg = json.loads((job.path / "config.json").read_text())
    rows = []
    for fig in job.exp.figures:
        per_seed = [fig.value(r) for r in seed_rows(result)]
        ci = interval(fig, per_seed)
        rows.append(
            {
                "table": job.exp.table,
                "experiment": job.exp.name,
                "arm": job.exp.arm,
                "default_experiment": job.exp.default or job.exp.name,
                "title": job.exp.title,
                "figure": fig.label.format(k=result["aggregate"]["snapshots"]),
                "metric": fig.metric,
                "thesis": fig.thesis,
                "thesis_text": fig.thesis_text,
                "source": fig.source,
                "mean": _num(ci.mean),
                "ci_low": _num(ci.low),
                "ci_high": _num(ci.high),
                "values": ci.n,
                "interval": "exact binomial"
                if fig.rate
                else ("median, bootstrap" if fig.median else "bootstrap BCa"),
                "per_seed": per_seed,
                "base_seed": cfg["seed"],
                "seeds": [r["seed"] for r in result["per_seed"]],
                "runs": len(result["per_seed"]),
                "policies": cfg["policies"],
                "iterations": cfg["iterations"],
                "profile": profile,
                "wall_s": summary.compile_seconds + summary.run_seconds,
                "trained_now": job.trained,
                # the code that trained the run (summary.json's provenance; None: an older run
                # that recorded none), beside the report's own commit
                "trained_commit": (summary.provenance or {}).get("commit"),
                "trained_dirty": (summary.provenance or {}).get("dirty"),
                "run_dir": str(job.path),
                "figures": [str(job.path / f) for f in result.get("figures", [])],
                "command": "python train.py " + " ".join(job.flags + ["--out", str(job.path)]),
            }
        )
    return rows


def interval(fig, per_seed: list) -> Any:
    """The figure's value over the seeds with its 95% interval (``nsjax.analysis.stats``): a
    rate's exact binomial interval, a median's or a mean's bootstrap one."""
    from nsjax.analysis import stats

    if fig.rate:
        return stats.rate_ci(per_seed)
    if fig.median:
        return stats.median_ci(per_seed)
    return stats.mean_ci(per_seed)


def _default_name(name: str) -> str:
    """The default arm's experiment of run ``name`` (its arm's ``ARM_SUFFIX`` taken off)."""
    for suffix in sorted(filter(None, ARM_SUFFIX.values()), key=len, reverse=True):
        if name.endswith(suffix):
            return name.removesuffix(suffix)
    return name


def recompute_intervals(report: dict) -> int:
    """Each row of ``report`` (a REPRODUCTION.json) given its interval anew from its per-seed
    values by today's ``interval``, the runs not needed; returns the rows changed. A row whose
    figure is no longer in ``EXPERIMENTS`` keeps its interval."""
    import re

    by_name = {e.name: e for e in EXPERIMENTS}
    changed = 0
    for row in report["rows"]:
        exp = by_name.get(row.get("default_experiment") or _default_name(row["experiment"]))
        figs = [
            f
            for f in (exp.figures if exp else ())
            if re.fullmatch(re.escape(f.label).replace(re.escape("{k}"), r"\d+"), row["figure"])
        ]
        if not figs:
            continue
        ci = interval(figs[0], row["per_seed"])
        new = {"mean": _num(ci.mean), "ci_low": _num(ci.low), "ci_high": _num(ci.high)}
        changed += any(row.get(k) != v for k, v in new.items())
        row.update(new, values=ci.n)
    return changed


def rewrite_intervals(path: Path) -> int:
    """The report JSON at ``path`` and its markdown report beside it rewritten with every row's
    interval recomputed (``recompute_intervals``), the date and commit of the recomputation in
    ``intervals_recomputed``; returns the rows given new intervals."""
    import datetime

    from nsjax.driver import provenance

    report = json.loads(path.read_text())
    n = recompute_intervals(report)
    report["intervals_recomputed"] = {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "commit": provenance.commit()["commit"],
    }
    write_report(report, path.with_suffix(".md"))
    return n


def _trained_at(trained: str | None, dirty: bool | None, this: str) -> str:
    """Which code trained a run, beside the report's own commit."""
    if not trained:
        return "trained by code that recorded no commit"
    mark = " with uncommitted changes" if dirty else ""
    if trained == this:
        return f"trained at this report's commit{mark}"
    return f"trained at commit `{trained[:12]}`{mark}, **not this report's**"


def _recomputed(report: dict) -> str:
    again = report.get("intervals_recomputed")
    if not again:
        return ""
    return (
        f" Intervals recomputed from the rows' per-seed values by `python -m nsjax.cli.docblocks "
        f"--intervals` ({again['date']}, commit `{again['commit'][:12]}`); the runs and their "
        "numbers are the ones above."
    )


def _num(x: float) -> float | None:
    return None if x != x else round(float(x), 6)


def _fmt(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.2f}" if abs(x) < 1000 else f"{x:,.0f}"
    return str(x)


def _ci(r: dict) -> str:
    if r["mean"] is None:
        return "-"
    out = f"**{_fmt(r['mean'])}** [{_fmt(r['ci_low'])}, {_fmt(r['ci_high'])}]"
    if r["values"] != r["runs"]:
        out += f" ({r['values']} of {r['runs']} runs)"
    return out


def thesis_cell(r: dict) -> str:
    """A row's "thesis (source)" cell: the thesis's value and where it says it, or only the
    source where the thesis gives none ("section 9.3 (not run by the thesis)")."""
    return r["source"] if r["thesis_text"] == "-" else f"{r['thesis_text']} ({r['source']})"


def _seeds(r: dict) -> str:
    parts = r.get("parts") or []
    if len(parts) > 1:  # a merged row (``merge``): each part's seeds and base seed
        return ", ".join(f"{s} ({p['base_seed']})" for p in parts for s in p["seeds"])
    return f"{r['seeds'][0]}-{r['seeds'][-1]} ({r['base_seed']})"


def _one_arm(rows: list[dict]) -> list[str]:
    """A table's lines: a row per figure."""
    lines = [
        "| experiment | figure | thesis (source) | nsjax mean "
        "[95% interval] | per seed | seeds (base) | runs | wall s | run |",
        "|---|---|---|---|---|---|---:|---:|---|",
    ]
    for r in rows:
        per = ", ".join(_fmt(v) for v in r["per_seed"])
        lines.append(
            f"| {r['title']} | {r['figure']} | {thesis_cell(r)} | {_ci(r)} "
            f"| {per} | {_seeds(r)} | {r['runs']} | {r['wall_s']:.0f} | `{r['run_dir']}` |"
        )
    return lines


def own_table(rows: list[dict]) -> bool:
    """Whether ``rows`` are a table the thesis did not run (no thesis value to set beside a
    figure, the generality table): shown as ``matrix``."""
    return bool(rows) and all(r["thesis_text"] == "-" for r in rows)


def matrix(rows: list[dict]) -> list[str]:
    """A table's lines as a matrix: an experiment per row, a figure per column (mean and 95%
    interval), its seeds, runs and wall; the compact form of a table of nsjax's own."""
    figures = list(dict.fromkeys(r["figure"] for r in rows))
    by = {(r["experiment"], r["figure"]): r for r in rows}
    lines = [
        "| experiment | " + " | ".join(figures) + " | seeds (base) | runs | wall s |",
        "|---|" + "---|" * len(figures) + "---|---:|---:|",
    ]
    for exp in dict.fromkeys(r["experiment"] for r in rows):
        got = [by.get((exp, f)) for f in figures]
        first = next(r for r in got if r is not None)
        cells = ["" if r is None else _ci(r) for r in got]
        lines.append(
            f"| {first['title']} | " + " | ".join(cells) + f" | {_seeds(first)} | "
            f"{first['runs']} | {first['wall_s']:,.0f} |"
        )
    return lines


def _side_by_side(rows: list[dict], arms: list[str]) -> list[str]:
    """A table's lines for a report of several arms: a row per figure of a default-arm
    experiment, each arm's mean, interval and per-seed values side by side (an experiment that
    has no run of its own in an arm, where none of its differences applies, says so)."""
    by = {
        (r.get("arm", "default"), r.get("default_experiment", r["experiment"]), r["figure"]): r
        for r in rows
    }
    keys = list(
        dict.fromkeys((r.get("default_experiment", r["experiment"]), r["figure"]) for r in rows)
    )
    head = " | ".join(f"{a}: mean [95% interval]; per seed" for a in arms)
    lines = [
        f"| experiment | figure | thesis (source) | {head} | seeds (base) | runs | wall s | runs |",
        "|---|---|---|" + "---|" * len(arms) + "---|---:|---:|---|",
    ]
    for exp, figure in keys:
        got = [by.get((a, exp, figure)) for a in arms]
        first = next(r for r in got if r is not None)
        cells = []
        for a, r in zip(arms, got, strict=True):
            if r is None:
                cells.append(
                    "(the default's run: no difference applies)" if a != "default" else "-"
                )
            else:
                cells.append(f"{_ci(r)}; {', '.join(_fmt(v) for v in r['per_seed'])}")
        present = [r for r in got if r is not None]
        lines.append(
            f"| {first['title']} | {figure} | {thesis_cell(first)} | "
            + " | ".join(cells)
            + f" | {_seeds(first)} | {' / '.join(str(r['runs']) for r in present)} | "
            + " / ".join(f"{r['wall_s']:.0f}" for r in present)
            + " | "
            + ", ".join(f"`{r['run_dir']}`" for r in present)
            + " |"
        )
    return lines


def write_report(report: dict, md_path: Path) -> Path:
    """``REPRODUCTION.md`` and the JSON beside it (same name, ``.json``); returns the JSON."""
    md_path.parent.mkdir(parents=True, exist_ok=True)
    js = md_path.with_suffix(".json")
    js.write_text(json.dumps(report, indent=1) + "\n")
    lines = _header(report) + _missing(report) + _notes(report) + _tables(report, md_path)
    md_path.write_text("\n".join(lines).rstrip() + "\n")
    return js


def _header(report: dict) -> list[str]:
    """The title, the profile's warning, the command, commit, machine and tables run."""
    prof = report["profile"]
    lines = ["# Reproduction of the thesis's tables", ""]
    if prof != "full":
        lines += [
            f"**Profile `{prof}`: smaller sizes than the thesis's experiments (see each command); "
            "it checks that every experiment runs. Its numbers are not the thesis's "
            "experiments.**",
            "",
        ]
    m, c = report["machine"], report["commit"]
    lines += [
        f"Written by `{report['command']}` ({report['date']}), commit `{c['commit'][:12]}`"
        + (" (with uncommitted changes)" if c["dirty"] else "")
        + f"; {m['cpu']}, {m['cores_available']} cores available, jax {m['jax']} on "
        f"{m['backend']}, load average {' / '.join(map(str, m['load_average']))} when it was "
        "written. "
        f"Suite wall time {report['wall_s']:.0f} s ({report['runs_trained']} runs trained, "
        f"{report['runs_reused']} reused). The JSON beside this file holds every row."
        + _recomputed(report),
        "",
    ]
    merged = report.get("merged_from") or []
    if merged:
        lines += [
            f"Merged from {len(merged)} reports of the same experiments' seeds, trained apart "
            "(`nsjax.reproduction.merge`): "
            + "; ".join(
                f"`{m['report']}` (`{m['command']}`, {m['date']}, "
                f"commit `{m['commit']['commit'][:12]}`)"
                for m in merged
            )
            + ". Each figure's intervals are over all their seeds.",
            "",
        ]
    lines += [
        "Tables in this report: "
        + (", ".join(f"`{t}`" for t in report.get("tables", [])) or "none")
        + "; not run by this command: "
        + (", ".join(f"`{t}`" for t in TABLES if t not in report.get("tables", [])) or "none")
        + " (`--only`).",
        "",
    ]
    return lines


def _missing(report: dict) -> list[str]:
    """The experiments of the report's tables it lacks (an ``--only`` of names, failures)."""
    lines: list[str] = []
    ran = {r["experiment"] for r in report["rows"]}
    left = [
        e.name for e in EXPERIMENTS if e.table in report.get("tables", []) and e.name not in ran
    ]
    if left:  # an --only of experiments by name: the rest of their tables' rows are missing
        lines += [
            "Experiments of these tables not in this report: "
            + ", ".join(f"`{n}`" for n in left)
            + " (not run by this command, or they failed: see its output).",
            "",
        ]
    return lines


def _notes(report: dict) -> list[str]:
    """How the intervals and walls are given; the arms, where there are two."""
    lines: list[str] = []
    lines += [
        "nsjax: over the seeds, a rate (runs solved, runs that found both paths) with its exact "
        "(Clopper-Pearson) 95% binomial interval, any other figure the mean with its 95% BCa "
        "bootstrap interval (10,000 resamples, fixed RNG seed; `nsjax.analysis.stats`). Wall: the "
        "run's compile + training seconds (summary.json).",
        "",
    ]
    arms = report.get("arms", ["default"])
    if len(arms) > 1:
        others = ", ".join(f"`{a}`" for a in arms[1:])
        lines += [
            "Arms side by side: `default` (the flags of each command without a suffix) and "
            f"{others} (`--arm`: the same experiment with the thesis's code's differences that "
            "apply to it, `thesis-code` all of them, each other arm one, run `<name>-<arm>`; "
            'docs/THESIS.md "The thesis\'s code as options"); runs and walls are given per arm.',
            "",
        ]
    return lines


def _tables(report: dict, md_path: Path) -> list[str]:
    """Each table's rows, commands and run directories."""
    lines: list[str] = []
    arms = report.get("arms", ["default"])
    for table, heading in TABLES.items():
        rows = [r for r in report["rows"] if r["table"] == table]
        if not rows:
            continue
        lines += [f"## {heading}", ""]
        if own_table(rows) and len(arms) == 1:  # the matrix first, each seed's values below
            lines += matrix(rows) + ["", "Each figure's values seed by seed:", ""]
        lines += _side_by_side(rows, arms) if len(arms) > 1 else _one_arm(rows)
        lines.append("")
        for fig in report.get("table_figures", {}).get(table, []):
            lines += [f"![{Path(fig).stem}]({figure_link(fig, md_path)})", ""]
        for cmd in dict.fromkeys(p["command"] for r in rows for p in r.get("parts") or [r]):
            lines.append(f"    {cmd}")
        lines.append("")
        for exp, path, figs, trained, dirty in dict.fromkeys(
            (
                r["experiment"],
                part["run_dir"],
                tuple(f for f in r["figures"] if Path(f).is_relative_to(part["run_dir"])),
                part.get("trained_commit"),
                part.get("trained_dirty"),
            )
            for r in rows
            for part in r.get("parts") or [r]  # a merged row: each of its runs
        ):
            names = ", ".join(Path(f).name for f in figs) or "none (--no-plots)"
            lines.append(
                f"- `{exp}`: `{path}/eval.json`; figures: {names}; "
                + _trained_at(trained, dirty, report["commit"]["commit"])
            )
        lines.append("")
    return lines
