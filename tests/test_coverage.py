"""Coverage (nsjax.analysis.coverage) against hand counts, and Lehman and Stanley's mazes
(envs.ls_maze): the published numbers, the walls that hold the ball, the coverage grid."""

import numpy as np
import pytest

from nsjax.analysis import coverage


def test_cumulative_cells_hand_count():
    grid = (0.0, 0.0, 1.0, 1.0)
    points = np.array(
        [
            [[0.5, 0.5], [0.9, 0.1], [np.nan, 0.0]],  # one cell (0, 0); NaN left out
            [[1.5, 0.5], [0.2, 0.2], [5.0, 5.0]],  # (1, 0) new, (0, 0) again, (5, 5) invalid
            [[-0.5, 0.5], [1.0, 1.0], [2.0, 2.0]],  # (-1, 0) and (1, 1) new, (2, 2) new
        ]
    )
    valid = np.array([[True, True, True], [True, True, False], [True, True, True]])
    assert coverage.cumulative_cells(points, valid, grid).tolist() == [1, 2, 5]
    assert coverage.cell_index([[1.99, -0.01]], (0.0, 0.0, 0.5, 1.0)).tolist() == [[3, -1]]
    with pytest.raises(ValueError, match="positive"):
        coverage.cell_index([[0.0, 0.0]], (0.0, 0.0, 0.0, 1.0))


def test_seed_coverage_reads_a_run_s_trajectories():
    # 2 iterations, episodes of 3 steps (the second 2 valid), one training env
    traj = {
        "eval_xy": np.array(
            [[[[0.1, 0.1], [1.1, 0.1], [2.1, 0.1]], [[0.1, 1.1], [0.1, 2.1], [9.0, 9.0]]]]
        ),
        "eval_len": np.array([[3, 2]]),
        "rollout_final_xy": np.array([[[[5.5, 5.5]], [[5.6, 5.4]]]]),
    }
    c = coverage.run_coverage(traj, (0.0, 0.0, 1.0, 1.0))
    # trajectories: (0,0) (1,0) (2,0), then (0,1) (0,2); the step past eval_len is left out
    assert c["trajectories"].tolist() == [[3, 5]]
    # ends: (5,5) and the episode's last (2,0); then (5,5) again and the last valid step (0,2)
    assert c["end_points"].tolist() == [[2, 3]]


def test_ls_mazes_published_numbers_and_walls():
    import envs
    from envs import ls_maze
    from envs.facts import SegmentMap

    hard = ls_maze.HARD_MAP
    assert isinstance(hard, SegmentMap) and len(hard.segments) == 11
    # map units (y down) to metres (y up), 0.05 m a unit, centred: the start (36, 184) of a
    # 5..200 box lies (36 - 102.5) * 0.05 = -3.325 m right and (102.5 - 184) * 0.05 below
    assert hard.start == (-3.325, -4.075) and hard.goal == (-3.575, 4.125)
    assert ls_maze.MEDIUM_MAP.start == (-6.0, 2.4)
    facts = envs.info("ls-hard")
    assert facts.has_success and facts.plot_map == hard
    assert facts.coverage_grid == (-4.875, -4.875, 1.0, 1.0)
    assert facts.episode_length == 1024
    pieces = ls_maze.pieces((0.0, 0.0, 3.2, 0.0), max_length=1.5)
    assert len(pieces) == 3 and pieces[-1][2] == pytest.approx(3.2)


@pytest.mark.slow
def test_ls_hard_walls_hold_the_ball():
    import jax
    import jax.numpy as jnp

    import envs
    from envs.ls_maze import WALL_RADIUS
    from envs.maze import _segment_distance

    env = envs.make("ls-hard", episode_length=2000)
    u = env.unwrapped if hasattr(env, "unwrapped") else env.env
    assert u.max_geom_pairs == 3  # the broad phase keeps 3 pairs (envs.maze.required_geom_pairs)
    state = jax.vmap(env.reset)(jax.random.split(jax.random.key(0), 8))
    actions = jnp.sign(jax.random.normal(jax.random.key(1), (150, 8, 2)))

    def f(s, a):
        s = jax.vmap(env.step)(s, a)
        return s, s.obs[:, :2]

    _, xy = jax.jit(lambda s: jax.lax.scan(f, s, actions))(state)
    xy = np.asarray(xy).reshape(-1, 2)
    seg = np.asarray(u.layout.segments)
    clearance = _segment_distance(xy, seg[:, :2], seg[:, 2:]).min(axis=1) - WALL_RADIUS - 0.1
    assert clearance.min() > -0.08  # soft contacts give a few cm, never a wall crossed
    assert np.abs(xy).max() < 4.875 and np.ptp(xy, axis=0).min() > 0.5  # the ball moved
