"""Lehman and Stanley's medium and hard mazes as MJX point-mass mazes (``ls-medium``, ``ls-hard``).

Lehman and Stanley (2011, "Abandoning objectives: evolution through the search for novelty
alone", figures 2 and 3) test novelty search on two deceptive mazes whose walls are line
segments: in the hard maze the shortest way to the goal (top left) starts by moving away from
it, and the fitness gradient (the distance to the goal) leads into a dead end below it. The
thesis's figure 1 is the hard maze, and its section 9.3 asks whether learned behaviour metrics
hold on "a broader spectrum of deceptive environments"; these mazes are that test
(docs/ENVS.md, docs/RESULTS.md "Generality").

The walls, start and goal are the published map files' numbers (``medium_maze.txt`` and
``hard_maze.txt`` of the novelty-search code accompanying the paper, as its port
``yaricom/goNEAT_NS``'s ``data/`` holds them: eleven segments each, boundaries included, in map
units with y pointing down). They are scaled to the point mass at ``SCALE`` = 0.05 m per map unit
(the hard maze spans 9.75 m, the medium 14.5 m by 6.5 m, the size of the thesis's 15 m by 11 m
Deceptive Maze), y flipped, centred on the origin.

The robot, controls and rewards are the Deceptive Maze's (``envs.maze.Maze``: point.xml's ball,
two motors, velocities clipped at 5 m/s, reward ``1 - d / 5``, +2500 and termination within
0.45 m of the goal). Each wall is a row of capsules of radius ``WALL_RADIUS`` at most
``PIECE_LENGTH`` long along its segment, so MJX's bounding-sphere broad phase keeps few pairs
(``envs.maze.required_geom_pairs`` sets the cap) and the exact contact solve applies as on the
Deceptive Maze.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from envs.facts import MAZE_GOAL_RADIUS, SegmentMap
from envs.maze import Maze, point_xml

#: metres per map unit of the published maps
SCALE = 0.05
#: wall half-thickness (m): the published walls are lines
WALL_RADIUS = 0.05
#: the longest capsule of a wall (m): short pieces keep MJX's broad phase tight (1.5 m: the
#: smallest caps, 4 on the medium maze and 3 on the hard, envs.maze.required_geom_pairs)
PIECE_LENGTH = 1.5
#: the exact contact solve runs over the 3 nearest of the capped pairs (``envs.mjx_exact``): the
#: ball touches at most 3 wall pieces at once but the bounding-sphere cap keeps 4 on the medium
#: maze's sharp corners, and 2 ** 4 candidate sets cost 1.6 times 2 ** 3 (docs/BENCHMARKS.md)
SOLVE_ROWS = 3

# The published maps (map units, y down): (x1, y1, x2, y2) per wall, the start and the goal.
# medium_maze.txt: boundaries (5, 5)-(295, 135), start (30, 22), exit (270, 100)
MEDIUM_SEGMENTS = (
    (5, 5, 295, 5),
    (295, 5, 295, 135),
    (295, 135, 5, 135),
    (5, 135, 5, 5),
    (241, 135, 58, 65),
    (114, 5, 73, 42),
    (130, 91, 107, 46),
    (196, 5, 139, 51),
    (219, 125, 182, 63),
    (267, 5, 214, 63),
    (271, 135, 237, 88),
)
MEDIUM_START, MEDIUM_GOAL = (30, 22), (270, 100)
# hard_maze.txt: boundaries (5, 5)-(200, 200), start (36, 184), exit (31, 20)
HARD_SEGMENTS = (
    (5, 5, 5, 200),
    (5, 200, 200, 200),
    (200, 200, 200, 5),
    (200, 5, 5, 5),
    (5, 49, 57, 53),
    (56, 54, 56, 157),
    (57, 106, 158, 162),
    (77, 200, 108, 164),
    (5, 80, 33, 121),
    (200, 146, 87, 91),
    (56, 55, 133, 30),
)
HARD_START, HARD_GOAL = (36, 184), (31, 20)


def to_metres(
    segments: Sequence[Sequence[float]], start: Sequence[float], goal: Sequence[float]
) -> SegmentMap:
    """A published map in map units (y down) as a ``SegmentMap`` in metres (y up), centred on
    the middle of its walls' bounding box."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 2)
    lo, hi = seg.reshape(-1, 2).min(axis=0), seg.reshape(-1, 2).max(axis=0)
    centre = (lo + hi) / 2.0

    def point(p):
        x, y = (np.asarray(p, dtype=np.float64) - centre) * SCALE
        return (round(float(x), 6), round(float(-y), 6))

    walls = tuple(point(a) + point(b) for a, b in seg)
    return SegmentMap(walls, point(start), point(goal))


