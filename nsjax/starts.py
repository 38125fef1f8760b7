"""Starts moved by a small perturbation, beyond the thesis (issue 20).

The Deceptive Maze's start has no noise (thesis section 4.4; docs/THESIS.md), so the thesis's
8 deterministic evaluation episodes of an iteration (section 6.3) are one episode eight times,
and a policy that "reaches the goal" may do so from that one point only. Two users move the
start of the planar ball of ``envs/maze.py`` (``qpos = (x, y)``, ``obs = [x, y, vx, vy]``; its
first physics step recomputes everything else from ``qpos``) by ``delta [n, 2]``, uniform in
the square ``[-scale, scale]^2`` or Gaussian with standard deviation ``scale`` (metres):

* ``perturbed_starts``: ``n`` moved starts, the robust success of a saved policy
  (``nsjax.analysis.robust``, ``eval.py --robust``);
* ``evaluation_starts``: the training's evaluation episodes (``--eval-start-noise``,
  ``nsjax.trainer``): episode 0 from the env's own start, bit for bit, episodes 1.. moved, so
  the evaluation's 8 episodes cost what they did and test 7 more starts.

The archive's collection (``--archive-start-noise``, ``nsjax.novelty.archive.collect_windows``)
moves its episodes' starts with ``start_deltas`` and ``moved_starts`` too.

Only the MJX mazes (``maze``, ``open-maze``) have this state; ``require_planar_ball`` refuses
other envs in one line.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

NOISES = ("uniform", "gaussian")


def require_planar_ball(env: Any) -> None:
    """Raise ``ValueError`` (one line) unless ``env`` (an ``envs.make`` env, wrappers allowed)
    declares ``start_noise``: its start is a planar ball that ``moved_starts`` can move."""
    inner = getattr(env, "unwrapped", env)
    if not getattr(inner, "start_noise", False):
        raise ValueError(
            "a perturbed start moves a planar ball's start: an env that declares start_noise "
            f"(the MJX mazes) only, not {type(inner).__name__}"
        )


def start_deltas(key: jax.Array, n: int, scale: float, noise: str = "uniform") -> jax.Array:
    """``delta [n, 2]``: uniform in ``[-scale, scale]^2`` or Gaussian with sd ``scale``."""
    if noise not in NOISES:
        raise ValueError(f"noise must be one of {', '.join(NOISES)}, not {noise!r}")
    if noise == "uniform":
        return jax.random.uniform(key, (n, 2), minval=-scale, maxval=scale)
    return scale * jax.random.normal(key, (n, 2))


def moved_starts(starts: Any, delta: jax.Array) -> Any:
    """A batched maze ``State [n]`` with the ball moved by ``delta [n, 2]`` (``qpos`` and the
    observation's position)."""
    data = starts.pipeline_state
    data = data.replace(qpos=data.qpos.at[:, :2].add(delta))
    return starts.replace(pipeline_state=data, obs=starts.obs.at[:, :2].add(delta))


def perturbed_starts(env: Any, key: jax.Array, n: int, scale: float, noise: str = "uniform") -> Any:
    """``n`` reset states of a maze env with the ball moved by ``start_deltas``: a batched
    ``State [n]``."""
    key_reset, key_delta = jax.random.split(key)
    delta = start_deltas(key_delta, n, scale, noise)  # first: a bad noise fails before tracing
    base = jax.vmap(env.reset)(jax.random.split(key_reset, n))
    return moved_starts(base, delta)


def evaluation_starts(env: Any, key: jax.Array, n: int, scale: float) -> Any:
    """The starts of ``n`` evaluation episodes, a batched ``State [n]``: episode 0 from the
    env's own reset (bit for bit: the thesis's deterministic evaluation), episodes 1..n-1 from
    starts moved uniformly in ``[-scale, scale]^2`` (``perturbed_starts``'s numbers for those
    lanes)."""
    key_reset, key_delta = jax.random.split(key)
    base = jax.vmap(env.reset)(jax.random.split(key_reset, n))
    moved = moved_starts(base, start_deltas(key_delta, n, scale))
    first = jnp.arange(n) == 0

    def keep_first(b, m):
        return jnp.where(first.reshape((n,) + (1,) * (b.ndim - 1)), b, m)

    return jax.tree.map(keep_first, base, moved)


__all__ = [
    "NOISES",
    "evaluation_starts",
    "moved_starts",
    "perturbed_starts",
    "require_planar_ball",
    "start_deltas",
]
