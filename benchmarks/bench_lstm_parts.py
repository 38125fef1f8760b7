"""One LSTM-AE gradient's recurrences piece by piece (thesis section 7, eq. 18; issue 21).

Each piece of ``nsjax/networks.py``'s recurrence jitted alone on one 1,024-step sequence (one
early episode start), best of ``--repeats``: the forward scan, the backward's vectorised
coefficients, the pure-JAX backward (coefficients and reverse scan), and the forward plus
backward of the pure-JAX and the numba recurrence, for the encoder (h = 8) and decoder (h = 16):

    PYTHONPATH=. taskset -c 1 python benchmarks/bench_lstm_parts.py
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
from bench_lstm_update import best_of  # this folder: the script's own directory is on sys.path

from nsjax import lstm_numba
from nsjax import networks as nw


def best_ms(fn, repeats: int, *args) -> float:
    """The fastest of ``repeats`` timed calls after one warm-up call, in ms of wall clock."""
    return best_of(fn, repeats, *args)[0] * 1e3


def vjp_of(recurrence):
    """``(x_proj, w_h, keep, dys) -> (dx_proj, dw_h)``: the forward and backward of one layer."""

    def fn(x_proj, w_h, keep, dys):
        _, pull = jax.vjp(lambda a, b: recurrence(a, b, keep), x_proj, w_h)
        return pull(dys)

    return jax.jit(fn)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1024)
    p.add_argument("--repeats", type=int, default=50)
    a = p.parse_args()
    t_len = a.steps
    kernels = {"jax": vjp_of(nw.lstm_recurrence)}
    if lstm_numba.available():
        kernels["numba"] = vjp_of(lstm_numba.lstm_recurrence_numba)
    forward = jax.jit(nw._lstm_forward)
    coefficients = jax.jit(nw.lstm_backward_coefficients)

    @jax.jit
    def backward(x_proj, ys, cs, w_h, keep, dys):
        return nw._lstm_bwd((x_proj, ys, cs, w_h, keep), dys)

    for h in (8, 16):
        key_x, key_w, key_dy = jax.random.split(jax.random.key(h), 3)
        x_proj = 0.5 * jax.random.normal(key_x, (t_len, 4 * h))
        w_h = 0.3 * jax.random.normal(key_w, (h, 4 * h))
        keep = jnp.ones(t_len).at[t_len // 2].set(0.0)
        dys = jax.random.normal(key_dy, (t_len, h))
        ys, cs = forward(x_proj, w_h, keep)
        res = (x_proj, ys, cs, w_h, keep)
        line = [
            f"h={h}: forward scan {best_ms(forward, a.repeats, x_proj, w_h, keep):.3f} ms",
            f"coefficients {best_ms(coefficients, a.repeats, *res):.3f} ms",
            f"pure-JAX backward {best_ms(backward, a.repeats, *res, dys):.3f} ms",
        ]
        for name, fn in kernels.items():
            ms = best_ms(fn, a.repeats, x_proj, w_h, keep, dys)
            line.append(f"forward + backward, {name} {ms:.3f} ms")
        print(", ".join(line), flush=True)


if __name__ == "__main__":
    main()
