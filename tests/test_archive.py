"""Between-policy novelty (thesis section 6): f_n, the archive's minimum, the windows, mu/sigma,
the dynamic alpha, the linear AE's training, and the archive reaching the PPO update."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from probe_env import Probe

import nsjax
from envs.base import EpisodeWrapper
from nsjax.config import ArchiveConfig, LSTMConfig, PPOConfig, RunConfig
from nsjax.novelty import archive as ar
from nsjax.novelty.modes import terms as novelty_terms
from nsjax.rollout import Transition
from nsjax.trainer import make_train


def test_novelty_fn_zero_at_mean_and_0462_one_sigma_above():
    assert float(nsjax.novelty_fn(3.0, 3.0, 2.0)) == pytest.approx(0.0, abs=1e-7)
    assert float(nsjax.novelty_fn(5.0, 3.0, 2.0)) == pytest.approx(0.4621172, abs=1e-6)
    assert float(nsjax.novelty_fn(1.0, 3.0, 2.0)) == pytest.approx(-0.4621172, abs=1e-6)
    x = jnp.array([[0.0, 1.0], [100.0, -100.0]])
    out = nsjax.novelty_fn(x, 0.0, 1.0)
    assert out.shape == (2, 2) and float(out[1, 0]) == pytest.approx(1.0, abs=1e-6)


F = 12  # window 4 x obs_dim 3
HIDDEN = (16, 8)


@pytest.fixture(scope="module")
def module():
    return ar.make_module(F, HIDDEN)


def _stack(module, n, seed=0):
    return _stack_of(module, n, F, seed)


def _stack_of(module, n, features, seed=0):
    keys = jax.random.split(jax.random.key(seed), n)
    return jax.jit(jax.vmap(lambda k: module.init(k, jnp.zeros((1, features)))))(keys)


@pytest.fixture(scope="module")
def scorers(module):
    """The archive functions, jitted once for the tests below."""
    params = _stack(module, 3)
    single = jax.jit(jax.vmap(lambda p, w: ar.window_mse(module, p, w), (0, None)))
    masked = jax.jit(lambda p, m, w: ar.archive_min_mse(module, p, m, w))
    filled = jax.jit(lambda p, c, w: ar.filled_min_mse(module, p, c, w))
    return params, single, masked, filled


def test_archive_minimum_is_a_loop_over_single_aes(scorers):
    params, single, masked, filled = scorers
    windows = jax.random.normal(jax.random.key(1), (5, 7, F))
    singles = np.asarray(single(params, windows))  # [3, 5, 7], one AE at a time
    loop = np.min(singles, axis=0)
    np.testing.assert_allclose(masked(params, jnp.ones(3, bool), windows), loop, rtol=1e-6)
    # the training path computes only the filled slots, and agrees with the mask
    two = filled(params, jnp.int32(2), windows)
    np.testing.assert_allclose(two, np.minimum(singles[0], singles[1]), rtol=1e-6)
    np.testing.assert_allclose(
        two, masked(params, jnp.array([True, True, False]), windows), rtol=1e-6
    )
    # the public scorer takes [..., W, d] windows
    public = nsjax.archive_window_mse(
        params, jnp.array([True, True, False]), windows.reshape(5, 7, 4, 3), hidden=HIDDEN
    )
    np.testing.assert_allclose(public, two, rtol=1e-6)


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_scoring_in_chunks_gives_the_whole_batchs_numbers(precision):
    """``chunked_window_mse``: the windows ``SCORE_CHUNK`` at a time (the last chunk padded),
    under ``vmap`` over seeds, give ``window_mse``'s numbers: bit for bit at the archive's own
    sizes (128-wide windows, the default hidden layers), within float32 rounding at others."""
    big = ar.make_module(128, ArchiveConfig().archive_hidden)
    params = _stack_of(big, 2, 128)
    windows = jax.random.normal(jax.random.key(3), (2, 1100, 128))  # 2 chunks a seed

    def both(p, w):
        return ar.window_mse(big, p, w, precision), ar.chunked_window_mse(big, p, w, precision)

    whole, chunked = jax.jit(jax.vmap(both))(params, windows)
    assert chunked.shape == (2, 1100)
    np.testing.assert_array_equal(chunked, whole)
    # small layers, windows in several padded chunks: XLA's kernels may round differently
    small = ar.make_module(F, HIDDEN)
    params, windows = _stack(small, 2), jax.random.normal(jax.random.key(4), (2, 5, 41, F))
    whole, chunked = jax.jit(
        jax.vmap(
            lambda p, w: (
                ar.window_mse(small, p, w, precision),
                ar.chunked_window_mse(small, p, w, precision, chunk=64),
            )
        )
    )(params, windows)
    np.testing.assert_allclose(chunked, whole, rtol=1e-6)


def test_an_empty_slot_never_wins(scorers):
    params, single, masked, filled = scorers
    # slot 2 outputs zeros: on tiny windows its error (mean x^2) beats the random AEs by far
    params = jax.tree.map(lambda p: p.at[2].set(0.0), params)
    windows = 1e-3 * jax.random.normal(jax.random.key(2), (5, 7, F))
    singles = np.asarray(single(params, windows))
    best = masked(params, jnp.array([True, True, False]), windows)
    assert singles[2].max() < float(best.min())  # it would win if it counted
    np.testing.assert_allclose(filled(params, jnp.int32(2), windows), best, rtol=1e-6)
    assert np.all(np.isinf(filled(params, jnp.int32(0), windows)))
    assert np.all(np.isinf(masked(params, jnp.zeros(3, bool), windows)))


def test_windows_never_span_an_episode_boundary_nor_the_seam():
    """Three rollouts in a row with random episode ends against a brute-force reference on the
    concatenated stream: window t holds the W latest states of step t's episode, or is invalid."""
    w, n, d, t_len, rollouts = 4, 3, 2, 7, 3
    rng = np.random.default_rng(0)
    total = t_len * rollouts
    states = np.arange(total * n * d, dtype=np.float32).reshape(total, n, d)
    done = (rng.uniform(size=(total, n)) < 0.2).astype(np.float32)
    done[t_len - 1, 0] = 1.0  # an episode ends exactly at the seam
    done[t_len - 2, 1] = 1.0  # one ends just before it (its window fills across the seam)
    done[t_len - 1 : t_len + 3, 1] = 0.0
    buffer = jnp.zeros((w, n, d))
    filled = jnp.zeros((n,), jnp.int32)
    got_w, got_v = [], []
    fn = jax.jit(ar.sliding_windows)
    for r in range(rollouts):
        sl = slice(r * t_len, (r + 1) * t_len)
        win, valid, buffer, filled = fn(buffer, filled, states[sl], done[sl])
        got_w.append(np.asarray(win))
        got_v.append(np.asarray(valid))
    got_w, got_v = np.concatenate(got_w), np.concatenate(got_v)
    for j in range(n):
        start = 0  # first step of the running episode
        for t in range(total):
            full = t - start + 1 >= w
            assert got_v[t, j] == full, (t, j)
            if full:
                np.testing.assert_array_equal(got_w[t, j], states[t - w + 1 : t + 1, j].ravel())
            if done[t, j]:
                start = t + 1
    assert got_v[t_len + 1, 1] == 0 and got_v[t_len + 2, 1] == 1  # across the seam, one episode
    assert got_v.sum() > 10 and (~got_v).sum() > 10


