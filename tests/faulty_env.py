"""Tiny Gymnasium envs for the host-adapter tests (NumPy only, picklable for worker processes).

``Counter``: obs = [t, sum of actions] (in the shape ``obs_shape``, of 2 elements); reward =
action[0]; ends after ``length`` steps. With ``fail_at = k`` its k-th step raises
``RuntimeError``; with ``exit_at = k`` it kills its process.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np


class Counter(gym.Env):
    def __init__(self, length=1000, fail_at=-1, exit_at=-1, obs_shape=(2,)):
        self.obs_shape = tuple(obs_shape)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, self.obs_shape, np.float32)
        self.action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.length, self.fail_at, self.exit_at = length, fail_at, exit_at
        self.t, self.total = 0, 0.0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.total = 0, float(self.np_random.uniform())
        return self._obs(), {}

    def _obs(self):
        return np.asarray([self.t, self.total], np.float32).reshape(self.obs_shape)

    def step(self, action):
        self.t += 1
        if self.t == self.fail_at:
            raise RuntimeError(f"Counter failed on purpose at step {self.t}")
        if self.t == self.exit_at:
            os._exit(3)
        self.total += float(action[0])
        return self._obs(), float(action[0]), False, self.t >= self.length, {}


def counter_xy(env) -> np.ndarray:
    return np.asarray([env.t, env.total], np.float32)
