"""The evaluation of one finished run: the rows ``eval.py`` prints and writes to ``eval.json``.

Thesis sections 5, 6.4 and 7.2, read off a run directory (``nsjax.driver.rundir.load``):

* evaluation return, final and best; for an env with a goal the evaluation success (final, mean
  over iterations) and the first iteration with a success (training envs / evaluation episodes);
* the intermediate policies' (snapshots') trajectories: Frechet distance matrix, unique ones by
  the consecutive rule (thesis Table 14; policy 1 counts by convention), against every later
  one (the thesis's commented-out all-pairs rule: a cluster counts once) and against all (Table
  13), threshold 2.5 by default, the three side by side; for a run of several policies
  (``--policies N``, thesis section 6) the same for the final trajectory of each policy instead
  (``compared: policies``; Tables 13 and 15 count of N);
* Deceptive Maze: which corridor (left / right) each successful snapshot (or policy) took, and
  how many of the two paths the run found (Table 12: distinct successful paths among a run's
  policies: their final actors, and each policy's best-evaluated iteration);
* UR5: the IK configuration (one of 8, ``nsjax.analysis.ur5_ik``) of each snapshot whose
  deterministic episode reached the target, and how many distinct ones each run found (Table 11);
* a ``--block`` or ``--mimic`` run (thesis section 9.3): each policy's Frechet distance to the
  chosen policies' trajectories and, where the env classifies, its outcome beside theirs
  (``nsjax.analysis.selection``, under ``selection``).

The best policy of each seed (the actor with the best deterministic evaluation return, kept by
the training step) is reported beside the final one. ``rerun`` loads the saved best and
last-evaluated actors from the checkpoints, re-runs their evaluation episodes from the same
starts, and returns the returns next to the recorded ones.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NamedTuple

EVAL_JSON = "eval.json"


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
    """``run``'s summary.json as the typed ``nsjax.driver.summary.Summary``; ``RunDirError``
    with one line for a summary that does not fit the schema."""
    from nsjax.driver import rundir
    from nsjax.driver.summary import Summary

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


def evaluate(
    run, threshold: float = 2.5, ik_sampled: int = 0, against: str = "", against_seed: int = 0
) -> dict[str, Any]:
    """Evaluate a loaded ``rundir.Run``: a dict for ``eval.json`` and
    ``nsjax.analysis.text.table``. ``ik_sampled``: an env with final configurations (the UR5),
    sampled-action episodes per snapshot besides the deterministic one whose configurations are
    counted too. ``against`` (``RUN[:POLICY,...]``, of seed ``against_seed``): the run's
    policies also measured against those policies of an earlier archive run
    (``nsjax.analysis.selection``)."""

    from nsjax.analysis import coverage
    from nsjax.analysis import policy as policy_lib
    from nsjax.analysis.selection import selection
    from nsjax.analysis.ur5_ik import ur5_ik_configurations

    cfg, tr, summary = run.config, run.trajectories, read_summary(run)
    facts = policy_lib.run_facts(cfg)  # the env's outcome classes and configurations
    has_success = summary.has_success  # train.py records whether the env has a goal
    snap = _compared(run)
    dist = snapshot_distances(snap.xy, snap.lengths)
    ret, ev_succ = run.metric("eval_return"), run.metric("eval_success")
    ik = ur5_ik_configurations(run, ik_sampled) if facts.configurations else (None, None, None)
    grid = facts.coverage_grid
    cover = coverage.run_coverage(tr, grid) if grid is not None else None
    seeds = []
    for s in range(cfg.seeds):
        row = _seed_row(run, s, snap, dist[s], threshold)
        if has_success:
            row.update(_success_row(run, s))
        row["best"] = _best_row(run, s, ret, ev_succ if has_success else None, facts)
        if facts.outcomes:
            row.update(_outcome_row(run, s, snap, facts, summary))
        if facts.configurations:
            row.update(
                _configuration_row(ik[0][s], ik_sampled, None if ik[2] is None else ik[2][s])
            )
        if cover is not None:
            for name, curve in cover.items():
                row[f"coverage_{name}"] = int(curve[s, -1])
                row[f"coverage_{name}_curve"] = curve[s]
        seeds.append(row)
    agg = _aggregate(run, seeds, snap, ret, ev_succ, has_success, facts, ik, ik_sampled, cover)
    # --block, --mimic, --against: against the chosen policies (else None)
    chosen = selection(run, against, against_seed)
    return {
        "run_dir": str(run.path),
        "env": cfg.env,
        "novelty": cfg.novelty,
        "seeds": cfg.seeds,
        "iterations": cfg.iterations,
        "policies": cfg.policies,
        "threshold": threshold,
        "per_seed": seeds,
        "aggregate": agg,
        "summary": {
            "steps_per_second": summary.steps_per_second,
            "compile_seconds": summary.compile_seconds,
        },
        **({} if chosen is None else {"selection": chosen}),
    }


class _Compared(NamedTuple):
    """The trajectories a run's uniqueness counts compare (its snapshots, or its policies)."""

    iterations: Any  # [K]
    xy: Any  # [S, K, T, 2]
    lengths: Any  # [S, K]


