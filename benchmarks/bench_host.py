"""Host-callback adapter throughput (envs/host.py): the adapter's env steps per second against
the same Gymnasium envs in a ``gymnasium.vector.SyncVectorEnv`` stepped from Python.

Both sides step the same batch of envs with the same precomputed uniform random actions and
reset finished episodes (the adapter as the rollout does, from one reset state per env; the
vector env with its own auto-reset), in episodes of at most ``--steps`` steps on both sides.
The adapter runs ``jit(scan(vmap(step)))``, compile time (first call) apart from the timed
calls (best of ``--repeats``, the cases interleaved so that the load of a shared machine hits
them alike); ``--workers`` adds adapter runs whose host envs live in that many worker
processes. All in one process, so the ratios come from one run.

    python benchmarks/bench_host.py                           # walker, batch 8 and 16
    python benchmarks/bench_host.py --envs walker ur5 --batch-sizes 8 --workers 2
    python benchmarks/bench_host.py --envs maze swimmer --batch-sizes 8 40   # native vs MJX
    python benchmarks/bench_host.py --envs gym:MountainCarContinuous-v0 gym:BipedalWalker-v3 \
        --batch-sizes 16                                   # the gym:ID path (docs/ENVS.md)

For maze and swimmer the adapter runs ``--backend native`` and a last row (workers ``mjx``) the
MJX env in the same harness.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument(
        "--envs",
        nargs="+",
        default=["walker"],
        help="walker, ur5, maze, swimmer, or gym:ID (the gym: path of envs/spec.py)",
    )
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[8, 16])
    p.add_argument("--steps", type=int, default=500, help="env steps per call (default 500)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per case (default 3)")
    p.add_argument("--workers", nargs="*", type=int, default=[], help="also with these workers")
    p.add_argument("--pin", type=int, nargs="+", default=None, metavar="CPU")
    return p.parse_args(argv)


def _gym_env(name, steps):
    """The Gymnasium env of ``name`` with episodes of ``steps`` steps, as the adapter's."""
    import gymnasium as gym

    if name.startswith("gym:"):
        return lambda: gym.make(name[4:], max_episode_steps=steps)
    from envs.ur5 import UR5Reach

    if name == "walker":
        return lambda: gym.make("BipedalWalker-v3", max_episode_steps=steps)
    if name == "swimmer":
        return lambda: gym.make("Swimmer-v5", max_episode_steps=steps)
    if name == "maze":
        from envs.native import make_point_maze

        return lambda: gym.wrappers.TimeLimit(make_point_maze(), max_episode_steps=steps)
    return lambda: gym.wrappers.TimeLimit(UR5Reach(), max_episode_steps=steps)


def gym_runner(name, batch, actions):
    """A timed call stepping a SyncVectorEnv through ``actions``; returns steps/s."""
    import gymnasium as gym

    venv = gym.vector.SyncVectorEnv([_gym_env(name, len(actions))] * batch)
    venv.reset(seed=0)

    def call(_):
        t = time.perf_counter()
        for a in actions:
            venv.step(a)
        return len(actions) * batch / (time.perf_counter() - t)

    return call, venv.close


def adapter_runner(name, batch, actions, workers):
    """A timed call of the compiled rollout (compiled here) of the host adapter (``workers``
    processes; maze and swimmer with ``--backend native``) or, with ``workers = "mjx"``, of the
    MJX env; returns steps/s.

    Episodes last ``len(actions)`` steps, so that every call's episodes end at its last step
    and give their host envs back: a call that left them running would strand them (the pool
    cannot know a state was dropped), and the next call would build new ones, timing the
    envs' construction instead of their steps."""
    import jax

    import envs
    from nsjax.rollout import where_done

    length = len(actions)
    if workers == "mjx":
        env = envs.make(name, episode_length=length)
    elif name in ("maze", "swimmer"):
        env = envs.make(name, episode_length=length, backend="native", workers=workers)
    else:
        env = envs.make(name, episode_length=length, workers=workers)

    @jax.jit
    def run(key, acts):
        first = jax.vmap(env.reset)(jax.random.split(key, batch))

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return where_done(s.done, first, s), s.reward

        return jax.lax.scan(body, first, acts)[1]

    t = time.perf_counter()
    jax.block_until_ready(run(jax.random.key(0), actions))
    compile_s = time.perf_counter() - t

    def call(r):
        t = time.perf_counter()
        jax.block_until_ready(run(jax.random.key(r + 1), actions))
        return len(actions) * batch / (time.perf_counter() - t)

    return call, getattr(env, "close", lambda: None), compile_s


def main(argv=None):
    ns = _parse(argv)
    if ns.pin:
        os.sched_setaffinity(0, set(ns.pin))
    import jax
    import numpy as np

    print(
        f"jax {jax.__version__}, {os.cpu_count()} CPUs, affinity {sorted(os.sched_getaffinity(0))}"
    )
    print(f"{'env':>7} {'batch':>5} {'gym vector':>11} {'nsjax':>9} {'overhead':>9}  host workers")
    for name in ns.envs:
        if name.startswith("gym:"):
            import gymnasium as gym

            act_dim = int(np.prod(gym.make(name[4:]).action_space.shape))
        else:
            act_dim = {"walker": 4, "ur5": 6, "maze": 2, "swimmer": 2}[name]
        for b in ns.batch_sizes:
            acts = np.random.default_rng(0).uniform(-1, 1, (ns.steps, b, act_dim))
            acts = acts.astype(np.float32)
            runners = {"gym": gym_runner(name, b, acts)}
            compile_s = {}
            mjx = ["mjx"] if name in ("maze", "swimmer") else []
            for w in [0] + list(ns.workers) + mjx:
                call, close, compile_s[w] = adapter_runner(name, b, acts, w)
                runners[w] = (call, close)
            best = {k: 0.0 for k in runners}
            for r in range(ns.repeats):  # interleaved, so load drifts hit every case alike
                for k, (call, _) in runners.items():
                    best[k] = max(best[k], call(r))
            for _, close in runners.values():
                close()
            ref = best.pop("gym")
            for w, sps in best.items():
                gym_col = f"{ref:>11,.0f}" if w == 0 else f"{'':>11}"
                print(
                    f"{name:>7} {b:>5} {gym_col} {sps:>9,.0f} {ref / sps - 1:>+9.0%}  {w} "
                    f"(compile {compile_s[w]:.1f} s)",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
