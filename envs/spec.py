"""The env specs ``--env`` takes beyond the registered names (thesis section 9.3: the method on
"a broader spectrum of deceptive environments"):

* ``gym:ID`` (or Gymnasium's ``gym:module:ID``, whose module registers the id on import, e.g.
  ``gym:gymnasium_robotics:PointMaze_Medium-v3``): any Gymnasium env with a Box action space and
  a Box observation (or a Dict of Boxes, flattened), stepped on the host adapter
  (``envs.host``); its time limit is its own (``max_episode_steps``); its goal is
  ``info["is_success"]`` or ``info["success"]`` where a step's info has one, or its termination
  with ``success="terminated"`` (MountainCar's flag);
* ``module:attr``: a factory ``attr(**kwargs)`` returning a JAX env of the contract of
  ``envs.base`` (Brax's ``reset(key)`` / ``step(state, action)``), jitted and vmapped inside the
  train step like the MJX envs (``UserEnv`` gives it the facts it does not declare).

``env_kwargs`` (a JSON object) go to ``gymnasium.make`` or the factory; ``behavior``
(``module:function``) gives the ``[2]`` behaviour that kNN novelty, trajectories and plots
read: of the unwrapped Gymnasium env, or of a JAX env's state; without one, the first two
observation components. ``env_path``: directories put on ``sys.path`` first (the run's
``config.json`` keeps the user's working directory, so a ``--procs`` child, ``--resume`` or
``eval.py`` elsewhere imports the same module).
"""

from __future__ import annotations

import functools
import importlib
import json
import sys
from collections.abc import Sequence
from typing import Any

GYM = "gym:"
#: how a ``gym:`` env's goal may be declared (``success``): read off the step's info, or its
#: termination
SUCCESS = ("", "terminated")


class SpecError(ValueError):
    """An env spec that cannot be built: one line that says what is wrong and how to mend it."""


def is_spec(name: str) -> bool:
    """Whether ``name`` is a ``gym:`` or ``module:attr`` spec (not a registered name)."""
    return name.startswith(GYM) or ":" in name


def is_gym(name: str) -> bool:
    return name.startswith(GYM)


def parse_kwargs(text: str | dict | None) -> dict[str, Any]:
    """``--env-kwargs``' JSON object as a dict (``SpecError`` for anything else)."""
    if isinstance(text, dict):
        return dict(text)
    if not text:
        return {}
    try:
        out = json.loads(text)
    except json.JSONDecodeError as e:
        raise SpecError(
            f"--env-kwargs must be a JSON object, e.g. '{{\"continuous\": true}}': {e}"
        ) from None
    if not isinstance(out, dict):
        raise SpecError(f"--env-kwargs must be a JSON object, not {type(out).__name__}")
    return out


def add_path(path: Sequence[str]) -> None:
    """Put the directories ``path`` at the front of ``sys.path`` (those not there yet)."""
    for d in reversed(list(path)):
        if d and d not in sys.path:
            sys.path.insert(0, d)


def import_attr(text: str, what: str) -> Any:
    """``module:attr`` imported (``SpecError`` in one line when it does not import)."""
    module, _, attr = text.partition(":")
    if not module or not attr:
        raise SpecError(f"{what} must be module:attr, got {text!r}")
    try:
        obj = importlib.import_module(module)
    except Exception as e:
        raise SpecError(
            f"{what} {text!r}: module {module!r} does not import ({type(e).__name__}: {e}); "
            "run from the directory that holds it or put it on PYTHONPATH"
        ) from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise SpecError(f"{what} {text!r}: module {module!r} has no {attr!r}")
        obj = getattr(obj, part)
    return obj


def _info_success(info: dict) -> bool:
    return bool(info.get("is_success", info.get("success", False)))


def _probe(spec: str, env_id: str, kwargs: dict, behavior: str, success: str) -> tuple:
    """One env of ``env_id`` made, its spaces checked (Box actions, Box or Dict of Boxes
    observations) and a step taken -> ``(its time limit or None, the coverage grid of its
    observation box or None, whether a step's info says whether the goal was reached)``;
    ``SpecError`` with the fix otherwise."""
    import gymnasium as gym
    import numpy as np

    try:
        probe = gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        raise SpecError(f"--env {spec}: {type(e).__name__}: {e}") from None
    except (ImportError, ModuleNotFoundError) as e:
        raise SpecError(f"--env {spec}: {e}; install the package that registers it") from None
    except TypeError as e:
        raise SpecError(f"--env {spec}: its kwargs do not fit ({e}); mend --env-kwargs") from None
    try:
        limit = probe.spec.max_episode_steps if probe.spec is not None else None
        act, obs = probe.action_space, probe.observation_space
        boxes = isinstance(obs, gym.spaces.Box) or (
            isinstance(obs, gym.spaces.Dict)
            and all(isinstance(s, gym.spaces.Box) for s in obs.spaces.values())
        )
        if not isinstance(act, gym.spaces.Box) or not boxes:
            raise SpecError(
                f"--env {spec}: nsjax needs a Box action space and a Box (or Dict of Boxes) "
                f"observation, not {type(act).__name__} actions and {type(obs).__name__} "
                "observations"
            )
        grid = _box_grid(obs) if not behavior else None
        has_info_success = False
        if not success:  # does a step's info say whether the goal was reached?
            probe.reset(seed=0)
            mid = np.asarray((act.low + act.high) / 2, act.dtype)
            _, _, _, _, info = probe.step(np.nan_to_num(mid))
            has_info_success = "is_success" in info or "success" in info
    finally:
        probe.close()
    return limit, grid, has_info_success


