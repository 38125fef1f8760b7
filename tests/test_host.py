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
from envs.host import GymSpec, HostEnv, HostEnvError, HostPool, host_seed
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
    """Gymnasium's BipedalWalker-v3 stepped by hand, a new env reset with the key's seed at the
    start and whenever an episode ends or reaches ``limit`` steps: obs, reward, done, hull xy."""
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
            env.close()
            env = gym.make("BipedalWalker-v3")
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


def test_auto_workers_step_half_the_envs_here_with_the_same_numbers(walker_run, monkeypatch):
    """``workers="auto"`` with a free core: one worker process and this process, each stepping
    half of the envs, with the numbers of the in-process run."""
    import envs.host

    _, keys, acts, first, traj = walker_run
    monkeypatch.setattr(envs.host, "auto_workers", lambda: 1)
    env = envs.make("walker", episode_length=100, workers="auto")
    try:
        _, traj2 = jax.device_get(_rollout_fn(env)(keys, acts[:40]))
        for k in ("obs", "reward", "done", "xy", "handle"):
            np.testing.assert_array_equal(traj2[k], traj[k][:40])
        assert len(env.pool.workers) == 1 and env.pool.local is not None
        assert env.pool.per_worker == [3, 3]  # 3 envs in the worker, 3 in this process
    finally:
        env.close()


def test_auto_workers_follow_the_cpu_affinity(monkeypatch):
    import envs.host

    monkeypatch.setattr(envs.host.os, "sched_getaffinity", lambda pid: {0, 1})
    assert envs.host.auto_workers() == 1
    monkeypatch.setattr(envs.host.os, "sched_getaffinity", lambda pid: {1})
    assert envs.host.auto_workers() == 0
    with pytest.raises(ValueError, match="'auto'"):
        envs.host.HostPool(GymSpec(make=Counter, behavior=counter_xy), workers="two")


class _CountingCounter(Counter):
    resets = 0

    def reset(self, *, seed=None, options=None):
        type(self).resets += 1
        return super().reset(seed=seed, options=options)


def test_a_reset_on_a_free_env_is_not_done_again_when_its_lane_binds():
    """``HostPool.reset`` resets idle free envs of this process (else the scratch env); the lane
    that binds the seed takes that env without a second reset, with the numbers of a pool that
    resets on binding."""
    from envs.host import HostPool

    spec = GymSpec(make=_CountingCounter, behavior=counter_xy, kwargs={"length": 50})
    keys = np.arange(8, dtype=np.uint32).reshape(4, 2)
    act = np.full((2, 1), 0.5, np.float32)

    def run(pool, free_first):
        if free_first:  # two envs bound, stepped once and released: two idle free envs
            obs, _ = pool.reset(keys[:2])
            out = pool.step(keys[:2], np.full(2, -1), np.zeros(2, np.int32), obs, act)
            pool.release(keys[:2], out[5], out[6])
        obs, xy = pool.reset(keys[2:])
        resets = _CountingCounter.resets
        out = pool.step(keys[2:], np.full(2, -1), np.zeros(2, np.int32), obs, act)
        out = pool.step(keys[2:], out[5], out[6], out[0], act)
        return obs, xy, out, _CountingCounter.resets - resets

    warm, cold = HostPool(spec), HostPool(spec)
    try:
        obs, xy, out, resets = run(warm, True)
        assert resets == 0 and not warm.fresh and warm.n_envs() == 2
        obs2, xy2, out2, resets2 = run(cold, False)
        assert resets2 == 2  # (the scratch env took the resets) one reset per binding
        np.testing.assert_array_equal(obs, obs2)
        np.testing.assert_array_equal(xy, xy2)
        for a, b in zip(out[:5] + out[6:], out2[:5] + out2[6:], strict=True):
            np.testing.assert_array_equal(a, b)
    finally:
        warm.close()
        cold.close()


def test_the_direct_host_call_equals_io_callback(walker_run, monkeypatch):
    """The adapter's callback (``envs.host._host_call``: io_callback's lowering without its
    per-call device_put) is in use on this JAX, and plain ``io_callback`` steps the same."""
    import envs.host

    assert envs.host._HOST_CALL is not None
    _, keys, acts, first, traj = walker_run
    monkeypatch.setattr(envs.host, "_HOST_CALL", None)  # read when the step is traced
    env = envs.make("walker", episode_length=100)
    try:
        first2, traj2 = jax.device_get(_rollout_fn(env)(keys, acts[:30]))
        np.testing.assert_array_equal(first2.obs, first.obs)
        for k in ("obs", "reward", "done", "xy", "handle"):
            np.testing.assert_array_equal(traj2[k], traj[k][:30])
    finally:
        env.close()


