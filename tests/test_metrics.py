"""nsjax.analysis.metrics: unique trajectories, Deceptive Maze paths, success (thesis 6.4, 7.2)."""

from __future__ import annotations

import numpy as np
import pytest

from nsjax.analysis import metrics
from nsjax.analysis.plots import DECEPTIVE_MAZE, cell_center


def through(*points, step=0.05):
    """A trajectory ``[T, 2]`` along straight segments between waypoints, ``step`` apart."""
    out = [np.asarray(points[0], float)]
    for a, b in zip(points[:-1], points[1:], strict=True):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step)))
        out += [a + (b - a) * t for t in np.linspace(0, 1, n + 1)[1:]]
    return np.stack(out).astype(np.float32)


def assert_in_free_cells(xy, maze_map=DECEPTIVE_MAZE):
    """Every point lies in a free cell of the map (the test paths do not go through walls)."""
    h, w = len(maze_map), len(maze_map[0])
    for x, y in xy:
        j, i = int(np.floor(x + w / 2)), int(np.floor(h / 2 - y))
        assert maze_map[i][j] != 1, f"({x:.2f}, {y:.2f}) is inside wall cell ({i}, {j})"


START, GOAL = (0.0, 2.0), (0.0, -4.0)
LEFT = through(START, (0, 3), (-6, 3), (-6, -3), (0, -3), GOAL)
RIGHT = through(START, (0, 3), (6, 3), (6, -3), (0, -3), GOAL)
STUCK = through(START, (0, -1))  # the local optimum above the goal
WANDER = through(START, (0, 3), (-6, 3), (-6, -3), (-3, -3))  # left corridor, goal not reached
# down the left, along the bottom to the right gate, up it and back down to the goal: 'right'
BOTH = through(START, (0, 3), (-6, 3), (-6, -3), (6, -3), (6, 0), (6, -3), (0, -3), GOAL)


def test_map_geometry():
    assert cell_center(3, 7, DECEPTIVE_MAZE) == (0.0, 2.0)  # 'r'
    assert cell_center(9, 7, DECEPTIVE_MAZE) == (0.0, -4.0)  # 'g'
    assert DECEPTIVE_MAZE[3][7] == "r" and DECEPTIVE_MAZE[9][7] == "g"
    # the wall row between the upper part and the bottom corridor has only the two gaps
    assert [j for j, c in enumerate(DECEPTIVE_MAZE[7]) if c != 1] == [1, 13]


def test_plots_map_is_the_envs_map():
    maze = pytest.importorskip("envs.maze")
    assert DECEPTIVE_MAZE == maze.DECEPTIVE_MAP


@pytest.mark.parametrize(
    "xy, path",
    [(LEFT, "left"), (RIGHT, "right"), (STUCK, "none"), (WANDER, "none"), (BOTH, "right")],
)
def test_maze_path(xy, path):
    assert_in_free_cells(xy)
    assert metrics.maze_path(xy) == path
    assert metrics.reached_goal(xy) == (path != "none")


def test_maze_path_is_mirror_symmetric():
    mirror = LEFT * np.array([-1, 1], np.float32)
    assert metrics.maze_path(mirror) == "right"


