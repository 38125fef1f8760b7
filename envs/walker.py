"""BipedalWalker (thesis section 4.3): Gymnasium's ``BipedalWalker-v3`` on Box2D, through the
host-callback adapter (``envs.host``).

Observation ``[24]`` (hull angle and velocities, joint angles and speeds, leg contacts, 10 lidar
readings), action ``[4]`` joint torques in ``[-1, 1]``, reward as Gymnasium's (forward progress,
minus torque and hull-angle costs, -100 when the hull touches the ground, which ends the
episode). Episodes of 1536 steps in training (thesis Table 10); Gymnasium's own 1600-step limit is
removed (``envs.make`` sets the limit). Behaviour: the hull's (x, y) in Box2D's world units.
"""

from __future__ import annotations

import numpy as np

from envs.host import GymSpec, HostEnv

__all__ = ["Walker", "hull_xy"]


def hull_xy(env) -> np.ndarray:
    """The hull's position (x, y) of an unwrapped ``BipedalWalker``: ``[2]``."""
    p = env.hull.position
    return np.asarray([p[0], p[1]], np.float32)


class Walker(HostEnv):
    """``BipedalWalker-v3`` as an nsjax env; ``workers`` processes step it (0: this process)."""

    episode_length = 1536
    has_success = False

    def __init__(self, workers: int = 0, hardcore: bool = False):
        kwargs = {"hardcore": True} if hardcore else {}
        super().__init__(GymSpec(make="BipedalWalker-v3", behavior=hull_xy, kwargs=kwargs), workers)
