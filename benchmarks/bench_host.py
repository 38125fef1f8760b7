"""Host-callback adapter throughput (envs/host.py): the adapter's env steps per second against
the same Gymnasium envs in a ``gymnasium.vector.SyncVectorEnv`` stepped from Python.

Both sides step the same batch of envs with the same precomputed uniform random actions and
reset finished episodes (the adapter as the rollout does, from one reset state per env; the
vector env with its own auto-reset). The adapter runs ``jit(scan(vmap(step)))``, compile time
(first call) apart from the timed calls (best of ``--repeats``); ``--workers`` adds adapter runs
whose host envs live in that many worker processes. All in one process, one after the other, so
the ratios come from one run.

    python benchmarks/bench_host.py                           # walker, batch 8 and 16
    python benchmarks/bench_host.py --envs walker ur5 --batch-sizes 8 --workers 2
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--envs", nargs="+", default=["walker"], choices=["walker", "ur5"])
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[8, 16])
    p.add_argument("--steps", type=int, default=500, help="env steps per call (default 500)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per case (default 3)")
    p.add_argument("--workers", nargs="*", type=int, default=[], help="also with these workers")
    p.add_argument("--pin", type=int, nargs="+", default=None, metavar="CPU")
    return p.parse_args(argv)


def _gym_env(name):
    import gymnasium as gym

    from envs.ur5 import UR5Reach

    if name == "walker":
        return lambda: gym.make("BipedalWalker-v3", max_episode_steps=1536)
    return lambda: gym.wrappers.TimeLimit(UR5Reach(), max_episode_steps=512)


def bench_gym(name, batch, actions, repeats):
    import gymnasium as gym

    venv = gym.vector.SyncVectorEnv([_gym_env(name)] * batch)
    venv.reset(seed=0)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for a in actions:
            venv.step(a)
        best = min(best, time.perf_counter() - t)
    venv.close()
    return len(actions) * batch / best


def bench_adapter(name, batch, actions, repeats, workers):
    import jax

    import envs
    from nsjax.rollout import _where_done

    env = envs.make(name, workers=workers)

    @jax.jit
    def run(key, acts):
        first = jax.vmap(env.reset)(jax.random.split(key, batch))

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return _where_done(s.done, first, s), s.reward

        return jax.lax.scan(body, first, acts)[1]

    t = time.perf_counter()
    jax.block_until_ready(run(jax.random.key(0), actions))
    compile_s = time.perf_counter() - t
    best = float("inf")
    for r in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(run(jax.random.key(r + 1), actions))
        best = min(best, time.perf_counter() - t)
    env.close()
    return len(actions) * batch / best, compile_s


def main(argv=None):
    ns = _parse(argv)
    if ns.pin:
        os.sched_setaffinity(0, set(ns.pin))
    import jax
    import numpy as np

    print(
        f"jax {jax.__version__}, {os.cpu_count()} CPUs, affinity {sorted(os.sched_getaffinity(0))}"
    )
    print(f"{'env':>7} {'batch':>5} {'gym vector':>11} {'adapter':>9} {'overhead':>9}  workers")
    for name in ns.envs:
        act_dim = 4 if name == "walker" else 6
        for b in ns.batch_sizes:
            acts = np.random.default_rng(0).uniform(-1, 1, (ns.steps, b, act_dim))
            acts = acts.astype(np.float32)
            ref = bench_gym(name, b, acts, ns.repeats)
            ada, comp = bench_adapter(name, b, acts, ns.repeats, 0)
            print(
                f"{name:>7} {b:>5} {ref:>11,.0f} {ada:>9,.0f} {ref / ada - 1:>+9.0%}  0 "
                f"(compile {comp:.1f} s)"
            )
            for w in ns.workers:
                ada, comp = bench_adapter(name, b, acts, ns.repeats, w)
                print(f"{name:>7} {b:>5} {'':>11} {ada:>9,.0f} {ref / ada - 1:>+9.0%}  {w}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