def _compared(run) -> _Compared:
    """The trajectories the uniqueness counts compare: the policies of a multi-policy run,
    else the snapshots."""
    import numpy as np

    from nsjax.driver import rundir

    tr = run.trajectories
    prefix = "policy" if run.config.policies > 1 else "snapshot"
    if f"{prefix}_xy" not in tr:
        raise rundir.RunDirError(f"{run.path} has no {prefix}_xy: train it again")
    return _Compared(
        iterations=np.asarray(tr[f"{prefix}_iterations"], dtype=int),
        xy=np.asarray(tr[f"{prefix}_xy"], dtype=np.float32),
        lengths=np.asarray(tr[f"{prefix}_len"], dtype=np.int32),
    )


def _aggregate(
    run, seeds, snap, ret, ev_succ, has_success: bool, facts, ik, ik_sampled: int, cover
) -> dict[str, Any]:
    """The means over seeds of ``evaluate``'s rows, the runs that reached the goal, the env's
    outcomes and configurations, coverage."""
    import numpy as np

    from nsjax.analysis import metrics

    compared = "policies" if run.config.policies > 1 else "snapshots"
    grid = facts.coverage_grid
    agg: dict[str, Any] = {
        "snapshots": snap.xy.shape[1],
        "compared": compared,
        "unique_consecutive_mean": float(np.mean([r["unique_consecutive"] for r in seeds])),
        "unique_vs_later_mean": float(np.mean([r["unique_vs_later"] for r in seeds])),
        "unique_vs_all_mean": float(np.mean([r["unique_vs_all"] for r in seeds])),
        "eval_return_final_mean": float(np.nanmean(ret[:, -1])) if _has(ret[:, -1]) else None,
    }
    if has_success:
        agg["runs_solved_train"] = metrics.runs_solved(run.metric("success_rate"))
        agg["runs_solved_eval"] = metrics.runs_solved(ev_succ)
    if facts.outcomes:
        agg.update(_outcome_aggregate(seeds))
    if facts.configurations:
        agg.update(_configuration_aggregate(seeds, ik[1], ik_sampled))
    if cover is not None:
        agg["coverage_grid"] = list(grid)
        for name in cover:
            agg[f"coverage_{name}_mean"] = float(np.mean([r[f"coverage_{name}"] for r in seeds]))
    return agg


def _seed_row(run, s: int, snap: _Compared, dist: Any, threshold: float) -> dict[str, Any]:
    """Seed ``s``'s returns and unique trajectories (``dist [K, K]``: its Frechet distances)."""
    import numpy as np

    from nsjax.analysis import metrics

    ret = run.metric("eval_return")
    k = snap.xy.shape[1]
    cons = metrics.unique_consecutive_mask(dist, threshold)
    later = metrics.unique_vs_later_mask(dist, threshold)
    alls = metrics.unique_vs_all_mask(dist, threshold)
    return {
        "seed": s,
        "eval_return_final": float(ret[s, -1]),
        "eval_return_best": float(np.nanmax(ret[s])) if _has(ret[s]) else math.nan,
        "snapshot_iterations": snap.iterations,
        "snapshot_eval_return": metrics.at_iterations(ret, snap.iterations)[s],
        "frechet": dist,
        "consecutive_distances": dist[np.arange(1, k), np.arange(k - 1)],
        "unique_consecutive": int(cons.sum()),
        "unique_consecutive_mask": cons,
        "unique_vs_later": int(later.sum()),
        "unique_vs_later_mask": later,
        "unique_vs_all": int(alls.sum()),
        "unique_vs_all_mask": alls,
    }