def _host_episode(pool_envs, seed, actions):
    """One episode of seed ``seed`` on host env 0 of ``pool_envs`` (an ``envs.host._Envs``):
    the reset observation, then every step's obs, reward, done flags and behaviour, flat."""
    out = []
    for t, a in enumerate(actions):
        obs, reward, term, trunc, success, xy, reset_obs = pool_envs.run(
            [0], {0: seed} if t == 0 else {}, np.asarray(a)[None]
        )
        out += [reset_obs[0]] if t == 0 else []
        out += [obs, reward, term, trunc, success, xy]
    return np.concatenate([np.asarray(x, np.float64).ravel() for x in out])


@pytest.mark.parametrize("name", ["walker", "ur5"])
def test_an_episode_on_a_reused_host_env_equals_it_on_a_fresh_env(name):
    # the pool resets a freed env with the next lane's seed and reuses it: the episode must not
    # depend on what the env simulated before (Gymnasium's walker keeps its Box2D world, whose
    # history changed the next episode in the last bits: envs.walker builds a new one)
    from envs.host import _Envs
    from envs.ur5 import UR5Reach, ee_xy, reach_success
    from envs.walker import FreshWorldWalker, hull_xy

    if name == "walker":
        spec = GymSpec(make=FreshWorldWalker, behavior=hull_xy)
    else:
        spec = GymSpec(make=UR5Reach, behavior=ee_xy, success=reach_success)
    act_dim = 4 if name == "walker" else 6
    actions, other = _actions(150, (), act_dim, seed=1), _actions(120, (), act_dim, seed=2)
    fresh, reused = _Envs(spec), _Envs(spec)
    try:
        ref = _host_episode(fresh, 11, actions)
        _host_episode(reused, 5, other)  # another episode first, cut short
        again = _host_episode(reused, 11, actions)
        np.testing.assert_array_equal(again, ref)
        assert np.ptp(ref) > 0
    finally:
        fresh.close()
        reused.close()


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
    with pytest.raises(Exception, match="host env worker 0 .* died") as info:
        _within(_run_steps(env, 10))
    # the mend names the usual cause from a user's script: no main guard under forkserver
    assert "if __name__ == '__main__':" in str(info.value)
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


def _collect_fn(env, lanes):
    """jit(keys [S]) -> collect_windows' windows of 2 actors on ``env`` for S seeds, at most
    ``lanes`` envs per seed stepped at once (None: all)."""
    from nsjax import ppo
    from nsjax.config import PPOConfig
    from nsjax.novelty.archive import collect_windows

    nets = ppo.make_networks(PPOConfig(hidden=(8,)), env.action_size)
    keys = jax.random.split(jax.random.key(5), 2)
    actors = jax.vmap(lambda k: ppo.init_params(nets, k, env.observation_size).actor)(keys)

    def collect(key):
        return collect_windows(env, nets, actors, key, 30, 4, 12, True, lanes)

    return jax.jit(jax.vmap(collect))


def test_collect_windows_in_passes_gives_the_same_windows_with_fewer_host_envs():
    # Counter episodes end after 10 steps, the time limit is 12: every lane restarts and is in
    # its second episode when its pass ends (its env must be released, not leaked)
    from envs.base import EpisodeWrapper

    def make():
        env = _counter_env(length=10)
        env.set_time_limit(12)
        return env, EpisodeWrapper(env, episode_length=12, action_repeat=1)

    keys = jax.random.split(jax.random.key(9), 2)  # two seeds (a vmap axis)
    (raw_p, env_p), (raw_1, env_1) = make(), make()
    try:
        win_p, valid_p = jax.device_get(_collect_fn(env_p, 2)(keys))  # 5 lanes: 3 passes of 2
        assert raw_p.pool.n_live() == 0  # every lane released at the end of its pass
        assert raw_p.pool.n_envs() == 2 * 2  # seeds x lanes of a pass, reused by every pass
        win_1, valid_1 = jax.device_get(_collect_fn(env_1, 5)(keys))  # 5 lanes at once
        assert raw_1.pool.n_live() == 0 and raw_1.pool.n_envs() == 2 * 5
        assert win_p.shape == (2, 30, 4 * 2) and np.ptp(win_p[..., 1]) > 0  # noise moved it
        np.testing.assert_array_equal(win_p, win_1)
        np.testing.assert_array_equal(valid_p, valid_1)
    finally:
        raw_p.close()
        raw_1.close()


