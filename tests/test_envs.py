"""Tests of the MJX envs (thesis sections 4.2 Swimmer and 4.4 Deceptive Maze).

Every jitted rollout is compiled once per module (fixtures) and shared, so the file stays within
about a minute and a half on two cores. The mazes are stepped beside Gymnasium-Robotics'
PointMaze built from the same map, the Swimmer beside Gymnasium's Swimmer-v5 from the same state.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs import maze as maze_lib
from envs import mjx_exact
from envs.base import NSEnv, terminated

MAZE_BATCH, MAZE_STEPS = 8, 400
SWIM_BATCH, SWIM_STEPS, SWIM_LIMIT = 4, 60, 50
TINY_MAP = [
    [1, 1, 1, 1, 1, 1],
    [1, "r", 0, 0, "g", 1],
    [1, 1, 1, 0, 1, 1],
    [1, 1, 1, 1, 1, 1],
]
TINY_LIMIT, TINY_STEPS = 100, 110


def _rollout_fn(env):
    """jit(keys [B, 2], actions [T, B, A]) -> (first State, dict of [T, B, ...] per step)."""

    def rollout(keys, actions):
        state = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            out = {
                "obs": s.obs,
                "reward": s.reward,
                "done": s.done,
                "truncation": s.info["truncation"],
                "steps": s.info["steps"],
                "terminated": terminated(s),
                "behavior": jax.vmap(env.behavior)(s),
                **{f"metric_{k}": v for k, v in s.metrics.items()},
            }
            return s, out

        _, traj = jax.lax.scan(body, state, actions)
        return state, traj

    return jax.jit(rollout)


def _maze_actions(rng: np.random.Generator, steps: int, batch: int) -> np.ndarray:
    """Uniform random actions for the first third of the batch, bang-bang held for 20 steps for
    the second, bang-bang held for 3 steps for the rest: ``[steps, batch, 2]``."""
    acts = np.empty((steps, batch, 2), np.float32)
    third = batch // 3
    acts[:, :third] = rng.uniform(-1, 1, (steps, third, 2))
    n2 = batch - 2 * third
    acts[:, third : third + n2] = rng.choice([-1.0, 1.0], (steps // 20 + 1, n2, 2)).repeat(20, 0)[
        :steps
    ]
    n3 = batch - third - n2
    acts[:, third + n2 :] = rng.choice([-1.0, 1.0], (steps // 3 + 1, n3, 2)).repeat(3, 0)[:steps]
    return acts


def _pointmaze(maze_map):
    """Gymnasium-Robotics PointMaze on ``maze_map``: episodic, no position noise."""
    gym = pytest.importorskip("gymnasium")
    gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
    gym.register_envs(gymnasium_robotics)
    env = gym.make(
        "PointMaze_UMaze-v3", maze_map=maze_map, continuing_task=False, max_episode_steps=None
    )
    # PointMazeEnv forwards its kwargs to MujocoEnv too, which rejects position_noise_range
    env.unwrapped.position_noise_range = 0.0
    return env


# -- fixtures: one compile per env ------------------------------------------------------------


@pytest.fixture(scope="module")
def maze_env():
    return envs.make("maze")


@pytest.fixture(scope="module")
def maze_run(maze_env):
    acts = _maze_actions(np.random.default_rng(0), MAZE_STEPS, MAZE_BATCH)
    keys = jax.random.split(jax.random.PRNGKey(0), MAZE_BATCH)
    fn = _rollout_fn(maze_env)
    first, traj = fn(keys, jnp.asarray(acts))
    traj = jax.tree_util.tree_map(np.asarray, traj)
    return {"fn": fn, "keys": keys, "acts": acts, "first": first, "traj": traj}


@pytest.fixture(scope="module")
def tiny_run():
    env = envs.make("maze", episode_length=TINY_LIMIT, maze_map=TINY_MAP)
    acts = np.zeros((TINY_STEPS, 3, 2), np.float32)
    acts[:, 0, 0] = 1.0  # straight to the goal
    acts[:, 1, 0] = -1.0  # into the left wall, until the time limit
    acts[:, 2] = np.random.default_rng(1).choice([-1.0, 1.0], (TINY_STEPS, 2))
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    _, traj = _rollout_fn(env)(keys, jnp.asarray(acts))
    return env, acts, jax.tree_util.tree_map(np.asarray, traj)


@pytest.fixture(scope="module")
def swim_env():
    return envs.make("swimmer", episode_length=SWIM_LIMIT)


@pytest.fixture(scope="module")
def swim_run(swim_env):
    acts = np.random.default_rng(2).uniform(-1, 1, (SWIM_STEPS, SWIM_BATCH, 2)).astype(np.float32)
    acts[:, -1] = 1.0  # one bang-bang env, to reach the joint limits
    acts[SWIM_STEPS // 2 :, -1] = -1.0
    keys = jax.random.split(jax.random.PRNGKey(2), SWIM_BATCH)
    fn = _rollout_fn(swim_env)
    first, traj = fn(keys, jnp.asarray(acts))
    return {
        "fn": fn,
        "keys": keys,
        "acts": acts,
        "first": first,
        "traj": jax.tree_util.tree_map(np.asarray, traj),
    }


# -- registry and contract --------------------------------------------------------------------


def test_make_unknown_name_raises():
    with pytest.raises(
        ValueError, match="unknown env 'nope'.*known envs: ls-hard, ls-medium, maze, open-maze"
    ):
        envs.make("nope")
    with pytest.raises(ValueError, match="episode_length"):
        envs.make("open-maze", episode_length=0)


@pytest.mark.parametrize(
    "name, obs, limit, success",
    [("maze", 4, 1024, True), ("open-maze", 4, 512, False), ("swimmer", 8, 1024, False)],
)
def test_contract(name, obs, limit, success):
    env = envs.make(name)
    assert isinstance(env.unwrapped, NSEnv)
    assert env.observation_size == obs and env.action_size == 2
    assert env.episode_length == limit and env.unwrapped.episode_length == limit
    assert env.has_success is success
    assert env.mj_model is not None and env.backend == "mjx"
    reset = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    stepped = jax.eval_shape(env.step, reset, jnp.zeros(2))
    assert reset.obs.shape == (obs,) and reset.obs.dtype == jnp.float32
    assert set(reset.metrics) == set(stepped.metrics)
    assert ("success" in reset.metrics) is success
    assert {"truncation", "steps"} <= set(stepped.info)
    assert jax.eval_shape(env.behavior, stepped).shape == (2,)


# -- the Deceptive Maze -----------------------------------------------------------------------


def test_maze_map_and_cap(maze_env):
    inner = maze_env.unwrapped
    np.testing.assert_allclose(inner.start, [0.0, 2.0])
    np.testing.assert_allclose(inner.goal, [0.0, -4.0])
    assert len(inner.rects) == int(inner.walls.sum()) == 77
    assert inner.max_geom_pairs == 3
    # the merged variant covers exactly the same cells with fewer boxes
    rects = maze_lib.merge_walls(inner.walls)
    cover = np.zeros_like(inner.walls, dtype=int)
    for i0, j0, rows, cols in rects:
        cover[i0 : i0 + rows, j0 : j0 + cols] += 1
    assert (cover == inner.walls).all() and len(rects) == 19


def test_maze_matches_pointmaze(maze_run):
    """Same map, same actions: positions within 0.01 m over the first 100 steps.

    Later, float32 against float64 differences of about 1e-3 m get amplified where the ball
    rolls over a wall's corner, after which single trajectories part (by 1.7 m after 400 steps in
    one env here; MJX's own solver parts there too); most stay within 0.01 m over all 400.
    """
    acts, traj = maze_run["acts"], maze_run["traj"]
    goal = np.array([0.0, -4.0])
    worst = []
    for b in range(MAZE_BATCH):
        ref = _pointmaze(maze_lib.DECEPTIVE_MAP)
        ref_obs, _ = ref.reset(seed=0)
        np.testing.assert_allclose(ref_obs["observation"], [0.0, 2.0, 0.0, 0.0])
        np.testing.assert_allclose(ref_obs["desired_goal"], goal)
        ours = traj["obs"][:, b]
        pos, vel, rew = [], [], []
        for t in range(MAZE_STEPS):
            obs, _, term, _, _ = ref.step(acts[t, b])
            pos.append(obs["achieved_goal"])
            vel.append(obs["observation"][2:])
            d = np.linalg.norm(obs["achieved_goal"] - goal)
            rew.append(1.0 - d / 5.0 + 2500.0 * (d <= 0.45))
            assert not term
        pos, vel, rew = np.array(pos), np.array(vel), np.array(rew)
        err = np.linalg.norm(ours[:, :2] - pos, axis=-1)
        assert err[:100].max() < 0.01, (b, err[:100].max())
        assert np.abs(ours[:100, 2:] - vel[:100]).max() < 0.05
        np.testing.assert_allclose(traj["reward"][:100, b], rew[:100], atol=0.005)
        worst.append(err.max())
    assert np.median(worst) < 0.01, worst


def test_maze_reward_and_metrics(maze_run):
    traj = maze_run["traj"]
    d = np.linalg.norm(traj["obs"][..., :2] - np.array([0.0, -4.0]), axis=-1)
    np.testing.assert_allclose(traj["metric_distance"], d, atol=1e-5)
    np.testing.assert_allclose(traj["reward"], 1.0 - d / 5.0, atol=1e-5)
    np.testing.assert_array_equal(traj["behavior"], traj["obs"][..., :2])
    assert (traj["metric_success"] == 0).all() and (traj["done"] == 0).all()


def test_maze_batch_deterministic_no_nan(maze_run):
    first, traj = maze_run["first"], maze_run["traj"]
    assert first.obs.shape == (MAZE_BATCH, 4)
    np.testing.assert_array_equal(first.obs, np.tile([0.0, 2.0, 0.0, 0.0], (MAZE_BATCH, 1)))
    assert traj["obs"].shape == (MAZE_STEPS, MAZE_BATCH, 4)
    assert np.isfinite(traj["obs"]).all() and np.isfinite(traj["reward"]).all()
    _, again = maze_run["fn"](maze_run["keys"], jnp.asarray(maze_run["acts"]))
    np.testing.assert_array_equal(np.asarray(again["obs"]), traj["obs"])
    # the velocity is clipped to 5 before each step (the motors add 0.24 m/s at most in one)
    assert np.abs(traj["obs"][..., 2:]).max() < 6.0


def _wall_penetration(walls: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """How far the ball (radius 0.1) reaches into the nearest wall cell: ``[...]`` metres."""
    height, width = walls.shape
    ii, jj = np.nonzero(walls)
    boxes = np.stack([jj + 0.5 - width / 2, height / 2 - (ii + 0.5), 0.5 + 0 * ii, 0.5 + 0 * ii], 1)
    dist = maze_lib._box_distance(xy.reshape(-1, 2), boxes) + maze_lib.COLLISION_RADIUS
    return (maze_lib.BALL_RADIUS - dist.min(axis=1)).reshape(xy.shape[:-1])


def test_maze_ball_stays_out_of_walls(maze_run, maze_env):
    xy = maze_run["traj"]["obs"][..., :2]
    walls = maze_env.unwrapped.walls
    assert (np.abs(xy[..., 0]) < 7.5 - 1.0).all() and (np.abs(xy[..., 1]) < 5.5 - 1.0).all()
    # the soft contacts let a ball at 5 m/s about 0.05 m into a wall (as in the reference), but
    # its centre never enters a wall cell
    assert _wall_penetration(walls, xy).max() < 0.07


def test_exact_solve_matches_native_mujoco(maze_run, maze_env):
    """On states in contact, the exact contact solve (with the geom-pair cap) gives native
    MuJoCo's constraint forces (float64, Newton, every wall tested)."""
    import mujoco

    inner = maze_env.unwrapped
    obs = maze_run["traj"]["obs"].reshape(-1, 4)
    pen = _wall_penetration(inner.walls, obs[:, :2])
    idx = np.argsort(-pen)[:16]  # the deepest contacts
    ctrl = np.random.default_rng(4).uniform(-1, 1, (16, 2)).astype(np.float32)
    data = jax.vmap(lambda o, c: inner._data0.replace(qpos=o[:2], qvel=o[2:], ctrl=c))(
        jnp.asarray(obs[idx]), jnp.asarray(ctrl)
    )
    ours = jax.jit(jax.vmap(mjx_exact.forward, (None, 0)))(inner._mjx_model, data)
    native = mujoco.MjData(inner.mj_model)
    forces = []
    for k, i in enumerate(idx):
        native.qpos[:], native.qvel[:], native.ctrl[:] = obs[i, :2], obs[i, 2:], ctrl[k]
        mujoco.mj_forward(inner.mj_model, native)
        forces.append(native.qfrc_constraint.copy())
        np.testing.assert_allclose(ours.qacc[k], native.qacc, rtol=1e-3, atol=0.05)
    assert (np.abs(np.array(forces)).max(axis=1) > 1.0).sum() >= 8  # really in contact