def _success_row(run, s: int) -> dict[str, Any]:
    """Seed ``s``'s success: final, over training, and its first iteration (eval and train)."""
    from nsjax.analysis import metrics

    ev_succ, tr_succ = run.metric("eval_success"), run.metric("success_rate")
    first_ev, first_tr = metrics.first_success(ev_succ), metrics.first_success(tr_succ)
    return {
        "eval_success_final": float(ev_succ[s, -1]),
        "success_rate": float(metrics.success_rate(ev_succ)[s]),
        "first_success_eval": int(first_ev[s]) if first_ev[s] >= 0 else None,
        "first_success_train": int(first_tr[s]) if first_tr[s] >= 0 else None,
    }


def _outcome_row(run, s: int, snap: _Compared, facts: Any, summary: Any) -> dict[str, Any]:
    """Seed ``s``'s outcomes (the env's ``classify``: the maze's paths, Table 12): of each
    snapshot or policy, over training, and of the models the thesis's code saved."""
    from nsjax.analysis import metrics
    from nsjax.analysis import policy as policy_lib

    cfg, tr = run.config, run.trajectories
    paths = policy_lib.outcomes_of(facts, snap.xy[s], snap.lengths[s])
    eval_paths = policy_lib.outcomes_of(facts, tr["eval_xy"][s], tr["eval_len"][s])
    row: dict[str, Any] = {
        "snapshot_paths": paths,
        "snapshot_success": [p != "none" for p in paths],
        "distinct_paths": policy_lib.distinct_outcomes(facts, paths),
        "eval_paths": {p: eval_paths.count(p) for p in facts.outcomes},
        "distinct_paths_over_training": policy_lib.distinct_outcomes(facts, eval_paths),
    }
    # each policy's best-evaluated iteration (train.py's; older runs: none)
    best_its = summary.seeds[s].policy_best_iteration if s < len(summary.seeds) else []
    if best_its:
        best_paths = [eval_paths[i] for i in best_its]
        # the thesis's way: final, best, fastest and last goal-reaching model of each
        ev_succ = run.metric("eval_success")
        models = metrics.thesis_models(
            eval_paths, tr["eval_len"][s], ev_succ[s], best_its, cfg.iterations
        )
        model_paths = metrics.thesis_model_paths(eval_paths, models)
        row.update(
            policy_best_iterations=best_its,
            policy_best_paths=best_paths,
            distinct_paths_best=policy_lib.distinct_outcomes(facts, best_paths),
            thesis_models=models,
            thesis_model_paths=model_paths,
            distinct_paths_thesis=policy_lib.distinct_outcomes(facts, model_paths),
        )
    return row


def _outcome_aggregate(seeds: list[dict[str, Any]]) -> dict[str, Any]:
    """The outcome counts' means over seeds, each with its 95% bootstrap (BCa) interval."""
    import numpy as np

    from nsjax.analysis import stats

    agg: dict[str, Any] = {
        "distinct_paths_mean": float(np.mean([r["distinct_paths"] for r in seeds])),
        "distinct_paths_over_training_mean": float(
            np.mean([r["distinct_paths_over_training"] for r in seeds])
        ),
    }
    if all("distinct_paths_best" in r for r in seeds):
        agg["distinct_paths_best_mean"] = float(np.mean([r["distinct_paths_best"] for r in seeds]))
        agg["distinct_paths_thesis_mean"] = float(
            np.mean([r["distinct_paths_thesis"] for r in seeds])
        )
    # each count's mean over seeds with its 95% bootstrap (BCa) interval (docs/RESULTS.md)
    agg["intervals"] = {
        name: stats.as_dict(stats.mean_ci([r[name] for r in seeds]))
        for name in (
            "distinct_paths",
            "distinct_paths_best",
            "distinct_paths_thesis",
            "distinct_paths_over_training",
        )
        if all(name in r for r in seeds)
    }
    return agg


