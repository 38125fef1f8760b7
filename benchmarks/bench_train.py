"""End-to-end training speed: rollout + novelty + GAE + PPO update + evaluation episodes.

Prints training env steps per second (compile excluded, compile time reported) for the given
env with 1 seed and with N vmapped seeds, for novelty ``none`` and ``lstm`` side by side in one
run, so the ratios (LSTM cost, seed-sweep gain) are read off one process. Everything is
compiled first; then each of ``--rounds`` rounds times every case (interleaved), so a change
of load hits all cases alike. ``--lstm-kernels jax numba`` times the LSTM modes with both
recurrence kernels (``--lstm-kernel``).

    python benchmarks/bench_train.py --env maze --iterations 3 --seeds 1 5
    taskset -c 1 python benchmarks/bench_train.py --env maze --iterations 3 --repeats 3 \\
        --seeds 1 --novelty none lstm --lstm-kernels jax numba --rounds 3
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

import envs  # noqa: E402
from nsjax.config import LSTM_KERNELS, LSTMConfig, RunConfig, episode_length  # noqa: E402
from nsjax.trainer import make_train  # noqa: E402


def prepare(env_name: str, novelty: str, seeds: int, iterations: int, kernel: str) -> dict:
    """Compile one vmapped chunk of ``iterations`` and run it once (warm-up). ``novelty`` is a
    mode, or ``lstm-batched`` for the LSTM with ``ae_per_env=False``; ``kernel`` the LSTM
    recurrence's (``--lstm-kernel``)."""
    mode, batched = novelty.removesuffix("-batched"), novelty.endswith("-batched")
    cfg = RunConfig.for_env(
        env_name,
        novelty=mode,
        seeds=seeds,
        iterations=iterations,
        lstm=LSTMConfig(ae_per_env=not batched, lstm_kernel=kernel),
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
    label = novelty if mode == "none" else f"{novelty}/{kernel}"
    steps = seeds * iterations * cfg.n_envs * cfg.n_steps
    return {
        "label": label,
        "novelty": novelty,
        "kernel": kernel,
        "seeds": seeds,
        "compile_s": compile_s,
        "steps": steps,
        "iterations": iterations,
        "run": lambda: jax.block_until_ready(compiled(state, keys)[1]),
    }


def time_once(case: dict, repeats: int) -> tuple[float, float]:
    """The best of ``repeats`` timed calls of the prepared chunk: wall-clock and this process's
    CPU seconds per iteration. On a shared core the CPU time is the steadier figure (it does
    not count the time other processes hold the core); pinned to one core, the two agree
    when the core is quiet."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        case["run"]()
        best = min(best, time.perf_counter() - t)
        best_cpu = min(best_cpu, time.process_time() - c)
    return best / case["iterations"], best_cpu / case["iterations"]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="maze")
    p.add_argument("--iterations", type=int, default=3, help="iterations per timed call")
    p.add_argument("--repeats", type=int, default=2, help="timed calls per round (best is kept)")
    p.add_argument("--rounds", type=int, default=1, help="rounds, every case timed in each")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 5])
    p.add_argument("--novelty", nargs="+", default=["none", "lstm", "lstm-batched"])
    p.add_argument(
        "--lstm-kernels",
        nargs="+",
        default=["auto"],
        choices=LSTM_KERNELS,
        help="time the LSTM modes with each of these recurrence kernels (default auto)",
    )
    a = p.parse_args()
    print(f"env {a.env}, jax {jax.__version__}, {jax.devices()[0]}, {os.cpu_count()} cpus")
    print(f"load average at start: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    cases = []
    for seeds in a.seeds:
        for nov in a.novelty:
            for kernel in ["jax"] if nov == "none" else a.lstm_kernels:
                c = prepare(a.env, nov, seeds, a.iterations, kernel)
                print(f"compiled {c['label']} x{seeds}: {c['compile_s']:.1f} s", flush=True)
                cases.append(c)
    best = {id(c): [float("inf"), float("inf")] for c in cases}
    print(
        f"{'round':>5} {'case':>20} {'seeds':>5} {'s/iter':>8} {'cpu s/iter':>10} {'steps/s':>10}"
    )
    for rnd in range(1, a.rounds + 1):
        per = {}
        for c in cases:  # interleaved: every case once per round
            s_it, cpu_it = time_once(c, a.repeats)
            per[(c["label"], c["seeds"])] = (s_it, cpu_it)
            b = best[id(c)]
            b[0], b[1] = min(b[0], s_it), min(b[1], cpu_it)
            sps = c["steps"] / (s_it * c["iterations"])
            print(
                f"{rnd:>5} {c['label']:>20} {c['seeds']:>5} {s_it:>8.3f} {cpu_it:>10.3f} "
                f"{sps:>10,.0f}"
            )
        for (label, seeds), (s_it, cpu_it) in per.items():
            if label.startswith("lstm") and ("none", seeds) in per:
                none_s, none_cpu = per[("none", seeds)]
                print(
                    f"round {rnd}: {label} / none per iteration, {seeds} seed(s): "
                    f"{s_it / none_s:.2f} (wall), {cpu_it / none_cpu:.2f} (cpu)",
                    flush=True,
                )
        print(f"load average after round {rnd}: {os.getloadavg()[0]:.1f}", flush=True)
    by = {(c["label"], c["seeds"]): best[id(c)] for c in cases}
    for (label, seeds), (s_it, cpu_it) in by.items():
        print(f"best {label} x{seeds}: {s_it:.3f} s/iter, {cpu_it:.3f} cpu s/iter")
        if label.startswith("lstm") and ("none", seeds) in by:
            none_s, none_cpu = by[("none", seeds)]
            print(
                f"best-of-rounds {label} / none per iteration, {seeds} seed(s): "
                f"{s_it / none_s:.2f} (wall), {cpu_it / none_cpu:.2f} (cpu)"
            )
    sb3 = 3000.0
    for c in cases:
        sps = c["steps"] / (best[id(c)][0] * c["iterations"])
        print(
            f"{c['label']} x{c['seeds']}: {sps / sb3:.1f} x the ~3,000 steps/s "
            "of Stable-Baselines3 PPO on this machine (docs/BENCHMARKS.md)"
        )


if __name__ == "__main__":
    main()
