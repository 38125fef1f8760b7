"""Probe: does a jitted program allocate its largest intermediate fresh every time?

``python benchmarks/probe_alloc.py loop|plain SEEDS``: one dense layer of the archive's AE on
``[SEEDS, 4096, 128]`` windows (its ``[SEEDS, 4096, 512]`` activation is 8.4 MB per seed), 20
times in a ``fori_loop`` (``loop``) or once per call (``plain``), 10 calls. Run it under
``/usr/bin/time -f "%U user, %S sys, %R faults"`` and ``strace -f -e trace=mmap``, with and
without ``GLIBC_TUNABLES``, to see the page faults (docs/BENCHMARKS.md, "a fifth of a long
archive run's CPU is kernel time").
"""

import sys
import time

import jax
import jax.numpy as jnp

mode, seeds = sys.argv[1], int(sys.argv[2])
x = jax.random.normal(jax.random.key(0), (seeds, 4096, 128))
w1 = jax.random.normal(jax.random.key(1), (128, 512)) * 0.05
w2 = jax.random.normal(jax.random.key(2), (512, 128)) * 0.05


def layer(x):
    h = jax.nn.relu(x @ w1)  # [S, 4096, 512]
    return jnp.mean((h @ w2 - x) ** 2)


if mode == "loop":
    f = jax.jit(lambda x: jax.lax.fori_loop(0, 20, lambda i, a: a + layer(x + a), 0.0))
else:
    f = jax.jit(lambda x: jax.vmap(layer)(x[None])[0])
f(x).block_until_ready()
print("ready", flush=True)
time.sleep(0.5)
for _ in range(10):
    f(x).block_until_ready()
