"""The env contract's optional hooks for what lives outside JAX (thesis section 4: the host
envs' simulators), callable on any env without importing a simulator.

``envs.base.NSEnv`` defines them as no-ops; ``envs.host.HostEnv`` overrides them. Each function
finds the hook through wrappers (Brax's ``Wrapper`` forwards unknown attributes) and does the
no-op for an env without one:

* ``park(env, state)``: the state a finished evaluation lane continues from (a host env: a
  parked lane that is not stepped again);
* ``repeat_first(env, state [E])``: lanes 1.. stepped as copies of lane 0 when every reset is
  the same start (the UR5's evaluation episodes are one episode);
* ``release(env, state)``: free what a dropped batched state holds outside JAX (a host env's
  simulator returns to the pool).
* ``binds_simulators(env)``: whether each lane binds a simulator outside JAX (a host env);
* ``simulator_counts(env)``: ``{"created": n, "live_at_end": n}`` simulators of a host env,
  ``None`` for an env whose state lives in JAX.
"""

from __future__ import annotations

from typing import Any


def park(env: Any, state: Any) -> Any:
    """``env.park(state)`` (found through wrappers); ``state`` for an env without one."""
    fn = getattr(env, "park", None)
    return state if fn is None else fn(state)


def repeat_first(env: Any, state: Any) -> Any:
    """``env.repeat_first(state)`` (found through wrappers); ``state`` for an env without one."""
    fn = getattr(env, "repeat_first", None)
    return state if fn is None else fn(state)


def release(env: Any, state: Any) -> None:
    """``env.release(state)`` (found through wrappers); nothing for an env without one."""
    fn = getattr(env, "release", None)
    if fn is not None:
        fn(state)


def binds_simulators(env: Any) -> bool:
    """``env.binds_simulators`` (found through wrappers); False for an env without it."""
    return bool(getattr(env, "binds_simulators", False))


def simulator_counts(env: Any) -> dict[str, int] | None:
    """``env.simulator_counts()`` (found through wrappers); None for an env without it."""
    fn = getattr(env, "simulator_counts", None)
    return None if fn is None else fn()
