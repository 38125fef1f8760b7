"""A tiny pure-JAX probe env for the PPO tests: a 1-D point that should move to x = 0.5."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import NSEnv, State


class Probe(NSEnv):
    """x' = clip(x + 0.2 a, -1, 1); reward -|x' - 0.5|; the episode ends (terminates) when
    |x' - 0.5| < 0.05 and ``terminate`` is set."""

    episode_length = 16
    has_success = True

    def __init__(self, terminate: bool = False):
        self.terminate = terminate

    def reset(self, rng: jax.Array) -> State:
        x = jax.random.uniform(rng, (), minval=-1.0, maxval=1.0)
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state=x,
            obs=jnp.stack([x, zero]),
            reward=zero,
            done=zero,
            metrics={"success": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        x = jnp.clip(state.pipeline_state + 0.2 * action[0], -1.0, 1.0)
        d = jnp.abs(x - 0.5)
        hit = (d < 0.05).astype(jnp.float32)
        done = hit if self.terminate else jnp.zeros_like(hit)
        return state.replace(
            pipeline_state=x,
            obs=jnp.stack([x, d]),
            reward=-d,
            done=done,
            metrics={"success": hit},
        )

    def behavior(self, state: State) -> jax.Array:
        return jnp.stack([state.pipeline_state, jnp.zeros(())])

    @property
    def observation_size(self) -> int:
        return 2

    @property
    def action_size(self) -> int:
        return 1
