"""The archive's options for the thesis's code (issue 20; docs/THESIS.md "Linear AE novelty"):
``--alpha-reset code``, ``--novelty-stats per-env``, ``--alpha-fitness mixed``."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from probe_env import Probe
from test_archive import TINY_ARCHIVE

from envs.base import EpisodeWrapper
from nsjax.config import ArchiveConfig, LSTMConfig, PPOConfig, RunConfig
from nsjax.novelty import archive as ar
from nsjax.novelty.modes import validate
from nsjax.rollout import Transition
from nsjax.trainer import make_train

TINY = TINY_ARCHIVE  # float32: the references below are float32 NumPy


def _alphas(cfg, fitness):
    step = jax.jit(lambda a, h, n, f: ar.update_alpha(a, h, n, f, cfg))
    alpha, hist, n = jnp.float32(0.5), jnp.zeros(5), jnp.int32(0)
    got = []
    for f in fitness:
        alpha, hist, n = step(alpha, hist, n, jnp.float32(f))
        got.append(float(alpha))
    return got


def test_code_reset_rule_resets_one_update_after_a_limit():
    """eq. 17 as printed: 0.9 is reached and reset on the next update; 0.1 is passed (the
    code's float drift) to 0.05 and reset on the next update."""
    fitness = [10, 10, 0, 10, 10]  # no change for the first 5
    fitness += [-1, -2, -3, -4, -5, -6, -7, -8]  # below the mean: up to 0.9
    fitness += [-9]  # below again, but alpha sits at the limit: reset
    fitness += [100 + i for i in range(9)]  # above: down to 0.1, then 0.05
    fitness += [0]  # below, but alpha is past the limit: reset
    fitness += [-1]  # below: +0.05
    expected = [0.5] * 5
    expected += [0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85, 0.9]
    expected += [0.5]
    expected += [0.45, 0.4, 0.35, 0.3, 0.25, 0.2, 0.15, 0.1, 0.05]
    expected += [0.5, 0.55]
    got = _alphas(dataclasses.replace(ArchiveConfig(), alpha_reset="code"), fitness)
    np.testing.assert_allclose(got, expected, atol=1e-5)
    # the same series under the default rule never leaves 0.15-0.85
    early = _alphas(ArchiveConfig(), fitness)
    assert min(early) > 0.14 and max(early) < 0.86 and early[12] == pytest.approx(0.5)


def test_option_values_are_checked():
    for field, bad in (("alpha_reset", "late"), ("alpha_fitness", "x"), ("novelty_stats", "env")):
        cfg = RunConfig(novelty="ae", archive=dataclasses.replace(TINY, **{field: bad}))
        with pytest.raises(ValueError, match=field.replace("_", "-")):
            validate(cfg)


def test_per_env_stats_match_numpy():
    """Each env's (count, mean, M2) over its columns, the evaluation columns e % N included."""
    rng = np.random.default_rng(0)
    n = 3
    stats = jnp.zeros((n, 3))
    seen = [[] for _ in range(n)]
    fold = jax.jit(ar.running_stats_per_env)
    for e in (n, n, 2 * n + 1, 2):  # rollouts of N columns, evaluation batches of E != N
        x = rng.normal(2.0, 3.0, size=(7, e)).astype(np.float32)
        valid = rng.uniform(size=(7, e)) < 0.6
        stats = fold(stats, jnp.asarray(x), jnp.asarray(valid))
        for col in range(e):
            seen[col % n].append(x[:, col][valid[:, col]])
    mu, sigma = ar.mu_sigma(stats)
    for i in range(n):
        xs = np.concatenate(seen[i])
        assert float(stats[i, 0]) == len(xs)
        assert float(mu[i]) == pytest.approx(xs.mean(), rel=1e-5)
        assert float(sigma[i]) == pytest.approx(xs.std(), rel=1e-4)
    # no x yet: (0, 1), as the pooled statistics
    mu0, sigma0 = ar.mu_sigma(jnp.zeros((n, 3)))
    assert np.all(np.asarray(mu0) == 0.0) and np.all(np.asarray(sigma0) == 1.0)


def _transition(rng, t_len, n, d, done_at=None):
    done = np.zeros((t_len, n), np.float32)
    for col, t in (done_at or {}).items():
        done[t, col] = 1.0
    f = lambda *s: jnp.asarray(rng.normal(size=s).astype(np.float32))
    return Transition(
        obs=f(t_len, n, d),
        action=f(t_len, n, 1),
        log_prob=f(t_len, n),
        reward=f(t_len, n),
        done=jnp.asarray(done),
        terminated=jnp.asarray(done),
        next_obs=f(t_len, n, d),
        xy=f(t_len, n, 2),
        success=jnp.zeros((t_len, n)),
    )


def _term(cfg, n=3, d=2):
    return ar.ArchiveNovelty(cfg, obs_size=d, n_envs=n, capacity=1)


def test_per_env_score_uses_each_envs_mu_and_sigma():
    """Column i of a per-env score is the pooled score with env i's statistics."""
    rng = np.random.default_rng(1)
    n, d = 3, 2
    per = _term(dataclasses.replace(TINY, novelty_stats="per-env"), n, d)
    pooled = _term(TINY, n, d)
    state = per.init(jax.random.key(0)).replace(count=jnp.int32(1))
    stats = jnp.asarray([[10.0, 0.5, 2.0], [20.0, 3.0, 80.0], [5.0, -1.0, 0.2]], jnp.float32)
    state = state.replace(stats=stats)
    tr = _transition(rng, 9, n, d)
    _, score, _, _ = jax.jit(per.score)(state, tr, jnp.int32(0))
    pooled_score = jax.jit(pooled.score)
    for i in range(n):
        ps = state.replace(stats=stats[i])
        _, ref, _, _ = pooled_score(ps, tr, jnp.int32(0))
        np.testing.assert_allclose(score[:, i], ref[:, i], rtol=1e-6, atol=1e-7)
    assert np.abs(np.asarray(score[4:, 0] - score[4:, 1])).max() > 1e-3


def test_mixed_fitness_is_the_evaluation_episodes_mixed_return():
    """``--alpha-fitness mixed``: the mean over the evaluation episodes (first episode of each
    env) of sum_t (1 - alpha) r_t + alpha f_n(x_t), x_t the AE's MSE of the window ending at t
    (from the episode's own start), f_n 0 where the window is not full; NumPy reference."""
    rng = np.random.default_rng(2)
    e, d, t_len, w = 2, 2, 12, TINY.window
    cfg = dataclasses.replace(TINY, alpha_fitness="mixed")
    term = _term(cfg, n=e, d=d)
    state = term.init(jax.random.key(3)).replace(count=jnp.int32(1), alpha=jnp.float32(0.3))
    state = state.replace(stats=jnp.asarray([40.0, 0.8, 40 * 0.25], jnp.float32))  # mu .8 sd .5
    ev = _transition(rng, t_len, e, d, done_at={1: 8})  # env 1's episode ends at step 8
    new, fitness, m = jax.jit(term.score_evaluation)(state, ev, jnp.float32(-123.0))
    one = jax.tree.map(lambda p: p[0], state.params)
    obs, r = np.asarray(ev.next_obs), np.asarray(ev.reward)
    total = []
    for col, length in ((0, t_len), (1, 9)):
        ret = 0.0
        for t in range(length):
            s = 0.0
            if t >= w - 1:
                win = obs[t - w + 1 : t + 1, col].reshape(1, -1)
                rec = np.asarray(term.module.apply(one, jnp.asarray(win)))
                x = float(np.mean((rec - win) ** 2))
                s = 2.0 / (1.0 + np.exp(-(x - 0.8) / (0.5 + 1e-8))) - 1.0
            ret += 0.7 * r[t, col] + 0.3 * s
        total.append(ret)
    assert float(fitness) == pytest.approx(np.mean(total), rel=1e-5)
    assert float(m["eval_mixed_return"]) == pytest.approx(np.mean(total), rel=1e-5)
    assert np.array_equal(np.asarray(new.stats), np.asarray(state.stats))  # pooled: untouched
    # with the task fitness the given value comes back; with an empty archive mixed = task
    task = _term(TINY, n=e, d=d)
    assert float(jax.jit(task.score_evaluation)(state, ev, jnp.float32(-123.0))[1]) == -123.0
    empty = state.replace(count=jnp.int32(0))
    task_return = r[:, 0].sum() + r[:9, 1].sum()
    got = float(jax.jit(term.score_evaluation)(empty, ev, jnp.float32(0.0))[1])
    assert got == pytest.approx(task_return / 2, rel=1e-5)


def test_the_step_with_the_codes_options():
    """One policy-1 step with mixed fitness, the code's reset and per-env statistics: alpha's
    history gets the mixed return, each env's statistics count its rollout windows and its
    evaluation episode's."""
    archive = dataclasses.replace(
        TINY, alpha_fitness="mixed", alpha_reset="code", novelty_stats="per-env"
    )
    cfg = RunConfig(
        env="probe",
        novelty="ae",
        policies=2,
        iterations=2,
        n_envs=2,
        n_steps=16,
        ppo=PPOConfig(n_eval_episodes=2, n_epochs=1),
        lstm=LSTMConfig(ae_train_steps=1),
        archive=archive,
    )
    trainer = make_train(cfg, EpisodeWrapper(Probe(), 16, 1))
    state = trainer.init(jax.random.key(0))
    ae = state.novelty["ae"]
    assert ae.stats.shape == (2, 3)
    # an archive of one (untrained) AE: the step only needs one filled slot
    state = state.replace(novelty={"ae": ae.replace(count=jnp.int32(1))})
    new, info = jax.jit(trainer.step)(state, jax.random.key(1))
    m = info.metrics
    hist = np.asarray(new.novelty["ae"].history)
    assert float(hist[-1]) == pytest.approx(float(m["eval_mixed_return"]), rel=1e-6)
    assert abs(float(m["eval_mixed_return"]) - float(m["eval_return"])) > 1e-4
    # 16 steps, window 4, no episode end: 13 full windows per env in the rollout, 13 in the
    # evaluation episode (16 steps, the probe never ends early)
    np.testing.assert_array_equal(np.asarray(new.novelty["ae"].stats[:, 0]), [26.0, 26.0])


def test_channel_errors_add_up_to_the_archives_error():
    """The position and velocity parts of the lowest window MSE add up to it, pick the AE the
    archive's minimum picks, and leave out an unfilled slot."""
    d, w = 4, 3
    module = ar.make_module(w * d, (8, 4))
    keys = jax.random.split(jax.random.key(0), 3)
    params = jax.vmap(lambda k: module.init(k, jnp.zeros((1, w * d))))(keys)
    windows = jax.random.normal(jax.random.key(1), (20, w * d))
    # velocities (state indices 2, 3) ten times the positions: their part dominates
    windows = (windows.reshape(20, w, d) * jnp.asarray([1.0, 1.0, 10.0, 10.0])).reshape(20, -1)
    x, parts, slot = jax.jit(ar.channel_errors, static_argnums=(0, 4))(
        module, params, jnp.int32(2), windows, ((0, 1), (2, 3))
    )
    ref = ar.filled_min_mse(module, params, jnp.int32(2), windows)
    np.testing.assert_allclose(x, ref, rtol=1e-6)
    np.testing.assert_allclose(parts.sum(0), x, rtol=1e-5)
    assert parts.shape == (2, 20) and np.all(np.asarray(slot) < 2)
    assert float((parts[1] > parts[0]).mean()) > 0.9
    # by hand for one window: the chosen slot's squared error of each channel over W * d
    one = jax.tree.map(lambda p: p[int(slot[0])], params)
    err = np.asarray((module.apply(one, windows[:1]) - windows[:1]) ** 2).reshape(w, d)
    assert float(parts[0, 0]) == pytest.approx(err[:, :2].sum() / (w * d), rel=1e-5)


def test_archive_channels_keep_only_the_chosen_observation_channels():
    """``--archive-channels 0 1``: the AE reads windows of channels 0 and 1 alone, so the other
    channels cannot change the score; its score equals a 2-channel archive's on the sliced
    states; a channel the env lacks is a one-line error."""
    rng = np.random.default_rng(4)
    n, d = 3, 4
    sliced = _term(dataclasses.replace(TINY, archive_channels=(0, 1)), n, d)
    assert sliced.obs_size == 2 and sliced.module.features == TINY.window * 2
    state = sliced.init(jax.random.key(5)).replace(count=jnp.int32(1))
    tr = _transition(rng, 9, n, d)
    score = jax.jit(sliced.score)
    _, s1, _, _ = score(state, tr, jnp.int32(0))
    noisy = tr._replace(next_obs=tr.next_obs.at[..., 2:].add(100.0))  # the "velocities"
    _, s2, _, _ = score(state, noisy, jnp.int32(0))
    np.testing.assert_array_equal(np.asarray(s1), np.asarray(s2))
    assert np.abs(np.asarray(s1)).max() > 0  # windows were scored
    two = _term(TINY, n, 2)  # the same AE on states that only have the two channels
    _, ref, _, _ = jax.jit(two.score)(state, tr._replace(next_obs=tr.next_obs[..., :2]), 0)
    np.testing.assert_allclose(np.asarray(s1), np.asarray(ref), rtol=1e-6, atol=1e-7)
    # the collection cuts the same channels
    cut = ar.cut_windows(tr._replace(next_obs=ar.select_channels(tr.next_obs, (0, 1))), 4, 2)
    assert cut[0].shape == (2, 4 * 2)
    with pytest.raises(ValueError, match="archive-channels 0 4"):
        _term(dataclasses.replace(TINY, archive_channels=(0, 4)), n, d)
    with pytest.raises(ValueError, match="archive-channels"):
        validate(
            RunConfig(novelty="ae", archive=dataclasses.replace(TINY, archive_channels=(1, 1)))
        )
