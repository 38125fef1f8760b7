"""Evaluate a train.py run: ``python eval.py RUN_DIR [--threshold 2.5] [--gif] [--out DIR]``.

Parses the arguments, calls ``nsjax.analysis`` (``evaluation.evaluate`` for the rows,
``robust``, ``diagnostics.dead_end``, ``figures``) and prints one table row per seed; the rows
go to ``eval.json`` and the PNG figures into the run directory (or ``--out``) (thesis sections
5, 6.4 and 7.2).

The rows (``nsjax.analysis.evaluation``'s docstring lists them): returns, unique trajectories,
success, and the env's outcomes (the maze's paths) and configurations (the UR5's IK).

Figures: ``learning_curves.png``, ``trajectories.png`` (snapshots over the walls, a panel per
seed), ``final_positions.png`` (where the training episodes ended), ``frechet.png`` (distance
matrices), ``coupling.png`` (seed 0's first against last snapshot, thesis figure 8). ``--gif``
renders each seed's final and best policy for MuJoCo envs (``final_seed<s>.gif``,
``best_seed<s>.gif``).

A ``--block`` or ``--mimic`` run (docs/SELECTION.md) gets the Frechet distance of each policy's
final and best trajectory to the nearest chosen policy's, and its path beside theirs in the
Deceptive Maze (``nsjax.analysis.selection``).

The best policy of each seed (the actor with the best deterministic evaluation return, kept by
the training step) is reported beside the final one: its iteration, return, success and, in the
Deceptive Maze, the path it takes; ``best_vs_final.png`` draws both trajectories. ``--rerun``
loads the saved best and last-evaluated actors from the checkpoints, re-runs their evaluation
episodes from the same starts, and prints the returns next to the recorded ones.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from nsjax.analysis import figures  # first: it points MuJoCo's renderer at a headless backend


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a finished train.py run directory")
    p.add_argument(
        "--threshold",
        type=float,
        default=2.5,
        help="Frechet distance, in the behaviour's units (metres in the mazes), above which two "
        "trajectories differ (unique trajectories, thesis Tables 13-15; default 2.5)",
    )
    p.add_argument(
        "--gif", action="store_true", help="render each seed's final and best policy (MuJoCo)"
    )
    p.add_argument(
        "--rerun",
        action="store_true",
        help="re-run the saved best and last-evaluated actors' evaluation episodes and print "
        "their returns next to the recorded ones",
    )
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--ik-sampled",
        type=int,
        default=0,
        help="ur5: also count the IK configurations of this many sampled-action episodes per "
        "snapshot",
    )
    p.add_argument(
        "--robust",
        type=int,
        default=0,
        metavar="N",
        help="maze: re-run each counted model (each policy's final, best, fastest and last "
        "goal-reaching actor, as saved) from N starts perturbed by --robust-scale and report its "
        "success rate and the Table 12 counts with robust success (at least half the starts)",
    )
    p.add_argument(
        "--robust-scale",
        type=float,
        default=1e-4,
        help="--robust: how far the start moves, metres (default 1e-4: 0.1 mm)",
    )
    p.add_argument(
        "--robust-noise",
        choices=("uniform", "gaussian"),
        default="uniform",
        help="--robust: uniform in [-scale, scale]^2 or Gaussian with sd scale (default uniform)",
    )
    p.add_argument(
        "--dead-end",
        action="store_true",
        help="maze, ae/both: re-run each later policy's final actor and split the archive's error "
        "of its windows at the dead end into position and velocity channels, with the eq. 15 "
        "score they get",
    )
    p.add_argument(
        "--against",
        default="",
        metavar="RUN[:POLICY,...]",
        help="also measure each policy against these policies of an earlier --novelty ae or "
        "both run (as --block names them): Frechet distances and, in the maze, paths, so an "
        "unblocked or fitness-only run is compared with a --block or --mimic one",
    )
    p.add_argument(
        "--against-seed",
        type=int,
        default=0,
        help="--against: the seed of RUN whose policies are taken (default 0)",
    )
    p.add_argument(
        "--out", default="", help="where eval.json and the figures go (default the run directory)"
    )
    return p.parse_args(argv)


def print_best(result: dict[str, Any]) -> None:
    """The best policy of each seed beside the final one."""
    rows = [(r["seed"], r["best"]) for r in result["per_seed"]]
    if any(b is None for _, b in rows):
        print("no best policies in this run directory (written by an older nsjax)")
        return
    succ = "eval_success" in rows[0][1]
    maze = "path" in rows[0][1]
    head = f"{'seed':>4}  {'best it':>7}  {'best ret':>9}  {'final ret':>9}"
    head += f"  {'best/final at goal':>18}" if succ else ""
    head += f"  {'best/final path':>15}" if maze else ""
    print(head)
    yn = lambda v: "yes" if v > 0 else "no"
    for s, b in rows:
        line = (
            f"{s:>4}  {b['iteration']:>7}  {b['eval_return']:>9.2f}  {b['final_eval_return']:>9.2f}"
        )
        if succ:
            line += f"  {yn(b['eval_success']) + '/' + yn(b['final_eval_success']):>18}"
        if maze:
            line += f"  {b['path'] + '/' + b['final_path']:>15}"
        print(line)
    if succ:
        n = len(rows)
        best_ok = sum(b["eval_success"] > 0 for _, b in rows)
        final_ok = sum(b["final_eval_success"] > 0 for _, b in rows)
        print(
            f"the best policy reaches the goal in {best_ok} of {n} seeds, "
            f"the final one in {final_ok}"
        )


def print_selection(result: dict[str, Any]) -> None:
    """A ``--block`` or ``--mimic`` run against the chosen policies: per seed and policy the
    Frechet distance of its final and best trajectory to the nearest chosen one, and its path
    where the env classifies (``nsjax.analysis.selection``)."""
    sel = result["selection"]
    for group, g in sel["groups"].items():
        flag = "--" + group  # --block, --mimic, --against
        paths = "" if g["paths"] is None else f", paths {' '.join(g['paths'])}"
        pols = ",".join("-" if p is None else str(p) for p in g["policies"])
        print(f"{flag}: {g['run']} seed {g['seed']}, policies {pols}{paths}")
        print("  the Frechet distance of each policy's trajectory to the nearest chosen one's")
        classify = g["paths"] is not None
        cols = [("seed", 4), ("policy", 6), ("Frechet final", 13), ("Frechet best", 12)]
        if classify:
            cols += [("final path", 10), ("best path", 9), ("a chosen path final/best", 24)]
        print("  " + "  ".join(f"{n:>{w}}" for n, w in cols))
        yn = lambda v: "yes" if v else "no"
        for r in sel["per_seed"]:
            d = r[group]
            for p in range(len(d["final"])):
                vals = [r["seed"], p, f"{min(d['final'][p]):.2f}", f"{min(d['best'][p]):.2f}"]
                if classify:
                    both = f"{yn(d['final_in_chosen'][p])}/{yn(d['best_in_chosen'][p])}"
                    vals += [r["final_paths"][p], r["best_paths"][p], both]
                print("  " + "  ".join(f"{v!s:>{w}}" for v, (_, w) in zip(vals, cols, strict=True)))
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
        print(line)


def print_rerun(rows: list[dict[str, Any]]) -> None:
    moved = bool(rows) and "rerun_starts_return" in rows[0]
    head = f"{'seed':>4}  {'policy':>6}  {'iter':>5}  {'recorded':>10}  {'re-run':>10}  {'diff':>9}"
    if moved:  # --eval-start-noise: the moved starts' mean too
        head += f"  {'moved starts':>12}  {'re-run':>10}"
    print(head)
    for r in rows:
        d = r["rerun_return"] - r["recorded_return"]
        line = (
            f"{r['seed']:>4}  {r['which']:>6}  {r['iteration']:>5}  {r['recorded_return']:>10.2f}"
            f"  {r['rerun_return']:>10.2f}  {d:>9.2g}"
        )
        if moved:
            line += f"  {r['recorded_starts_return']:>12.2f}  {r['rerun_starts_return']:>10.2f}"
        print(line)


def print_dead_end(result: dict[str, Any]) -> None:
    print(
        "the archive at the dead end (final actors' windows): x = position + velocity part, "
        "eq. 15 score of x / of the position part alone / of the windows elsewhere"
    )
    print(
        f"{'seed':>4} {'pol':>3} {'at dead end':>13} {'x':>9} {'x pos':>9} {'x vel':>9} "
        f"{'mu':>8} {'sigma':>8} {'score':>6} {'pos only':>8} {'elsewhere':>9}"
    )
    for r in result["dead_end"]:
        print(
            f"{r['seed']:>4} {r['policy']:>3} {r['dead_end_windows']:>6} of {r['windows']:>4} "
            f"{_fmt(r['x'], '.4f'):>9} {_fmt(r['x_position'], '.4f'):>9} "
            f"{_fmt(r['x_velocity'], '.4f'):>9} {_fmt(r['mu'], '.4f'):>8} "
            f"{_fmt(r['sigma'], '.4f'):>8} {_fmt(r['score']):>6} "
            f"{_fmt(r['score_position_only']):>8} {_fmt(r['score_elsewhere']):>9}"
        )


def print_robust(result: dict[str, Any]) -> None:
    """Each saved model's robust success rate, then the robust Table 12 counts."""
    rb = result["aggregate"]["robust"]
    print(
        f"robust success from {rb['starts']} starts moved by {rb['scale']:g} m ({rb['noise']}); "
        f"a model counts when at least {rb['level']:.0%} reach the goal"
    )
    for r in result["per_seed"]:
        cells = []
        for p, t in enumerate(r["robust_models"]):
            got = [f"{n} {m['path'][0]} {m['success']:.2f}" for n, m in t.items()]
            cells.append(f"p{p}: " + ", ".join(got))
        print(f"  seed {r['seed']}: " + "; ".join(cells))
    iv = result["aggregate"]["intervals"]
    print(
        "distinct successful paths with robust success: final policies "
        f"{iv['distinct_paths_robust']['mean']:.2f} [{iv['distinct_paths_robust']['low']:.1f}, "
        f"{iv['distinct_paths_robust']['high']:.1f}], any saved model "
        f"{iv['distinct_paths_thesis_robust']['mean']:.2f} "
        f"[{iv['distinct_paths_thesis_robust']['low']:.1f}, "
        f"{iv['distinct_paths_thesis_robust']['high']:.1f}] (of 2; 95% bootstrap (BCa) intervals)"
    )