def gym_env(
    spec: str,
    env_kwargs: str | dict | None = None,
    behavior: str = "",
    success: str = "",
    workers: int | str = 0,
    env_path: Sequence[str] = (),
) -> Any:
    """The nsjax env of ``gym:[module:]ID`` on the host adapter (see the module docstring)."""
    from envs.host import GymSpec, HostEnv

    add_path(env_path)
    env_id = spec[len(GYM) :]
    kwargs = parse_kwargs(env_kwargs)
    if success not in SUCCESS:
        raise SpecError(f"--success must be empty or 'terminated', not {success!r}")
    limit, grid, has_info_success = _probe(spec, env_id, kwargs, behavior, success)
    gspec = GymSpec(
        make=env_id,
        behavior=import_attr(behavior, "--behavior") if behavior else None,
        kwargs=kwargs,
        success=_info_success if has_info_success else None,
        success_on_terminated=success == "terminated",
    )
    env = HostEnv(gspec, workers)
    env.episode_length = int(limit) if limit else 1000
    env.has_success = bool(has_info_success or success == "terminated")
    env.spec_name = spec
    env.coverage_grid = grid
    return env


#: cells per axis of a Gymnasium env's coverage grid over its observation bounds
GRID_CELLS = 10


def _box_grid(space: Any) -> tuple[float, float, float, float] | None:
    """Coverage cells (``nsjax.analysis.coverage``) for the default behaviour, the first two
    components of a Box observation: ``GRID_CELLS`` per axis over their bounds, or None where
    a bound is infinite (or the observation is a Dict)."""
    import gymnasium as gym
    import numpy as np

    if not isinstance(space, gym.spaces.Box) or int(np.prod(space.shape)) < 2:
        return None
    low, high = np.ravel(space.low)[:2].astype(float), np.ravel(space.high)[:2].astype(float)
    if not (np.isfinite(low).all() and np.isfinite(high).all()) or np.any(high <= low):
        return None
    dx, dy = (high - low) / GRID_CELLS
    return (float(low[0]), float(low[1]), float(dx), float(dy))


def factory_env(
    spec: str,
    env_kwargs: str | dict | None = None,
    behavior: str = "",
    env_path: Sequence[str] = (),
) -> Any:
    """The nsjax env that factory ``module:attr`` returns (wrapped in ``UserEnv``)."""
    from envs import _import_mjx_quietly

    _import_mjx_quietly()  # a user's env may import brax, which imports MJX: without its lines
    add_path(env_path)
    factory = import_attr(spec, "--env")
    if not callable(factory):
        raise SpecError(f"--env {spec}: {type(factory).__name__} is not a factory")
    try:
        env = factory(**parse_kwargs(env_kwargs))
    except SpecError:
        raise
    except Exception as e:
        raise SpecError(f"--env {spec}: the factory raised {type(e).__name__}: {e}") from None
    for name in ("reset", "step"):
        if not callable(getattr(env, name, None)):
            raise SpecError(
                f"--env {spec}: the factory's {type(env).__name__} has no {name}(); it must "
                "return a Brax-style env (reset(key) -> State, step(state, action) -> State)"
            )
    fn = import_attr(behavior, "--behavior") if behavior else None
    return UserEnv(env, fn)


#: the facts a user's env declares where it has them (``envs.base.NSEnv``'s defaults elsewhere)
USER_FACTS = (
    "episode_length",
    "has_success",
    "deterministic_reset",
    "mj_model",
    "default_iterations",
    "default_n_steps",
    "outcomes",
    "configurations",
    "plot_map",
    "coverage_grid",
    "dead_end",
)


@functools.cache
def _user_env_class():
    from envs.base import NSEnv

    class UserEnv(NSEnv):
        """A user's JAX env with the facts nsjax asks of every env: its own where it declares
        them (``episode_length``, ``has_success``, ``outcomes``, ...), the defaults of
        ``envs.base.NSEnv`` elsewhere; its behaviour the ``behavior`` function's, the env's
        own ``behavior(state)``, or the first two observation components."""

        FACTS = USER_FACTS

        def __init__(self, env: Any, behavior: Any = None):
            self.env, self._behavior = env, behavior
            for name in self.FACTS:
                if hasattr(env, name):
                    setattr(self, name, getattr(env, name))

        def reset(self, rng):
            return self.env.reset(rng)

        def step(self, state, action):
            return self.env.step(state, action)

        @property
        def observation_size(self) -> int:
            return int(self.env.observation_size)

        @property
        def action_size(self) -> int:
            return int(self.env.action_size)

        def behavior(self, state):
            import jax.numpy as jnp

            if self._behavior is not None:
                return jnp.asarray(self._behavior(state), jnp.float32)
            own = getattr(self.env, "behavior", None)
            if callable(own):
                return jnp.asarray(own(state), jnp.float32)
            obs = jnp.ravel(state.obs)[:2].astype(jnp.float32)
            return jnp.pad(obs, (0, 2 - obs.shape[0]))

        def classify(self, xy, length=None):
            own = getattr(self.env, "classify", None)
            return own(xy, length) if callable(own) else "none"

        def configuration(self, obs):
            own = getattr(self.env, "configuration", None)
            return own(obs) if callable(own) else -1

    return UserEnv


def UserEnv(env: Any, behavior: Any = None) -> Any:  # noqa: N802
    """A user's JAX ``env`` as an ``envs.base.NSEnv`` (the class is made on first use:
    ``envs.base`` imports MJX, and importing ``envs`` loads no simulator)."""
    return _user_env_class()(env, behavior)