# -- a custom tiny map: goal, bonus, truncation -------------------------------------------------


def test_tiny_map_goal_terminates_with_bonus(tiny_run):
    env, _, traj = tiny_run
    inner = env.unwrapped
    np.testing.assert_allclose(inner.start, [-1.5, 0.5])
    np.testing.assert_allclose(inner.goal, [1.5, 0.5])
    done = traj["done"][:, 0]
    k = int(np.argmax(done))
    assert done[k] == 1 and (done[:k] == 0).all() and 0 < k < TINY_LIMIT - 1
    d = np.linalg.norm(traj["obs"][k, 0, :2] - inner.goal)
    assert d <= 0.45 < np.linalg.norm(traj["obs"][k - 1, 0, :2] - inner.goal)
    np.testing.assert_allclose(traj["reward"][k, 0], 1 - d / 5 + 2500, rtol=1e-6)
    assert traj["reward"][k - 1, 0] < 2
    assert traj["metric_success"][k, 0] == 1 and traj["terminated"][k, 0] == 1
    assert traj["truncation"][k, 0] == 0


def test_tiny_map_truncation_at_time_limit(tiny_run):
    _, _, traj = tiny_run
    t = TINY_LIMIT - 1  # index of the step that reaches the limit
    assert (traj["done"][:t, 1] == 0).all()
    assert traj["done"][t, 1] == 1 and traj["truncation"][t, 1] == 1
    assert traj["terminated"][t, 1] == 0 and traj["steps"][t, 1] == TINY_LIMIT


