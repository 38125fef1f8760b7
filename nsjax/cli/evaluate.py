"""Evaluate a train.py run: ``python eval.py RUN_DIR [--threshold 2.5] [--gif] [--out DIR]``.

Parses the arguments, calls ``nsjax.analysis`` (``evaluation.evaluate`` for the rows,
``robust``, ``diagnostics.dead_end``, ``figures``) and prints one table row per seed (the text
of ``nsjax.analysis.text``); the rows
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
import sys
from pathlib import Path
from typing import Any

# figures first: it points MuJoCo's renderer at a headless backend
from nsjax.analysis import figures, text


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
        help="an env with a goal and a start it can move (the mazes): re-run each counted model "
        "(each policy's final, best, fastest and last goal-reaching actor, as saved) from N "
        "starts perturbed by --robust-scale and report its success rate, the run's best actor's "
        "and, where the env names its paths, the Table 12 counts with robust success (at least "
        "half the starts)",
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


def _print(lines: list[str]) -> None:
    for line in lines:
        print(line)


def print_table(result: dict[str, Any]) -> None:
    """One line per seed, then the means over seeds (``nsjax.analysis.text.table``)."""
    _print(text.table(result))


def print_dead_end(result: dict[str, Any]) -> None:
    """``--dead-end``'s rows (``nsjax.analysis.text.dead_end``)."""
    _print(text.dead_end(result))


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
        _print(text.best(result))
        if "selection" in result:  # a --block or --mimic run
            _print(text.selection(result))
        if ns.rerun:
            result["rerun"] = rerun(run)
            _print(text.rerun(result["rerun"]))
        if ns.robust:
            robust(run, result, ns.robust, ns.robust_scale, ns.robust_noise)
            _print(text.robust(result))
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