MEDIUM_MAP = to_metres(MEDIUM_SEGMENTS, MEDIUM_START, MEDIUM_GOAL)
HARD_MAP = to_metres(HARD_SEGMENTS, HARD_START, HARD_GOAL)


def cell_grid(layout: SegmentMap) -> tuple[float, float, float, float]:
    """1 m coverage cells from the lower left corner of ``layout``'s walls."""
    seg = np.asarray(layout.segments, dtype=np.float64).reshape(-1, 2)
    x0, y0 = seg.min(axis=0)
    return (float(x0), float(y0), 1.0, 1.0)


def pieces(
    segment: Sequence[float], max_length: float = PIECE_LENGTH
) -> list[tuple[float, float, float, float]]:
    """Wall ``(x1, y1, x2, y2)`` cut into equal pieces of at most ``max_length``."""
    x1, y1, x2, y2 = (float(v) for v in segment)
    n = max(1, math.ceil(math.hypot(x2 - x1, y2 - y1) / max_length))
    xs, ys = np.linspace(x1, x2, n + 1), np.linspace(y1, y2, n + 1)
    return [(xs[k], ys[k], xs[k + 1], ys[k + 1]) for k in range(n)]


def segment_xml(layout: SegmentMap, max_geom_pairs: int | None = None) -> str:
    """The MJCF of the point mass among ``layout``'s walls, each a row of capsules in the plane
    of the ball's centre (z = 0)."""
    lines, k = [], 0
    for wall in layout.segments:
        for x1, y1, x2, y2 in pieces(wall):
            lines.append(
                f'    <geom name="wall_{k}" type="capsule" size="{WALL_RADIUS}" '
                f'fromto="{x1:.6f} {y1:.6f} 0 {x2:.6f} {y2:.6f} 0" margin="0" contype="1" '
                f'conaffinity="1" rgba="0.7 0.5 0.3 1.0"/>'
            )
            k += 1
    return point_xml("\n".join(lines), layout.goal, max_geom_pairs)


class SegmentMaze(Maze):
    """A point mass among the line-segment walls of ``layout`` (``envs.facts.SegmentMap``), with
    the Deceptive Maze's robot, controls, reward and goal (``envs.maze.Maze``, whose keyword
    options it takes)."""

    has_success = True
    default_n_steps = 1024

    def __init__(
        self,
        layout: SegmentMap,
        *,
        episode_length: int = 1024,
        distance_scale: float = 5.0,
        goal_radius: float = MAZE_GOAL_RADIUS,
        goal_bonus: float = 2500.0,
        terminate_at_goal: bool = True,
        velocity_limit: float = 5.0,
        max_geom_pairs: int | None = None,
        solver: str = "exact",
    ):
        if solver not in ("exact", "mjx"):
            raise ValueError(f"solver must be 'exact' or 'mjx', got {solver!r}")
        self.layout = layout
        self.plot_map = layout
        self.coverage_grid = cell_grid(layout)
        self.maze_map = None
        self.walls = None
        self._set_task(
            "distance",
            layout.start,
            layout.goal,
            distance_scale=distance_scale,
            forward_scale=0.0,
            goal_radius=goal_radius,
            goal_bonus=goal_bonus,
            terminate_at_goal=terminate_at_goal,
            velocity_limit=velocity_limit,
            episode_length=episode_length,
        )
        self.rects = []
        self._compile(lambda cap: segment_xml(layout, cap), max_geom_pairs, solver, SOLVE_ROWS)


class LSMediumMaze(SegmentMaze):
    """Lehman and Stanley's medium maze (``ls-medium``): start top left, goal on the right.
    Its shortest way (13.3 m, docs/ENVS.md) takes 266 steps at the 5 m/s limit, a quarter of
    the 1024-step episode. 500 iterations: in a probe of ``knn`` (docs/RESULTS.md
    "Generality") one seed's coverage grew until about iteration 500 and first reached the
    goal at 398."""

    episode_length = 1024
    default_iterations = 500
    plot_map = MEDIUM_MAP
    coverage_grid = cell_grid(MEDIUM_MAP)

    def __init__(self, **overrides):
        super().__init__(MEDIUM_MAP, **overrides)


class LSHardMaze(SegmentMaze):
    """Lehman and Stanley's hard maze (``ls-hard``): start bottom left, goal top left behind the
    deceptive dead end. Its shortest way (21.7 m, docs/ENVS.md) takes 435 steps at the 5 m/s
    limit, 42% of the 1024-step episode. 300 iterations: in a probe of ``knn`` (docs/RESULTS.md
    "Generality") both seeds' coverage stopped growing by iteration 50."""

    episode_length = 1024
    default_iterations = 300
    plot_map = HARD_MAP
    coverage_grid = cell_grid(HARD_MAP)

    def __init__(self, **overrides):
        super().__init__(HARD_MAP, **overrides)
