"""Evaluate a train.py run: ``python eval.py RUN_DIR [--threshold 2.5] [--gif] [--out DIR]``.

A thin CLI over ``nsjax.analysis.metrics``, ``nsjax.analysis.frechet`` and ``nsjax.analysis.plots``
(thesis sections 5, 6.4
and 7.2): reads the run directory (``nsjax.rundir.load``), prints one table row per seed, and
writes ``eval.json`` and PNG figures into the run directory (or ``--out``):

* evaluation return, final and best; for the Deceptive Maze the evaluation success (final, mean
  over iterations) and the first iteration with a success (training envs / evaluation episodes);
* the intermediate policies' (snapshots') trajectories: Frechet distance matrix, unique ones by
  the consecutive rule (thesis Table 14; policy 1 counts by convention) and against all (Table
  13), threshold 2.5 by default; for a run of several policies (``--policies N``, thesis
  section 6) the same for the final trajectory of each policy instead (``compared:
  policies``; Tables 13 and 15 count ``unique_vs_all`` of N);
* Deceptive Maze: which corridor (left / right) each successful snapshot (or policy) took, and
  how many of the two paths the run found (Table 12: distinct successful paths among a run's
  policies: their final actors, and each policy's best-evaluated iteration);
* UR5: the IK configuration (one of 8, ``envs.ur5_kinematics.ik_configuration``) of each snapshot
  whose deterministic episode reached the target, and how many distinct ones each run found
  (Table 11).

Figures: ``learning_curves.png``, ``trajectories.png`` (snapshots over the walls, a panel per
seed), ``final_positions.png`` (where the training episodes ended), ``frechet.png`` (distance
matrices), ``coupling.png`` (seed 0's first against last snapshot, thesis figure 8). ``--gif``
renders each seed's final and best policy for MuJoCo envs (``final_seed<s>.gif``,
``best_seed<s>.gif``).

The best policy of each seed (the actor with the best deterministic evaluation return, kept by
the training step) is reported beside the final one: its iteration, return, success and, in the
Deceptive Maze, the path it takes; ``best_vs_final.png`` draws both trajectories. ``--rerun``
loads the saved best and last-evaluated actors from the checkpoints, re-runs their evaluation
episodes from the same starts, and prints the returns next to the recorded ones.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any


def _headless_gl() -> None:
    """Without a display, point MuJoCo's renderer at EGL, else OSMesa, whichever library is
    installed (MUJOCO_GL is read when mujoco is imported, so this runs first; a MUJOCO_GL
    already set is kept)."""
    import ctypes.util

    if os.environ.get("DISPLAY") or "MUJOCO_GL" in os.environ:
        return
    for backend, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            return


_headless_gl()

EVAL_JSON = "eval.json"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a finished train.py run directory")
    p.add_argument(
        "--threshold",
        type=float,
        default=2.5,
        help="Frechet distance above which two trajectories differ (unique trajectories; "
        "default 2.5)",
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
        "--out", default="", help="where eval.json and the figures go (default the run directory)"
    )
    return p.parse_args(argv)


def _clean(x: Any) -> Any:
    """JSON-safe: numpy to Python, NaN/inf to None."""
    import numpy as np

    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _has(a) -> bool:
    import numpy as np

    return bool(np.size(a)) and not bool(np.all(np.isnan(a)))


def read_summary(run) -> Any:
    """``run``'s summary.json as the typed ``nsjax.summary.Summary``; ``RunDirError`` with one
    line for a summary that does not fit the schema."""
    from nsjax import rundir
    from nsjax.summary import Summary

    try:
        return Summary.from_json(run.summary)
    except (KeyError, TypeError, ValueError) as e:
        raise rundir.RunDirError(
            f"{run.path / rundir.SUMMARY} does not fit summary.json's schema "
            f"({type(e).__name__}: {e}); train the run again"
        ) from None


def snapshot_distances(xy, lengths):
    """``[S, K, K]`` Frechet matrices of the ``[S, K, T, 2]`` snapshot trajectories."""
    import jax
    import numpy as np

    from nsjax.analysis import frechet

    return np.asarray(jax.jit(jax.vmap(frechet.pairwise))(xy, lengths), dtype=np.float64)


def evaluate(run, threshold: float = 2.5, ik_sampled: int = 0) -> dict[str, Any]:
    """Evaluate a loaded ``rundir.Run``: a dict for ``eval.json`` and ``print_table``.
    ``ik_sampled``: UR5 only, sampled-action episodes per snapshot besides the deterministic
    one whose IK configurations are counted too."""
    import numpy as np

    from nsjax import rundir
    from nsjax.analysis import metrics, stats

    cfg, tr, summary = run.config, run.trajectories, read_summary(run)
    s_count = cfg.seeds
    is_maze = cfg.env == "maze"
    ret = run.metric("eval_return")
    ev_succ = run.metric("eval_success")
    tr_succ = run.metric("success_rate")
    has_success = summary.has_success  # train.py records whether the env has a goal
    compared = "policies" if cfg.policies > 1 else "snapshots"
    prefix = "policy" if cfg.policies > 1 else "snapshot"
    if f"{prefix}_xy" not in tr:
        raise rundir.RunDirError(f"{run.path} has no {prefix}_xy: train it again")
    snap_iters = np.asarray(tr[f"{prefix}_iterations"], dtype=int)
    snap_xy = np.asarray(tr[f"{prefix}_xy"], dtype=np.float32)
    snap_len = np.asarray(tr[f"{prefix}_len"], dtype=np.int32)
    k = snap_xy.shape[1]
    dist = snapshot_distances(snap_xy, snap_len)
    snap_ret = metrics.at_iterations(ret, snap_iters)
    first_ev = metrics.first_success(ev_succ)
    first_tr = metrics.first_success(tr_succ)
    rate = metrics.success_rate(ev_succ)

    is_ur5 = cfg.env == "ur5"
    ik_configs, ik_envs = ur5_ik_configurations(run, ik_sampled) if is_ur5 else (None, None)
    seeds = []
    for s in range(s_count):
        cons = metrics.unique_consecutive_mask(dist[s], threshold)
        alls = metrics.unique_vs_all_mask(dist[s], threshold)
        row = {
            "seed": s,
            "eval_return_final": float(ret[s, -1]),
            "eval_return_best": float(np.nanmax(ret[s])) if _has(ret[s]) else math.nan,
            "snapshot_iterations": snap_iters,
            "snapshot_eval_return": snap_ret[s],
            "frechet": dist[s],
            "consecutive_distances": dist[s][np.arange(1, k), np.arange(k - 1)],
            "unique_consecutive": int(cons.sum()),
            "unique_consecutive_mask": cons,
            "unique_vs_all": int(alls.sum()),
            "unique_vs_all_mask": alls,
        }
        if has_success:
            row.update(
                eval_success_final=float(ev_succ[s, -1]),
                success_rate=float(rate[s]),
                first_success_eval=int(first_ev[s]) if first_ev[s] >= 0 else None,
                first_success_train=int(first_tr[s]) if first_tr[s] >= 0 else None,
            )
        row["best"] = _best_row(run, s, ret, ev_succ if has_success else None, is_maze)
        if is_maze:
            paths = metrics.maze_paths(snap_xy[s], snap_len[s])
            eval_paths = metrics.maze_paths(tr["eval_xy"][s], tr["eval_len"][s])
            row.update(
                snapshot_paths=paths,
                snapshot_success=[p != "none" for p in paths],
                distinct_paths=metrics.distinct_successful_paths(paths),
                eval_paths={p: eval_paths.count(p) for p in metrics.PATHS},
                distinct_paths_over_training=metrics.distinct_successful_paths(eval_paths),
            )
            # each policy's best-evaluated iteration (train.py's; older runs: none)
            best_its = summary.seeds[s].policy_best_iteration if s < len(summary.seeds) else []
            if best_its:
                best_paths = [eval_paths[i] for i in best_its]
                # the thesis's way: final, best, fastest and last goal-reaching model of each
                models = metrics.thesis_models(
                    eval_paths, tr["eval_len"][s], ev_succ[s], best_its, cfg.iterations
                )
                model_paths = metrics.thesis_model_paths(eval_paths, models)
                row.update(
                    policy_best_iterations=best_its,
                    policy_best_paths=best_paths,
                    distinct_paths_best=metrics.distinct_successful_paths(best_paths),
                    thesis_models=models,
                    thesis_model_paths=model_paths,
                    distinct_paths_thesis=metrics.distinct_successful_paths(model_paths),
                )
        if is_ur5:
            det = [int(c) if c >= 0 else None for c in ik_configs[s, :, 0]]
            row.update(
                ik_configurations=det,
                distinct_ik_configurations=len({c for c in det if c is not None}),
            )
            if ik_sampled:
                found = sorted({int(c) for c in ik_configs[s, :, 1:].ravel() if c >= 0})
                row.update(
                    ik_configurations_sampled=found,
                    distinct_ik_configurations_sampled=len(found),
                )
        seeds.append(row)

    agg: dict[str, Any] = {
        "snapshots": k,
        "compared": compared,
        "unique_consecutive_mean": float(np.mean([r["unique_consecutive"] for r in seeds])),
        "unique_vs_all_mean": float(np.mean([r["unique_vs_all"] for r in seeds])),
        "eval_return_final_mean": float(np.nanmean(ret[:, -1])) if _has(ret[:, -1]) else None,
    }
    if has_success:
        agg["runs_solved_train"] = metrics.runs_solved(tr_succ)
        agg["runs_solved_eval"] = metrics.runs_solved(ev_succ)
    if is_maze:
        agg["distinct_paths_mean"] = float(np.mean([r["distinct_paths"] for r in seeds]))
        agg["distinct_paths_over_training_mean"] = float(
            np.mean([r["distinct_paths_over_training"] for r in seeds])
        )
        if all("distinct_paths_best" in r for r in seeds):
            agg["distinct_paths_best_mean"] = float(
                np.mean([r["distinct_paths_best"] for r in seeds])
            )
            agg["distinct_paths_thesis_mean"] = float(
                np.mean([r["distinct_paths_thesis"] for r in seeds])
            )
        # each count's mean over seeds with its 95% bootstrap interval (docs/RESULTS.md)
        agg["intervals"] = {
            name: stats.as_dict(stats.bootstrap_mean([r[name] for r in seeds]))
            for name in (
                "distinct_paths",
                "distinct_paths_best",
                "distinct_paths_thesis",
                "distinct_paths_over_training",
            )
            if all(name in r for r in seeds)
        }
    if is_ur5:
        agg["ik_host_envs"] = ik_envs  # PyBullet clients the IK count used (at most IK_LANES)
        agg["distinct_ik_configurations_mean"] = float(
            np.mean([r["distinct_ik_configurations"] for r in seeds])
        )
        if ik_sampled:
            agg["distinct_ik_configurations_sampled_mean"] = float(
                np.mean([r["distinct_ik_configurations_sampled"] for r in seeds])
            )
    return {
        "run_dir": str(run.path),
        "env": cfg.env,
        "novelty": cfg.novelty,
        "seeds": s_count,
        "iterations": cfg.iterations,
        "policies": cfg.policies,
        "threshold": threshold,
        "per_seed": seeds,
        "aggregate": agg,
        "summary": {
            "steps_per_second": summary.steps_per_second,
            "compile_seconds": summary.compile_seconds,
        },
    }


def _best_row(run, s: int, ret, ev_succ, is_maze: bool) -> dict[str, Any] | None:
    """Seed ``s``'s best policy beside its final one (None for runs without a best policy)."""
    from nsjax import config as config_lib
    from nsjax.analysis import metrics

    seeds = read_summary(run).seeds
    if s >= len(seeds):
        return None
    # the run's last iteration (of its last policy), as the best one counts over the whole run
    it, last = int(seeds[s].best_iteration), config_lib.total_iterations(run.config) - 1
    tr = run.trajectories
    row: dict[str, Any] = {
        "iteration": it,
        "eval_return": float(seeds[s].best_eval_return),
        "final_eval_return": float(ret[s, last]),
    }
    if ev_succ is not None:
        row.update(eval_success=float(ev_succ[s, it]), final_eval_success=float(ev_succ[s, last]))
    if is_maze:
        row.update(
            path=metrics.maze_path(tr["eval_xy"][s, it], int(tr["eval_len"][s, it])),
            final_path=metrics.maze_path(tr["eval_xy"][s, last], int(tr["eval_len"][s, last])),
        )
    return row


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


