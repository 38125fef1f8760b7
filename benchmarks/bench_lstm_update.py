"""The LSTM-AE's training alone (thesis section 7): one ``LSTMNovelty.update`` of a maze-sized
rollout (8 envs x 1,024 steps, env by env, 10 Adam steps each: 80 gradients of a 1,024-step
sequence), vmapped over one seed as the trainer runs it, and one gradient of one env's loss.

It imports ``nsjax`` from ``PYTHONPATH`` (it does not put its own tree first), so
``bench_against.py --script-here`` times this same script against another checkout's library:

    PYTHONPATH=. taskset -c 1 python benchmarks/bench_lstm_update.py
    taskset -c 1 python benchmarks/bench_against.py --base /tmp/base-speed --script-here \\
        --keep "ms" -- bench_lstm_update.py
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

import nsjax
from nsjax.config import LSTMConfig
from nsjax.novelty.lstm import LSTMNovelty
from nsjax.rollout import Transition, episode_starts


def best_of(fn, repeats, *args) -> float:
    """The fastest of ``repeats`` timed calls after one warm-up call, in seconds."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=1024)
    p.add_argument("--envs", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args()
    t_len, n, d = a.steps, a.envs, 4
    phase = 6.0 * jax.random.uniform(jax.random.key(0), (1, n, d))
    obs = jnp.sin(jnp.linspace(0, 20, t_len)[:, None, None] + phase)  # [T, N, 4]
    done = jnp.zeros((t_len, n)).at[t_len // 2, 3].set(1.0)  # one early end in env 3
    z = jnp.zeros((t_len, n))
    tr = Transition(obs, obs[..., :2], z, z, done, done, obs, obs[..., :2], z)
    term = LSTMNovelty(LSTMConfig(ae_loss_stop=0.0), obs_size=d)  # never stops early
    state = jax.tree.map(lambda x: x[None], term.init(jax.random.key(1)))
    update = jax.jit(jax.vmap(term.update, (0, None, None)))
    grad = jax.jit(jax.grad(term.loss))
    params = jax.tree.map(lambda x: x[0], state.params)
    starts = episode_starts(done)[:, :1]
    t_update = best_of(update, a.repeats, state, tr, jax.random.key(2))
    t_grad = best_of(grad, a.repeats, params, obs[:, :1], starts)
    print(f"nsjax from {nsjax.__file__}, jax {jax.__version__}")
    print(f"update ({n * 10} Adam steps of {t_len}-step sequences): {t_update * 1e3:.0f} ms")
    print(f"one gradient of one {t_len}-step sequence: {t_grad * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