def test_cut_windows_do_not_overlap_and_stay_in_one_episode():
    t_len, b, d, w = 20, 3, 1, 4
    obs = np.arange(t_len * b, dtype=np.float32).reshape(t_len, b, d)
    done = np.zeros((t_len, b), np.float32)
    done[9, 0] = done[5, 1] = done[14, 1] = 1.0  # env 0: 10 + 10; env 1: 6 + 9 + 5; env 2: 20
    zeros = jnp.zeros((t_len, b))
    tr = Transition(obs, obs, zeros, zeros, done, done, obs, jnp.zeros((t_len, b, 2)), zeros)
    windows, n_valid = jax.jit(ar.cut_windows, static_argnums=(1, 2))(tr, w, 14)
    assert int(n_valid) == 2 + 2 + 1 + 2 + 1 + 5  # floor(len / 4) per episode
    windows = np.asarray(windows)
    firsts = set()
    for row in windows[:13]:
        env = int(row[0]) % b
        steps = (row.astype(int) - env) // b
        assert np.all(np.diff(steps) == 1) and np.all(row.astype(int) % b == env)
        assert not np.any(done[steps[:-1], env])  # no episode ends inside a window
        firsts.add((env, steps[0]))
    assert len(firsts) == 13  # all different, and aligned to the episode starts below
    assert (0, 10) in firsts and (1, 6) in firsts and (1, 15) in firsts and (2, 16) in firsts
    np.testing.assert_array_equal(windows[13], windows[0])  # cycled when short


