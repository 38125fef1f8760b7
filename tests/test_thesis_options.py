"""The thesis's code as options (issue 36; docs/THESIS.md "The thesis's code as options"), each
against a case worked by hand: the LSTM-AE's scored window and its Adam state, the archive's
AE windows as one stream; the defaults compute what they did before.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nsjax.config import LSTMConfig
from nsjax.novelty import archive
from nsjax.novelty.lstm import LSTMNovelty
from nsjax.rollout import Transition


def _transition(obs, done=None):
    zeros = jnp.zeros(obs.shape[:2])
    done = zeros if done is None else done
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


def _constant_ae(term: LSTMNovelty, bias: float):
    """LSTM-AE parameters whose reconstruction is ``bias`` at every step: every weight 0 (the
    LSTMs' gates are 1/2, their cell input tanh(0) = 0, so every h is 0), the output layer's
    bias ``bias``."""
    params = jax.tree.map(jnp.zeros_like, term.init(jax.random.key(0)).params)
    out = params["params"]["output"]
    out = dict(out, bias=jnp.full_like(out["bias"], bias))
    return {"params": dict(params["params"], output=out)}


# --- --lstm-score-window ---------------------------------------------------------------------


def test_the_thesis_window_scores_a_row_of_zeros_at_the_last_step():
    """Reconstruction 1 everywhere, states 1 + 0.1 t (t = 0 .. 3, one env, 2 channels): the
    errors are 0, 0.1, 0.2, 0.3, so the default scores 2 e / 0.3 - 1. The thesis's window zeroes
    step 3: its error is |0 - 1| = 1, the maximum, and the steps score 2 e / 1 - 1."""
    obs = (1.0 + 0.1 * jnp.arange(4.0))[:, None, None] * jnp.ones((4, 1, 2))
    tr = _transition(obs)
    default = LSTMNovelty(LSTMConfig(lstm_kernel="jax"), 2)
    term = LSTMNovelty(LSTMConfig(lstm_kernel="jax", lstm_score_window="thesis"), 2)
    np.testing.assert_array_equal(default.observed(tr), obs)  # the default: as collected
    np.testing.assert_array_equal(term.observed(tr)[-1], 0.0)
    np.testing.assert_array_equal(term.observed(tr)[:-1], obs[:-1])
    state = term.init(jax.random.key(0)).replace(params=_constant_ae(term, 1.0))
    _, score, _, m = jax.jit(term.score)(state, tr, jnp.int32(0))
    np.testing.assert_allclose(score[:, 0], [-1.0, -0.8, -0.6, 1.0], atol=1e-5)
    assert float(m["lstm_error"]) == pytest.approx(0.325, abs=1e-6)  # (0 + .1 + .2 + 1) / 4
    # the same parameters on the default's window: 2 e / 0.3 - 1
    errors = jnp.mean(jnp.abs(obs - 1.0), axis=-1)
    np.testing.assert_allclose(2 * errors[:, 0] / 0.3 - 1, [-1.0, -1 / 3, 1 / 3, 1.0], atol=1e-5)


def test_the_thesis_window_is_what_the_term_trains_on():
    """``update`` fits the window it scored: under ``thesis`` the last step's state is never
    seen, so a rollout whose last state is 5 trains the LSTM-AE exactly as one whose last state
    is 0 (the default's loss would see the difference)."""
    obs = 1.0 + jnp.sin(jnp.arange(12.0))[:, None, None] * jnp.ones((12, 1, 3))
    term = LSTMNovelty(LSTMConfig(lstm_kernel="jax", lstm_score_window="thesis"), 3)
    state = term.init(jax.random.key(1))
    update = jax.jit(term.update)
    a, _ = update(state, _transition(obs.at[-1].set(5.0)), jax.random.key(2))
    b, _ = update(state, _transition(obs.at[-1].set(0.0)), jax.random.key(2))
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_array_equal(x, y)
    moved = zip(jax.tree.leaves(a.params), jax.tree.leaves(state.params), strict=True)
    assert max(float(jnp.abs(x - y).max()) for x, y in moved) > 0  # it did train


# --- --lstm-optimizer ------------------------------------------------------------------------


def test_a_fresh_optimizer_takes_adams_first_step_on_every_call():
    """Adam's first step from new moments is ``-lr m_hat / (sqrt(v_hat) + eps)`` with ``m_hat
    = g`` and ``v_hat = g^2``: every parameter moves by ``lr |g| / (|g| + 1e-8)``, lr for any
    gradient well above 1e-8. With ``fresh`` the second one-step training call, on another
    rollout, moves them so again; the default's carried moments would mix the first call's
    gradient into it (and count two steps)."""
    obs = 1.0 + jnp.sin(0.7 * jnp.arange(10.0))[:, None, None] * jnp.ones((10, 1, 2))
    tr, tr2 = _transition(obs), _transition(2.0 - 3.0 * obs[::-1])
    cfg = LSTMConfig(lstm_kernel="jax", ae_train_steps=1, ae_loss_stop=0.0, ae_lr=1e-3)
    fresh = LSTMNovelty(dataclasses.replace(cfg, lstm_optimizer="fresh"), 2)
    update = jax.jit(fresh.update)
    state = fresh.init(jax.random.key(3))
    first, _ = update(state, tr, jax.random.key(0))
    second, _ = update(first, tr2, jax.random.key(0))
    for before, after in ((state, first), (first, second)):
        step = np.concatenate(
            [
                np.abs(np.asarray(x - y)).ravel()
                for x, y in zip(
                    jax.tree.leaves(after.params), jax.tree.leaves(before.params), strict=True
                )
            ]
        )
        step /= cfg.ae_lr
        assert step.max() <= 1.0 + 1e-4
        assert np.mean(np.abs(step - 1.0) < 1e-2) > 0.9  # lr, but for near-zero gradients
    # its Adam state is a new one each call: one step counted, not two
    counts = [x for x in jax.tree.leaves(second.opt_state) if x.dtype == jnp.int32]
    assert counts and all(int(c) == 1 for c in counts)


# --- --archive-windows -----------------------------------------------------------------------


def test_stream_windows_run_across_episode_resets_and_lanes():
    """5 steps x 2 lanes of one channel, state = 10 lane + t, lane 0's episode ending at t = 1:
    the stream is 0 1 2 3 4 10 11 12 13 14, cut every 2 states (the stream's order, windows
    across the reset at t = 1 | 2 and across the lanes at 4 | 10), where the default's
    episode-aligned cut (tests/test_archive.py) gives (0 1) (2 3) (10 11) (12 13)."""
    t_len, b = 5, 2
    obs = (10.0 * jnp.arange(b)[None, :] + jnp.arange(t_len)[:, None])[..., None]
    done = jnp.zeros((t_len, b)).at[1, 0].set(1.0)
    tr = _transition(obs, done)._replace(next_obs=obs)
    got, n_valid = archive.cut_windows(tr, 2, 6, stream=True)
    assert int(n_valid) == 5
    want = [[0, 1], [2, 3], [4, 10], [11, 12], [13, 14], [0, 1]]  # 6 asked: cycled
    np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="no window"):
        archive.cut_windows(tr, 11, 1, stream=True)


def test_the_archive_collects_stream_windows_when_asked(monkeypatch):
    """``ArchiveConfig.archive_windows`` reaches the AE's collection: ``end_policy`` asks
    ``collect_windows`` for stream windows under ``stream`` only."""
    from types import SimpleNamespace

    from nsjax.config import ArchiveConfig

    asked = []

    def collect(*args):
        asked.append(args[-1])  # stream, collect_windows' last argument
        return jnp.zeros((4, 8)), jnp.zeros((2,), jnp.int32)

    monkeypatch.setattr(archive, "collect_windows", collect)
    ctx = SimpleNamespace(env=None, nets=None, episode_length=8, lanes=None)
    for windows, stream in (("episode", False), ("stream", True)):
        cfg = ArchiveConfig(window=4, archive_hidden=(4,), archive_batches=1, archive_batch_size=4)
        term = archive.ArchiveNovelty(dataclasses.replace(cfg, archive_windows=windows), 2, 2, 1)
        monkeypatch.setattr(term, "add", lambda state, w, key: (state, {}))
        term.end_policy(None, None, jax.random.key(0), ctx)
        assert asked[-1] is stream