def test_tiny_map_ball_stays_inside(tiny_run):
    env, _, traj = tiny_run
    xy = traj["obs"][..., :2]
    assert np.isfinite(xy).all()
    assert _wall_penetration(env.unwrapped.walls, xy).max() < 0.07


def test_tiny_map_matches_pointmaze(tiny_run):
    _, acts, traj = tiny_run
    ref = _pointmaze(TINY_MAP)
    ref.reset(seed=0)
    for t in range(TINY_STEPS):
        obs, _, term, _, _ = ref.step(acts[t, 2])
        assert np.abs(traj["obs"][t, 2] - obs["observation"]).max() < 0.01
        assert not term


def test_map_errors():
    with pytest.raises(ValueError, match="same length"):
        maze_lib.Maze([[1, 1], [1]])
    with pytest.raises(ValueError, match="unknown maze cell"):
        maze_lib.Maze([[1, "x", "r", "g"]])
    with pytest.raises(ValueError, match="start"):
        maze_lib.Maze([[1, 0, "g"]])
    with pytest.raises(ValueError, match="reward"):
        maze_lib.Maze([["r", "g"]], reward="speed")


# -- the Open Maze --------------------------------------------------------------------------


def test_open_maze():
    env = envs.make("open-maze", fitness=True)
    plain = envs.make("open-maze", fitness=False)
    assert env.unwrapped.rects == [] and env.unwrapped.goal is None
    acts = jnp.asarray(np.random.default_rng(3).uniform(-1, 1, (50, 2, 2)), jnp.float32)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    first, traj = _rollout_fn(env)(keys, acts)
    np.testing.assert_array_equal(first.obs, np.zeros((2, 4)))
    np.testing.assert_allclose(traj["reward"], 0.1 * traj["obs"][..., 2], rtol=1e-6)
    assert (np.asarray(traj["done"]) == 0).all()
    assert set(first.metrics) == {"x_velocity", "distance_from_start"}
    # without fitness the reward is 0 (checked on the reward alone: a second compile costs ~5 s)
    assert plain.unwrapped.reward_type == "none"
    assert float(plain.unwrapped._reward(jnp.zeros(2), jnp.ones(2), jnp.zeros(()))) == 0.0