def test_running_mean_and_sigma_match_numpy():
    rng = np.random.default_rng(1)
    stats = jnp.zeros(3)
    mu, sigma = ar.mu_sigma(stats)
    assert float(mu) == 0.0 and float(sigma) == 1.0
    seen = []
    for _ in range(4):
        x = rng.normal(3.0, 2.0, size=(6, 5)).astype(np.float32)
        valid = rng.uniform(size=(6, 5)) < 0.7
        stats = ar.running_stats(stats, jnp.asarray(x), jnp.asarray(valid))
        seen.append(x[valid])
    mu, sigma = ar.mu_sigma(stats)
    allx = np.concatenate(seen)
    assert float(mu) == pytest.approx(allx.mean(), rel=1e-5)
    assert float(sigma) == pytest.approx(allx.std(), rel=1e-4)


def test_alpha_rule_on_a_scripted_fitness_sequence():
    cfg = ArchiveConfig()
    fitness = [10, 10, 0, 10, 10]  # the first 5: no change, whatever they are
    fitness += [-1, -2, -3, -4, -5, -6, -7, -8]  # below the mean: +0.05 each, 0.9 resets
    fitness += [-8]  # below the mean of (-4 .. -8): +0.05
    fitness += [100 + i for i in range(9)]  # above: -0.05 each, reaching 0.1 resets
    fitness += [104]  # below the mean of (104 .. 108): +0.05
    expected = [0.5] * 5
    expected += [0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.5]
    expected += [0.55]
    expected += [0.5, 0.45, 0.4, 0.35, 0.3, 0.25, 0.2, 0.15, 0.5]
    expected += [0.55]
    step = jax.jit(lambda a, h, n, f: ar.update_alpha(a, h, n, f, cfg))
    alpha, hist, n = jnp.float32(0.5), jnp.zeros(5), jnp.int32(0)
    got = []
    for f in fitness:
        alpha, hist, n = step(alpha, hist, n, jnp.float32(f))
        got.append(float(alpha))
    np.testing.assert_allclose(got, expected, atol=1e-5)
    # a fitness equal to the mean of the 5 previous leaves alpha alone
    alpha2, _, _ = step(jnp.float32(0.3), jnp.full(5, 7.0), jnp.int32(5), jnp.float32(7.0))
    assert float(alpha2) == pytest.approx(0.3)


