"""Tests of the host-callback adapter (envs/host.py) and the BipedalWalker on it.

The adapter, inside ``jit`` and under two ``vmap`` axes (seeds x envs) with the rollout's
auto-reset, is stepped beside the same Gymnasium envs stepped by hand with the same actions and
seeds: observations and rewards must be equal to the bit. The walker rollout is compiled once
per module and shared.
"""

from __future__ import annotations

import concurrent.futures

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from faulty_env import Counter, counter_xy

import envs
from envs.host import GymSpec, HostEnv, host_seed
from nsjax.rollout import where_done

SEEDS, LANES, STEPS = 2, 3, 120


def _rollout_fn(env):
    """jit(keys [S, B], actions [T, S, B, A]) -> (reset State, per-step dict [T, S, B, ...]);
    a finished env restarts from its reset state, as nsjax.rollout does."""
    vv = lambda f: jax.vmap(jax.vmap(f))

    def rollout(keys, actions):
        first = vv(env.reset)(keys)

        def body(s, a):
            s = vv(env.step)(s, a)
            out = {
                "obs": s.obs,
                "reward": s.reward,
                "done": s.done,
                "handle": s.pipeline_state.env,
                "xy": vv(env.behavior)(s),
            }
            return where_done(s.done, first, s), out

        return first, jax.lax.scan(body, first, actions)[1]

    return jax.jit(rollout)


def _actions(steps, shape, act_dim, seed=0):
    return (
        np.random.default_rng(seed).uniform(-1, 1, (steps,) + shape + (act_dim,)).astype(np.float32)
    )


@pytest.fixture(scope="module")
def walker_run():
    env = envs.make("walker", episode_length=100)
    keys = jax.random.split(jax.random.key(7), SEEDS * LANES).reshape(SEEDS, LANES)
    acts = _actions(STEPS, (SEEDS, LANES), 4)
    first, traj = _rollout_fn(env)(keys, acts)
    traj = jax.device_get(traj)
    yield env, keys, acts, jax.device_get(first), traj
    env.close()


def _by_hand(key_data, actions, limit):
    """One Gymnasium BipedalWalker-v3 stepped by hand, reset with the key's seed at the start
    and whenever an episode ends or reaches ``limit`` steps: obs, reward, done, hull xy."""
    env = gym.make("BipedalWalker-v3")
    obs0, _ = env.reset(seed=host_seed(key_data))
    out = {"obs": [], "reward": [], "done": [], "xy": []}
    t = 0
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        t += 1
        p = env.unwrapped.hull.position
        done = term or trunc or t >= limit
        for k, v in zip(out, (obs, r, done, (p[0], p[1])), strict=True):
            out[k].append(v)
        if done:
            env.reset(seed=host_seed(key_data))
            t = 0
    env.close()
    return obs0, {k: np.asarray(v, np.float32) for k, v in out.items()}


def test_walker_equals_gymnasium_by_hand_under_jit_and_vmap(walker_run):
    env, keys, acts, first, traj = walker_run
    assert env.observation_size == 24 and env.action_size == 4
    kd = np.asarray(jax.random.key_data(keys))
    n_done = 0
    for s in range(SEEDS):
        for b in range(LANES):
            obs0, ref = _by_hand(kd[s, b], acts[:, s, b], limit=100)
            np.testing.assert_array_equal(first.obs[s, b], obs0)
            np.testing.assert_array_equal(traj["obs"][:, s, b], ref["obs"])
            np.testing.assert_array_equal(traj["reward"][:, s, b], ref["reward"])
            np.testing.assert_array_equal(traj["done"][:, s, b], ref["done"])
            np.testing.assert_array_equal(traj["xy"][:, s, b], ref["xy"])
            n_done += int(ref["done"].sum())
    assert n_done >= SEEDS * LANES  # every lane ended at least one episode (time limit 100)


def test_seeds_and_lanes_never_share_a_host_env(walker_run):
    env, _, _, _, traj = walker_run
    h = traj["handle"].reshape(STEPS, -1)
    for t in range(STEPS):
        assert len(set(h[t].tolist())) == SEEDS * LANES
    # finished envs are freed and reused: no more host envs than lanes
    assert env.pool.n_envs() == SEEDS * LANES