# -- the Swimmer ----------------------------------------------------------------------------


def test_swimmer_matches_gymnasium(swim_run):
    """From our reset state, Gymnasium's Swimmer-v5 gives the same observations and rewards."""
    gym = pytest.importorskip("gymnasium")
    first, traj, acts = swim_run["first"], swim_run["traj"], swim_run["acts"]
    qpos0 = np.asarray(first.pipeline_state.qpos, np.float64)
    qvel0 = np.asarray(first.pipeline_state.qvel, np.float64)
    worst_obs = worst_rew = 0.0
    for b in range(SWIM_BATCH):
        ref = gym.make("Swimmer-v5")
        ref.reset(seed=b)
        ref.unwrapped.set_state(qpos0[b], qvel0[b])
        for t in range(SWIM_STEPS):
            obs, rew, term, trunc, _ = ref.step(acts[t, b])
            assert not term and not trunc
            worst_obs = max(worst_obs, np.abs(traj["obs"][t, b] - obs).max())
            worst_rew = max(worst_rew, abs(traj["reward"][t, b] - rew))
    assert worst_obs < 5e-4 and worst_rew < 5e-4, (worst_obs, worst_rew)
    # the bang-bang env hits the +-100 degree joint limits
    assert np.abs(traj["obs"][:, -1, 1:3]).max() > np.deg2rad(99)


