"""The env contract, checked: ``check_env(env)`` and ``python -m envs.check SPEC``.

As Stable-Baselines3's ``check_env`` and Gymnasium's env checker do for theirs, a user's env is
checked before nsjax trains on it (``train.py`` checks every ``gym:`` and ``module:attr`` env
at its start, in seconds). The rules, each a one-line ``ContractError`` naming it:

* ``reset`` and ``step`` trace under ``jit`` and ``vmap`` (``jax.eval_shape`` on a batch of 2);
* the observation is ``[observation_size]`` float32, reward and done scalars, at reset and
  step alike; the state's leaves keep their shapes and dtypes from reset to step;
* ``metrics`` has the same keys at reset and step (``success`` among them where the env has a
  goal);
* ``info['truncation']`` and ``info['steps']`` exist (``envs.make``'s time limit), so
  termination and truncation stay apart;
* the behaviour is ``[2]`` float32;
* one jitted reset and step on a batch of 2 give finite observations and rewards, and the
  reset is deterministic for a key (two resets with one key give one observation).

Host envs are stepped through their simulators and released after.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


class ContractError(ValueError):
    """An env that breaks the contract: the line names the rule and how it is broken."""


def _fail(name: str, rule: str) -> None:
    raise ContractError(f"env {name} breaks the env contract: {rule}")


def check_env(env: Any, name: str | None = None) -> None:
    """Raise ``ContractError`` (one line) unless ``env`` (an ``envs.make`` env) keeps the
    contract of the module docstring; returns None when it does."""
    import jax
    import jax.numpy as jnp

    name = name or type(getattr(env, "unwrapped", env)).__name__
    keys = jax.random.split(jax.random.key(0), 2)
    try:
        s0 = jax.eval_shape(jax.vmap(env.reset), keys)
    except Exception as e:
        _fail(name, f"reset(key) does not trace under jit and vmap ({type(e).__name__}: {e})")
    obs_size, act_size = int(env.observation_size), int(env.action_size)
    actions = jnp.zeros((2, act_size), jnp.float32)
    try:
        s1 = jax.eval_shape(jax.vmap(env.step), s0, actions)
    except Exception as e:
        _fail(
            name, f"step(state, action) does not trace under jit and vmap ({type(e).__name__}: {e})"
        )
    _check_states(env, name, obs_size, s0, s1)
    try:
        xy = jax.eval_shape(jax.vmap(env.behavior), s1)
    except Exception as e:
        _fail(name, f"behavior(state) does not trace ({type(e).__name__}: {e})")
    if xy.shape != (2, 2):
        _fail(name, f"behavior(state) is {list(xy.shape[1:])}, not [2]; give --behavior")
    _check_values(env, name, keys, actions)


def _check_states(env: Any, name: str, obs_size: int, s0: Any, s1: Any) -> None:
    """The traced states after reset (``s0``) and a step (``s1``) of 2 lanes: observation,
    reward and done shapes, metrics, info, the state's leaves."""
    import jax
    import jax.numpy as jnp

    for when, s in (("reset", s0), ("step", s1)):
        if s.obs.shape != (2, obs_size) or s.obs.dtype != jnp.float32:
            _fail(
                name,
                f"the observation after {when} is {s.obs.dtype}{list(s.obs.shape[1:])}, not "
                f"float32[{obs_size}] (observation_size)",
            )
        for field in ("reward", "done"):
            leaf = getattr(s, field)
            if leaf.shape != (2,):
                _fail(name, f"{field} after {when} has shape {list(leaf.shape[1:])}, not a scalar")
    if set(s0.metrics) != set(s1.metrics):
        _fail(
            name,
            f"metrics keys differ between reset {sorted(s0.metrics)} and step {sorted(s1.metrics)}",
        )
    if getattr(env, "has_success", False) and "success" not in s1.metrics:
        _fail(name, "has_success is set but metrics has no 'success'")
    for key in ("truncation", "steps"):
        if key not in s1.info:
            _fail(name, f"info has no {key!r}: build it with envs.make (the time limit)")
    a = jax.tree.map(lambda x: (x.shape, x.dtype), s0.pipeline_state)
    b = jax.tree.map(lambda x: (x.shape, x.dtype), s1.pipeline_state)
    if a != b:
        _fail(name, "the state's leaves change shape or dtype between reset and step")


def _check_values(env: Any, name: str, keys: Any, actions: Any) -> None:
    """Two resets and a step, run: finite values, a reset that is a function of its key."""
    import jax
    import numpy as np

    from envs.hooks import release

    @jax.jit
    def run(keys):
        first = jax.vmap(env.reset)(keys)
        again = jax.vmap(env.reset)(keys)
        nxt = jax.vmap(env.step)(first, actions)
        release(env, nxt)
        return first.obs, again.obs, nxt.obs, nxt.reward

    o0, o_again, o1, r1 = (np.asarray(x) for x in jax.device_get(run(keys)))
    if not (np.isfinite(o0).all() and np.isfinite(o1).all() and np.isfinite(r1).all()):
        _fail(name, "reset or step gives an observation or reward that is not finite")
    if not np.array_equal(o0, o_again):
        _fail(
            name,
            "two resets with one key give different observations (reset must be a "
            "function of its key)",
        )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="check an env against nsjax's env contract")
    p.add_argument("spec", help="a registered name, gym:ID or module:attr")
    p.add_argument(
        "--env-kwargs", default="", help="a JSON object for gymnasium.make / the factory"
    )
    p.add_argument("--behavior", default="", help="module:function giving the [2] behaviour")
    ns = p.parse_args(argv)
    import envs

    try:
        options = {"env_kwargs": ns.env_kwargs, "behavior": ns.behavior}
        options = {k: v for k, v in options.items() if v} if envs.spec.is_spec(ns.spec) else {}
        if envs.is_host(ns.spec, **options):
            options["workers"] = 0
        env = envs.make(ns.spec, **options)
        try:
            check_env(env, ns.spec)
        finally:
            if hasattr(env, "close"):
                env.close()
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{ns.spec}: keeps the env contract")
    return 0


if __name__ == "__main__":
    sys.exit(main())
