"""The result of a run's evaluation as the text eval.py prints (thesis sections 5, 6.4 and 7.2):
each function takes what ``nsjax.analysis`` computed and returns its lines.

``table``: one line per seed of the rows of ``evaluation.evaluate`` (returns, success, unique
trajectories, the env's outcomes and configurations), the means over seeds and Table 12
counted four ways (``thesis_paths``); ``best``: the best policy of each seed beside the final
one; ``selection``: a ``--block`` or ``--mimic`` run against the chosen policies; ``rerun``,
``robust``, ``dead_end``: those flags' rows.
"""

from __future__ import annotations

import math
from typing import Any


def best(result: dict[str, Any]) -> list[str]:
    """The best policy of each seed beside the final one."""
    lines: list[str] = []
    rows = [(r["seed"], r["best"]) for r in result["per_seed"]]
    if any(b is None for _, b in rows):
        lines.append("no best policies in this run directory (written by an older nsjax)")
        return lines
    succ = "eval_success" in rows[0][1]
    maze = "path" in rows[0][1]
    head = f"{'seed':>4}  {'best it':>7}  {'best ret':>9}  {'final ret':>9}"
    head += f"  {'best/final at goal':>18}" if succ else ""
    head += f"  {'best/final path':>15}" if maze else ""
    lines.append(head)
    yn = lambda v: "yes" if v > 0 else "no"
    for s, b in rows:
        line = (
            f"{s:>4}  {b['iteration']:>7}  {b['eval_return']:>9.2f}  {b['final_eval_return']:>9.2f}"
        )
        if succ:
            line += f"  {yn(b['eval_success']) + '/' + yn(b['final_eval_success']):>18}"
        if maze:
            line += f"  {b['path'] + '/' + b['final_path']:>15}"
        lines.append(line)
    if succ:
        n = len(rows)
        best_ok = sum(b["eval_success"] > 0 for _, b in rows)
        final_ok = sum(b["final_eval_success"] > 0 for _, b in rows)
        lines.append(
            f"the best policy reaches the goal in {best_ok} of {n} seeds, "
            f"the final one in {final_ok}"
        )
    return lines


def selection(result: dict[str, Any]) -> list[str]:
    """A ``--block`` or ``--mimic`` run against the chosen policies: per seed and policy the
    Frechet distance of its final and best trajectory to the nearest chosen one, and its path
    where the env classifies (``nsjax.analysis.selection``)."""
    lines: list[str] = []
    sel = result["selection"]
    for group, g in sel["groups"].items():
        flag = "--" + group  # --block, --mimic, --against
        paths = "" if g["paths"] is None else f", paths {' '.join(g['paths'])}"
        pols = ",".join("-" if p is None else str(p) for p in g["policies"])
        lines.append(f"{flag}: {g['run']} seed {g['seed']}, policies {pols}{paths}")
        lines.append(
            "  the Frechet distance of each policy's trajectory to the nearest chosen one's"
        )
        classify = g["paths"] is not None
        cols = [("seed", 4), ("policy", 6), ("Frechet final", 13), ("Frechet best", 12)]
        if classify:
            cols += [("final path", 10), ("best path", 9), ("a chosen path final/best", 24)]
        lines.append("  " + "  ".join(f"{n:>{w}}" for n, w in cols))
        yn = lambda v: "yes" if v else "no"
        for r in sel["per_seed"]:
            d = r[group]
            for p in range(len(d["final"])):
                vals = [r["seed"], p, f"{min(d['final'][p]):.2f}", f"{min(d['best'][p]):.2f}"]
                if classify:
                    both = f"{yn(d['final_in_chosen'][p])}/{yn(d['best_in_chosen'][p])}"
                    vals += [r["final_paths"][p], r["best_paths"][p], both]
                lines.append(
                    "  " + "  ".join(f"{v!s:>{w}}" for v, (_, w) in zip(vals, cols, strict=True))
                )
        a = sel["aggregate"][group]
        line = (
            f"  mean Frechet distance to the nearest chosen policy: final {a['final_min_mean']:.2f}"
            f", best {a['best_min_mean']:.2f} (over {a['policies']} policies)"
        )
        if a["final_in_chosen"] is not None:
            line += (
                f"; a chosen path: {a['final_in_chosen']} final, {a['best_in_chosen']} best of "
                f"{a['policies']}"
            )
        lines.append(line)
        if "dead_end_share" in g:
            shares = ", ".join(f"{v:.2f}" for v in g["dead_end_share"])
            lines.append(f"  share of steps in the dead end: the chosen {shares}")
    if "final_dead_end_share" in sel:
        lines.append(
            "share of steps in the dead end, the final policies (mean): "
            f"{sel['final_dead_end_share']:.2f}"
        )
    return lines