def _configuration_row(configs: Any, ik_sampled: int, models: Any = None) -> dict[str, Any]:
    """A seed's final configurations (the UR5's IK, Table 11) from ``configs [K, 1 + sampled]``
    (-1: the episode did not reach the goal) and, where the run saved them, its policies'
    saved models' (``models [P, 3]``: best, fastest, last goal-reaching; the thesis's
    protocol: the configuration of each kept model's last pose)."""
    det = [int(c) if c >= 0 else None for c in configs[:, 0]]
    row: dict[str, Any] = {
        "ik_configurations": det,
        "distinct_ik_configurations": len({c for c in det if c is not None}),
    }
    if models is not None:
        per = [[int(c) if c >= 0 else None for c in pol] for pol in models]
        row.update(
            ik_configurations_models=per,
            distinct_ik_configurations_models=len({c for pol in per for c in pol if c is not None}),
        )
    if ik_sampled:
        found = sorted({int(c) for c in configs[:, 1:].ravel() if c >= 0})
        row.update(
            ik_configurations_sampled=found,
            distinct_ik_configurations_sampled=len(found),
        )
    return row


def _configuration_aggregate(seeds: list[dict[str, Any]], ik_envs: Any, ik_sampled: int) -> dict:
    """The configuration counts' means over seeds, and the simulators the count used."""
    import numpy as np

    agg: dict[str, Any] = {
        "ik_host_envs": ik_envs,  # PyBullet clients the IK count used (at most IK_LANES)
        "distinct_ik_configurations_mean": float(
            np.mean([r["distinct_ik_configurations"] for r in seeds])
        ),
    }
    if ik_sampled:
        agg["distinct_ik_configurations_sampled_mean"] = float(
            np.mean([r["distinct_ik_configurations_sampled"] for r in seeds])
        )
    if seeds and "distinct_ik_configurations_models" in seeds[0]:
        agg["distinct_ik_configurations_models_mean"] = float(
            np.mean([r["distinct_ik_configurations_models"] for r in seeds])
        )
    return agg


def _best_row(run, s: int, ret, ev_succ, facts: Any) -> dict[str, Any] | None:
    """Seed ``s``'s best policy beside its final one (None for runs without a best policy)."""
    from nsjax import config as config_lib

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
    if facts.outcomes:
        row.update(
            path=facts.classify(tr["eval_xy"][s, it], int(tr["eval_len"][s, it])),
            final_path=facts.classify(tr["eval_xy"][s, last], int(tr["eval_len"][s, last])),
        )
    return row


def rerun(run) -> list[dict[str, Any]]:
    """Re-run the evaluation episodes of each seed's saved best actor and of its last-evaluated
    actor (the last snapshot) from the starts training drew, beside the recorded returns (with
    ``--eval-start-noise``: also from the moved starts, beside ``eval_starts_return``)."""
    import jax

    from nsjax.analysis import policy as policy_lib
    from nsjax.driver import rundir
    from nsjax.keys import iteration_key, seed_keys, step_keys

    cfg = run.config
    if cfg.policies > 1:
        raise rundir.RunDirError(
            f"--rerun takes a single-policy run; {run.path} trained {cfg.policies} policies"
        )
    evaluate, evaluate_moved = _evaluators(cfg)
    noise = cfg.eval_start_noise
    _, run_keys = seed_keys(cfg.seed, cfg.seeds)
    last = cfg.iterations - 1
    ret = run.metric("eval_return")
    actors = {
        "best": policy_lib.load_actors(run.path, "best"),
        "last": policy_lib.load_actors(run.path, last),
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


def _evaluators(cfg) -> tuple[Any, Any]:
    """``(evaluate, evaluate_moved)``, jitted, ``(actor, key) -> the summarised evaluation
    episodes``: from the starts training drew, and from the trainer's moved starts
    (``nsjax.starts``)."""
    import jax

    from nsjax import config as config_lib
    from nsjax import ppo, rollout, starts
    from nsjax.analysis import policy as policy_lib

    env = policy_lib.run_env(cfg)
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

    return evaluate, evaluate_moved


def write_json(result: dict[str, Any], out: Path) -> Path:
    """Write ``eval.json`` (NaN as null) into ``out``."""
    path = out / EVAL_JSON
    path.write_text(json.dumps(_clean(result), indent=1) + "\n")
    return path
