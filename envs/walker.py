"""BipedalWalker (thesis section 4.3): Gymnasium's ``BipedalWalker-v3`` on Box2D, through the
host-callback adapter (``envs.host``).

Observation ``[24]`` (hull angle and velocities, joint angles and speeds, leg contacts, 10 lidar
readings), action ``[4]`` joint torques in ``[-1, 1]``, reward as Gymnasium's (forward progress,
minus torque and hull-angle costs, -100 when the hull touches the ground, which ends the
episode). Episodes of 1536 steps in training (thesis Table 10); Gymnasium's own 1600-step limit is
removed (``envs.make`` sets the limit). Behaviour: the hull's (x, y) in Box2D's world units.

Every reset builds a new Box2D world (``FreshWorldWalker``): Gymnasium's env keeps one world
for its life and only replaces the bodies, and the world's history (its broad-phase tree, its
contacts) changes the next episode in the last bits. With a fresh world an episode depends on
its seed alone, so a host env that the adapter reuses gives the episode of a new env.
"""

from __future__ import annotations

import Box2D
import numpy as np
from gymnasium.envs.box2d.bipedal_walker import BipedalWalker

from envs.facts import WALKER_JOINTS
from envs.host import GymSpec, HostEnv

__all__ = ["FreshWorldWalker", "Walker", "hull_xy"]


class FreshWorldWalker(BipedalWalker):
    """Gymnasium's ``BipedalWalker`` (v3) whose every reset starts from a new Box2D world."""

    def reset(self, *, seed=None, options=None):
        self._destroy()  # the old bodies go with their world
        self.world = Box2D.b2World()
        return super().reset(seed=seed, options=options)


def hull_xy(env) -> np.ndarray:
    """The hull's position (x, y) of an unwrapped ``BipedalWalker``: ``[2]``."""
    p = env.hull.position
    return np.asarray([p[0], p[1]], np.float32)


class Walker(HostEnv):
    """``BipedalWalker-v3`` as an nsjax env; ``workers`` processes step it (0: this process)."""

    episode_length = 1536
    has_success = False
    default_iterations, default_n_steps = 200, 1536
    gait_joints = WALKER_JOINTS

    def __init__(self, workers: int | str = 0, hardcore: bool = False):
        kwargs = {"hardcore": True} if hardcore else {}
        super().__init__(GymSpec(make=FreshWorldWalker, behavior=hull_xy, kwargs=kwargs), workers)