def test_finished_evaluation_lanes_are_parked_with_the_same_numbers():
    # Counter episodes end after 10 steps; the rollout is 16: without parking, each evaluation
    # lane restarts and steps 6 more times for nothing
    from envs.base import EpisodeWrapper
    from nsjax import ppo
    from nsjax.config import PPOConfig
    from nsjax.rollout import rollout_and_evaluate

    nets = ppo.make_networks(PPOConfig(hidden=(8,)), 1)
    params = ppo.init_params(nets, jax.random.key(0), 2)

    def run(parking):
        raw = _counter_env(length=10)
        raw.set_time_limit(16)
        if not parking:
            raw.park = lambda state: state  # NSEnv's default: a finished lane restarts
        env = EpisodeWrapper(raw, episode_length=16, action_repeat=1)

        @jax.jit
        def go(key):
            k_train, k_eval, k_roll = jax.random.split(key, 3)
            start = jax.vmap(env.reset)(jax.random.split(k_train, 2))
            ev0 = jax.vmap(env.reset)(jax.random.split(k_eval, 3))
            _, tr, ev = rollout_and_evaluate(env, nets, params, start, start, ev0, k_roll, 16, 16)
            return tr, ev

        try:
            out = jax.device_get(go(jax.random.key(4)))
            return out, raw.pool.lanes_stepped, raw.pool.n_live()
        finally:
            raw.close()

    (tr, ev), stepped, live = run(parking=True)
    (tr_ref, ev_ref), stepped_ref, live_ref = run(parking=False)
    for a, b in zip(jax.tree.leaves((tr, ev)), jax.tree.leaves((tr_ref, ev_ref)), strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.all(ev.length == 10) and np.ptp(ev.ret) > 0
    assert stepped == 2 * 16 + 3 * 10 and stepped_ref == 2 * 16 + 3 * 16
    # the training lanes, in their second episode, are carried; the restarted evaluation lanes
    # were released
    assert live == 2 and live_ref == 2


def _pool_run(pool, limit, lanes=4, steps=20):
    """``pool.step`` (a ``HostPool`` of Counter envs) driven by hand as the rollout drives it
    (a lane whose episode ended or reached ``limit`` restarts from its reset state) -> every
    step's outputs, the number of restarts and the last ``(key, env, t, obs)``."""
    pool.time_limit = limit
    key = np.asarray(jax.random.key_data(jax.random.split(jax.random.key(2), lanes)))
    first, _ = pool.reset(key)
    env, t, obs = np.full(lanes, -1, np.int32), np.zeros(lanes, np.int32), first
    out, restarts = [], 0
    for a in 2 * _actions(steps, (lanes,), 1, seed=4):  # Counter's Box is [-2, 2]
        step = pool.step(key, env, t, obs, a)
        out.append(step)
        obs, _, done, _, _, env, t = step
        restart = (done > 0) | (t >= limit)
        env, t = np.where(restart, -1, env), np.where(restart, 0, t)
        obs, restarts = np.where(restart[:, None], first, obs), restarts + restart.sum()
    return out, restarts, (key, env, t, obs)


def _counter_pool(length, obs_shape=(2,)):
    return HostPool(GymSpec(Counter, None, {"length": length, "obs_shape": obs_shape}), 0)


@pytest.mark.parametrize("length, limit", [(6, 9), (1000, 5)])  # ends by the env, the limit
def test_the_common_case_step_equals_the_general_path(length, limit):
    # every step of a lane after its first takes HostPool._step_bound, a few array operations
    # over the batch; the general path (binding, parking, copies, workers), which steps all
    # when it is switched off, must give the same outputs and leave the same table (episode
    # steps, the free envs in the same order)
    fast, general, square = _counter_pool(length), _counter_pool(length), None
    general._step_bound = lambda *args: None
    try:
        out, restarts, _ = _pool_run(fast, limit)
        ref, _, _ = _pool_run(general, limit)
        assert restarts >= 4 * 2
        for a, b in zip(jax.tree.leaves(out), jax.tree.leaves(ref), strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)
        assert fast.lanes_stepped == general.lanes_stepped == 4 * 20
        assert fast.own_t.tolist() == general.own_t.tolist() and fast.free == general.free
        assert fast.n_live() == general.n_live() == (4 if length < limit else 0)
        # a 2-D Box observation is flattened: the same numbers as the flat one's
        square = _counter_pool(length, obs_shape=(2, 1))
        flat = jax.tree.leaves(_pool_run(square, limit)[0])
        for a, b in zip(jax.tree.leaves(out), flat, strict=True):
            np.testing.assert_array_equal(a, b)
    finally:
        for pool in (fast, general, square):
            if pool is not None:
                pool.close()


def test_the_common_case_step_refuses_two_lanes_of_one_state():
    pool = _counter_pool(1000)
    try:
        _, _, (key, env, t, obs) = _pool_run(pool, 50, steps=3)
        twice = [0, 0]
        with pytest.raises(HostEnvError, match="lane 1: .* does not match the env"):
            pool.step(key[twice], env[twice], t[twice], obs[twice], np.zeros((2, 1), np.float32))
    finally:
        pool.close()
