"""The cost of an archive's empty and filled slots in one training step (thesis section 6).

Times one jitted ``Trainer.step`` (1 seed, maze, 8 envs x 1,024 steps) of ``--novelty ae`` with
archive capacities 1 and 10, each with 0 and 1 filled slots, beside the plain (``none``) step.
An empty archive should cost about what the plain step costs, whatever its capacity.

    taskset -c 1 python benchmarks/bench_empty_archive.py
"""

from __future__ import annotations

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from bench_archive import best_of  # noqa: E402  (this script's folder is on sys.path)

import envs  # noqa: E402
from nsjax.config import RunConfig, episode_length  # noqa: E402
from nsjax.trainer import make_train  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="maze")
    p.add_argument("--repeats", type=int, default=6, help="timed calls (best is kept)")
    p.add_argument("--capacities", type=int, nargs="+", default=[1, 10])
    a = p.parse_args()
    print(f"env {a.env}, jax {jax.__version__}, {jax.devices()[0]}")
    key = jax.random.key(1)
    for novelty, capacity in [("none", 0)] + [("ae", c) for c in a.capacities]:
        policies = capacity + 1 if novelty == "ae" else 1
        cfg = RunConfig.for_env(a.env, novelty=novelty, policies=policies)
        trainer = make_train(cfg, envs.make(a.env, episode_length=episode_length(cfg)))
        state = jax.jit(trainer.init)(jax.random.key(0))
        step = jax.jit(trainer.step)
        if novelty == "none":
            print(f"none: {best_of(step, a.repeats, state, key) * 1e3:.0f} ms per step")
            continue
        row = []
        for count in (0, 1):
            ae = state.novelty["ae"].replace(count=jnp.int32(count))
            row.append(best_of(step, a.repeats, state.replace(novelty={"ae": ae}), key))
        print(
            f"ae, capacity {capacity}: {row[0] * 1e3:.0f} ms per step empty, "
            f"{row[1] * 1e3:.0f} ms with 1 AE",
            flush=True,
        )


if __name__ == "__main__":
    main()