def test_linear_ae_loss_falls_on_its_own_windows():
    module = ar.make_module(16)  # the thesis's topology on windows of 8 states x 2

    @jax.jit
    def run(key):
        key_phase, key_init, key_train = jax.random.split(key, 3)
        t = jnp.linspace(0, 6, 8)[None, :, None]
        phase = jax.random.uniform(key_phase, (4800, 1, 2), maxval=6.0)
        windows = jnp.sin(t + phase).reshape(4800, 16)
        params = module.init(key_init, windows[:1])
        new, losses = ar.train_autoencoder(module, params, windows, key_train, 150, 32, 3e-3)
        mse = lambda q: jnp.mean(ar.window_mse(module, q, windows))
        return losses, mse(params), mse(new)

    losses, before, after = run(jax.random.key(0))
    assert losses.shape == (150,)
    assert float(after) < 0.3 * float(before)
    assert float(losses[-10:].mean()) < 0.3 * float(losses[:10].mean())


# --- the archive inside the training step (probe env, tiny sizes) -----------------------------

TINY_ARCHIVE = ArchiveConfig(
    window=4,
    archive_hidden=(16, 8),
    archive_batches=4,
    archive_batch_size=16,
    archive_actors=2,
    archive_precision="float32",
)


def _cfg(novelty="ae", policies=2):
    return RunConfig(
        env="probe",
        novelty=novelty,
        policies=policies,
        iterations=2,
        n_envs=4,
        n_steps=16,
        ppo=PPOConfig(n_eval_episodes=2, n_epochs=1),
        lstm=LSTMConfig(ae_train_steps=1),
        archive=TINY_ARCHIVE,
    )


@pytest.fixture(scope="module")
def trainer():
    return make_train(_cfg(), EpisodeWrapper(Probe(), 16, 1))


@pytest.fixture(scope="module")
def chunk(trainer):
    """``run_chunk`` of 2 iterations, compiled once for the tests below."""
    return jax.jit(functools.partial(trainer.run_chunk, n=2))


@pytest.fixture(scope="module")
def policy1(trainer, chunk):
    """A state at the start of policy 1: policy 0 trained 2 iterations, its AE archived."""
    state = trainer.init(jax.random.key(0))
    state, info = chunk(state, jax.random.key(1))
    state, m = jax.jit(trainer.end_policy)(state, info.actor, jax.random.key(2))
    return state, jax.jit(trainer.start_policy)(state, jax.random.key(3)), m


def test_end_and_start_policy(trainer, policy1):
    before, state, m = policy1
    ae = state.novelty["ae"]
    assert int(ae.count) == 1 and list(np.asarray(ae.mask())) == [True]
    assert int(m["ae_windows_valid"][0]) > 0 and np.all(np.isfinite(np.asarray(m["ae_losses"])))
    assert int(state.iteration) == 0 and float(ae.alpha) == 0.5 and float(ae.stats[0]) == 0.0
    assert int(ae.filled.max()) == 0
    # fresh PPO parameters, the archive kept
    old, new = before.params.actor, state.params.actor
    diff = jax.tree.leaves(jax.tree.map(lambda a, b: float(jnp.abs(a - b).max()), old, new))
    assert max(diff) > 1e-3
    same = jax.tree.map(
        lambda a, b: float(jnp.abs(a - b).max()), before.novelty["ae"].params, ae.params
    )
    assert max(jax.tree.leaves(same)) == 0.0


def test_the_archive_changes_the_advantages(chunk, policy1):
    """Policy 1's first step with its archive gives other rewards and another PPO update than
    the same step with the archive emptied (a novelty term must reach GAE, docs/THESIS.md);
    the policy-0 chunk's program, its first iteration compared."""
    _, state, _ = policy1
    empty = state.replace(novelty={"ae": state.novelty["ae"].replace(count=jnp.int32(0))})
    s_with, i_with = chunk(state, jax.random.key(4))
    s_none, i_none = chunk(empty, jax.random.key(4))
    m = {k: v[0] for k, v in i_with.metrics.items()}  # the first iteration's
    m0 = {k: v[0] for k, v in i_none.metrics.items()}
    assert float(m0["reward_mean"]) == pytest.approx(float(m0["task_reward_mean"]))
    assert float(m["task_reward_mean"]) == pytest.approx(float(m0["task_reward_mean"]))
    assert abs(float(m["reward_mean"]) - float(m["task_reward_mean"])) > 1e-4
    assert float(m["ae_archive_size"]) == 1.0 and float(m0["ae_score_mean"]) == 0.0
    assert float(m["ae_mu"]) == 0.0 and float(m["ae_sigma"]) == 1.0  # first rollout
    diff = jax.tree.leaves(
        jax.tree.map(lambda a, b: jnp.abs(a - b).max(), s_with.params.actor, s_none.params.actor)
    )
    assert max(float(x) for x in diff) > 1e-6
    # after the rollout mu and sigma are those of the x it saw
    assert float(s_with.novelty["ae"].stats[0]) > 0


