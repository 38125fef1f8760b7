"""The LSTM-AE's training alone (thesis section 7): one ``LSTMNovelty.update`` of a maze-sized
rollout (8 envs x 1,024 steps, env by env, 10 Adam steps each: 80 gradients of a 1,024-step
sequence), vmapped over one seed as the trainer runs it, and one gradient of one env's loss.

It imports ``nsjax`` from ``PYTHONPATH`` (it does not put its own tree first), so
``bench_against.py --script-here`` times this same script against another checkout's library:

    PYTHONPATH=. taskset -c 1 python benchmarks/bench_lstm_update.py
    taskset -c 1 python benchmarks/bench_against.py --base /tmp/base-speed --script-here \\
        --keep "ms" -- bench_lstm_update.py

``--kernels jax numba --rounds 3`` times the pure-JAX and the numba recurrence (issue 21)
side by side, interleaved, in one process:

    PYTHONPATH=. taskset -c 1 python benchmarks/bench_lstm_update.py --kernels jax numba --rounds 3
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp

import nsjax
from nsjax.config import LSTMConfig
from nsjax.novelty.lstm import LSTMNovelty
from nsjax.rollout import Transition, episode_starts


def best_of(fn, repeats, *args) -> tuple[float, float]:
    """The fastest of ``repeats`` timed calls after one warm-up call: wall-clock and this
    process's CPU seconds (the steadier figure on a shared core)."""
    jax.block_until_ready(fn(*args))
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return best, best_cpu


def prepare(kernel: str | None, t_len: int, n: int, d: int) -> dict:
    """The jitted update and one-env gradient of a ``kernel`` (None: the library's default,
    for a checkout without ``--lstm-kernel``), their arguments, and one warm-up call each."""
    phase = 6.0 * jax.random.uniform(jax.random.key(0), (1, n, d))
    obs = jnp.sin(jnp.linspace(0, 20, t_len)[:, None, None] + phase)  # [T, N, 4]
    done = jnp.zeros((t_len, n)).at[t_len // 2, 3 % n].set(1.0)  # one early end in env 3
    z = jnp.zeros((t_len, n))
    tr = Transition(obs, obs[..., :2], z, z, done, done, obs, obs[..., :2], z)
    extra = {} if kernel is None else {"lstm_kernel": kernel}
    term = LSTMNovelty(LSTMConfig(ae_loss_stop=0.0, **extra), obs_size=d)  # never stops early
    state = jax.tree.map(lambda x: x[None], term.init(jax.random.key(1)))
    update = jax.jit(jax.vmap(term.update, (0, None, None)))
    grad = jax.jit(jax.grad(term.loss))
    params = jax.tree.map(lambda x: x[0], state.params)
    starts = episode_starts(done)[:, :1]
    u_args, g_args = (state, tr, jax.random.key(2)), (params, obs[:, :1], starts)
    t = time.perf_counter()
    jax.block_until_ready(update(*u_args))
    jax.block_until_ready(grad(*g_args))
    label = getattr(term, "kernel", "default") if kernel is None else kernel
    print(f"{label}: compiled and ran once in {time.perf_counter() - t:.1f} s", flush=True)
    return {"label": label, "update": (update, u_args), "grad": (grad, g_args)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1024)
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5, help="timed calls per round (best kept)")
    p.add_argument("--rounds", type=int, default=1, help="rounds, each kernel timed in each")
    p.add_argument(
        "--kernels",
        nargs="+",
        default=None,
        help="LSTM recurrence kernels to time side by side (jax, numba, auto; default: the "
        "library's default only, which also works for a checkout without --lstm-kernel)",
    )
    a = p.parse_args()
    t_len, n, d = a.steps, a.envs, 4
    print(f"nsjax from {nsjax.__file__}, jax {jax.__version__}")
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    cases = [prepare(k, t_len, n, d) for k in (a.kernels or [None])]
    names = {
        "update": f"update ({n * 10} Adam steps of {t_len}-step sequences)",
        "grad": f"one gradient of one {t_len}-step sequence",
    }
    inf = float("inf")
    best = {c["label"]: {"update": [inf, inf], "grad": [inf, inf]} for c in cases}
    for rnd in range(1, a.rounds + 1):
        for c in cases:  # interleaved: every kernel once per round
            for what in ("update", "grad"):
                fn, args = c[what]
                wall, cpu = best_of(fn, a.repeats, *args)
                b = best[c["label"]][what]
                b[0], b[1] = min(b[0], wall), min(b[1], cpu)
                print(
                    f"round {rnd} {c['label']}: {names[what]}: {wall * 1e3:.1f} ms "
                    f"({cpu * 1e3:.1f} ms cpu)",
                    flush=True,
                )
        print(f"load average after round {rnd}: {os.getloadavg()[0]:.1f}", flush=True)
    for label, b in best.items():
        for what in ("update", "grad"):
            wall, cpu = b[what]
            print(f"best {label}: {names[what]}: {wall * 1e3:.1f} ms ({cpu * 1e3:.1f} ms cpu)")
    if "jax" in best and "numba" in best:
        for what in ("update", "grad"):
            j, n_ = best["jax"][what], best["numba"][what]
            print(
                f"numba faster than jax, {what} (best of rounds): {j[0] / n_[0]:.2f}x wall, "
                f"{j[1] / n_[1]:.2f}x cpu"
            )


if __name__ == "__main__":
    main()
