"""Env facts that analysis, plots and the trainer read without a simulator (thesis section 4):
action bounds, termination, the Deceptive Maze's map, goal and gate, the BipedalWalker's joint
angles and the UR5's joint slice of the observation.

Plain Python and NumPy only (the maze's path classifier, ``maze_path``, among them): importing
this module (or ``envs``) loads no MuJoCo, Box2D or PyBullet; the envs that use these facts
import them from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

#: every nsjax env's action space is [ACTION_LOW, ACTION_HIGH]^action_size
ACTION_LOW = -1.0
ACTION_HIGH = 1.0


def terminated(state: Any) -> Any:
    """1.0 where the task (not the time limit) ended the episode; same shape as ``state.done``
    (Brax's ``EpisodeWrapper`` sets ``info['truncation']``)."""
    return state.done * (1.0 - state.info["truncation"])


#: the Double Deceptive Maze of the thesis (fig. 6): 15 wide, 11 tall, start (0, 2), goal (0, -4)
DECEPTIVE_MAP: list[list[Any]] = [
    [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
    [1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 1, 0, "r", 0, 1, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 1, 1, 0, 1, 1, 0, 0, 0, 0, 1],
    [1, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 1, 0, 1],
    [1, 0, 1, 0, 0, 0, 1, 0, 1, 0, 0, 0, 1, 0, 1],
    [1, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 1],
    [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1],
    [1, 0, 0, 0, 0, 0, 1, "g", 1, 0, 0, 0, 0, 0, 1],
    [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
]


class SegmentMap(NamedTuple):
    """A maze whose walls are line segments (``envs.ls_maze``), in metres: ``segments`` of
    ``(x1, y1, x2, y2)``, the ``start`` and the ``goal`` ``(x, y)``. Trajectory plots draw it
    (an env's ``plot_map``) as they draw a cell map like ``DECEPTIVE_MAP``."""

    segments: tuple[tuple[float, float, float, float], ...]
    start: tuple[float, float]
    goal: tuple[float, float]


#: the Deceptive Maze's goal (the ``"g"`` cell of ``DECEPTIVE_MAP``) and the distance to it at
#: which an episode succeeds and ends (``envs.maze.Maze``'s ``goal_radius``)
MAZE_GOAL = (0.0, -4.0)
MAZE_GOAL_RADIUS = 0.45
#: one env step moves the ball at most 5 m/s * 0.01 s; a recorded trajectory may stop one step
#: short of the goal, so success is read off a trajectory with this much slack
MAZE_STEP_SLACK = 0.05
#: the top of the Deceptive Maze's bottom corridor: y below this is row 7 or lower
MAZE_GATE_Y = -2.5

#: BipedalWalker-v3 observation indices of the hip and knee angles (knees offset by +1 rad)
WALKER_JOINTS = {"hip 1": 4, "knee 1": 6, "hip 2": 9, "knee 2": 11}

#: the UR5 reach task's observation slice of the six joint angles (``envs.ur5``)
UR5_JOINTS = slice(6, 12)

#: the Deceptive Maze's two corridors from the start to the goal (``maze_path``, Table 12)
MAZE_PATHS = ("left", "right")
#: the Deceptive Maze's dead end, the local optimum: the lower two cells of the central corridor
#: below the start (x in [-0.5, 0.5], y in [-1.5, 0.5]; wall row 7 below it), where fitness
#: alone ends (thesis figure 30)
MAZE_DEAD_END = ((-0.5, 0.5), (-1.5, 0.5))


def _valid(xy, length) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"a maze trajectory must be [T, 2], got shape {xy.shape}")
    n = xy.shape[0] if length is None else int(np.clip(int(length), 0, xy.shape[0]))
    return xy[:n]


def goal_step(
    xy,
    length=None,
    goal: Sequence[float] = MAZE_GOAL,
    radius: float = MAZE_GOAL_RADIUS + MAZE_STEP_SLACK,
) -> int:
    """First step at which a trajectory is within ``radius`` of ``goal``, or -1 if never.

    Args:
      xy: ``[T, 2]`` positions; length: valid steps (``None``: all T).
    """
    p = _valid(xy, length)
    hit = np.linalg.norm(p - np.asarray(goal, dtype=np.float64), axis=1) <= radius
    return int(np.argmax(hit)) if hit.any() else -1


def maze_path(
    xy,
    length=None,
    *,
    goal: Sequence[float] = MAZE_GOAL,
    radius: float = MAZE_GOAL_RADIUS + MAZE_STEP_SLACK,
    gate_y: float = MAZE_GATE_Y,
    min_abs_x: float = 1.0,
) -> str:
    """Which corridor a Deceptive Maze trajectory took to the goal: 'left', 'right' or 'none'.

    Args:
      xy: ``[T, 2]`` ball positions; length: valid steps (``None``: all T).
      goal, radius: the goal and the distance that counts as reaching it.
      gate_y: the top of the bottom corridor (the y of the wall row's lower edge, -2.5).
      min_abs_x: how far from the mirror axis the crossing must be to be named.

    Returns 'none' when the goal is never reached (or reached without ever having been above
    ``gate_y``, or the crossing is within ``min_abs_x`` of x = 0, which the map's walls rule
    out). Otherwise the side (x < 0: 'left', x > 0: 'right') at the last step above ``gate_y``
    before the goal is first reached, i.e. the gap in the wall row it came through last.
    """
    p = _valid(xy, length)
    t_goal = goal_step(p, None, goal, radius)
    if t_goal < 0:
        return "none"
    above = np.nonzero(p[:t_goal, 1] > gate_y)[0]
    if above.size == 0:
        return "none"
    x = p[above[-1], 0]
    if x <= -min_abs_x:
        return "left"
    if x >= min_abs_x:
        return "right"
    return "none"


class DeceptiveMazeFacts:
    """What the Deceptive Maze declares (``envs.base.NSEnv``'s facts), on MJX
    (``envs.maze.DeceptiveMaze``) and on Gymnasium-Robotics (``envs.native.NativeMaze``)."""

    episode_length = 1024
    default_iterations, default_n_steps = 100, 1024
    has_success = True
    outcomes = MAZE_PATHS
    plot_map = DECEPTIVE_MAP
    coverage_grid = (-7.5, -5.5, 1.0, 1.0)  # the map's cells
    dead_end = MAZE_DEAD_END
    classify = staticmethod(maze_path)