def test_workers_step_the_same_envs(walker_run):
    _, keys, acts, first, traj = walker_run
    env = envs.make("walker", episode_length=100, workers=2)
    try:
        _, traj2 = _rollout_fn(env)(keys, acts[:40])
        traj2 = jax.device_get(traj2)
        for k in ("obs", "reward", "done", "xy"):
            np.testing.assert_array_equal(traj2[k], traj[k][:40])
        assert len(env.pool.workers) == 2
        assert sorted(env.pool.per_worker) == [3, 3]  # the 6 envs split between the workers
    finally:
        env.close()


def _counter_env(workers=0, **kw):
    spec = GymSpec(make=Counter, behavior=counter_xy, kwargs=kw)
    return HostEnv(spec, workers=workers)


def test_actions_are_mapped_to_the_env_bounds_and_seeds_come_from_the_key():
    env = _counter_env()
    key = jax.random.key(3)
    s0 = jax.jit(env.reset)(key)
    s1 = jax.jit(env.step)(s0, jnp.array([0.5]))
    ref = Counter()
    obs, _ = ref.reset(seed=host_seed(np.asarray(jax.random.key_data(key))))
    np.testing.assert_array_equal(s0.obs, obs)
    assert float(s1.reward) == 1.0  # 0.5 in [-1, 1] is 1.0 in the Box [-2, 2]
    np.testing.assert_allclose(s1.obs, [1.0, obs[1] + 1.0], rtol=1e-6)
    env.close()


def _within(fn, seconds=120):
    """Run ``fn`` in a thread: its exception, or a failure when it does not end in time."""
    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        fut = ex.submit(fn)
        try:
            fut.result(timeout=seconds)
        except concurrent.futures.TimeoutError:
            pytest.fail(f"hung for {seconds} s instead of raising")


def _run_steps(env, n):
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, 2))

        def body(s, _):
            return jax.vmap(env.step)(s, jnp.zeros((2, 1))), None

        return jax.lax.scan(body, s, None, length=n)[0].obs

    return lambda: jax.block_until_ready(jax.jit(run)(jax.random.key(0)))


def test_stepping_a_state_twice_is_refused():
    env = _counter_env()
    step = jax.jit(env.step)
    s0 = env.reset(jax.random.key(1))
    s1 = step(s0, jnp.zeros(1))
    step(s1, jnp.zeros(1))
    with pytest.raises(Exception, match="can be stepped once"):
        jax.block_until_ready(step(s1, jnp.zeros(1)))
    env.close()


@pytest.mark.parametrize("workers", [0, 1])
def test_a_raising_host_env_is_an_error_not_a_hang(workers):
    env = _counter_env(workers=workers, fail_at=5)
    with pytest.raises(Exception, match="Counter failed on purpose at step 5"):
        _within(_run_steps(env, 10))
    env.close()


def test_a_dying_worker_is_an_error_not_a_hang():
    env = _counter_env(workers=1, exit_at=4)
    with pytest.raises(Exception, match="host env worker 0 .* died"):
        _within(_run_steps(env, 10))
    env.close()


def test_gait_figure(tmp_path):
    from nsjax.analysis.plots import plot_gait

    obs = np.random.default_rng(0).normal(size=(2, 50, 24))
    hull_y = np.linspace(5.0, 4.0, 100).reshape(2, 50)
    fig = plot_gait(hull_y, obs, np.array([50, 20]), ["a", "b"])
    lines = fig.axes[2].get_lines()  # policy 0's joint panel (axes in row order)
    assert len(lines) == 4 and np.array_equal(lines[0].get_ydata(), obs[0, :, 4])
    assert len(fig.axes[3].get_lines()[0].get_ydata()) == 20  # policy 1 stops at its end
    plot_gait(hull_y, obs, np.array([50, 20]), path=tmp_path / "g.png")
    assert (tmp_path / "g.png").stat().st_size > 1000
