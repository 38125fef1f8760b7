"""LSTM-AE novelty (thesis section 7): normalisation, epsilon, training, episode masking."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nsjax.config import LSTMConfig
from nsjax.networks import LSTMAutoencoder, broadcast_segment_last
from nsjax.novelty.lstm import LSTMNovelty, epsilon, lstm_novelty_score, normalise_errors
from nsjax.rollout import Transition, episode_starts


def test_normalise_errors_known_numbers():
    e = jnp.array([[1.0, 2.0], [4.0, 0.0]])
    np.testing.assert_allclose(normalise_errors(e), [[-0.5, 0.0], [1.0, -1.0]], atol=1e-6)


def test_epsilon_schedule():
    assert float(epsilon(0, 0.01)) == pytest.approx(1.0)
    assert float(epsilon(100, 0.01)) == pytest.approx(np.exp(-1.0), rel=1e-6)
    assert float(epsilon(37, 0.01)) == pytest.approx(np.exp(-0.37), rel=1e-6)


def test_episode_starts_and_segment_broadcast():
    done = jnp.array([[0.0], [0.0], [1.0], [0.0], [1.0], [0.0]])
    starts = episode_starts(done)
    np.testing.assert_array_equal(starts[:, 0], [1, 0, 0, 1, 0, 1])
    y = jnp.arange(6.0)[:, None]
    np.testing.assert_array_equal(broadcast_segment_last(y, starts[:, 0])[:, 0], [2, 2, 2, 4, 4, 5])


def _sequence(t_len=24, n=2, d=4, seed=0):
    t = jnp.linspace(0, 3, t_len)[:, None, None]
    phase = jax.random.uniform(jax.random.key(seed), (1, n, d))
    return jnp.sin(t + 6 * phase)


def _transition(obs, done):
    zeros = jnp.zeros(obs.shape[:2])
    return Transition(
        obs=obs,
        action=obs[..., :1],
        log_prob=zeros,
        reward=zeros,
        done=done,
        terminated=done,
        next_obs=obs,
        xy=obs[..., :2],
        success=zeros,
    )


@pytest.fixture(scope="module")
def term():
    return LSTMNovelty(LSTMConfig(ae_train_steps=10, ae_lr=1e-2, ae_per_env=False), obs_size=4)


def test_lstm_ae_loss_falls_on_a_fixed_sequence(term):
    obs = _sequence()
    tr = _transition(obs, jnp.zeros(obs.shape[:2]))
    state = term.init(jax.random.key(0))
    update = jax.jit(term.update)
    start = float(term.loss(state.params, obs, episode_starts(tr.done)))
    for _ in range(5):
        state, m = update(state, tr, jax.random.key(1))
    end = float(term.loss(state.params, obs, episode_starts(tr.done)))
    assert float(m["lstm_steps"]) == 10.0
    assert end < 0.5 * start


def test_lstm_training_stops_early_below_threshold():
    term = LSTMNovelty(LSTMConfig(ae_loss_stop=1e9), obs_size=4)
    obs = _sequence()
    tr = _transition(obs, jnp.zeros(obs.shape[:2]))
    state = term.init(jax.random.key(0))
    new_state, m = jax.jit(term.update)(state, tr, jax.random.key(1))
    assert float(m["lstm_steps"]) == 0.0
    same = jax.tree.map(lambda a, b: jnp.abs(a - b).max(), state.params, new_state.params)
    assert max(float(x) for x in jax.tree.leaves(same)) == 0.0


def test_early_terminated_episode_is_masked():
    """States after an episode's end change nothing in that episode's reconstruction."""
    module = LSTMAutoencoder(4)
    obs = _sequence(t_len=20, n=1)[:, 0]
    starts = jnp.zeros(20).at[0].set(1.0).at[12].set(1.0)  # episode ends at step 11
    params = module.init(jax.random.key(0), obs, starts)
    base = module.apply(params, obs, starts)
    other = module.apply(params, obs.at[12:].set(7.0), starts)
    np.testing.assert_allclose(base[:12], other[:12], atol=1e-6)
    assert float(jnp.abs(base[12:] - other[12:]).max()) > 1e-3
    # and without the start flag the future would leak into the first episode's code
    leaky = module.apply(params, obs.at[12:].set(7.0), jnp.zeros(20).at[0].set(1.0))
    assert float(jnp.abs(base[:12] - leaky[:12]).max()) > 1e-4


def test_scorer_is_a_plain_jitted_function(term):
    params = term.init(jax.random.key(0)).params
    obs = _sequence(t_len=16, n=3)
    score_fn = jax.jit(lstm_novelty_score, static_argnames=("enc_hidden", "dec_hidden"))
    s0 = score_fn(params, obs, iteration=0)
    s50 = score_fn(params, obs, iteration=50)
    assert s0.shape == (16, 3)
    assert float(s0.max()) == pytest.approx(1.0, abs=1e-5)
    assert float(s0.min()) >= -1.0
    np.testing.assert_allclose(s50, np.exp(-0.5) * s0, rtol=1e-5, atol=1e-6)
    # the term's own score agrees with the plain function
    tr = _transition(obs, jnp.zeros(obs.shape[:2]))
    _, s_term, w, _ = term.score(term.init(jax.random.key(0)), tr, jnp.int32(50))
    np.testing.assert_allclose(s_term, s50, rtol=1e-5, atol=1e-6)
    assert float(w) == 0.5


def test_per_env_training_takes_steps_env_by_env():
    obs = _sequence(n=3)
    tr = _transition(obs, jnp.zeros(obs.shape[:2]))
    per_env = LSTMNovelty(LSTMConfig(ae_train_steps=4, ae_per_env=True, ae_lr=1e-2), obs_size=4)
    state = per_env.init(jax.random.key(0))
    new_state, m = jax.jit(per_env.update)(state, tr, jax.random.key(1))
    assert float(m["lstm_steps"]) == 12.0  # 4 steps for each of 3 envs
    before = float(per_env.loss(state.params, obs, episode_starts(tr.done)))
    after = float(per_env.loss(new_state.params, obs, episode_starts(tr.done)))
    assert after < before