def test_maze_path_respects_length_and_padding():
    """A padded trajectory is read up to its length; frozen padding changes nothing."""
    t = len(LEFT)
    padded = np.concatenate([LEFT, np.repeat(LEFT[-1:], 50, axis=0)])
    assert metrics.maze_path(padded, t) == "left"
    assert metrics.maze_path(padded, t // 2) == "none"  # cut before the goal
    goal_at = metrics.goal_step(LEFT)
    assert 0 < goal_at < t
    assert np.linalg.norm(LEFT[goal_at] - GOAL) <= metrics.MAZE_GOAL_RADIUS + 0.05


def test_maze_paths_and_distinct():
    xy = np.stack(
        [np.pad(p, ((0, 600 - len(p)), (0, 0)), mode="edge") for p in (LEFT, STUCK, RIGHT, LEFT)]
    )
    lengths = [len(LEFT), len(STUCK), len(RIGHT), len(LEFT)]
    paths = metrics.maze_paths(xy, lengths)
    assert paths == ["left", "none", "right", "left"]
    assert metrics.distinct_successful_paths(paths) == 2
    assert metrics.distinct_successful_paths(["left", "none", "left"]) == 1
    assert metrics.distinct_successful_paths(["none"]) == 0


DIST = np.array(
    [
        [0.0, 3.0, 1.0, 5.0],
        [3.0, 0.0, 4.0, 6.0],
        [1.0, 4.0, 0.0, 2.0],
        [5.0, 6.0, 2.0, 0.0],
    ]
)


def test_unique_vs_all():
    np.testing.assert_array_equal(metrics.unique_vs_all_mask(DIST), [False, True, False, False])
    assert metrics.unique_vs_all(DIST) == 1
    assert metrics.unique_vs_all(DIST, threshold=0.5) == 4
    assert metrics.unique_vs_all(DIST, threshold=10) == 0
    assert metrics.unique_vs_all(np.zeros((1, 1))) == 1  # alone, it is unique
    # strictly above: a distance equal to the threshold does not count
    assert metrics.unique_vs_all(np.array([[0, 2.5], [2.5, 0]])) == 0


def test_unique_vs_later():
    # 0: d(0, 2) = 1 is within 2.5; 1: d = 4, 6 later, both farther; 2: d(2, 3) = 2 within;
    # 3: the last, with nothing after it
    np.testing.assert_array_equal(metrics.unique_vs_later_mask(DIST), [False, True, False, True])
    assert metrics.unique_vs_later(DIST) == 2
    assert metrics.unique_vs_later(DIST, threshold=0.5) == 4
    assert metrics.unique_vs_later(DIST, threshold=10) == 1  # the last always counts
    assert metrics.unique_vs_later(np.zeros((1, 1))) == 1
    assert metrics.unique_vs_later(np.zeros((0, 0))) == 0
    assert metrics.unique_vs_later(np.array([[0, 2.5], [2.5, 0]])) == 1  # strictly above
    # a cluster of three near-equal trajectories and one far away: the cluster counts once
    # here (its last member), zero against all, and once by the consecutive rule (its first)
    cluster = np.array(
        [
            [0.0, 1.0, 0.5, 9.0],
            [1.0, 0.0, 1.0, 9.0],
            [0.5, 1.0, 0.0, 9.0],
            [9.0, 9.0, 9.0, 0.0],
        ]
    )
    np.testing.assert_array_equal(metrics.unique_vs_later_mask(cluster), [0, 0, 1, 1])
    assert metrics.unique_vs_all(cluster) == 1 and metrics.unique_consecutive(cluster) == 2
    # only the upper triangle is read: the order of the trajectories matters
    assert metrics.unique_vs_later(np.triu(DIST) + np.tril(np.full((4, 4), 9.0), -1)) == 2


def test_unique_consecutive():
    # policy 1 counts; d(2,1) = 3 and d(3,2) = 4 count; d(4,3) = 2 does not
    np.testing.assert_array_equal(metrics.unique_consecutive_mask(DIST), [True, True, True, False])
    assert metrics.unique_consecutive(DIST) == 3
    assert metrics.unique_consecutive(DIST, threshold=10) == 1  # the first always counts
    # ten policies all far from their predecessors: 10/10 is reachable
    far = np.full((10, 10), 9.0)
    np.fill_diagonal(far, 0.0)
    assert metrics.unique_consecutive(far) == 10


def test_unique_consecutive_from_trajectories():
    t = np.linspace(0, 5, 20, dtype=np.float32)
    line = lambda y: np.stack([t, np.full_like(t, y)], axis=1)
    trajs = np.stack([line(0.0), line(3.0), line(3.1), line(-1.0)])
    # distances to the predecessor: 3.0, 0.1, 4.1
    assert metrics.unique_consecutive(trajs) == 3
    np.testing.assert_array_equal(metrics.unique_consecutive_mask(trajs), [1, 1, 0, 1])
    # with lengths: policies 2 and 3 cut at the same step stay 0.1 apart; the others differ
    assert metrics.unique_consecutive(trajs, lengths=[20, 10, 10, 20]) == 3
    assert metrics.unique_consecutive(trajs, lengths=[20, 10, 20, 20]) == 4


def test_first_success_and_rates():
    succ = np.array([[0, 0, 0.25, 1.0], [0, 0, 0, 0], [np.nan, 0.5, 0, 0]])
    np.testing.assert_array_equal(metrics.first_success(succ), [2, -1, 1])
    np.testing.assert_array_equal(metrics.first_success(succ, level=0.5), [3, -1, -1])
    assert metrics.runs_solved(succ) == 2
    np.testing.assert_allclose(metrics.success_rate(succ), [0.3125, 0.0, 0.5 / 3])
    assert np.isnan(metrics.success_rate(np.full((1, 3), np.nan))[0])
    np.testing.assert_array_equal(metrics.first_success([0, 1, 1]), [1])  # one run, [I]


def test_at_iterations():
    ret = np.arange(12.0).reshape(2, 6)
    np.testing.assert_array_equal(metrics.at_iterations(ret, [1, 5]), [[1, 5], [7, 11]])