def rerun(rows: list[dict[str, Any]]) -> list[str]:
    """``--rerun``'s rows (``nsjax.analysis.evaluation.rerun``): each re-run actor's return
    beside the recorded one."""
    lines: list[str] = []
    moved = bool(rows) and "rerun_starts_return" in rows[0]
    head = f"{'seed':>4}  {'policy':>6}  {'iter':>5}  {'recorded':>10}  {'re-run':>10}  {'diff':>9}"
    if moved:  # --eval-start-noise: the moved starts' mean too
        head += f"  {'moved starts':>12}  {'re-run':>10}"
    lines.append(head)
    for r in rows:
        d = r["rerun_return"] - r["recorded_return"]
        line = (
            f"{r['seed']:>4}  {r['which']:>6}  {r['iteration']:>5}  {r['recorded_return']:>10.2f}"
            f"  {r['rerun_return']:>10.2f}  {d:>9.2g}"
        )
        if moved:
            line += f"  {r['recorded_starts_return']:>12.2f}  {r['rerun_starts_return']:>10.2f}"
        lines.append(line)
    return lines


def dead_end(result: dict[str, Any]) -> list[str]:
    """``--dead-end``'s rows (``nsjax.analysis.diagnostics.dead_end``)."""
    lines: list[str] = []
    lines.append(
        "the archive at the dead end (final actors' windows): x = position + velocity part, "
        "eq. 15 score of x / of the position part alone / of the windows elsewhere"
    )
    lines.append(
        f"{'seed':>4} {'pol':>3} {'at dead end':>13} {'x':>9} {'x pos':>9} {'x vel':>9} "
        f"{'mu':>8} {'sigma':>8} {'score':>6} {'pos only':>8} {'elsewhere':>9}"
    )
    for r in result["dead_end"]:
        lines.append(
            f"{r['seed']:>4} {r['policy']:>3} {r['dead_end_windows']:>6} of {r['windows']:>4} "
            f"{_fmt(r['x'], '.4f'):>9} {_fmt(r['x_position'], '.4f'):>9} "
            f"{_fmt(r['x_velocity'], '.4f'):>9} {_fmt(r['mu'], '.4f'):>8} "
            f"{_fmt(r['sigma'], '.4f'):>8} {_fmt(r['score']):>6} "
            f"{_fmt(r['score_position_only']):>8} {_fmt(r['score_elsewhere']):>9}"
        )
    return lines


def robust(result: dict[str, Any]) -> list[str]:
    """Each saved model's robust success rate, then the robust Table 12 counts."""
    lines: list[str] = []
    rb = result["aggregate"]["robust"]
    lines.append(
        f"robust success from {rb['starts']} starts moved by {rb['scale']:g} m ({rb['noise']}); "
        f"a model counts when at least {rb['level']:.0%} reach the goal"
    )
    for r in result["per_seed"]:
        cells = []
        for p, t in enumerate(r["robust_models"]):
            got = [f"{n} {m['path'][0]} {m['success']:.2f}" for n, m in t.items()]
            cells.append(f"p{p}: " + ", ".join(got))
        lines.append(f"  seed {r['seed']}: best {_fmt(r['robust_best'])}; " + "; ".join(cells))
    iv = result["aggregate"]["intervals"]
    if "robust_best" in iv:
        b = iv["robust_best"]
        lines.append(
            f"runs whose best actor succeeds robustly: {b['mean']:.2f} "
            f"[{b['low']:.2f}, {b['high']:.2f}] of {b['n']} (exact 95% interval)"
        )
    if "distinct_paths_robust" not in iv:  # an env without outcome classes: no path counts
        return lines
    lines.append(
        "distinct successful paths with robust success: final policies "
        f"{iv['distinct_paths_robust']['mean']:.2f} [{iv['distinct_paths_robust']['low']:.1f}, "
        f"{iv['distinct_paths_robust']['high']:.1f}], any saved model "
        f"{iv['distinct_paths_thesis_robust']['mean']:.2f} "
        f"[{iv['distinct_paths_thesis_robust']['low']:.1f}, "
        f"{iv['distinct_paths_thesis_robust']['high']:.1f}] (of 2; 95% bootstrap (BCa) intervals)"
    )
    return lines


