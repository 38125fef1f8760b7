"""Classic kNN novelty search (nsjax.novelty.knn): the score against a NumPy brute force, the
behaviour archive's ring and mask, the per-step credit, and the term reaching PPO."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from probe_env import Probe

from envs.base import EpisodeWrapper
from nsjax.config import KNNConfig, PPOConfig, RunConfig
from nsjax.novelty import knn
from nsjax.novelty.modes import validate
from nsjax.rollout import Transition
from nsjax.trainer import make_train


def _brute(queries, q_mask, archive, a_mask, k):
    out = []
    for i, q in enumerate(queries):
        refs = [a for a, ok in zip(archive, a_mask, strict=True) if ok]
        refs += [p for j, (p, ok) in enumerate(zip(queries, q_mask, strict=True)) if ok and j != i]
        d = sorted(float(np.linalg.norm(q - r)) for r in refs)[:k]
        out.append(np.mean(d) if d else 0.0)
    return np.asarray(out)


@pytest.mark.parametrize("k", [1, 3, 50])
def test_knn_novelty_matches_brute_force(k):
    rng = np.random.default_rng(k)
    queries = rng.normal(size=(12, 4)).astype(np.float32)
    archive = rng.normal(size=(20, 4)).astype(np.float32)
    q_mask = rng.random(12) < 0.7
    a_mask = rng.random(20) < 0.5
    got = jax.jit(knn.knn_novelty, static_argnums=4)(queries, q_mask, archive, a_mask, k)
    want = _brute(queries, q_mask, archive, a_mask, k)
    np.testing.assert_allclose(np.asarray(got)[q_mask], want[q_mask], rtol=1e-5, atol=1e-6)
    # with nothing to compare against the novelty is 0
    lone = knn.knn_novelty(queries[:1], np.ones(1, bool), archive, np.zeros(20, bool), k)
    assert float(lone[0]) == 0.0


def test_sampled_behaviour_is_the_trajectory_every_l_over_k_steps():
    """K = 4 points of an 8-step episode: the positions after steps 2, 4, 6, 8; an episode that
    ends after 3 steps repeats its last position; the carry continues across rollouts."""
    thr = knn.sample_thresholds(8, 4)
    assert list(thr) == [2, 4, 6, 8] and list(knn.sample_thresholds(8, 1)) == [8]
    t_len, n = 6, 2
    xy = jnp.stack([jnp.arange(t_len, dtype=jnp.float32) + 10 * e for e in range(n)], 1)
    xy = jnp.stack([xy, -xy], -1)  # [T, N, 2]
    done = jnp.zeros((t_len, n)).at[2, 1].set(1.0)
    pts, steps = jnp.zeros((n, 4, 2)), jnp.zeros((n,), jnp.int32)
    b, pts2, steps2 = knn.episode_behaviours(pts, steps, xy, done, jnp.asarray(thr))
    # env 1 ends after its 3rd step (positions 10, 11, 12): slots at steps 2, 4, 6, 8
    np.testing.assert_allclose(np.asarray(b[2, 1]).reshape(4, 2)[:, 0], [11, 12, 12, 12])
    assert list(np.asarray(steps2)) == [6, 3]
    # env 0 runs on into the next rollout: its 8th step completes the behaviour
    b2, _, _ = knn.episode_behaviours(pts2, steps2, xy + 100, jnp.zeros((t_len, n)), thr)
    np.testing.assert_allclose(np.asarray(b2[1, 0]).reshape(4, 2)[:, 0], [1, 3, 5, 101])


def _transition(xy, done):
    t_len, n = done.shape
    z = jnp.zeros((t_len, n))
    obs = jnp.concatenate([xy, xy], -1)
    return Transition(obs, jnp.zeros((t_len, n, 1)), z, z, done, z, obs, xy, z)


def test_archive_fills_masks_and_rings():
    """Each rollout adds its knn_add most novel episodes; empty slots are masked out of the
    score; a full archive replaces its oldest."""
    cfg = KNNConfig(knn_k=2, knn_capacity=5, knn_add=2, knn_ends=2)
    term = knn.KNNNovelty(cfg, n_envs=3, episode_length=4)
    state = term.init(jax.random.key(0))
    assert not bool(state.mask().any())
    score = jax.jit(term.score)
    done = jnp.zeros((4, 3)).at[-1].set(1.0)
    finals = []
    for r in range(4):
        xy = jnp.broadcast_to(jnp.asarray([0.0, 1.0, 5.0 + 3 * r])[None, :, None], (4, 3, 2))
        before = state
        state, s, w, m = score(state, _transition(xy, done), jnp.int32(r))
        q = np.asarray(xy[-1])  # this rollout's three behaviours [3, 2]
        filled = np.asarray(before.archive)[np.asarray(before.mask())]
        rho = _brute(q, np.ones(3, bool), filled, np.ones(len(filled), bool), 2)
        assert float(m["knn_novelty_mean"]) == pytest.approx(rho.mean(), rel=1e-5)
        assert float(m["knn_archive_size"]) == min(2 * r, 5)
        # the two most novel join the archive, in the ring's next slots
        top = q[np.argsort(-rho, kind="stable")[:2]]
        finals.extend(top)
        assert int(state.added) == 2 * (r + 1)
        assert float(w) == 0.5
    assert list(np.asarray(state.mask())) == [True] * 5
    ring = np.asarray(finals[5:] + finals[3:5])  # 8 added: slots 0..2 hold the last 3
    np.testing.assert_allclose(np.sort(np.asarray(state.archive), 0), np.sort(ring, 0))


def test_credit_per_step():
    """``episode``: every step of an ended episode gets its normalised novelty; steps whose
    episode has not ended score 0; ``last``: only the ending step; knn_ends caps the ends."""
    t_len, n = 6, 2
    xy = jnp.stack([jnp.arange(t_len, dtype=jnp.float32)] * n, 1)[..., None] * jnp.ones(2)
    xy = xy.at[:, 1].multiply(-1.0)
    done = jnp.zeros((t_len, n)).at[1, 0].set(1.0).at[3, 0].set(1.0).at[4, 1].set(1.0)
    tr = _transition(xy, done)
    for credit in ("episode", "last"):
        cfg = KNNConfig(knn_k=1, knn_ends=2, knn_credit=credit)
        term = knn.KNNNovelty(cfg, n_envs=n, episode_length=t_len)
        _, s, _, m = jax.jit(term.score)(term.init(jax.random.key(0)), tr, jnp.int32(0))
        s = np.asarray(s)
        assert float(m["knn_episodes"]) == 3 and float(m["knn_ends_dropped"]) == 0
        assert s.max() == pytest.approx(1.0) and np.all(s >= -1) and np.all(s <= 1)
        if credit == "episode":
            assert s[0, 0] == s[1, 0] and s[2, 0] == s[3, 0] and np.all(s[:5, 1] == s[0, 1])
            assert s[4, 0] == 0 and s[5, 0] == 0 and s[5, 1] == 0  # not ended
        else:
            ends = np.zeros((t_len, n), bool)
            ends[[1, 3], 0] = ends[4, 1] = True
            assert np.all(s[~ends] == 0) and np.all(s[ends] != 0)
    one = knn.KNNNovelty(KNNConfig(knn_ends=1), n_envs=n, episode_length=t_len)
    _, s, _, m = jax.jit(one.score)(one.init(jax.random.key(0)), tr, jnp.int32(0))
    assert float(m["knn_ends_dropped"]) == 1 and np.all(np.asarray(s)[2:, 0] == 0)


def test_knn_checks():
    for kw, msg in ((dict(knn_credit="x"), "--knn-credit"), (dict(knn_k=0), "--knn-k")):
        cfg = RunConfig(novelty="knn", knn=KNNConfig(**kw))
        with pytest.raises(ValueError, match=msg):
            validate(cfg)
    with pytest.raises(ValueError, match="needs --novelty ae or both"):
        validate(RunConfig(novelty="knn", policies=2))


@pytest.fixture(scope="module")
def probe_trainer():
    cfg = RunConfig(
        env="probe",
        novelty="knn",
        iterations=2,
        n_envs=4,
        n_steps=16,
        ppo=PPOConfig(n_eval_episodes=2, n_epochs=1),
        knn=KNNConfig(knn_k=6, knn_capacity=8),
    )
    return make_train(cfg, EpisodeWrapper(Probe(), 16, 1))


def test_knn_changes_the_advantages(probe_trainer):
    """The same step with an empty archive and with one full of far behaviours: the novelty
    scores differ, so do the rewards and the PPO update (a term must reach GAE)."""
    state = probe_trainer.init(jax.random.key(0))
    far = state.novelty["knn"].replace(
        archive=jnp.full((8, 2), 50.0).at[:, 1].set(0.0), added=jnp.int32(8)
    )
    step = jax.jit(probe_trainer.step)
    s_empty, i_empty = step(state, jax.random.key(1))
    s_far, i_far = step(state.replace(novelty={"knn": far}), jax.random.key(1))
    m, m_far = i_empty.metrics, i_far.metrics
    assert float(m["task_reward_mean"]) == float(m_far["task_reward_mean"])
    assert abs(float(m["reward_mean"]) - float(m["task_reward_mean"])) > 1e-4
    assert abs(float(m["reward_mean"]) - float(m_far["reward_mean"])) > 1e-4
    assert float(m["knn_episodes"]) == 4 and float(m["knn_archive_size"]) == 0
    assert float(m_far["knn_archive_size"]) == 8
    assert float(m_far["knn_novelty_mean"]) > 10 * float(m["knn_novelty_mean"])
    assert int(s_empty.novelty["knn"].added) == 4  # knn_add of the 4 episodes
    diff = jax.tree.leaves(
        jax.tree.map(lambda a, b: jnp.abs(a - b).max(), s_empty.params.actor, s_far.params.actor)
    )
    assert max(float(x) for x in diff) > 1e-6
