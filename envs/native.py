"""``--backend native``: the Gymnasium references of the MJX envs, stepped on the host through the
adapter (``envs.host``), so a CPU user can pick the faster simulator for their batch size
(docs/BENCHMARKS.md). Thesis sections 4.2 (Swimmer) and 4.4 (Deceptive Maze).

* ``swimmer``: Gymnasium's ``Swimmer-v5`` itself (same reward and reset noise as
  ``envs.swimmer``; the noise comes from the seed's NumPy generator, not the JAX key).
* ``maze``: Gymnasium-Robotics' ``PointMaze`` on the nsjax map (needs ``gymnasium-robotics``),
  with no position noise, its observation reduced to ``[x, y, vx, vy]`` and the nsjax reward
  (``1 - d / 5``, +2500 and the end of the episode at ``d <= 0.45``).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from envs import facts
from envs.facts import DECEPTIVE_MAP
from envs.host import GymSpec, HostEnv

__all__ = ["NativeSwimmer", "NativeMaze", "PointMazeReward", "make_point_maze"]


def swimmer_xy(env) -> np.ndarray:
    """The Swimmer's torso position ``qpos[0:2]``: ``[2]``."""
    return np.asarray(env.data.qpos[0:2], np.float32)


class NativeSwimmer(HostEnv):
    """``Swimmer-v5`` on native MuJoCo through the host adapter; ``kwargs`` go to Swimmer-v5."""

    episode_length = 1024
    has_success = False
    default_iterations, default_n_steps = 200, 1024

    def __init__(self, workers: int | str = 0, **kwargs):
        super().__init__(GymSpec(make="Swimmer-v5", behavior=swimmer_xy, kwargs=kwargs), workers)


class PointMazeReward(gym.Wrapper):
    """PointMaze with the nsjax observation ``[x, y, vx, vy]``, reward and termination."""

    def __init__(self, env, distance_scale=5.0, goal_radius=0.45, goal_bonus=2500.0):
        super().__init__(env)
        self.distance_scale, self.goal_radius, self.goal_bonus = (
            distance_scale,
            goal_radius,
            goal_bonus,
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float64)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs["observation"], info

    def step(self, action):
        obs, _, _, truncated, info = self.env.step(action)
        d = float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"]))
        success = d <= self.goal_radius
        reward = 1.0 - d / self.distance_scale + (self.goal_bonus if success else 0.0)
        info = {**info, "success": success, "distance": d}
        return obs["observation"], reward, success, truncated, info


def make_point_maze(maze_map=None, **reward_kwargs) -> gym.Env:
    """Gymnasium-Robotics PointMaze on ``maze_map`` (default the Deceptive Maze), no noise."""
    try:
        import gymnasium_robotics
    except ImportError as e:
        raise ImportError(
            "--backend native for maze needs Gymnasium-Robotics: pip install gymnasium-robotics"
        ) from e
    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        "PointMaze_UMaze-v3",
        maze_map=DECEPTIVE_MAP if maze_map is None else maze_map,
        continuing_task=False,
    )
    # gym.make's max_episode_steps=None means the registered limit (300 steps for
    # PointMaze_UMaze-v3), which would end every native episode at 300: the time limit is
    # envs.make's (episode_length), so the TimeLimit goes, as GymSpec.build does for an id
    while isinstance(env, gym.wrappers.TimeLimit):
        env = env.env
    # PointMazeEnv forwards its kwargs to MujocoEnv too, which rejects position_noise_range
    env.unwrapped.position_noise_range = 0.0
    return PointMazeReward(env, **reward_kwargs)


def ball_xy(env) -> np.ndarray:
    """The ball's (x, y) in an unwrapped PointMaze: ``[2]``."""
    return np.asarray(env.point_env.data.qpos[0:2], np.float32)


def _maze_success(info: dict) -> bool:
    return bool(info.get("success", False))


class NativeMaze(facts.DeceptiveMazeFacts, HostEnv):
    """The Deceptive Maze on Gymnasium-Robotics' PointMaze through the host adapter."""

    def __init__(self, workers: int | str = 0, **kwargs):
        spec = GymSpec(make=make_point_maze, behavior=ball_xy, kwargs=kwargs, success=_maze_success)
        super().__init__(spec, workers)
