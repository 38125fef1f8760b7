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
    model takes from the moved starts can be named (``metrics.maze_path``)."""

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
    "perturbed_starts",
    "robust_episodes",
    "robust_success",
]
