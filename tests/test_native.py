"""``--backend native`` (envs/native.py): the Gymnasium references of the MJX envs on the host
adapter, against Gymnasium (Swimmer-v5) and Gymnasium-Robotics (PointMaze) stepped by hand."""

from __future__ import annotations

import gymnasium as gym
import jax
import numpy as np
import pytest

import envs
from envs.host import host_seed


def _run(env, keys, acts):
    @jax.jit
    def run(keys, acts):
        s = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.reward, s.done, jax.vmap(env.behavior)(s))

        return s, jax.lax.scan(body, s, acts)[1]

    return jax.device_get(run(keys, acts)[1])


def test_native_swimmer_equals_swimmer_v5_by_hand():
    env = envs.make("swimmer", backend="native", episode_length=100)
    keys = jax.random.split(jax.random.key(4), 2)
    acts = np.random.default_rng(0).uniform(-1, 1, (30, 2, 2)).astype(np.float32)
    obs, rew, done, xy = _run(env, keys, acts)
    env.close()
    for b in range(2):
        ref = gym.make("Swimmer-v5")
        ref.reset(seed=host_seed(np.asarray(jax.random.key_data(keys[b]))))
        for t in range(30):
            o, r, *_ = ref.step(acts[t, b])
            np.testing.assert_array_equal(obs[t, b], o.astype(np.float32))
            assert np.float32(r) == rew[t, b]
            np.testing.assert_array_equal(xy[t, b], ref.unwrapped.data.qpos[:2].astype(np.float32))
    assert not done.any()


def test_native_maze_is_pointmaze_with_the_nsjax_reward():
    """Same observations as Gymnasium-Robotics' PointMaze by hand; reward ``1 - d/5`` (the MJX
    maze's fidelity to PointMaze is tests/test_envs.py's)."""
    pytest.importorskip("gymnasium_robotics")
    from envs.maze import DECEPTIVE_MAP
    from envs.native import make_point_maze

    keys = jax.random.split(jax.random.key(0), 2)
    acts = np.random.default_rng(1).uniform(-1, 1, (60, 2, 2)).astype(np.float32)
    env = envs.make("maze", backend="native")
    assert env.has_success and env.observation_size == 4
    obs, rew, done, xy = _run(env, keys, acts)
    env.close()
    ref = make_point_maze(DECEPTIVE_MAP).env  # the plain PointMaze below the reward wrapper
    for b in range(2):
        ref.reset(seed=host_seed(np.asarray(jax.random.key_data(keys[b]))))
        for t in range(60):
            o, *_ = ref.step(acts[t, b])
            np.testing.assert_array_equal(obs[t, b], o["observation"].astype(np.float32))
    d = np.linalg.norm(obs[..., :2] - np.array([0.0, -4.0]), axis=-1)
    np.testing.assert_allclose(rew, 1.0 - d / 5.0, atol=1e-5)
    np.testing.assert_array_equal(xy, obs[..., :2])
    assert not done.any()


def test_native_backend_only_where_there_is_one():
    with pytest.raises(ValueError, match="--backend native exists for maze, swimmer"):
        envs.make("walker", backend="native")
    with pytest.raises(ValueError, match="unknown backend"):
        envs.make("maze", backend="cuda")


def test_cli_refuses_native_walker_in_one_line(tmp_path, capsys):
    from nsjax.cli import train

    out = tmp_path / "never"
    assert train.main(["--env", "walker", "--backend", "native", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --backend native exists for") and err.count("\n") == 1
    assert not out.exists()
