"""Initialise and compile a small training as train.py does, then run one chunk: the sequence
that deadlocked XLA's CPU pool when the orthogonal initialiser used a batched LAPACK QR (issue
13). Run as a script: ``python tests/stress_init.py SEEDS``; prints ``ok`` and exits 0."""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402

import envs  # noqa: E402
from nsjax.config import RunConfig  # noqa: E402
from nsjax.train import make_train  # noqa: E402

seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
cfg = RunConfig.for_env("maze", novelty="lstm", seeds=seeds, n_envs=8, n_steps=16, iterations=1)
trainer = make_train(cfg, envs.make("maze", episode_length=16))
keys = jax.random.split(jax.random.key(0), seeds)
state = jax.jit(jax.vmap(trainer.init))(keys)  # dispatched asynchronously, as in train.py
chunk = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
compiled = chunk.lower(state, keys, 1).compile()
state, info = compiled(state, keys)
jax.device_get(info.metrics)
print("ok", flush=True)
