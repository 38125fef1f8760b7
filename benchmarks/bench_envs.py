"""Env throughput: the MJX envs (thesis sections 4.2 Swimmer, 4.4 Deceptive Maze) against the
reference simulators stepped from Python.

For each env and batch size: ``jit(scan(vmap(step)))`` over ``--steps`` steps with uniform random
actions precomputed, after a reset; compile time (first call) is reported apart from the run time
(best and median of ``--repeats`` calls). The references are Gymnasium-Robotics' PointMaze on the
same map and Gymnasium's Swimmer-v5, one env stepped from a Python loop, in the same process, so
the ratios come from one run.

    python benchmarks/bench_envs.py                      # all envs, batches 8, 40, 256
    python benchmarks/bench_envs.py --pin 0              # the same on one core (like taskset -c 0)
    python benchmarks/bench_envs.py --envs maze --batch-sizes 40 --steps 2000
    python benchmarks/bench_envs.py --variants           # + MJX's solver, merged walls, no limits
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

ENVS = ("maze", "open-maze", "ls-medium", "ls-hard", "swimmer")


def _parse(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--envs", nargs="+", default=list(ENVS), choices=ENVS)
    p.add_argument("--batch-sizes", nargs="+", type=int, default=[8, 40, 256])
    p.add_argument("--steps", type=int, default=1000, help="env steps per scan (default 1000)")
    p.add_argument("--repeats", type=int, default=5, help="timed calls per case (default 5)")
    p.add_argument("--ref-steps", type=int, default=5000, help="steps of each reference env")
    p.add_argument("--no-ref", action="store_true", help="skip the reference simulators")
    p.add_argument(
        "--variants",
        action="store_true",
        help="also time the slower or unfaithful options at batch 40 (MJX's own solver, merged "
        "walls, Swimmer without joint limits)",
    )
    p.add_argument(
        "--pin",
        type=int,
        nargs="+",
        default=None,
        metavar="CPU",
        help="restrict this process to these CPUs before JAX starts (like taskset -c)",
    )
    return p.parse_args(argv)


VARIANTS = (
    ("maze", {"solver": "mjx"}),
    ("maze", {"merge": True}),
    ("maze", {"max_geom_pairs": 0, "solver": "mjx"}),
    ("swimmer", {"solver": "mjx"}),
    ("swimmer", {"limits": False}),
)


def _bench_mjx(name: str, batch: int, steps: int, repeats: int, **overrides) -> dict:
    import jax
    import jax.numpy as jnp

    import envs

    env = envs.make(name, **overrides)

    def run(keys, actions):
        state = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, s.reward

        state, rewards = jax.lax.scan(body, state, actions)
        return state.obs, rewards.sum()

    fn = jax.jit(run)
    keys = jax.random.split(jax.random.PRNGKey(0), batch)
    actions = jax.random.uniform(
        jax.random.PRNGKey(1), (steps, batch, env.action_size), minval=-1.0, maxval=1.0
    )
    t0 = time.perf_counter()
    jax.block_until_ready(fn(keys, actions))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(keys, actions))
        times.append(time.perf_counter() - t0)
    assert bool(jnp.isfinite(out[0]).all()), f"{name}: non-finite observations"
    n = batch * steps
    label = name + "".join(f" {k}={v}" for k, v in overrides.items())
    return {
        "env": label,
        "batch": batch,
        "compile_s": compile_s,
        "best": n / min(times),
        "median": n / statistics.median(times),
    }


def _bench_reference(name: str, steps: int) -> dict:
    import gymnasium as gym
    import numpy as np

    if name == "swimmer":
        env = gym.make("Swimmer-v5")
        label = "Gymnasium Swimmer-v5"
    else:
        import gymnasium_robotics

        from envs.maze import DECEPTIVE_MAP

        gym.register_envs(gymnasium_robotics)
        env = gym.make(
            "PointMaze_UMaze-v3",
            maze_map=DECEPTIVE_MAP,
            continuing_task=False,
            max_episode_steps=None,
        )
        env.unwrapped.position_noise_range = 0.0
        label = "Gymnasium-Robotics PointMaze (same map)"
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 2))
    rates = []
    for _ in range(3):
        env.reset(seed=0)
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
    return {"env": label, "best": max(rates), "median": statistics.median(rates)}


def main(argv=None) -> None:
    args = _parse(argv)
    if args.pin is not None:
        os.sched_setaffinity(0, set(args.pin))
    import jax

    cpus = sorted(os.sched_getaffinity(0))
    print(f"# bench_envs: jax {jax.__version__}, {jax.devices()[0].platform}, CPUs {cpus}")
    print(f"# command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"# steps per scan {args.steps}, best and median of {args.repeats} calls")
    print()
    print("| env | batch | env steps/s (best) | median | compile s |")
    print("|---|---:|---:|---:|---:|")
    results = []
    for name in args.envs:
        for batch in args.batch_sizes:
            r = _bench_mjx(name, batch, args.steps, args.repeats)
            results.append(r)
            print(
                f"| {name} | {batch} | {r['best']:,.0f} | {r['median']:,.0f} |"
                f" {r['compile_s']:.1f} |",
                flush=True,
            )
    if args.variants:
        for name, overrides in VARIANTS:
            if name not in args.envs:
                continue
            r = _bench_mjx(name, 40, args.steps, args.repeats, **overrides)
            results.append(r)
            print(
                f"| {r['env']} | {r['batch']} | {r['best']:,.0f} | {r['median']:,.0f} |"
                f" {r['compile_s']:.1f} |",
                flush=True,
            )
    if args.no_ref:
        return
    print()
    print("| reference (one env, Python loop) | env steps/s (best) | median |")
    print("|---|---:|---:|")
    refs = {}
    for name in ("maze", "swimmer"):
        if name == "maze" and not {"maze", "open-maze"} & set(args.envs):
            continue
        if name == "swimmer" and "swimmer" not in args.envs:
            continue
        r = _bench_reference(name, args.ref_steps)
        refs[name] = r
        print(f"| {r['env']} | {r['best']:,.0f} | {r['median']:,.0f} |", flush=True)
    print()
    print("| env | batch | MJX / reference (best) |")
    print("|---|---:|---:|")
    for r in results:
        ref = refs.get("swimmer" if r["env"].startswith("swimmer") else "maze")
        if ref is not None:
            print(f"| {r['env']} | {r['batch']} | {r['best'] / ref['best']:.1f}x |")


if __name__ == "__main__":
    main()
