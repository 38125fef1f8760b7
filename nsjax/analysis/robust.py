"""Robust success, beyond the thesis: a policy's success rate from perturbed starts (issue 20).

The thesis (and ``eval.py``'s counts of Table 12) call a policy successful when its one
deterministic evaluation episode reaches the goal: from one exact start, in one exact float
order. The Deceptive Maze's start has no noise (thesis section 4.4), so a policy that "reaches
the goal" may do so only from that point. ``robust_success`` re-runs a saved actor's
deterministic episode from ``n`` starts moved by a tenth of a millimetre (``scale = 1e-4`` m,
uniform in the square ``[-scale, scale]^2`` or Gaussian with standard deviation ``scale``) and
returns the fraction that reaches the goal. A policy succeeds *robustly* when at least half of
them do (``ROBUST_LEVEL``).

The planar ball of ``envs/maze.py`` has ``qpos = (x, y)`` and ``obs = [x, y, vx, vy]``; a start
is perturbed by moving both (its first physics step recomputes everything else from ``qpos``).
"""

from __future__ import annotations

from typing import Any

import jax

from nsjax.ppo import Networks, Params
from nsjax.rollout import rollout, summarize_episodes

#: a policy succeeds robustly when at least this fraction of the perturbed starts reaches the goal
ROBUST_LEVEL = 0.5
#: the perturbation of the start, metres (0.1 mm)
DEFAULT_SCALE = 1e-4
NOISES = ("uniform", "gaussian")


def perturbed_starts(
    env: Any, key: jax.Array, n: int, scale: float = DEFAULT_SCALE, noise: str = "uniform"
) -> Any:
    """``n`` reset states of a planar maze env with the ball moved by ``delta [n, 2]``
    (``noise``: uniform in ``[-scale, scale]^2`` or Gaussian with sd ``scale``): a batched
    ``State [n]``."""
    if noise not in NOISES:
        raise ValueError(f"noise must be one of {', '.join(NOISES)}, not {noise!r}")
    key_reset, key_delta = jax.random.split(key)
    base = jax.vmap(env.reset)(jax.random.split(key_reset, n))
    if noise == "uniform":
        delta = jax.random.uniform(key_delta, (n, 2), minval=-scale, maxval=scale)
    else:
        delta = scale * jax.random.normal(key_delta, (n, 2))
    data = base.pipeline_state
    data = data.replace(qpos=data.qpos.at[:, :2].add(delta))
    return base.replace(pipeline_state=data, obs=base.obs.at[:, :2].add(delta))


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


__all__ = ["DEFAULT_SCALE", "ROBUST_LEVEL", "perturbed_starts", "robust_success"]