def rerun(run) -> list[dict[str, Any]]:
    """Re-run the evaluation episodes of each seed's saved best actor and of its last-evaluated
    actor (the last snapshot) from the starts training drew, beside the recorded returns (with
    ``--eval-start-noise``: also from the moved starts, beside ``eval_starts_return``)."""
    import jax

    from nsjax import config as config_lib
    from nsjax import ppo, rollout, rundir, starts
    from nsjax.analysis import policy
    from nsjax.keys import iteration_key, seed_keys, step_keys

    cfg = run.config
    if cfg.policies > 1:
        raise rundir.RunDirError(
            f"--rerun takes a single-policy run; {run.path} trained {cfg.policies} policies"
        )
    env = _make_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    n, length = cfg.ppo.n_eval_episodes, config_lib.episode_length(cfg)
    evaluate = jax.jit(
        lambda actor, key: rollout.evaluate(env, nets, ppo.Params(actor, None), key, n, length)
    )
    noise = cfg.eval_start_noise

    @jax.jit
    def evaluate_moved(actor, key):  # the trainer's moved evaluation starts (nsjax.starts)
        start = starts.evaluation_starts(env, key, n, noise)
        tr = rollout.evaluate_transitions(env, nets, ppo.Params(actor, None), key, n, length, start)
        return rollout.summarize_episodes(tr)

    _, run_keys = seed_keys(cfg.seed, cfg.seeds)
    last = cfg.iterations - 1
    ret = run.metric("eval_return")
    actors = {
        "best": policy.load_actors(run.path, "best"),
        "last": policy.load_actors(run.path, last),
    }
    out, summary = [], read_summary(run)
    for s in range(cfg.seeds):
        best_it = int(summary.seeds[s].best_iteration)
        for which, it in (("best", best_it), ("last", last)):
            key = step_keys(iteration_key(run_keys[s], it)).eval
            actor = jax.tree.map(lambda x, s=s: x[s], actors[which])
            ev = evaluate(actor, key)
            row = {
                "seed": s,
                "which": which,
                "iteration": it,
                "recorded_return": float(ret[s, it]),
                "rerun_return": float(ev.ret.mean()),
                "rerun_success": float(ev.success.mean()),
            }
            if noise > 0:
                moved = evaluate_moved(actor, key)
                row.update(
                    recorded_starts_return=float(run.metric("eval_starts_return")[s, it]),
                    rerun_starts_return=float(moved.ret.mean()),
                    rerun_starts_success=float(moved.success.mean()),
                )
            out.append(row)
    return out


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


