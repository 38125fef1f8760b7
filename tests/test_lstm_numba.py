"""The numba LSTM kernel (thesis section 7, eq. 18; issue 21) against the pure-JAX recurrence,
and the choice between them (``--lstm-kernel``)."""

import dataclasses
import importlib.util

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nsjax import lstm_numba
from nsjax.config import LSTMConfig, RunConfig
from nsjax.networks import LSTMAutoencoder, lstm_recurrence, resolve_lstm_kernel
from nsjax.novelty import modes
from nsjax.novelty.lstm import LSTMNovelty
from nsjax.rollout import Transition

needs_numba = pytest.mark.skipif(
    not lstm_numba.available(), reason="numba is not installed (the pure-JAX path is tested)"
)


def _case(h: int, t_len: int = 40, seeds: int = 2, envs: int = 3):
    """``x_proj [S, N, T, 4h]``, ``w_h [S, h, 4h]``, ``keep [S, N, T]`` with episodes starting
    inside the sequences (steps 13 and 30 of env 0, 7 of env 1)."""
    kx, kw = jax.random.split(jax.random.key(h))
    x_proj = jax.random.normal(kx, (seeds, envs, t_len, 4 * h))
    w_h = 0.4 * jax.random.normal(kw, (seeds, h, 4 * h))
    keep = jnp.ones((seeds, envs, t_len)).at[:, :, 0].set(0.0)
    keep = keep.at[:, 0, 13].set(0.0).at[:, 0, 30].set(0.0).at[:, 1, 7].set(0.0)
    return x_proj, w_h, keep


def _vmapped(fn):
    """``fn`` over envs (w_h shared) and then seeds: ``[S, N, T, 4h], [S, h, 4h], [S, N, T]``."""
    return jax.vmap(jax.vmap(fn, in_axes=(0, None, 0)))


@needs_numba
def test_numba_recurrence_matches_jax_under_vmap_and_jit():
    """Hidden 8 here; the autoencoder test below runs both widths (8 and 16)."""
    h = 8
    x_proj, w_h, keep = _case(h)
    weights = jax.random.normal(jax.random.key(7), (2, 3, 40, h))

    def loss(fn):
        return lambda x, w: jnp.sum(weights * jnp.tanh(_vmapped(fn)(x, w, keep)))

    ys_n = jax.jit(_vmapped(lstm_numba.lstm_recurrence_numba))(x_proj, w_h, keep)
    ys_j = jax.jit(_vmapped(lstm_recurrence))(x_proj, w_h, keep)
    np.testing.assert_allclose(ys_n, ys_j, rtol=1e-5, atol=1e-7)
    g_n = jax.jit(jax.grad(loss(lstm_numba.lstm_recurrence_numba), (0, 1)))(x_proj, w_h)
    g_j = jax.jit(jax.grad(loss(lstm_recurrence), (0, 1)))(x_proj, w_h)
    for a, b in zip(g_n, g_j, strict=True):
        assert float(jnp.abs(b).max()) > 1e-3
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    # the episode start cuts the gradient: nothing after step 13 reaches env 0's steps < 13
    dx = jax.grad(lambda x: jnp.sum(lstm_numba.lstm_recurrence_numba(x, w_h[0], keep[0, 0])[13:]))(
        x_proj[0, 0]
    )
    assert float(jnp.abs(dx[:13]).max()) == 0.0
    assert float(jnp.abs(dx[13:]).max()) > 0.0


@pytest.fixture(scope="module")
def ae_case():
    t_len = 48
    t = jnp.linspace(0, 3, t_len)[:, None, None]
    obs = jnp.sin(t + 6 * jax.random.uniform(jax.random.key(3), (1, 2, 4)))  # [T, 2, 4]
    starts = jnp.zeros((t_len, 2)).at[0].set(1.0).at[17, 0].set(1.0).at[33, 1].set(1.0)
    return obs, starts


@needs_numba
def test_numba_autoencoder_gradient_matches_jax(ae_case):
    obs, starts = ae_case
    params = LSTMAutoencoder(4).init(jax.random.key(5), obs[:, 0], starts[:, 0])

    def grads(kernel):
        module = LSTMAutoencoder(4, kernel=kernel)

        def loss(p):
            rec = jax.vmap(module.apply, in_axes=(None, 1, 1), out_axes=1)(p, obs, starts)
            return jnp.mean((rec - obs) ** 2)

        return jax.jit(jax.value_and_grad(loss))(params)

    (l_n, g_n), (l_j, g_j) = grads("numba"), grads("jax")
    assert float(l_n) == pytest.approx(float(l_j), rel=1e-6)
    leaves_n, leaves_j = jax.tree.leaves(g_n), jax.tree.leaves(g_j)
    assert len(leaves_n) == 8
    for a, b in zip(leaves_n, leaves_j, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)


def _transition(obs, starts):
    done = jnp.concatenate([starts[1:], jnp.zeros_like(starts[:1])])  # done before a start
    zeros = jnp.zeros(obs.shape[:2])
    return Transition(obs, obs[..., :1], zeros, zeros, done, done, obs, obs[..., :2], zeros)