def test_both_mode_weights():
    terms = novelty_terms(dataclasses.replace(_cfg("both")), obs_size=2)
    ae, lstm = terms
    assert ae.name == "ae" and ae.share == pytest.approx(2 / 3)
    assert lstm.name == "lstm" and lstm.cfg.novelty_weight == pytest.approx(1 / 3)
    assert novelty_terms(_cfg("ae"), obs_size=2)[0].share == 1.0


def test_both_policy0_lstm_weight():
    """In ``both``, policy 0 (empty archive) mixes r/2 + r_lstm/2 as the thesis's code; from
    policy 1 on the LSTM-AE gets section 8.1's 1/3 (the weight rides in the LSTM term's state:
    set at init, changed by start_policy). Other modes keep their weights, and no state leaf."""
    cfg = _cfg("both")
    ae, lstm = novelty_terms(cfg, obs_size=2)
    first = lstm.init(jax.random.key(0))
    later = lstm.start_policy(first, lstm.init(jax.random.key(1)))
    assert float(lstm.weight(first)) == pytest.approx(0.5)
    assert float(lstm.weight(later)) == pytest.approx(1 / 3)
    quarter = dataclasses.replace(TINY_ARCHIVE, both_lstm_first=0.25)
    literal = dataclasses.replace(cfg, archive=quarter)
    (_, lstm_lit) = novelty_terms(literal, obs_size=2)
    assert float(lstm_lit.weight(lstm_lit.init(jax.random.key(0)))) == pytest.approx(0.25)
    plain = novelty_terms(_cfg("lstm", policies=1), obs_size=2)[0]
    s0 = plain.init(jax.random.key(0))
    assert s0.weight is None and float(plain.weight(s0)) == pytest.approx(0.5)
    assert float(plain.weight(plain.start_policy(s0, s0))) == pytest.approx(0.5)
    # the archive's weight is 0 while it is empty, 2 alpha / 3 once it holds an AE
    tr = _probe_transition()
    for count, want in ((0, 0.0), (1, 2 / 3 * 0.5)):
        st = ae.init(jax.random.key(0)).replace(count=jnp.int32(count))
        assert float(ae.score(st, tr, jnp.int32(0))[2]) == pytest.approx(want)
    # --both-lstm-weight w: the LSTM-AE w from policy 1 on, the archive (1 - w) alpha
    tenth = dataclasses.replace(
        cfg, archive=dataclasses.replace(TINY_ARCHIVE, both_lstm_weight=0.1)
    )
    ae_w, lstm_w = novelty_terms(tenth, obs_size=2)
    later_w = lstm_w.start_policy(lstm_w.init(jax.random.key(0)), lstm_w.init(jax.random.key(1)))
    assert float(lstm_w.weight(later_w)) == pytest.approx(0.1)
    st = ae_w.init(jax.random.key(0)).replace(count=jnp.int32(1))
    assert float(ae_w.score(st, tr, jnp.int32(0))[2]) == pytest.approx(0.9 * 0.5)
    # the default is section 8.1's exactly: the same float32 weight as 2/3 of alpha
    assert np.float32(ae.share) == np.float32(2.0 / 3.0)