def _fmt(v: Any, spec: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec) if isinstance(v, float) else str(v)


def table(result: dict[str, Any]) -> list[str]:
    """The rows of ``evaluation.evaluate``: one line per seed, then the means over seeds."""
    lines: list[str] = []
    seeds, agg = result["per_seed"], result["aggregate"]
    k = agg["snapshots"]
    what = "policy" if agg.get("compared") == "policies" else "snapshot"
    has_success = "runs_solved_train" in agg
    has_paths = "distinct_paths_mean" in agg  # an env with outcomes (the maze's paths)
    cols = _columns(k, what, has_success, has_paths)
    lines.append(
        f"{result['env']} / {result['novelty']}: {result['run_dir']}  "
        f"(Frechet threshold {result['threshold']})"
    )
    lines.append("  ".join(f"{name:>{w}}" for name, w in cols))
    for r in seeds:
        vals = _seed_row(r, has_success, has_paths)
        lines.append("  ".join(f"{v:>{w}}" for v, (_, w) in zip(vals, cols, strict=True)))
    line = _means_line(result, k, has_success)
    if "distinct_ik_configurations_mean" in agg:
        lines += _ik_configurations(seeds)
        line += f"; distinct IK configurations {agg['distinct_ik_configurations_mean']:.1f} of 8"
    if has_paths:
        line += _paths_line(agg, what)
    lines.append(line)
    if has_paths and "distinct_paths_thesis_mean" in agg:
        lines += thesis_paths(result)
    sm = result["summary"]
    if "steps_per_second" in sm:
        lines.append(
            f"training: {sm['steps_per_second']:,.0f} steps/s, compile "
            f"{sm.get('compile_seconds', math.nan):.1f} s"
        )
    return lines


def _columns(k: int, what: str, has_success: bool, has_paths: bool) -> list[tuple[str, int]]:
    """The per-seed table's ``(heading, width)``s."""
    cols = [("seed", 4), ("ret final", 10), ("ret best", 10)]
    if has_success:
        cols += [("succ final", 10), ("succ mean", 9), ("1st succ tr/ev", 14)]
    cols += [(f"uniq consec/{k}", 14), (f"uniq later/{k}", 14), (f"uniq all/{k}", 11)]
    if has_paths:
        cols += [(f"{what} paths L/R", 18), ("all evals L/R", 13)]
    return cols


def _seed_row(r: dict[str, Any], has_success: bool, has_paths: bool) -> list[str]:
    """One seed's cells, in ``_columns``'s order."""
    vals = [str(r["seed"]), _fmt(r["eval_return_final"]), _fmt(r["eval_return_best"])]
    if has_success:
        vals += [
            _fmt(r["eval_success_final"]),
            _fmt(r["success_rate"]),
            f"{_fmt(r['first_success_train'])}/{_fmt(r['first_success_eval'])}",
        ]
    vals += [str(r["unique_consecutive"]), str(r["unique_vs_later"]), str(r["unique_vs_all"])]
    if has_paths:
        p = r["snapshot_paths"]
        e = r["eval_paths"]
        vals += [
            f"{p.count('left')}/{p.count('right')} ({r['distinct_paths']} of 2)",
            f"{e['left']}/{e['right']} ({r['distinct_paths_over_training']} of 2)",
        ]
    return vals


