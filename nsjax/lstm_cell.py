"""The LSTM cell's recurrence (thesis eq. 18) with its hand-written gradient.

``lstm_recurrence`` runs one LSTM layer over precomputed input projections; its backward pass
splits into a vectorised part (``lstm_backward_coefficients``, every step at once) and a
reverse loop, here in JAX and in ``nsjax.lstm_numba`` in numba. Both ``nsjax.networks`` (the
LSTM-AE) and ``nsjax.lstm_numba`` import it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _gates(z: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The activated gates ``(i, f, g, o)`` of pre-activations ``z [..., 4h]`` (eq. 18)."""
    i, f, g, o = jnp.split(z, 4, axis=-1)
    return jax.nn.sigmoid(i), jax.nn.sigmoid(f), jnp.tanh(g), jax.nn.sigmoid(o)


def _lstm_forward(x_proj: jax.Array, w_h: jax.Array, keep: jax.Array):
    """The recurrence: its outputs and cell states ``(ys [T, h], cs [T, h])``."""
    h = w_h.shape[0]

    def body(carry, inp):
        c, y = carry
        xt, kt = inp
        c, y = c * kt, y * kt
        i, f, g, o = _gates(xt + y @ w_h)
        c = f * c + i * g
        y = o * jnp.tanh(c)
        return (c, y), (y, c)

    zeros = jnp.zeros((h,), x_proj.dtype)
    _, out = jax.lax.scan(body, (zeros, zeros), (x_proj, keep))
    return out


@jax.custom_vjp
def lstm_recurrence(x_proj: jax.Array, w_h: jax.Array, keep: jax.Array) -> jax.Array:
    """One LSTM layer's recurrence (thesis eq. 18) over precomputed input projections.

    ``x_proj [T, 4h]`` (the input's matmul and bias, gates in the order i, f, g, o), the
    recurrent kernel ``w_h [h, 4h]`` and ``keep [T]`` (0 where an episode starts: the carry is
    zeroed before that step) -> the outputs ``ys [T, h]``.

    Its gradient is hand-written (``custom_vjp``). The forward scan keeps only ``ys`` and the
    cell states; the backward pass recomputes every step's gates at once (one ``[T, h] x
    [h, 4h]`` matmul), so its reverse scan carries ``(dy, dc)`` and does one small matvec and
    a few multiplies a step; the gates' and the recurrent kernel's gradients are then formed
    for all T steps at once. Autodiff of the scan instead runs about twice the kernels a
    step (docs/BENCHMARKS.md "The LSTM-AE's training"). Exact to float32 rounding
    (``tests/test_lstm.py`` checks it against autodiff of the old layer and against float64).
    """
    return _lstm_forward(x_proj, w_h, keep)[0]


def _lstm_fwd(x_proj, w_h, keep):
    ys, cs = _lstm_forward(x_proj, w_h, keep)
    return ys, (x_proj, ys, cs, w_h, keep)


def lstm_backward_coefficients(x_proj, ys, cs, w_h, keep):
    """The vectorised part of ``lstm_recurrence``'s backward pass, for all T steps at once:
    ``(y_prev [T, h], dc_from_dy [T, h], dz_coef [T, 4h], carry_f [T, h])``: each step's
    starting output (zeroed at an episode's start), ``dc += dy * dc_from_dy``, ``dz = [dc, dc,
    dc, dy] * dz_coef`` and the cell carry's factor. The reverse loop (here, or numba's in
    ``nsjax.lstm_numba``) takes it from there."""
    h = w_h.shape[0]
    zeros = jnp.zeros((1, h), ys.dtype)
    k = keep[:, None]
    # the carry each step started from (zeroed at an episode's start) and its gates, at once
    c_prev = jnp.concatenate([zeros, cs[:-1]], axis=0) * k
    y_prev = jnp.concatenate([zeros, ys[:-1]], axis=0) * k
    i, f, g, o = _gates(x_proj + y_prev @ w_h)
    tc = jnp.tanh(cs)
    dc_from_dy = o * (1.0 - tc * tc)  # dc += dy * this
    dz_coef = jnp.concatenate(  # dz = [dc, dc, dc, dy] * this
        [g * i * (1.0 - i), c_prev * f * (1.0 - f), i * (1.0 - g * g), tc * o * (1.0 - o)],
        axis=-1,
    )
    return y_prev, dc_from_dy, dz_coef, f * k


def _lstm_bwd(res, dys):
    x_proj, ys, cs, w_h, keep = res
    h = w_h.shape[0]
    y_prev, dc_from_dy, dz_coef, carry_f = lstm_backward_coefficients(x_proj, ys, cs, w_h, keep)
    w_t = w_h.T

    def body(carry, inp):
        dy_next, dc_next = carry
        dy_t, a_t, coef, f_t, k_t = inp
        dy = dy_t + dy_next
        dc = dc_next + dy * a_t
        dz = jnp.concatenate([dc, dc, dc, dy], axis=-1) * coef
        return ((dz @ w_t) * k_t, dc * f_t), (dy, dc)

    init = (jnp.zeros((h,), ys.dtype), jnp.zeros((h,), ys.dtype))
    xs = (dys, dc_from_dy, dz_coef, carry_f, keep)
    _, (dy, dc) = jax.lax.scan(body, init, xs, reverse=True)
    dz = jnp.concatenate([dc, dc, dc, dy], axis=-1) * dz_coef
    return dz, y_prev.T @ dz, jnp.zeros_like(keep)


lstm_recurrence.defvjp(_lstm_fwd, _lstm_bwd)
