"""The env contract every nsjax environment follows (thesis section 4).

nsjax reuses Brax's ``Env``/``State``/``Wrapper`` rather than writing twins:

* ``reset(key) -> State`` and ``step(state, action) -> State`` are pure and jit/vmap cleanly;
  static model data (the MJX model, the maze map, the goal) lives on the env object, never in
  the state.
* ``State.obs`` is ``[obs_dim]`` float32, ``State.reward`` and ``State.done`` are scalars
  (float32, ``done`` is 1.0 when the episode ended for any reason).
* Termination and time-limit truncation are kept apart: Brax's ``EpisodeWrapper`` (applied by
  ``envs.make``) counts ``info['steps']`` and sets ``info['truncation']`` to 1.0 only when the
  time limit, not the task, ended the episode. ``terminated = done * (1 - truncation)``. GAE
  bootstraps with V(s') on truncation and not on termination.
* ``State.metrics`` holds per-step scalars the trainer logs, always with the same keys from
  ``reset`` on. Envs with a goal report ``metrics['success']`` (1.0 on the step the goal is
  reached).

On top of Brax's ``Env`` an nsjax env (``NSEnv``) declares:

* ``episode_length``: the default time limit (thesis Table 10), used by ``envs.make``;
* ``has_success``: whether ``metrics['success']`` is meaningful;
* ``deterministic_reset``: every reset gives the same start whatever the key, and the env is
  deterministic (the thesis's UR5), so the deterministic evaluation episodes are one episode;
* ``repeat_first(state)``: for such an env, the batched evaluation start ``[E]`` with lanes
  1.. repeating lane 0 (a host env steps lane 0 alone and copies its results); the state
  itself by default. ``envs.base.repeat_first(env, state)``;
* ``behavior(state) -> [2]``: the planar position used for trajectories, Frechet distances and
  plots (the ball's (x, y) in the mazes, the Swimmer's front tip);
* ``mj_model``: the ``mujoco.MjModel`` for rendering, or ``None`` for host envs;
* ``release(state)``: called on a batched state that the caller drops before its episodes end
  (the evaluation lanes after their scan, the AE's collection lanes, a policy's old training
  envs); an env whose state names outside resources (a host env's simulator) frees them. A
  no-op for pure-JAX envs (nothing is traced). ``envs.base.release(env, state)`` calls it
  through wrappers and on envs without one;
* ``park(state)``: the state a finished evaluation lane continues from (its steps no longer
  count). The state itself by default (the lane restarts: free on a vectorised simulator); a
  host env returns a state whose steps touch no simulator. ``envs.base.park(env, state)``.
* ``binds_simulators``: each lane binds a simulator outside JAX (a host env), so many-lane
  work runs in passes of the evaluation's lanes (``envs.base.binds_simulators(env)``);
* ``simulator_counts()``: the simulators it created and those still bound, or ``None``
  (``envs.base.simulator_counts(env)``).

And the facts a run's config and its analysis ask of an env (class attributes, read through
``envs.info(name)`` without building it), never its name:

* ``default_iterations``, ``default_n_steps``: thesis Table 10's iterations per policy and steps
  per env per rollout (``None``: the run config's own defaults);
* ``start_noise``: its start is a planar ball that ``nsjax.starts`` may move a little;
* ``config_options``: the run config's fields its constructor takes (the Open Maze's
  ``fitness``);
* ``outcomes`` and ``classify(xy [T, 2], length) -> str``: the distinct ways a behaviour
  trajectory reaches the goal (the maze's corridors), ``"none"`` for one that does not;
* ``configurations`` and ``configuration(obs [obs_dim]) -> int``: the distinct configurations
  a final observation may end in (the UR5's 8 IK solutions), ``-1`` for none;
* ``coverage_grid`` ``(x0, y0, dx, dy)``: the cells of the behaviour plane that coverage counts
  (``nsjax.analysis.coverage``; the mazes' 1 m cells), or ``None``;
* ``plot_map`` (the walls under trajectory plots), ``dead_end`` (the region ``((x0, x1), (y0,
  y1))`` of the behaviour plane where fitness alone ends), ``gait_joints`` (named observation
  indices of the joint angles of a gait plot).

All actions live in ``[-1, 1]^action_size``; the trainer clips sampled actions to these bounds
before the env sees them.
"""