def _probe_transition(t=16, n=4, d=2):
    z = jnp.zeros((t, n))
    obs = jax.random.normal(jax.random.key(5), (t, n, d))
    return Transition(
        obs=obs,
        action=jnp.zeros((t, n, 1)),
        log_prob=z,
        reward=z,
        done=z.at[-1].set(1.0),
        terminated=z,
        next_obs=obs,
        xy=obs[..., :2],
        success=z,
    )


def test_unshuffled_ae_training_reads_windows_in_order():
    module = ar.make_module(8, (8, 4))
    windows = jax.random.normal(jax.random.key(0), (64, 8))
    params = module.init(jax.random.key(1), windows[:1])
    train = jax.jit(ar.train_autoencoder, static_argnums=(0, 4, 5, 6, 7))
    _, in_order = train(module, params, windows, jax.random.key(2), 4, 16, 3e-3, False)
    _, shuffled = train(module, params, windows, jax.random.key(2), 4, 16, 3e-3, True)
    first = float(jnp.mean(ar.window_mse(module, params, windows[:16])))
    assert float(in_order[0]) == pytest.approx(first, rel=1e-5)
    assert abs(float(shuffled[0]) - first) > 1e-4


def test_mean_action_collection_follows_the_mean(trainer):
    """``sampled=False``: every step of every collected window is the actor's mean action
    (the probe's x' = clip(x + 0.2 clip(mean))), which sampled actions break."""
    nets = trainer.nets
    actors = jax.tree.map(
        lambda a: jnp.stack([a, 0.5 * a]), trainer.init(jax.random.key(5)).params.actor
    )

    @functools.partial(jax.jit, static_argnums=1)
    def gap(key, sampled):
        w, _ = ar.collect_windows(trainer.env, nets, actors, key, 12, 4, 16, sampled)
        states = w.reshape(12, 4, 2)
        mean = jax.vmap(lambda a, o: nets.actor.apply(a, o)[0], in_axes=(0, 0))(
            jax.tree.map(lambda a: jnp.repeat(a, 6, axis=0), actors), states[:, :-1]
        )
        x_next = jnp.clip(states[:, :-1, 0] + 0.2 * jnp.clip(mean[..., 0], -1, 1), -1, 1)
        return jnp.abs(x_next - states[:, 1:, 0]).max()

    assert float(gap(jax.random.key(6), False)) < 1e-5
    assert float(gap(jax.random.key(6), True)) > 1e-3


def test_linear_ae_init_is_pytorchs_default():
    """Every kernel and bias U(-1/sqrt(fan_in), 1/sqrt(fan_in)), drawn in one call."""
    module = ar.make_module(64)
    params = jax.jit(lambda k: ar.torch_linear_params(module, k))(jax.random.key(0))
    ref = jax.eval_shape(module.init, jax.random.key(0), jnp.zeros((1, 64)))
    assert jax.tree.structure(params) == jax.tree.structure(ref)
    fan_in = 64
    for i, w in enumerate((512, 256, 128, 64, 32, 64, 128, 256, 512, 64)):
        layer = params["params"][f"Dense_{i}"]
        assert layer["kernel"].shape == (fan_in, w) and layer["bias"].shape == (w,)
        bound = 1.0 / np.sqrt(fan_in)
        for leaf in (layer["kernel"], layer["bias"]):
            assert float(jnp.abs(leaf).max()) <= bound
        assert float(jnp.abs(layer["kernel"]).max()) > 0.9 * bound
        fan_in = w


# --- the archive's scoring precision (issue 21) ---------------------------------------------


