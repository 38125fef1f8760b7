"""End-to-end training speed: rollout + novelty + GAE + PPO update + evaluation episodes.

Prints training env steps per second (compile excluded, compile time reported) for the given
env with 1 seed and with N vmapped seeds, for novelty ``none`` and ``lstm`` side by side in one
run, so the ratios (LSTM cost, seed-sweep gain) are read off one process.

    python benchmarks/bench_train.py --env maze --iterations 3 --seeds 1 5
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

import envs  # noqa: E402
from nsjax.config import LSTMConfig, RunConfig, episode_length  # noqa: E402
from nsjax.trainer import make_train  # noqa: E402


def measure(env_name: str, novelty: str, seeds: int, iterations: int, repeats: int) -> dict:
    """``novelty`` is a mode, or ``lstm-batched`` for the LSTM with ``ae_per_env=False``."""
    mode, batched = novelty.removesuffix("-batched"), novelty.endswith("-batched")
    cfg = RunConfig.for_env(
        env_name,
        novelty=mode,
        seeds=seeds,
        iterations=iterations,
        lstm=LSTMConfig(ae_per_env=not batched),
    )
    env = envs.make(env_name, episode_length=episode_length(cfg))
    trainer = make_train(cfg, env)
    keys = jax.random.split(jax.random.key(0), seeds)
    state = jax.jit(jax.vmap(trainer.init))(keys)
    fn = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
    t = time.perf_counter()
    compiled = fn.lower(state, keys, iterations).compile()
    compile_s = time.perf_counter() - t
    state, info = compiled(state, keys)  # warm-up
    jax.block_until_ready(info)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        state, info = compiled(state, keys)
        jax.block_until_ready(info)
        times.append(time.perf_counter() - t)
    best = min(times)
    steps = seeds * iterations * cfg.n_envs * cfg.n_steps
    return {
        "novelty": novelty,
        "seeds": seeds,
        "compile_s": compile_s,
        "seconds_per_iteration": best / iterations,
        "steps_per_second": steps / best,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="maze")
    p.add_argument("--iterations", type=int, default=3, help="iterations per timed call")
    p.add_argument("--repeats", type=int, default=2, help="timed calls (best is kept)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
    p.add_argument("--novelty", nargs="+", default=["none", "lstm", "lstm-batched"])
    a = p.parse_args()
    print(f"env {a.env}, jax {jax.__version__}, {jax.devices()[0]}, {os.cpu_count()} cpus")
    print(f"{'novelty':>8} {'seeds':>5} {'compile s':>10} {'s/iter':>8} {'steps/s':>10}")
    rows = []
    for seeds in a.seeds:
        for nov in a.novelty:
            r = measure(a.env, nov, seeds, a.iterations, a.repeats)
            rows.append(r)
            print(
                f"{nov:>8} {seeds:>5} {r['compile_s']:>10.1f} {r['seconds_per_iteration']:>8.3f} "
                f"{r['steps_per_second']:>10,.0f}",
                flush=True,
            )
    by = {(r["novelty"], r["seeds"]): r for r in rows}
    for seeds in a.seeds:
        if ("none", seeds) in by and ("lstm", seeds) in by:
            ratio = (
                by[("lstm", seeds)]["seconds_per_iteration"]
                / by[("none", seeds)]["seconds_per_iteration"]
            )
            print(f"lstm / none time per iteration, {seeds} seed(s): {ratio:.2f}")
    sb3 = 3000.0
    for r in rows:
        print(
            f"{r['novelty']} x{r['seeds']}: {r['steps_per_second'] / sb3:.1f} x the ~3,000 steps/s "
            "of Stable-Baselines3 PPO on this machine (docs/BENCHMARKS.md)"
        )


if __name__ == "__main__":
    main()