from __future__ import annotations

import abc
from typing import Any

import jax

from envs import _import_mjx_quietly
from envs.facts import ACTION_HIGH, ACTION_LOW, terminated
from envs.hooks import binds_simulators, park, release, repeat_first, simulator_counts

_import_mjx_quietly()  # brax imports mujoco.mjx: without its "Failed to import warp" lines

from brax.envs.base import Env, State, Wrapper  # noqa: E402
from brax.envs.wrappers.training import EpisodeWrapper  # noqa: E402

__all__ = [
    "ACTION_HIGH",
    "ACTION_LOW",
    "Env",
    "State",
    "Wrapper",
    "EpisodeWrapper",
    "NSEnv",
    "binds_simulators",
    "park",
    "release",
    "repeat_first",
    "simulator_counts",
    "terminated",
]


class NSEnv(Env, abc.ABC):
    """A Brax env with the few extra facts nsjax needs (see the module docstring)."""

    #: default time limit in env steps (thesis Table 10)
    episode_length: int = 1000
    #: whether ``state.metrics['success']`` marks reaching a goal
    has_success: bool = False
    #: every reset gives the same start whatever the key (and the env is deterministic)
    deterministic_reset: bool = False
    #: the MuJoCo model, for rendering (None for host envs)
    mj_model: Any = None
    #: each lane binds a simulator that lives outside JAX (host envs): work over many lanes at
    #: once (the AE's window collection) goes in passes of the evaluation's lanes, so no more
    #: simulators live than training and evaluation bind (False: every lane at once)
    binds_simulators: bool = False
    #: thesis Table 10: iterations per policy and steps per env per rollout (None: RunConfig's
    #: own defaults, 100 and 1024)
    default_iterations: int | None = None
    default_n_steps: int | None = None
    #: its start is a planar ball that ``nsjax.starts`` can move by a small perturbation
    start_noise: bool = False
    #: RunConfig fields its constructor takes as keyword options (``nsjax.config.make_env``)
    config_options: tuple[str, ...] = ()
    #: the ways a behaviour trajectory can reach the goal (``classify``); () for no classifier
    outcomes: tuple[str, ...] = ()
    #: how many configurations a final observation may end in (``configuration``); 0 for none
    configurations: int = 0
    #: ``(x0, y0, dx, dy)``: the grid of the behaviour plane that coverage counts, or None
    coverage_grid: tuple[float, float, float, float] | None = None
    #: the walls drawn under trajectory plots (``envs.facts.DECEPTIVE_MAP``'s form), or None
    plot_map: Any = None
    #: ``((x0, x1), (y0, y1))``: where in the behaviour plane fitness alone ends, or None
    dead_end: Any = None
    #: ``{name: observation index}`` of the joint angles a gait plot draws, or None
    gait_joints: dict[str, int] | None = None

    @classmethod
    def classify(cls, xy: Any, length: int | None = None) -> str:
        """Which of ``outcomes`` the behaviour trajectory ``xy [T, 2]`` (``length`` valid steps)
        took to the goal, or ``"none"``."""
        del xy, length
        return "none"

    @classmethod
    def configuration(cls, obs: Any) -> int:
        """Which of ``configurations`` the final observation ``obs [obs_dim]`` is in, or -1."""
        del obs
        return -1

    @abc.abstractmethod
    def behavior(self, state: State) -> jax.Array:
        """The planar behaviour coordinates of one state: ``[2]`` float32."""

    @property
    def backend(self) -> str:
        return "mjx"

    def park(self, state: State) -> State:
        """The state a finished evaluation lane continues from: ``state`` (a restart)."""
        return state

    def repeat_first(self, state: State) -> State:
        """Batched ``state [E]`` with lanes 1.. stepped as copies of lane 0 (here: as is)."""
        return state

    def release(self, state: State) -> None:
        """Free what the dropped batched ``state`` holds outside JAX (nothing here)."""
        del state

    def simulator_counts(self) -> dict[str, int] | None:
        """The simulators outside JAX that this env created: ``{"created": n, "live_at_end":
        n}`` (summary.json's ``host_envs``); None here (the state lives in JAX)."""
        return None
