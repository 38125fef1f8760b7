"""A small JAX env written as a user would write one (Brax's ``reset`` / ``step``), for
``tests/test_user_env.py`` and docs/ENVS.md: a point on a plane that its action pushes, with
some noise, toward a goal. Its state holds what current JAX code holds: a typed PRNG key
(``jax.random.key``), an integer step count and a nested dataclass.
"""

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State
from flax import struct


@struct.dataclass
class Point:
    pos: jax.Array  # [2]
    key: jax.Array  # a typed key: the step noise's
    t: jax.Array  # int32


class PointGoal(Env):
    """Reach ``goal`` from near the origin; reward minus the distance; success within 0.1."""

    episode_length = 40
    has_success = True

    def __init__(self, goal_x: float = 1.0, noise: float = 0.01):
        self.goal = jnp.asarray([goal_x, 1.0], jnp.float32)
        self.noise = noise

    @property
    def observation_size(self) -> int:
        return 4

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "jax"

    def _obs(self, pos):
        return jnp.concatenate([pos, self.goal - pos])

    def reset(self, rng: jax.Array) -> State:
        key_start, key = jax.random.split(rng)
        pos = jax.random.uniform(key_start, (2,), minval=-0.1, maxval=0.1)
        zero = jnp.zeros((), jnp.float32)
        point = Point(pos=pos, key=key, t=jnp.int32(0))
        return State(point, self._obs(pos), zero, zero, {"success": zero})

    def step(self, state: State, action: jax.Array) -> State:
        p = state.pipeline_state
        key, key_noise = jax.random.split(p.key)
        pos = p.pos + 0.1 * action + self.noise * jax.random.normal(key_noise, (2,))
        dist = jnp.linalg.norm(self.goal - pos)
        success = (dist < 0.1).astype(jnp.float32)
        return state.replace(
            pipeline_state=Point(pos=pos, key=key, t=p.t + 1),
            obs=self._obs(pos),
            reward=-dist,
            done=success,
            metrics={"success": success},
        )

    def behavior(self, state: State) -> jax.Array:
        return state.pipeline_state.pos


def make(goal_x: float = 1.0) -> PointGoal:
    """The factory ``--env user_env:make`` names."""
    return PointGoal(goal_x)