def test_swimmer_reset_noise_and_determinism(swim_run):
    first = swim_run["first"]
    qpos, qvel = np.asarray(first.pipeline_state.qpos), np.asarray(first.pipeline_state.qvel)
    assert qpos.shape == (SWIM_BATCH, 5) and qvel.shape == (SWIM_BATCH, 5)
    assert np.abs(qpos).max() <= 0.1 and np.abs(qvel).max() <= 0.1
    assert np.unique(qpos[:, 0]).size == SWIM_BATCH  # different keys, different starts
    np.testing.assert_array_equal(first.obs, np.concatenate([qpos[:, 2:], qvel], axis=1))
    again, traj = swim_run["fn"](swim_run["keys"], jnp.asarray(swim_run["acts"]))
    np.testing.assert_array_equal(np.asarray(again.obs), np.asarray(first.obs))
    np.testing.assert_array_equal(np.asarray(traj["obs"]), swim_run["traj"]["obs"])


def test_swimmer_steps_and_truncation(swim_run):
    traj = swim_run["traj"]
    assert traj["obs"].shape == (SWIM_STEPS, SWIM_BATCH, 8)
    assert np.isfinite(traj["obs"]).all() and np.isfinite(traj["reward"]).all()
    t = SWIM_LIMIT - 1
    assert (traj["done"][:t] == 0).all() and (traj["done"][t] == 1).all()
    assert (traj["truncation"][t] == 1).all() and (traj["terminated"] == 0).all()
    ctrl = 1e-4 * (swim_run["acts"] ** 2).sum(-1)
    np.testing.assert_allclose(traj["metric_reward_ctrl"], -ctrl, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(
        traj["reward"], traj["metric_x_velocity"] - ctrl, rtol=1e-5, atol=1e-5
    )
    np.testing.assert_array_equal(traj["behavior"][..., 0], traj["metric_x_position"])