def _robust_models(run) -> dict[str, tuple[Any, list[list[int]]]]:
    """The saved actors ``robust`` re-runs: name -> (actors ``[S, P, ...]``, their iterations
    ``[S][P]``, -1 where there is none). ``final``: each policy's last evaluated actor; with
    ``checkpoints/models`` each policy's ``best``, ``fastest`` and ``last`` goal-reaching one;
    without it (older runs) the run's best actor as its policy's ``best``."""
    import jax
    import numpy as np

    from nsjax import rundir

    cfg, path = run.config, run.path
    n_s, n_p, n_it = cfg.seeds, cfg.policies, cfg.iterations
    summ = read_summary(run).seeds
    pol_its = [int(i) for i in run.trajectories.get("policy_iterations", [n_it - 1])]
    if n_p > 1:
        final = rundir.load_params(path, "policies")
    else:  # the last snapshot is the last evaluated actor (checkpoints/final is after its update)
        final = jax.tree.map(lambda x: x[:, -1:], rundir.load_params(path, "snapshots"))
    out = {"final": (final, [pol_its for _ in range(n_s)])}
    if (path / rundir.CHECKPOINTS / "models").exists():
        m = rundir.load_params(path, "models")
        for name, key in (
            ("best", "policy_best_iteration"),
            ("fastest", "policy_fastest_goal_iteration"),
            ("last", "policy_last_goal_iteration"),
        ):
            out[name] = (m[name], [[int(i) for i in getattr(summ[s], key)] for s in range(n_s)])
    elif (path / rundir.CHECKPOINTS / "best").exists():
        best = rundir.load_params(path, "best")  # [S, ...]
        its = [[-1] * n_p for _ in range(n_s)]
        for s in range(n_s):
            it = int(summ[s].best_iteration)
            its[s][it // n_it] = it
        out["best"] = (jax.tree.map(lambda x: np.repeat(x[:, None], n_p, axis=1), best), its)
    return out


def robust_path(paths: list[str]) -> str:
    """The path most of a model's goal-reaching episodes from the moved starts took
    (``paths``: each start's ``metrics.maze_path``; 'left' before 'right' on a tie), 'none'
    when none reached the goal."""
    from nsjax.analysis import metrics

    counts = {p: paths.count(p) for p in metrics.PATHS}
    top = max(counts.values())
    return next(p for p in metrics.PATHS if counts[p] == top) if top else "none"


def counted_path(model: dict[str, Any]) -> str:
    """The path a robustly successful model counts for: its recorded one (the exact start's
    episode), or, where that names none (it missed the goal from the exact start), the one
    most of its episodes from the moved starts took (``robust_path``)."""
    from nsjax.analysis import metrics

    return model["path"] if model["path"] in metrics.PATHS else model["robust_path"]


def robust(run, result: dict[str, Any], n_starts: int, scale: float, noise: str) -> None:
    """Robust success (``nsjax.analysis.robust``) of every saved model of every policy, added
    to ``result``: per seed ``robust_models`` (per policy: name -> iteration, recorded path,
    the path most of its goal-reaching episodes from the moved starts took, success rate from
    ``n_starts`` perturbed starts) and the Table 12 counts with robust success,
    ``distinct_paths_robust`` (final policies) and ``distinct_paths_thesis_robust`` (any saved
    model of a policy), a model counting for ``counted_path``; means with bootstrap intervals
    in the aggregate."""
    import jax
    import numpy as np

    from nsjax import config as config_lib
    from nsjax import ppo, rundir
    from nsjax.analysis import metrics, stats
    from nsjax.analysis import robust as robust_lib

    cfg = run.config
    if cfg.env != "maze":
        raise rundir.RunDirError(f"--robust takes a Deceptive Maze run; {run.path} is {cfg.env}")
    models = _robust_models(run)
    # every (seed, policy, model) with an actor, in one stacked batch
    picks = [
        (s, p, name, its[s][p])
        for name, (_, its) in models.items()
        for s in range(cfg.seeds)
        for p in range(cfg.policies)
        if its[s][p] >= 0
    ]
    actors = jax.tree.map(
        lambda *xs: np.stack(xs),
        *[jax.tree.map(lambda x, s=s, p=p: x[s, p], models[n][0]) for s, p, n, _ in picks],
    )
    env = _make_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    length = config_lib.episode_length(cfg)
    key_starts, key_roll = jax.random.split(jax.random.key(0))

    @jax.jit
    def run_all(actors):
        starts = robust_lib.perturbed_starts(env, key_starts, n_starts, scale, noise)
        return robust_lib.robust_episodes(env, nets, actors, starts, length, key_roll)

    episodes = jax.device_get(run_all(actors))
    rates = np.asarray(episodes.success).mean(axis=1)  # [M]
    # the path each model takes from the moved starts (--best-by success may keep an actor
    # whose recorded episode, from the exact start, missed the goal)
    moved_paths = [
        robust_path(metrics.maze_paths(np.swapaxes(xy, 0, 1), lens))
        for xy, lens in zip(episodes.xy, episodes.length, strict=True)
    ]
    level = robust_lib.ROBUST_LEVEL
    for r in result["per_seed"]:
        s = r["seed"]
        paths = metrics.maze_paths(run.trajectories["eval_xy"][s], run.trajectories["eval_len"][s])
        table: list[dict[str, Any]] = [{} for _ in range(cfg.policies)]
        for (ps, p, name, it), rate, moved in zip(picks, rates, moved_paths, strict=True):
            if ps == s:
                table[p][name] = {
                    "iteration": it,
                    "path": paths[it],
                    "robust_path": moved,
                    "success": float(rate),
                }
        ok = lambda m: m["success"] >= level
        finals = [counted_path(m["final"]) for m in table if ok(m["final"])]
        anys = [counted_path(m) for t in table for m in t.values() if ok(m)]
        r.update(
            robust_models=table,
            distinct_paths_robust=metrics.distinct_successful_paths(finals),
            distinct_paths_thesis_robust=metrics.distinct_successful_paths(anys),
        )
    agg = result["aggregate"]
    agg["robust"] = {
        "starts": n_starts,
        "scale": scale,
        "noise": noise,
        "level": level,
        "models": sorted(models),
    }
    for name in ("distinct_paths_robust", "distinct_paths_thesis_robust"):
        agg["intervals"][name] = stats.as_dict(
            stats.bootstrap_mean([r[name] for r in result["per_seed"]])
        )


def dead_end(run, result: dict[str, Any]) -> None:
    """The archive's view of the dead end (a diagnostic, issue 20), added to ``result`` as
    ``dead_end`` rows: for each seed and each policy p >= 1, its final actor's deterministic
    episode is re-run and cut into its windows (every step whose W latest states are of the
    episode); those whose W positions all lie in the dead end (``metrics.MAZE_DEAD_END``) are
    scored against the archive policy p trained with (AEs 0 .. p - 1): the lowest MSE x, its
    position (x, y) and velocity (vx, vy) parts (``archive.channel_errors``), and eq. 15's
    score of x with the mu and sigma of the policy's last rollout (metrics ``ae_mu``,
    ``ae_sigma``; pooled over envs), beside the score x_position alone would get (as if the
    velocities were reconstructed perfectly) and the mean score of the episode's other
    windows."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from nsjax import config as config_lib
    from nsjax import ppo, rundir
    from nsjax.analysis import metrics
    from nsjax.novelty import archive as ar
    from nsjax.rollout import first_episode, rollout

    cfg = run.config
    has_archive = (Path(run.path) / rundir.CHECKPOINTS / "archive").is_dir()
    if cfg.env != "maze" or not has_archive or cfg.policies < 2:
        raise rundir.RunDirError(
            f"--dead-end takes a Deceptive Maze run with an archive (--novelty ae or both, "
            f"--policies 2 or more); {run.path} is {cfg.env} / {cfg.novelty} with "
            f"{cfg.policies} policies"
        )
    archive = rundir.load_params(run.path, "archive")
    finals = rundir.load_params(run.path, "policies")
    env = _make_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    length = config_lib.episode_length(cfg)
    w, d = cfg.archive.window, env.observation_size
    kept = tuple(cfg.archive.archive_channels) or tuple(range(d))  # the AE's channels
    module = ar.make_module(w * len(kept), cfg.archive.archive_hidden)
    # position (x, y) and velocity (vx, vy) as indices into the kept channels; a group the
    # archive does not see (--archive-channels 0 1: the velocities) contributes 0
    groups = [tuple(i for i, c in enumerate(kept) if c in g) for g in ((0, 1), (2, 3))]
    key = jax.random.key(0)

    def windows_of(states, done):
        return ar.sliding_windows(
            jnp.zeros((w, 1, states.shape[-1])), jnp.zeros((1,), jnp.int32), states, done
        )[:2]

    @jax.jit
    def score(actor, params, count):
        start = jax.vmap(env.reset)(jax.random.split(key, 1))
        _, tr = rollout(env, nets, ppo.Params(actor, None), start, start, key, length, True)
        full, valid = windows_of(tr.next_obs, tr.done)  # all channels: the dead-end test
        seen, _ = windows_of(ar.select_channels(tr.next_obs, kept), tr.done)
        valid = valid[:, 0] & (first_episode(tr.done)[:, 0] > 0)
        x, seen_parts, _ = ar.channel_errors(
            module, params, count, seen[:, 0], [g for g in groups if g]
        )
        it = iter(seen_parts)
        parts = jnp.stack([next(it) if g else jnp.zeros_like(x) for g in groups])
        return full[:, 0].reshape(length, w, d), valid, x, parts

    mu_all, sigma_all = run.metric("ae_mu"), run.metric("ae_sigma")
    rows = []
    for s in range(cfg.seeds):
        params = jax.tree.map(lambda x, s=s: x[s], archive["params"])
        for p in range(1, cfg.policies):
            actor = jax.tree.map(lambda x, s=s, p=p: x[s, p], finals)
            win, valid, x, parts = (np.asarray(a) for a in score(actor, params, jnp.int32(p)))
            at = valid & metrics.in_dead_end(win[..., :2]).all(axis=1)
            last = (p + 1) * cfg.iterations - 1
            mu, sigma = float(mu_all[s, last]), float(sigma_all[s, last])
            f_n = lambda v, mu=mu, sigma=sigma: 2.0 / (1.0 + np.exp(-(v - mu) / (sigma + 1e-8))) - 1
            mean = lambda v, m: float(v[m].mean()) if m.any() else None
            rows.append(
                {
                    "seed": s,
                    "policy": p,
                    "windows": int(valid.sum()),
                    "dead_end_windows": int(at.sum()),
                    "x": mean(x, at),
                    "x_position": mean(parts[0], at),
                    "x_velocity": mean(parts[1], at),
                    "mu": mu,
                    "sigma": sigma,
                    "score": mean(f_n(x), at),
                    "score_position_only": mean(f_n(parts[0]), at),
                    "score_elsewhere": mean(f_n(x), valid & ~at),
                }
            )
    result["dead_end"] = rows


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
        f"{iv['distinct_paths_thesis_robust']['high']:.1f}] (of 2; 95% bootstrap intervals)"
    )


#: the most UR5 episodes ``ur5_ik_configurations`` steps at once (one PyBullet client each,
#: about 27 MB; Table 11's 400 snapshots x 9 episodes at once held 23 GB and met the OOM killer)
IK_LANES = 64


def ur5_ik_episodes(run, sampled: int = 0) -> tuple[Any, Any, Any, dict[str, int]]:
    """UR5: every snapshot's episodes, ``(next_obs [S, K, E, T, d], success [S, K, E, T],
    done [S, K, E, T], simulators)``: E = 1 + ``sampled``, episode 0 with the mean action (the
    UR5's reset is deterministic, so this is the snapshot's reach), episodes 1.. with sampled
    actions; ``simulators`` the env's ``simulator_counts``. The episodes run in passes of at
    most ``IK_LANES`` (a ``lax.scan``), each pass's envs released for the next, so the PyBullet
    clients stay within ``IK_LANES`` whatever the run's size; each episode depends on its
    snapshot and key alone, so the passes do not change a number."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from envs.hooks import release, simulator_counts
    from nsjax import config as config_lib
    from nsjax import ppo, rundir
    from nsjax.rollout import gaussian_act, unroll

    cfg = run.config
    env = _make_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    actors = rundir.load_params(run.path, "snapshots")  # leaves [seeds, snapshots, ...]
    length = config_lib.episode_length(cfg)
    n_eps = 1 + sampled
    scale = jnp.arange(n_eps) > 0  # [E]: episode 0 deterministic
    keys = jax.random.split(jax.random.key(cfg.seed), n_eps)
    s_count, k = jax.tree.leaves(actors)[0].shape[:2]
    n = s_count * k
    per_pass = max(1, min(IK_LANES // n_eps, n))  # snapshots per pass
    n_passes = -(-n // per_pass)
    pick = np.arange(n_passes * per_pass) % n  # the last pass padded with the first snapshots
    flat = jax.tree.map(lambda x: np.asarray(x).reshape((n,) + x.shape[2:]), actors)
    passes = jax.tree.map(lambda x: x[pick].reshape((n_passes, per_pass) + x.shape[1:]), flat)

    def episode(actor, key, noisy):
        key_reset, key_noise = jax.random.split(key)
        first = env.reset(key_reset)
        act = gaussian_act(nets, actor, noisy)
        final, tr = unroll(env, act, first, key_noise, length, reset_state=first, batched=False)
        return final, (tr.next_obs, tr.success, tr.done)

    def one_pass(carry, chunk):  # chunk: leaves [per_pass, ...]
        eps = jax.vmap(lambda a: jax.vmap(episode, (None, 0, 0))(a, keys, scale))
        final, out = eps(chunk)
        release(env, final)  # episodes that restarted are mid-episode: free them for the next
        return carry, out

    try:
        _, got = jax.jit(lambda p: jax.lax.scan(one_pass, None, p))(passes)
        obs, success, done = jax.device_get(got)  # [P, per_pass, E, T, ...]
        counts = simulator_counts(env) or {}
    finally:
        env.close()
    unpad = lambda x: x.reshape((n_passes * per_pass,) + x.shape[2:])[:n]
    obs, success, done = (
        unpad(x).reshape((s_count, k) + x.shape[2:]) for x in (obs, success, done)
    )
    return obs, success, done, counts


def ur5_ik_configurations(run, sampled: int = 0) -> tuple[Any, dict[str, int]]:
    """UR5: ``[seeds, snapshots, 1 + sampled]`` IK configurations (0..7; -1 where the episode
    did not reach the target) of the joint angles on the step each snapshot's episode
    (``ur5_ik_episodes``) reached the target, and the simulators used."""
    import numpy as np

    from envs.facts import UR5_JOINTS
    from envs.ur5_kinematics import ik_configuration

    obs, success, done, counts = ur5_ik_episodes(run, sampled)
    out = np.full(obs.shape[:3], -1, np.int32)
    for idx in np.ndindex(*obs.shape[:3]):
        end = int(np.argmax(done[idx] > 0))  # the first episode's last step
        if success[idx][end] > 0:
            out[idx] = ik_configuration(obs[idx][end, UR5_JOINTS])
    return out, counts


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
    is_maze = "distinct_paths_mean" in agg
    cols = [("seed", 4), ("ret final", 10), ("ret best", 10)]
    if has_success:
        cols += [("succ final", 10), ("succ mean", 9), ("1st succ tr/ev", 14)]
    cols += [(f"uniq consec/{k}", 14), (f"uniq all/{k}", 11)]
    if is_maze:
        cols += [(f"{what} paths L/R", 18), ("all evals L/R", 13)]
    print(
        f"{result['env']} / {result['novelty']}: {result['run_dir']}  "
        f"(Frechet threshold {result['threshold']})"
    )
    print("  ".join(f"{name:>{w}}" for name, w in cols))
    for r in seeds:
        vals = [str(r["seed"]), _fmt(r["eval_return_final"]), _fmt(r["eval_return_best"])]
        if has_success:
            vals += [
                _fmt(r["eval_success_final"]),
                _fmt(r["success_rate"]),
                f"{_fmt(r['first_success_train'])}/{_fmt(r['first_success_eval'])}",
            ]
        vals += [str(r["unique_consecutive"]), str(r["unique_vs_all"])]
        if is_maze:
            p = r["snapshot_paths"]
            e = r["eval_paths"]
            vals += [
                f"{p.count('left')}/{p.count('right')} ({r['distinct_paths']} of 2)",
                f"{e['left']}/{e['right']} ({r['distinct_paths_over_training']} of 2)",
            ]
        print("  ".join(f"{v:>{w}}" for v, (_, w) in zip(vals, cols, strict=True)))
    line = (
        f"mean over {result['seeds']} seeds: unique consecutive "
        f"{agg['unique_consecutive_mean']:.1f}/{k}, unique vs all "
        f"{agg['unique_vs_all_mean']:.1f}/{k}"
    )
    if has_success:
        line += (
            f"; goal reached in {agg['runs_solved_train']} of {result['seeds']} runs "
            f"(evaluation: {agg['runs_solved_eval']})"
        )
    if "distinct_ik_configurations_mean" in agg:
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
        line += f"; distinct IK configurations {agg['distinct_ik_configurations_mean']:.1f} of 8"
    if is_maze:
        line += (
            f"; distinct successful paths {agg['distinct_paths_mean']:.1f} of 2 among the "
            f"{'policies' if what == 'policy' else 'snapshots'}, "
            f"{agg['distinct_paths_over_training_mean']:.1f} of 2 among all "
            "iterations' evaluation episodes"
        )
        if what == "policy" and "distinct_paths_best_mean" in agg:
            line += (
                f", {agg['distinct_paths_best_mean']:.1f} of 2 among the policies' best iterations"
            )
    print(line)
    if is_maze and "distinct_paths_thesis_mean" in agg:
        print_thesis_paths(result)
    sm = result["summary"]
    if "steps_per_second" in sm:
        print(
            f"training: {sm['steps_per_second']:,.0f} steps/s, compile "
            f"{sm.get('compile_seconds', math.nan):.1f} s"
        )


def print_thesis_paths(result: dict[str, Any]) -> None:
    """Table 12 counted four ways per seed, then each mean with its 95% bootstrap interval over
    seeds: the final policies, each policy's best iteration, the thesis's way (any of each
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


def write_figures(run, result: dict[str, Any], out: Path) -> list[str]:
    """The PNG figures of a run (the walker's gait.png too); returns their file names."""
    import numpy as np

    from nsjax import config as config_lib
    from nsjax.analysis import frechet, plots

    cfg, tr = run.config, run.trajectories
    maze_map = plots.DECEPTIVE_MAZE if cfg.env == "maze" else None
    prefix = "policy" if cfg.policies > 1 else "snapshot"
    snap_iters = [int(i) for i in tr[f"{prefix}_iterations"]]
    if cfg.policies > 1:
        labels = [f"policy {n}" for n in range(len(snap_iters))]
    else:
        labels = [f"{n + 1}: it {i}" for n, i in enumerate(snap_iters)]
    per_seed = result["per_seed"]
    rule = "unique_vs_all" if cfg.policies > 1 else "unique_consecutive"
    titles = [
        f"seed {r['seed']}: {r[rule]}/{len(snap_iters)} unique ({rule.split('_', 1)[1]})"
        for r in per_seed
    ]
    written = []

    def save(name, fn, *a, **kw):
        fn(*a, path=out / name, **kw)
        written.append(name)

    keys = [k for k, _ in plots.CURVES]
    save("learning_curves.png", plots.plot_learning_curves, {k: run.metric(k) for k in keys})
    save(
        "trajectories.png",
        plots.plot_trajectories,
        tr[f"{prefix}_xy"],
        tr[f"{prefix}_len"],
        labels=labels,
        maze_map=maze_map,
        titles=titles,
    )
    save(
        "final_positions.png", plots.plot_final_positions, tr["rollout_final_xy"], maze_map=maze_map
    )
    dist = np.stack([np.asarray(r["frechet"]) for r in per_seed])
    save(
        "frechet.png",
        plots.plot_distance_matrix,
        dist,
        labels=[str(i) for i in snap_iters],
        threshold=result["threshold"],
    )
    if all(r["best"] is not None for r in per_seed):
        last = config_lib.total_iterations(cfg) - 1
        its = np.array([[last, r["best"]["iteration"]] for r in per_seed])
        rows = np.arange(len(per_seed))[:, None]
        save(
            "best_vs_final.png",
            plots.plot_trajectories,
            tr["eval_xy"][rows, its],
            tr["eval_len"][rows, its],
            labels=["final", "best"],
            maze_map=maze_map,
            titles=[
                f"seed {r['seed']}: best at iteration {r['best']['iteration']}" for r in per_seed
            ],
        )
    xy, ln = tr[f"{prefix}_xy"][0], tr[f"{prefix}_len"][0]
    last = len(snap_iters) - 1
    ca = frechet.coupling_matrix(xy[0], xy[last], ln[0], ln[last])
    save(
        "coupling.png",
        plots.plot_coupling,
        ca,
        title=f"seed 0: {prefix} at iteration {snap_iters[0]} vs {snap_iters[last]}",
        labels=(f"iteration {snap_iters[0]}", f"iteration {snap_iters[last]}"),
    )
    if cfg.env == "walker":  # the final policies' gaits (eval.py and the reproduction suite)
        written += write_gaits(run, out)
    return written


def _make_env(cfg):
    """The run's env (``nsjax.config.make_env``), host envs in this process."""
    from nsjax import config as config_lib

    return config_lib.make_env(cfg, workers=0)


def _gif_options(env, qpos) -> dict[str, Any]:
    """``render_gif``'s options for an episode of ``env``: about 200 frames at 50 fps; for an
    env whose qpos gives a planar position (the mazes' ``qpos_xy``), its trail and its goal."""
    import numpy as np

    opts: dict[str, Any] = {"fps": 50, "every": -(-len(qpos) // 200)}
    qpos_xy = getattr(env, "qpos_xy", None)
    if callable(qpos_xy):
        opts["trail"] = np.asarray(qpos_xy(np.asarray(qpos)))
        goal = getattr(env, "goal", None)
        if goal is not None:
            opts["goal"] = tuple(float(v) for v in goal)
    return opts


def write_gifs(run, out: Path) -> list[str]:
    """Render one deterministic episode of each seed's final policy (``final_seed<s>.gif``) and
    of its best one (``best_seed<s>.gif``, when the run kept one)."""
    import jax

    from nsjax import ppo, rollout, rundir
    from nsjax.analysis import plots, policy

    cfg = run.config
    env = _make_env(cfg)
    mj_model = getattr(env, "mj_model", None)
    if mj_model is None:
        print(f"note: {cfg.env} has no MuJoCo model to render; no GIFs", file=sys.stderr)
        return []
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    final = rundir.load_params(run.path, "final")
    written = []
    for s in range(cfg.seeds):
        pick = lambda x, s=s: x[s]
        params = ppo.Params(
            actor=jax.tree.map(pick, final["actor"]), critic=jax.tree.map(pick, final["critic"])
        )
        qpos = rollout.episode_qpos(env, nets, params, jax.random.key(cfg.seed + s))
        name = f"final_seed{s}.gif"
        plots.render_gif(mj_model, qpos, out / name, **_gif_options(env, qpos))
        written.append(name)
    if (run.path / rundir.CHECKPOINTS / "best").exists():
        best = policy.load_actors(run.path, "best")
        for s in range(cfg.seeds):
            params = ppo.Params(actor=jax.tree.map(lambda x, s=s: x[s], best), critic=None)
            qpos = rollout.episode_qpos(env, nets, params, jax.random.key(cfg.seed + s))
            name = f"best_seed{s}.gif"
            plots.render_gif(mj_model, qpos, out / name, **_gif_options(env, qpos))
            written.append(name)
    return written


def write_gaits(run, out: Path) -> list[str]:
    """Walker: one deterministic episode of each seed's final policy, its hull height and joint
    angles over time (``gait.png``)."""
    import jax
    import numpy as np

    from nsjax import config as config_lib
    from nsjax import ppo, rundir
    from nsjax.analysis import plots
    from nsjax.rollout import mean_act, unroll

    cfg = run.config
    env = _make_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    actors = rundir.load_params(run.path, "final")["actor"]  # leaves [seeds, ...]
    length = config_lib.episode_length(cfg)

    def episode(actor, key):
        first = env.reset(key)
        act = mean_act(nets, actor)  # a host env ends with its episode: restart from first
        _, tr = unroll(env, act, first, key, length, reset_state=first, batched=False)
        return tr.next_obs, tr.xy, tr.done

    keys = jax.vmap(lambda s: jax.random.key(cfg.seed + s))(np.arange(cfg.seeds))
    try:
        obs, xy, done = jax.device_get(jax.jit(jax.vmap(episode))(actors, keys))
    finally:
        env.close()
    ends = np.where(done.any(axis=1), np.argmax(done > 0, axis=1) + 1, length)
    titles = [
        f"seed {s}: {int(ends[s])} steps, x {xy[s, ends[s] - 1, 0]:.1f}" for s in range(len(ends))
    ]
    plots.plot_gait(xy[..., 1], obs, ends, titles, out / "gait.png")
    return ["gait.png"]


def write_json(result: dict[str, Any], out: Path) -> Path:
    """Write ``eval.json`` (NaN as null) into ``out``."""
    path = out / EVAL_JSON
    path.write_text(json.dumps(_clean(result), indent=1) + "\n")
    return path


def _checkpoints_read(path: Path, ns: argparse.Namespace) -> list[str]:
    """The checkpoints ``--gif`` and ``--rerun`` will restore (``best`` where the run has one)."""
    from nsjax import rundir

    best = ["best"] if (path / rundir.CHECKPOINTS / "best").exists() else []
    return (["final"] + best if ns.gif else []) + (best + ["snapshots"] if ns.rerun else [])


def main(argv: list[str] | None = None) -> int:
    ns = parse_args(argv)
    from nsjax import versions

    if versions.check():  # a release outside the tested range: one line, exit 2
        return 2
    from nsjax import rundir
    from nsjax.cli import exits

    try:
        run = rundir.load(ns.run_dir)
        for name in _checkpoints_read(run.path, ns):  # refused before anything is written
            rundir.load_params(run.path, name)
        out = Path(ns.out) if ns.out else run.path
        out.mkdir(parents=True, exist_ok=True)
        result = evaluate(run, ns.threshold, ns.ik_sampled)
        print_table(result)
        print_best(result)
        if ns.rerun:
            result["rerun"] = rerun(run)
            print_rerun(result["rerun"])
        if ns.robust:
            robust(run, result, ns.robust, ns.robust_scale, ns.robust_noise)
            print_robust(result)
        if ns.dead_end:
            dead_end(run, result)
            print_dead_end(result)
        result["figures"] = [] if ns.no_plots else write_figures(run, result, out)
        write_json(result, out)
        if ns.gif:
            result["figures"] += write_gifs(run, out)
            write_json(result, out)
    except Exception as e:  # RunDirError 2, RenderError 3 (nsjax.cli.exits); a bug raises
        return exits.report(e)
    print(f"wrote {out / EVAL_JSON} and {len(result['figures'])} figures to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
