"""LSTM-AE novelty (thesis section 7): normalisation, epsilon, training, episode masking."""

import flax.linen as nn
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


# --- the restructured LSTM-AE against the layer it replaced (issue 21) ------------------------


class _ReferenceLSTM(nn.Module):
    """The LSTM layer before issue 21: autodiff through a scan of the gates."""

    features: int

    @nn.compact
    def __call__(self, x, starts):
        h = self.features
        init = lambda key, shape, dtype=jnp.float32: jnp.zeros(shape, dtype)
        x_proj = nn.Dense(4 * h, kernel_init=init, bias_init=init, name="input")(x)
        w_h = self.param("recurrent", init, (h, 4 * h))

        def body(carry, inp):
            c, y = carry
            xt, st = inp
            keep = 1.0 - st
            c, y = c * keep, y * keep
            i, f, g, o = jnp.split(xt + y @ w_h, 4, axis=-1)
            c = nn.sigmoid(f) * c + nn.sigmoid(i) * jnp.tanh(g)
            y = nn.sigmoid(o) * jnp.tanh(c)
            return (c, y), y

        zeros = jnp.zeros(x.shape[:-2] + (h,), x.dtype)
        _, ys = jax.lax.scan(body, (zeros, zeros), (x_proj, starts.astype(x.dtype)[..., None]))
        return ys


def _reference_segment_last(y, starts):
    """The copy-back scan the gather replaced."""
    ends = jnp.concatenate([starts[1:], jnp.ones_like(starts[:1])]).astype(bool)

    def back(nxt, inp):
        cur = jnp.where(inp[1], inp[0], nxt)
        return cur, cur

    return jax.lax.scan(back, y[-1], (y, ends), reverse=True)[1]


class _ReferenceAE(nn.Module):
    obs_dim: int
    enc_hidden: int = 8
    dec_hidden: int = 16

    @nn.compact
    def __call__(self, x, starts):
        starts = starts.astype(bool).at[0].set(True)
        enc = _ReferenceLSTM(self.enc_hidden, name="encoder")(x, starts)
        code = _reference_segment_last(enc, starts)
        dec = _ReferenceLSTM(self.dec_hidden, name="decoder")(code, starts)
        return nn.Dense(self.obs_dim, name="output")(dec)


def _grads(module, params, obs, starts):
    """The LSTM-AE's loss and gradient on ``obs [T, N, d]`` (``LSTMNovelty.loss``'s form)."""

    def loss(p):
        rec = jax.vmap(module.apply, in_axes=(None, 1, 1), out_axes=1)(p, obs, starts)
        return jnp.mean((rec - obs) ** 2)

    return jax.jit(jax.value_and_grad(loss))(params)


@pytest.fixture(scope="module")
def lstm_case():
    """Two envs of 40 steps, env 0 with episodes starting at steps 0, 13 and 30."""
    obs = _sequence(t_len=40, n=2, d=4, seed=3)
    starts = jnp.zeros((40, 2)).at[0].set(1.0).at[13, 0].set(1.0).at[30, 0].set(1.0)
    params = LSTMAutoencoder(4).init(jax.random.key(5), obs[:, 0], starts[:, 0])
    return obs, starts, params


def test_segment_last_gather_matches_the_copy_back_scan(lstm_case):
    _, starts, _ = lstm_case
    y = jax.random.normal(jax.random.key(0), (40, 3))
    for s in (starts[:, 0], starts[:, 1], jnp.ones(40), jnp.zeros(40).at[39].set(1.0)):
        np.testing.assert_array_equal(
            broadcast_segment_last(y, s), _reference_segment_last(y, s.astype(bool))
        )


def test_restructured_lstm_gradient_matches_autodiff_of_the_old_layer(lstm_case):
    obs, starts, params = lstm_case
    loss_new, g_new = _grads(LSTMAutoencoder(4), params, obs, starts)
    loss_ref, g_ref = _grads(_ReferenceAE(4), params, obs, starts)
    assert float(loss_new) == pytest.approx(float(loss_ref), rel=1e-6)
    flat_new, flat_ref = jax.tree.leaves(g_new), jax.tree.leaves(g_ref)
    assert len(flat_new) == 8  # 3 per LSTM (input kernel and bias, recurrent), 2 the output
    for a, b in zip(flat_new, flat_ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
        assert float(jnp.abs(b).max()) > 0.0


def test_restructured_lstm_gradient_matches_float64(lstm_case):
    """The float32 gradient is as close to the float64 one as the old layer's was."""
    obs, starts, params = lstm_case
    _, g32 = _grads(LSTMAutoencoder(4), params, obs, starts)
    _, g_ref = _grads(_ReferenceAE(4), params, obs, starts)
    with jax.enable_x64(True):
        p64 = jax.tree.map(lambda p: jnp.asarray(p, jnp.float64), params)
        _, g64 = _grads(LSTMAutoencoder(4), p64, jnp.asarray(obs, jnp.float64), jnp.asarray(starts))
        assert jax.tree.leaves(g64)[0].dtype == jnp.float64
        g64 = jax.tree.map(np.asarray, g64)
    for a, r, e in zip(*map(jax.tree.leaves, (g32, g_ref, g64)), strict=True):
        scale = np.abs(e).max()
        np.testing.assert_allclose(a, e, rtol=1e-4, atol=1e-6 * scale)
        assert np.abs(a - e).max() <= 4 * np.abs(np.asarray(r) - e).max() + 1e-7 * scale