def _means_line(result: dict[str, Any], k: int, has_success: bool) -> str:
    """The means over seeds: uniqueness, runs that reached the goal, coverage."""
    seeds, agg = result["per_seed"], result["aggregate"]
    line = (
        f"mean over {result['seeds']} seeds: unique consecutive "
        f"{agg['unique_consecutive_mean']:.1f}/{k}, unique vs later "
        f"{agg['unique_vs_later_mean']:.1f}/{k}, unique vs all "
        f"{agg['unique_vs_all_mean']:.1f}/{k}"
    )
    if has_success:
        line += (
            f"; goal reached in {agg['runs_solved_train']} of {result['seeds']} runs "
            f"(evaluation: {agg['runs_solved_eval']})"
        )
    if "coverage_grid" in agg:
        per = ", ".join(f"{r['coverage_trajectories']}/{r['coverage_end_points']}" for r in seeds)
        line += (
            f"; cells visited (evaluation trajectories / episode ends) {per}, means "
            f"{agg['coverage_trajectories_mean']:.1f} / {agg['coverage_end_points_mean']:.1f}"
        )
    return line


def _ik_configurations(seeds: list[dict[str, Any]]) -> list[str]:
    """One line per seed: its snapshots' IK configurations (the UR5's)."""
    lines: list[str] = []
    for r in seeds:
        cfgs = ["-" if c is None else str(c) for c in r["ik_configurations"]]
        line_s = (
            f"seed {r['seed']}: snapshots' IK configurations {' '.join(cfgs)} "
            f"({r['distinct_ik_configurations']} distinct of 8)"
        )
        if "ik_configurations_sampled" in r:
            line_s += (
                f"; with sampled actions {r['ik_configurations_sampled']} "
                f"({r['distinct_ik_configurations_sampled']} of 8)"
            )
        if "ik_configurations_models" in r:
            kept = " ".join(
                "/".join("-" if c is None else str(c) for c in pol)
                for pol in r["ik_configurations_models"]
            )
            line_s += (
                f"; the saved models' (best/fastest/last a policy) {kept} "
                f"({r['distinct_ik_configurations_models']} of 8)"
            )
        lines.append(line_s)
    return lines


def _paths_line(agg: dict[str, Any], what: str) -> str:
    """The distinct successful paths' means, to append to the means line."""
    line = (
        f"; distinct successful paths {agg['distinct_paths_mean']:.1f} of 2 among the "
        f"{'policies' if what == 'policy' else 'snapshots'}, "
        f"{agg['distinct_paths_over_training_mean']:.1f} of 2 among all "
        "iterations' evaluation episodes"
    )
    if what == "policy" and "distinct_paths_best_mean" in agg:
        line += f", {agg['distinct_paths_best_mean']:.1f} of 2 among the policies' best iterations"
    return line


def thesis_paths(result: dict[str, Any]) -> list[str]:
    """Table 12 counted four ways per seed, then each mean with its 95% bootstrap (BCa) interval
    over seeds: the final policies, each policy's best iteration, the thesis's way (any of each
    policy's final, best, fastest and last goal-reaching models took the path), and all
    evaluation episodes."""
    lines: list[str] = []
    names = (
        ("final", "distinct_paths"),
        ("best", "distinct_paths_best"),
        ("thesis", "distinct_paths_thesis"),
        ("all evals", "distinct_paths_over_training"),
    )
    w = 12
    lines.append(f"{'distinct successful paths':<26}" + "".join(f"{n:>{w}}" for n, _ in names))
    for r in result["per_seed"]:
        lines.append(
            f"{'  seed ' + str(r['seed']):<26}" + "".join(f"{r[k]:>{w}}" for _, k in names)
        )
    iv = result["aggregate"]["intervals"]
    lines.append(
        f"{'  mean over seeds':<26}" + "".join(f"{iv[k]['mean']:>{w}.2f}" for _, k in names)
    )
    cell = lambda d: f"[{d['low']:.1f}, {d['high']:.1f}]"
    lines.append(
        f"{'  95% bootstrap interval':<26}" + "".join(f"{cell(iv[k]):>{w}}" for _, k in names)
    )
    return lines