def _maze_windows(window=32, episodes=8, steps=96):
    """Sliding windows ``[K, window * 4]`` of random-action Deceptive Maze episodes (the
    Gymnasium PointMaze the native backend runs: the maze's own ``[x, y, vx, vy]``), no JIT."""
    pytest.importorskip("gymnasium_robotics")
    from envs.maze import DECEPTIVE_MAP
    from envs.native import make_point_maze

    env = make_point_maze(DECEPTIVE_MAP)
    rng = np.random.default_rng(0)
    seqs = []
    for ep in range(episodes):
        env.reset(seed=ep)
        seqs.append([env.step(rng.uniform(-1, 1, 2))[0] for _ in range(steps)])
    env.close()
    obs = np.asarray(seqs, np.float32)  # [episodes, steps, 4]
    idx = np.arange(0, steps - window + 1, 2)[:, None] + np.arange(window)[None, :]
    return obs, jnp.asarray(obs[:, idx].reshape(-1, window * 4))


@pytest.fixture(scope="module")
def maze_archive():
    """Three AEs of the thesis's topology, each trained a little on real maze windows."""
    obs, windows = _maze_windows()
    module = ar.make_module(windows.shape[-1])
    keys = jax.random.split(jax.random.key(7), 3)

    @jax.jit
    def fit(key):
        key_init, key_train = jax.random.split(key)
        params = ar.torch_linear_params(module, key_init)

        def one(p, k):
            return ar.train_autoencoder(module, p, windows, k, 4, 64, 3e-3)[0], None

        return jax.lax.scan(one, params, jax.random.split(key_train, 30))[0]

    return module, obs, windows, jax.vmap(fit)(keys)


def test_bfloat16_scoring_error_is_small_in_sigma(maze_archive):
    module, _, windows, params = maze_archive
    score = jax.jit(
        lambda p, c, w, prec: ar.filled_min_mse(module, p, c, w, prec), static_argnums=3
    )
    exact = np.asarray(score(params, jnp.int32(3), windows, "float32"))
    low = np.asarray(score(params, jnp.int32(3), windows, "bfloat16"))
    np.testing.assert_allclose(
        exact, np.asarray(ar.archive_min_mse(module, params, jnp.ones(3, bool), windows)), 1e-5
    )
    sigma = exact.std()
    err = np.abs(low - exact) / sigma
    assert 0.0 < err.max() < 0.05, err.max()  # bf16 differs, by a few hundredths of sigma at most
    assert err.mean() < 0.01
    # the public scorer takes the precision too
    public = nsjax.archive_window_mse(params, jnp.ones(3, bool), windows, precision="bfloat16")
    np.testing.assert_allclose(public, low, rtol=1e-6)


def _slot(params, i):
    return jax.tree.map(lambda p: p[i], params)


def test_filled_min_mse_slot_is_the_minimum_and_its_winner(maze_archive):
    module, _, windows, params = maze_archive
    for prec in ar.PRECISIONS:
        x, slot = jax.jit(ar.filled_min_mse_slot, static_argnums=(0, 4))(
            module, params, jnp.int32(3), windows, prec
        )
        ref = jax.jit(ar.filled_min_mse, static_argnums=(0, 4))(
            module, params, jnp.int32(3), windows, prec
        )
        np.testing.assert_array_equal(x, ref)  # the same loop: bit for bit
        per_ae = np.stack(
            [ar.window_mse(module, _slot(params, i), windows, prec) for i in range(3)]
        )
        np.testing.assert_array_equal(slot, np.argmin(per_ae, axis=0))
        assert len(np.unique(slot)) > 1  # the AEs share the windows: the slot matters
    x, slot = ar.filled_min_mse_slot(module, params, jnp.int32(0), windows)
    assert np.all(np.isinf(x)) and not np.any(slot)


