"""Env facts that analysis, plots and the trainer read without a simulator (thesis section 4):
action bounds, termination, the Deceptive Maze's map, goal and gate, the BipedalWalker's joint
angles and the UR5's joint slice of the observation.

Plain Python and NumPy only: importing this module (or ``envs``) loads no MuJoCo, Box2D or
PyBullet; the envs that use these facts import them from here.
"""

from __future__ import annotations

from typing import Any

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