def _fmt(v: Any, spec: str = ".2f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec) if isinstance(v, float) else str(v)


def print_table(result: dict[str, Any]) -> None:
    """One line per seed, then the means over seeds."""
    seeds, agg = result["per_seed"], result["aggregate"]
    k = agg["snapshots"]
    what = "policy" if agg.get("compared") == "policies" else "snapshot"
    has_success = "runs_solved_train" in agg
    has_paths = "distinct_paths_mean" in agg  # an env with outcomes (the maze's paths)
    cols = _columns(k, what, has_success, has_paths)
    print(
        f"{result['env']} / {result['novelty']}: {result['run_dir']}  "
        f"(Frechet threshold {result['threshold']})"
    )
    print("  ".join(f"{name:>{w}}" for name, w in cols))
    for r in seeds:
        vals = _seed_row(r, has_success, has_paths)
        print("  ".join(f"{v:>{w}}" for v, (_, w) in zip(vals, cols, strict=True)))
    line = _means_line(result, k, has_success)
    if "distinct_ik_configurations_mean" in agg:
        _print_ik_configurations(seeds)
        line += f"; distinct IK configurations {agg['distinct_ik_configurations_mean']:.1f} of 8"
    if has_paths:
        line += _paths_line(agg, what)
    print(line)
    if has_paths and "distinct_paths_thesis_mean" in agg:
        print_thesis_paths(result)
    sm = result["summary"]
    if "steps_per_second" in sm:
        print(
            f"training: {sm['steps_per_second']:,.0f} steps/s, compile "
            f"{sm.get('compile_seconds', math.nan):.1f} s"
        )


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


def _print_ik_configurations(seeds: list[dict[str, Any]]) -> None:
    """One line per seed: its snapshots' IK configurations (the UR5's)."""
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
        print(line_s)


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


def print_thesis_paths(result: dict[str, Any]) -> None:
    """Table 12 counted four ways per seed, then each mean with its 95% bootstrap (BCa) interval
    over seeds: the final policies, each policy's best iteration, the thesis's way (any of each
    policy's final, best, fastest and last goal-reaching models took the path), and all
    evaluation episodes."""
    names = (
        ("final", "distinct_paths"),
        ("best", "distinct_paths_best"),
        ("thesis", "distinct_paths_thesis"),
        ("all evals", "distinct_paths_over_training"),
    )
    w = 12
    print(f"{'distinct successful paths':<26}" + "".join(f"{n:>{w}}" for n, _ in names))
    for r in result["per_seed"]:
        print(f"{'  seed ' + str(r['seed']):<26}" + "".join(f"{r[k]:>{w}}" for _, k in names))
    iv = result["aggregate"]["intervals"]
    print(f"{'  mean over seeds':<26}" + "".join(f"{iv[k]['mean']:>{w}.2f}" for _, k in names))
    cell = lambda d: f"[{d['low']:.1f}, {d['high']:.1f}]"
    print(f"{'  95% bootstrap interval':<26}" + "".join(f"{cell(iv[k]):>{w}}" for _, k in names))


def _checkpoints_read(path: Path, ns: argparse.Namespace) -> list[str]:
    """The checkpoints ``--gif`` and ``--rerun`` will restore (``best`` where the run has one)."""
    from nsjax.driver import rundir

    best = ["best"] if (path / rundir.CHECKPOINTS / "best").exists() else []
    return (["final"] + best if ns.gif else []) + (best + ["snapshots"] if ns.rerun else [])


def main(argv: list[str] | None = None) -> int:
    ns = parse_args(argv)
    from nsjax import versions

    if versions.check():  # a release outside the tested range: one line, exit 2
        return 2
    from nsjax.analysis.diagnostics import dead_end
    from nsjax.analysis.evaluation import EVAL_JSON, evaluate, rerun, write_json
    from nsjax.analysis.robust import robust
    from nsjax.cli import exits
    from nsjax.driver import rundir

    try:
        run = rundir.load(ns.run_dir)
        for name in _checkpoints_read(run.path, ns):  # refused before anything is written
            rundir.load_params(run.path, name)
        out = Path(ns.out) if ns.out else run.path
        out.mkdir(parents=True, exist_ok=True)
        result = evaluate(run, ns.threshold, ns.ik_sampled, ns.against, ns.against_seed)
        print_table(result)
        print_best(result)
        if "selection" in result:  # a --block or --mimic run
            print_selection(result)
        if ns.rerun:
            result["rerun"] = rerun(run)
            print_rerun(result["rerun"])
        if ns.robust:
            robust(run, result, ns.robust, ns.robust_scale, ns.robust_noise)
            print_robust(result)
        if ns.dead_end:
            dead_end(run, result)
            print_dead_end(result)
        result["figures"] = [] if ns.no_plots else figures.write_figures(run, result, out)
        write_json(result, out)
        if ns.gif:
            result["figures"] += figures.write_gifs(run, out)
            write_json(result, out)
    except Exception as e:  # RunDirError 2, RenderError 3 (nsjax.cli.exits); a bug raises
        return exits.report(e)
    print(f"wrote {out / EVAL_JSON} and {len(result['figures'])} figures to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
