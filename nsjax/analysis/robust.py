"""Robust success, beyond the thesis: a policy's success rate from perturbed starts (issue 20).

The thesis (and ``eval.py``'s counts of Table 12) call a policy successful when its one
deterministic evaluation episode reaches the goal: from one exact start, in one exact float
order. The Deceptive Maze's start has no noise (thesis section 4.4), so a policy that "reaches
the goal" may do so only from that point. ``robust_success`` re-runs a saved actor's
deterministic episode from ``n`` starts moved by a tenth of a millimetre (``scale = 1e-4`` m,
uniform in the square ``[-scale, scale]^2`` or Gaussian with standard deviation ``scale``) and
returns the fraction that reaches the goal. A policy succeeds *robustly* when at least half of
them do (``ROBUST_LEVEL``).

The starts are ``nsjax.starts.perturbed_starts``'s (the training's ``--eval-start-noise`` moves
its evaluation episodes' starts with the same code).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax

from nsjax.ppo import Networks, Params
from nsjax.rollout import rollout, summarize_episodes
from nsjax.starts import NOISES, perturbed_starts

#: a policy succeeds robustly when at least this fraction of the perturbed starts reaches the goal
ROBUST_LEVEL = 0.5
#: the perturbation of the start, metres (0.1 mm)
DEFAULT_SCALE = 1e-4


def robust_success(
    env: Any, nets: Networks, actors: Any, starts: Any, length: int, key: jax.Array
) -> jax.Array:
    """Each of M actors (stacked parameters ``[M, ...]``) runs one deterministic episode of at
    most ``length`` steps from every start of ``starts [n]``: ``success [M, n]`` (1.0 where the
    episode reached the goal). The actors run one after another (``lax.map``); jit at the top."""

    def one(actor):
        _, tr = rollout(env, nets, Params(actor, None), starts, starts, key, length, True)
        return summarize_episodes(tr).success

    return jax.lax.map(one, actors)


class RobustEpisodes(NamedTuple):
    """The episodes of ``robust_episodes``: M actors from n starts each."""

    success: jax.Array  # [M, n] 1.0 where the episode reached the goal
    xy: jax.Array  # [M, T, n, 2] the ball's positions (valid for the first ``length`` steps)
    length: jax.Array  # [M, n] steps until the episode ended


def robust_episodes(
    env: Any, nets: Networks, actors: Any, starts: Any, length: int, key: jax.Array
) -> RobustEpisodes:
    """``robust_success``'s episodes with their trajectories (``T = length``), so the path a
    model takes from the moved starts can be named (the env's ``classify``)."""

    def one(actor):
        _, tr = rollout(env, nets, Params(actor, None), starts, starts, key, length, True)
        ev = summarize_episodes(tr)
        return RobustEpisodes(success=ev.success, xy=tr.xy, length=ev.length)

    return jax.lax.map(one, actors)


__all__ = [
    "DEFAULT_SCALE",
    "NOISES",
    "ROBUST_LEVEL",
    "RobustEpisodes",
    "applies",
    "best_rate",
    "perturbed_starts",
    "robust_episodes",
    "robust_success",
]


def _robust_models(run) -> dict[str, tuple[Any, list[list[int]]]]:
    """The saved actors ``robust`` re-runs: name -> (actors ``[S, P, ...]``, their iterations
    ``[S][P]``, -1 where there is none). ``final``: each policy's last evaluated actor; with
    ``checkpoints/models`` each policy's ``best``, ``fastest`` and ``last`` goal-reaching one;
    without it (older runs) the run's best actor as its policy's ``best``."""
    import jax
    import numpy as np

    from nsjax.analysis.evaluation import read_summary
    from nsjax.driver import rundir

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


def robust_path(paths: list[str], outcomes: tuple[str, ...]) -> str:
    """The path most of a model's goal-reaching episodes from the moved starts took
    (``paths``: each start's outcome, the env's ``classify``; on a tie the first of the env's
    ``outcomes``), 'none' when none reached the goal."""
    counts = {p: paths.count(p) for p in outcomes}
    top = max(counts.values())
    return next(p for p in outcomes if counts[p] == top) if top else "none"


def counted_path(model: dict[str, Any]) -> str:
    """The path a robustly successful model counts for: its recorded one (the exact start's
    episode), or, where that names none (it missed the goal from the exact start), the one
    most of its episodes from the moved starts took (``robust_path``)."""
    return model["path"] if model["path"] != "none" else model["robust_path"]


def robust(run, result: dict[str, Any], n_starts: int, scale: float, noise: str) -> None:
    """Robust success (``nsjax.analysis.robust``) of every saved model of every policy, added
    to ``result``: per seed ``robust_models`` (per policy: name -> iteration, recorded path,
    the path most of its goal-reaching episodes from the moved starts took, success rate from
    ``n_starts`` perturbed starts) and the Table 12 counts with robust success,
    ``distinct_paths_robust`` (final policies) and ``distinct_paths_thesis_robust`` (any saved
    model of a policy), a model counting for ``counted_path``, where the env names its paths;
    ``robust_best`` (the rate of the seed's best actor, ``best_rate``) and ``robust_best_held``
    (1.0 when it succeeds robustly); means with bootstrap intervals and the rate of runs whose
    best actor succeeds robustly (exact) in the aggregate."""
    from nsjax.analysis import policy as policy_lib
    from nsjax.analysis import stats
    from nsjax.analysis.evaluation import read_summary
    from nsjax.driver import rundir

    cfg = run.config
    facts = policy_lib.run_facts(cfg)
    if not applies(facts):
        raise rundir.RunDirError(
            f"--robust takes a run of an env with a goal and a start it can move (the mazes); "
            f"{run.path} is {cfg.env}"
        )
    models = _robust_models(run)
    picks, actors = _picks(models, cfg.seeds, cfg.policies)
    rates, moved_paths = _from_moved_starts(cfg, facts, actors, n_starts, scale, noise)
    summ = read_summary(run).seeds
    ok = lambda m: m["success"] >= ROBUST_LEVEL
    for r in result["per_seed"]:
        table = _seed_models(run, facts, r["seed"], picks, rates, moved_paths)
        best_it = int(summ[r["seed"]].best_iteration) if r["seed"] < len(summ) else -1
        rate = best_rate(table, best_it)
        held = None if rate is None else float(rate >= ROBUST_LEVEL)
        r.update(robust_models=table, robust_best=rate, robust_best_held=held)
        if facts.outcomes:  # the Table 12 counts: the env names its paths
            finals = [counted_path(m["final"]) for m in table if ok(m["final"])]
            anys = [counted_path(m) for t in table for m in t.values() if ok(m)]
            r.update(
                distinct_paths_robust=policy_lib.distinct_outcomes(facts, finals),
                distinct_paths_thesis_robust=policy_lib.distinct_outcomes(facts, anys),
            )
    agg = result["aggregate"]
    agg["robust"] = {
        "starts": n_starts,
        "scale": scale,
        "noise": noise,
        "level": ROBUST_LEVEL,
        "models": sorted(models),
    }
    names = ("distinct_paths_robust", "distinct_paths_thesis_robust") if facts.outcomes else ()
    for name in names:
        agg.setdefault("intervals", {})[name] = stats.as_dict(
            stats.mean_ci([r[name] for r in result["per_seed"]])
        )
    held = [r["robust_best_held"] for r in result["per_seed"]]
    if any(h is not None for h in held):  # runs whose best actor succeeds robustly: a rate
        agg.setdefault("intervals", {})["robust_best"] = stats.as_dict(stats.rate_ci(held))


def applies(facts: Any) -> bool:
    """Whether ``robust`` can re-run an env's saved actors: it has a goal and a start that
    ``nsjax.starts`` may move (``envs.base.NSEnv``'s facts ``has_success``, ``start_noise``)."""
    return bool(facts.start_noise and facts.has_success)


def best_rate(table: list[dict[str, Any]], best_iteration: int) -> float | None:
    """The robust success rate of a seed's best actor (train.py's ``checkpoints/best``, the best
    over its policies at ``best_iteration`` of the whole run) from its ``robust_models``
    ``table`` (per policy: model name -> iteration, success, ...): the policy model saved at
    that iteration, None when no re-run model is it."""
    for t in table:
        for name in ("best", "final"):
            m = t.get(name)
            if m is not None and m["iteration"] == best_iteration:
                return m["success"]
    return None


def _picks(models: dict[str, tuple[Any, list[list[int]]]], n_s: int, n_p: int) -> tuple[list, Any]:
    """Every (seed, policy, model name, iteration) with an actor, and their actors stacked
    ``[M, ...]`` in that order."""
    import numpy as np

    picks = [
        (s, p, name, its[s][p])
        for name, (_, its) in models.items()
        for s in range(n_s)
        for p in range(n_p)
        if its[s][p] >= 0
    ]
    actors = jax.tree.map(
        lambda *xs: np.stack(xs),
        *[jax.tree.map(lambda x, s=s, p=p: x[s, p], models[n][0]) for s, p, n, _ in picks],
    )
    return picks, actors


def _from_moved_starts(
    cfg, facts: Any, actors: Any, n_starts: int, scale: float, noise: str
) -> tuple[Any, list[str]]:
    """The M actors' episodes from ``n_starts`` moved starts: (success rates ``[M]``, the path
    each takes from them, ``robust_path``)."""
    import numpy as np

    from nsjax import config as config_lib
    from nsjax import ppo
    from nsjax.analysis import policy as policy_lib

    env = policy_lib.run_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    length = config_lib.episode_length(cfg)
    key_starts, key_roll = jax.random.split(jax.random.key(0))

    @jax.jit
    def run_all(actors):
        starts = perturbed_starts(env, key_starts, n_starts, scale, noise)
        return robust_episodes(env, nets, actors, starts, length, key_roll)

    episodes = jax.device_get(run_all(actors))
    rates = np.asarray(episodes.success).mean(axis=1)  # [M]
    # the path each model takes from the moved starts (--best-by success may keep an actor
    # whose recorded episode, from the exact start, missed the goal)
    moved_paths = [
        robust_path(policy_lib.outcomes_of(facts, np.swapaxes(xy, 0, 1), lens), facts.outcomes)
        if facts.outcomes
        else "none"  # an env without outcome classes names no path
        for xy, lens in zip(episodes.xy, episodes.length, strict=True)
    ]
    return rates, moved_paths


def _seed_models(
    run, facts: Any, s: int, picks: list, rates: Any, moved_paths: list[str]
) -> list[dict[str, Any]]:
    """Seed ``s``'s ``robust_models``: per policy, model name -> iteration, recorded path,
    the path from the moved starts, success rate."""
    from nsjax.analysis import policy as policy_lib

    tr = run.trajectories
    paths = policy_lib.outcomes_of(facts, tr["eval_xy"][s], tr["eval_len"][s])
    table: list[dict[str, Any]] = [{} for _ in range(run.config.policies)]
    for (ps, p, name, it), rate, moved in zip(picks, rates, moved_paths, strict=True):
        if ps == s:
            table[p][name] = {
                "iteration": it,
                "path": paths[it],
                "robust_path": moved,
                "success": float(rate),
            }
    return table