@needs_numba
def test_numba_update_matches_jax_and_repeats_bit_for_bit(ae_case):
    """LSTMNovelty.update env by env, vmapped over 2 seeds as the trainer runs it."""
    obs, starts = ae_case
    tr = _transition(obs, starts)
    cfg = LSTMConfig(ae_train_steps=3, ae_lr=1e-2, ae_loss_stop=0.0)
    out = {}
    for kernel in ("numba", "jax"):
        term = LSTMNovelty(dataclasses.replace(cfg, lstm_kernel=kernel), obs_size=4)
        assert term.kernel == kernel
        state = jax.vmap(term.init)(jax.random.split(jax.random.key(0), 2))
        update = jax.jit(jax.vmap(term.update, (0, None, None)))
        out[kernel] = update(state, tr, jax.random.key(1))
        if kernel == "numba":  # the same run twice: the same bits
            again = update(state, tr, jax.random.key(1))
            for a, b in zip(*map(jax.tree.leaves, (out[kernel], again)), strict=True):
                np.testing.assert_array_equal(a, b)
    (s_n, m_n), (s_j, m_j) = out["numba"], out["jax"]
    np.testing.assert_array_equal(m_n["lstm_steps"], [6.0, 6.0])
    np.testing.assert_allclose(m_n["lstm_loss"], m_j["lstm_loss"], rtol=1e-5)
    for a, b in zip(*map(jax.tree.leaves, (s_n.params, s_j.params)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-6)


def test_kernel_choice_and_the_fallback(monkeypatch):
    assert resolve_lstm_kernel("jax") == "jax"
    expected = "numba" if lstm_numba.available() else "jax"
    assert resolve_lstm_kernel("auto") == expected
    assert LSTMConfig().lstm_kernel == "auto"
    with pytest.raises(ValueError, match="--lstm-kernel must be one of"):
        resolve_lstm_kernel("cuda")
    with pytest.raises(ValueError, match="--lstm-kernel must be one of"):
        modes.validate(RunConfig(lstm=LSTMConfig(lstm_kernel="fast")))
    # not on a CPU backend: auto is the pure-JAX path
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert resolve_lstm_kernel("auto") == "jax"
    monkeypatch.undo()
    # numba not installed (simulated): auto falls back, numba asked for by name is an error
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "numba" else real_find_spec(name, *a),
    )
    assert not lstm_numba.numba_installed()
    assert not lstm_numba.available.__wrapped__()  # the check itself, not its cached answer
    monkeypatch.undo()
    # a jaxlib whose FFI API this handler does not speak (simulated): not available
    assert lstm_numba._jaxlib_ffi_api() is not None
    monkeypatch.setattr(lstm_numba, "_jaxlib_ffi_api", lambda: (1, 0))
    assert not lstm_numba.available.__wrapped__()
    monkeypatch.setattr(lstm_numba, "available", lambda: False)
    assert resolve_lstm_kernel("auto") == "jax"
    with pytest.raises(ValueError, match="pip install numba"):
        resolve_lstm_kernel("numba")
    term = LSTMNovelty(LSTMConfig(ae_train_steps=1), obs_size=4)
    assert term.kernel == "jax" and term.module.kernel == "jax"


def test_the_fallback_builds_the_pure_jax_program(ae_case, monkeypatch):
    """With numba unavailable the default config's update is the pure-JAX program (its
    training is tests/test_lstm.py's and the comparisons above)."""
    monkeypatch.setattr(lstm_numba, "available", lambda: False)
    obs, starts = ae_case
    term = LSTMNovelty(LSTMConfig(ae_train_steps=2, ae_lr=1e-2, ae_loss_stop=0.0), obs_size=4)
    assert term.kernel == "jax"
    jaxpr = str(
        jax.make_jaxpr(term.update)(
            term.init(jax.random.key(0)), _transition(obs, starts), jax.random.key(1)
        )
    )
    assert "ffi_call" not in jaxpr and lstm_numba.TARGET not in jaxpr
    assert "while" in jaxpr  # the pure-JAX recurrence's scan


@needs_numba
def test_numba_kernel_is_in_the_program():
    term = LSTMNovelty(LSTMConfig(ae_train_steps=1, lstm_kernel="numba"), obs_size=4)
    obs = jnp.zeros((8, 1, 4))
    starts = jnp.zeros((8, 1)).at[0].set(1.0)
    text = jax.jit(jax.grad(term.loss)).lower(term.init(jax.random.key(0)).params, obs, starts)
    assert lstm_numba.TARGET in text.as_text()
    # float64 takes the pure-JAX path (the kernel is float32 only)
    with jax.enable_x64(True):
        module = LSTMAutoencoder(4, kernel="numba")
        x = jnp.zeros((8, 4), jnp.float64)
        params = module.init(jax.random.key(0), x, starts[:, 0])
        out = module.apply(params, x, starts[:, 0])
        assert out.dtype == jnp.float64
        hlo = jax.jit(jax.grad(lambda p: module.apply(p, x, starts[:, 0]).sum())).lower(params)
        assert lstm_numba.TARGET not in hlo.as_text()
