"""Table 12 and the dead-end diagnostic of an unfinished multi-policy maze run (issue 20).

``eval.py`` reads finished runs only (summary.json is written last). A run stopped early still
has its newest training checkpoint (``checkpoints/train``): the record of every iteration so
far (evaluation trajectories, metrics) and the train state (the archive), and each finished
policy's last evaluated actor. This script counts the distinct successful paths of the finished
policies four ways (final, best, the thesis's models, all evaluations; ``eval.py``'s counts,
each with a 95% bootstrap interval over seeds), prints each policy's alpha range, and runs
``eval.py --dead-end``'s diagnostic on the finished policies' final actors.

    python benchmarks/unfinished_run.py RUN_DIR [--robust N]

``--robust N``: also the success rate of each finished policy's best actor whose evaluation
reached the goal, from N starts moved by 0.1 mm (``eval.py --robust``'s measure).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import types
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nsjax.analysis import (  # noqa: E402
    diagnostics,  # noqa: E402
    metrics,
    stats,
)
from nsjax.analysis import policy as policy_lib  # noqa: E402
from nsjax.cli import evaluate as eval_cli  # noqa: E402
from nsjax.driver import (
    checkpoint,  # noqa: E402
    rundir,
)
from nsjax.driver.runner import _unflat  # noqa: E402
from nsjax.trainer import make_train  # noqa: E402


def main(path: Path, n_robust: int = 0) -> None:
    cfg = rundir.read_config(path)
    step = checkpoint.steps(path)[-1]
    folder = checkpoint._path(path, step)
    with rundir.checkpointer() as ck:
        got = ck.restore((folder / "arrays").absolute())
    meta = json.loads((folder / "meta.json").read_text())
    done = len(meta["policy_info"])
    print(f"checkpoint {step}: iteration {meta['iteration']}, {done} policies finished")
    rec, m = got["record"], {k: np.asarray(v) for k, v in got["metrics"].items()}
    xy, ln = np.asarray(rec["eval_xy"]), np.asarray(rec["eval_len"])
    succ, ret, alpha = m["eval_success"], m["eval_return"], m["alpha"]
    n_it = cfg.iterations
    counts: dict[str, list[int]] = {k: [] for k in ("final", "best", "thesis", "all")}
    for s in range(cfg.seeds):
        paths = metrics.maze_paths(xy[s], ln[s])
        n = done * n_it
        best = [p * n_it + int(np.argmax(ret[s, p * n_it : (p + 1) * n_it])) for p in range(done)]
        models = metrics.thesis_models(paths[:n], ln[s, :n], succ[s, :n], best, n_it)
        finals = [paths[(p + 1) * n_it - 1] for p in range(done)]
        counts["final"].append(metrics.distinct_successful_paths(finals))
        counts["best"].append(metrics.distinct_successful_paths([paths[i] for i in best]))
        counts["thesis"].append(
            metrics.distinct_successful_paths(metrics.thesis_model_paths(paths, models))
        )
        counts["all"].append(metrics.distinct_successful_paths(paths[:n]))
        for p in range(done):
            its = range(p * n_it, (p + 1) * n_it)
            a = alpha[s, p * n_it : (p + 1) * n_it]
            goal = [paths[i] for i in its if succ[s, i] > 0]
            hi, lo = np.mean(a >= 0.7 - 1e-6), np.mean(a <= 0.1 + 1e-6)
            print(
                f"seed {s} policy {p}: final return {ret[s, its[-1]]:.1f}, best "
                f"{ret[s, best[p]]:.1f} ({paths[best[p]]}), goal-reaching evaluations L/R "
                f"{goal.count('left')}/{goal.count('right')}, alpha {a.min():.2f}-{a.max():.2f} "
                f"(>= 0.7 in {hi:.0%}, <= 0.1 in {lo:.0%})"
            )
    for k, v in counts.items():
        print(f"distinct successful paths, {k}: per seed {v}, mean {stats.mean_ci(v)}")
    if done < 2:
        return
    # the dead-end diagnostic of eval.py on the finished policies
    env = policy_lib.run_env(cfg)
    like = jax.eval_shape(
        jax.vmap(make_train(cfg, env).init), jax.random.split(jax.random.key(0), cfg.seeds)
    )
    leaves = jax.tree.leaves(like)
    flat = {  # the checkpoint leaves out empty arrays
        f"{i:04d}": got["state"].get(f"{i:04d}", np.zeros(x.shape, x.dtype))
        for i, x in enumerate(leaves)
    }
    ae = _unflat(flat, like).novelty["ae"]
    actors = _unflat(got["policies"], like.params.actor)  # [S, P, ...]
    tmp = Path(tempfile.mkdtemp())
    rundir.save_params(tmp, "archive", {"params": ae.params, "count": np.asarray(ae.count)})
    rundir.save_params(tmp, "policies", jax.tree.map(lambda x: x[:, :done], actors))
    run = types.SimpleNamespace(
        config=dataclasses.replace(cfg, policies=done), path=tmp, metric=lambda k: m[k]
    )
    result: dict = {}
    diagnostics.dead_end(run, result)
    eval_cli.print_dead_end(result)
    if n_robust:
        robust_bests(cfg, env, got, like, done, succ, n_robust)


def robust_bests(cfg, env, got, like, done, succ, n_robust) -> None:
    """Robust success of each finished policy's best actor that reached the goal."""
    from nsjax import config as config_lib
    from nsjax import ppo
    from nsjax.analysis import robust

    bests = _unflat(got["bests"], like.best)  # leaves [P, S, ...] (like's: the structure)
    picks = [
        (p, s, int(bests.iteration[p, s]))
        for p in range(done)
        for s in range(cfg.seeds)
        if succ[s, int(bests.iteration[p, s])] > 0
    ]
    if not picks:
        print("no finished policy's best actor reached the goal")
        return
    actors = jax.tree.map(lambda x: np.stack([x[p, s] for p, s, _ in picks]), bests.actor)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    length = config_lib.episode_length(cfg)
    key_starts, key_roll = jax.random.split(jax.random.key(0))

    @jax.jit
    def go(actors):
        starts = robust.perturbed_starts(env, key_starts, n_robust, robust.DEFAULT_SCALE)
        return robust.robust_success(env, nets, actors, starts, length, key_roll)

    rates = np.asarray(go(actors)).mean(axis=1)
    for (p, s, it), rate in zip(picks, rates, strict=True):
        print(
            f"seed {s} policy {p}: best actor (iteration {it}) reaches the goal from "
            f"{rate:.0%} of {n_robust} starts moved by up to 0.1 mm"
        )


if __name__ == "__main__":
    args = sys.argv[1:]
    n = int(args[args.index("--robust") + 1]) if "--robust" in args else 0
    main(Path(args[0]), n)
