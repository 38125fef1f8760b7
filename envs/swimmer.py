"""Swimmer-v5 on MJX (thesis section 4.2).

The model is Gymnasium's own ``gymnasium/envs/mujoco/assets/swimmer.xml``, read from the installed
package (not copied): three capsules in a viscous fluid (inertia-box fluid model, density 4000,
viscosity 0.1), two hinge motors with gear 150, RK4 with timestep 0.01. As ``Swimmer-v5``: frame
skip 4 (dt = 0.04), observation ``qpos[2:]`` and ``qvel`` (8 values), reward
``forward_reward_weight * (x_after - x_before) / dt - ctrl_cost_weight * |a|^2`` with ``x =
qpos[0]``, reset noise uniform in ``[-0.1, 0.1]`` on every ``qpos`` and ``qvel``, no termination.
"""

from __future__ import annotations

# isort: off
import envs.base  # noqa: F401  (first: it imports mujoco.mjx without the warp lines)

# isort: on

import importlib.util
import os

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

from envs import mjx_exact
from envs.base import NSEnv, State

__all__ = ["Swimmer", "swimmer_xml_path"]


def swimmer_xml_path() -> str:
    """Path of ``swimmer.xml`` inside the installed ``gymnasium`` package."""
    spec = importlib.util.find_spec("gymnasium")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("gymnasium is not installed; the Swimmer needs its swimmer.xml")
    root = list(spec.submodule_search_locations)[0]
    path = os.path.join(root, "envs", "mujoco", "assets", "swimmer.xml")
    if not os.path.exists(path):
        raise FileNotFoundError(f"swimmer.xml not found at {path}")
    return path


class Swimmer(NSEnv):
    """Gymnasium ``Swimmer-v5`` physics and reward on MJX (see the module docstring).

    Observation ``[8]`` float32, action ``[2]`` in ``[-1, 1]``.

    The only constraints are the two +-100 degree hinge limits (no geom pair can collide, so
    contacts are disabled without changing anything). They are reached often, even under random
    actions, so they stay on. ``solver="exact"`` (default) solves the two limit rows exactly
    (``envs.mjx_exact``): about 5x faster on a CPU than MJX's Newton solver (``solver="mjx"``) and
    closer to native MuJoCo. ``limits=False`` drops the limits (only 10% faster, and it changes
    the dynamics whenever a joint reaches +-100 degrees: not faithful).

    Metrics: ``{'x_position', 'x_velocity', 'reward_forward', 'reward_ctrl'}``.
    """

    episode_length = 1024
    has_success = False
    default_iterations, default_n_steps = 200, 1024

    def __init__(
        self,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 1e-4,
        reset_noise_scale: float = 0.1,
        frame_skip: int = 4,
        episode_length: int = 1024,
        limits: bool = True,
        solver: str = "exact",
    ):
        if solver not in ("exact", "mjx"):
            raise ValueError(f"solver must be 'exact' or 'mjx', got {solver!r}")
        self.forward_reward_weight = float(forward_reward_weight)
        self.ctrl_cost_weight = float(ctrl_cost_weight)
        self.reset_noise_scale = float(reset_noise_scale)
        self.frame_skip = int(frame_skip)
        self.episode_length = int(episode_length)
        self.limits = bool(limits)
        self.mj_model = mujoco.MjModel.from_xml_path(swimmer_xml_path())
        sim_model = mujoco.MjModel.from_xml_path(swimmer_xml_path())
        # no geom pair can collide (contype/conaffinity), so contacts are off either way
        sim_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        if not self.limits:
            sim_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_LIMIT
        self._mjx_model = mjx.put_model(sim_model, device=jax.local_devices()[0])  # see maze.py
        self._data0 = mjx.make_data(self._mjx_model, device=jax.local_devices()[0])
        self.solver = solver
        if solver == "exact":
            mjx_exact.check_model(sim_model, self._data0)
            self._physics_step, self._forward = mjx_exact.step, mjx_exact.forward
        else:
            self._physics_step, self._forward = mjx.step, mjx.forward
        self.dt = float(self.mj_model.opt.timestep) * self.frame_skip

    @property
    def observation_size(self) -> int:
        return 8

    @property
    def action_size(self) -> int:
        return 2

    def _obs(self, data: mjx.Data) -> jax.Array:
        return jnp.concatenate([data.qpos[2:], data.qvel]).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        """``rng [2]`` -> State with ``obs [8]``; qpos and qvel get uniform +-0.1 noise."""
        k1, k2 = jax.random.split(rng)
        s = self.reset_noise_scale
        nq, nv = self.mj_model.nq, self.mj_model.nv
        qpos = jnp.asarray(self.mj_model.qpos0) + jax.random.uniform(k1, (nq,), minval=-s, maxval=s)
        qvel = jax.random.uniform(k2, (nv,), minval=-s, maxval=s)
        data = self._data0.replace(qpos=qpos, qvel=qvel)
        data = self._forward(self._mjx_model, data)
        zero = jnp.zeros(())
        metrics = {
            "x_position": data.qpos[0],
            "x_velocity": zero,
            "reward_forward": zero,
            "reward_ctrl": zero,
        }
        return State(data, self._obs(data), zero, zero, metrics, {})

    def step(self, state: State, action: jax.Array) -> State:
        """``action [2]`` -> the next State (``frame_skip`` RK4 steps)."""
        data0 = state.pipeline_state
        data = data0.replace(ctrl=action)
        model, physics_step = self._mjx_model, self._physics_step
        data = jax.lax.fori_loop(0, self.frame_skip, lambda _, d: physics_step(model, d), data)
        x_velocity = (data.qpos[0] - data0.qpos[0]) / self.dt
        forward = self.forward_reward_weight * x_velocity
        ctrl = self.ctrl_cost_weight * jnp.sum(jnp.square(action))
        metrics = {
            "x_position": data.qpos[0],
            "x_velocity": x_velocity,
            "reward_forward": forward,
            "reward_ctrl": -ctrl,
        }
        return state.replace(
            pipeline_state=data,
            obs=self._obs(data),
            reward=forward - ctrl,
            done=jnp.zeros(()),
            metrics=metrics,
        )

    def behavior(self, state: State) -> jax.Array:
        """The torso's planar position ``qpos[0:2]``: ``[2]`` float32."""
        return state.pipeline_state.qpos[..., 0:2]