def test_bfloat16_term_reports_its_error(maze_archive):
    module, obs, _, params = maze_archive
    cfg = ArchiveConfig(archive_precision="bfloat16")
    term = ar.ArchiveNovelty(cfg, obs_size=4, n_envs=obs.shape[0], capacity=3)
    state = term.init(jax.random.key(0)).replace(params=params, count=jnp.int32(3))
    state = state.replace(stats=jnp.array([100.0, 0.1, 100.0 * 0.05**2]))  # sigma 0.05
    states = jnp.swapaxes(jnp.asarray(obs), 0, 1)  # [T, N, 4]
    zeros = jnp.zeros(states.shape[:2])
    tr = Transition(
        obs=states,
        action=states[..., :2],
        log_prob=zeros,
        reward=zeros,
        done=zeros,
        terminated=zeros,
        next_obs=states,
        xy=states[..., :2],
        success=zeros,
    )
    _, score, _, m = jax.jit(term.score)(state, tr, jnp.int32(0))
    err = float(m["ae_precision_error_sigma"])
    assert 0.0 < err < 0.05
    # the metric is the winning AE's error on a sample of its windows: rebuilt here by hand
    windows, valid, _, _ = ar.sliding_windows(state.buffer, state.filled, states, zeros)
    flat, valid = windows.reshape(-1, windows.shape[-1]), np.asarray(valid.reshape(-1))
    per_ae = lambda prec: np.stack(
        [np.asarray(ar.window_mse(module, _slot(params, i), flat, prec)) for i in range(3)]
    )
    low_all = per_ae("bfloat16")  # [3, M]
    slot = np.argmin(low_all, axis=0)
    ae = np.bincount(slot[valid], minlength=3).argmax()
    mine = np.nonzero(valid & (slot == ae))[0]
    pick = mine[(np.arange(ar.PRECISION_SAMPLE) * len(mine)) // ar.PRECISION_SAMPLE]
    exact = np.asarray(ar.window_mse(module, _slot(params, ae), flat[pick]))
    want = np.max(np.abs(low_all[ae, pick] - exact)) / 0.05
    assert err == pytest.approx(float(want), rel=1e-4)
    # it scores in float32 only with the winner: the same as the archive's float32 minimum on
    # the windows where that AE also wins in float32
    exact_all = per_ae("float32")
    same = np.argmin(exact_all[:, pick], axis=0) == ae
    assert same.mean() > 0.5
    np.testing.assert_allclose(exact[same], exact_all.min(0)[pick][same], rtol=1e-6)
    # a float32 term has no such metric
    f32 = ar.ArchiveNovelty(
        ArchiveConfig(archive_precision="float32"), obs_size=4, n_envs=obs.shape[0], capacity=3
    )
    assert "ae_precision_error_sigma" not in jax.eval_shape(f32.score, state, tr, 0)[3]


def test_archive_precision_is_validated():
    from nsjax.novelty.modes import validate

    with pytest.raises(ValueError, match="--archive-precision must be float32, bfloat16 or auto"):
        validate(RunConfig(archive=ArchiveConfig(archive_precision="float16")))
    with pytest.raises(ValueError, match="--archive-precision must be"):
        ar.resolve_precision("float16")


def test_auto_precision_is_bfloat16_where_the_cpu_multiplies_it(tmp_path):
    """``--archive-precision auto`` (the default): bfloat16 on a CPU whose flags name AVX512-BF16
    or AMX, float32 on one without them or where the flags cannot be read; the others as given."""
    assert jax.default_backend() == "cpu"
    amx = tmp_path / "amx"
    amx.write_text("processor : 0\nflags : fpu sse avx512f amx_bf16 amx_tile\n")
    plain = tmp_path / "plain"
    plain.write_text("processor : 0\nflags : fpu sse avx2 avx512f\n")
    assert ar.resolve_precision("auto", str(amx)) == "bfloat16"
    assert ar.resolve_precision("auto", str(plain)) == "float32"
    assert ar.resolve_precision("auto", str(tmp_path / "none")) == "float32"
    assert ar.resolve_precision("float32", str(amx)) == "float32"
    assert ar.resolve_precision("bfloat16", str(plain)) == "bfloat16"
    assert ArchiveConfig().archive_precision == "auto"
    term = ar.ArchiveNovelty(ArchiveConfig(), obs_size=2, n_envs=2, capacity=1)
    assert term.precision == ar.resolve_precision("auto")
