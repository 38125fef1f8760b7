"""Benchmark nsjax.analysis.frechet (thesis section 5) against plain-Python and numpy dynamic
programmes.

Two workloads: the ``[10, 10]`` pairwise matrix of 10 trajectories of 512 planar steps (what
``eval.py`` computes per seed for 10 intermediate policies: 45 pairs, all vmapped at once, and
one pair at a time under ``lax.map``), and one pair of 1024-step curves.
The jitted JAX times exclude compilation, which is reported on its own line.

    python benchmarks/bench_frechet.py [--repeats 5] [--python-pairs 45]

``--python-pairs`` bounds how many of the 45 pairs the plain-Python loop runs (it takes ~0.3 s
a pair); its pairwise time is scaled up to 45 pairs when fewer are run.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nsjax.analysis import frechet  # noqa: E402


def python_dp(p, q) -> float:
    """The coupling table cell by cell in plain Python (the thesis's Algorithm 2, iterative)."""
    p, q = p.tolist(), q.tolist()
    n, m = len(p), len(q)
    prev = [0.0] * m
    for i in range(n):
        cur = [0.0] * m
        for j in range(m):
            d = math.dist(p[i], q[j])
            if i == 0 and j == 0:
                cur[j] = d
            elif i == 0:
                cur[j] = max(cur[j - 1], d)
            elif j == 0:
                cur[j] = max(prev[j], d)
            else:
                cur[j] = max(min(prev[j], cur[j - 1], prev[j - 1]), d)
        prev = cur
    return prev[-1]


def numpy_dp(p, q) -> float:
    """The same anti-diagonal programme as nsjax.analysis.frechet, in numpy (one vector op a
    diagonal)."""
    n, m = len(p), len(q)
    dist = np.linalg.norm(p[:, None, :] - q[None, :, :], axis=-1)
    i = np.arange(n)
    prev2 = np.full(n, np.inf)
    prev = np.full(n, np.inf)
    for k in range(n + m - 1):
        j = k - i
        valid = (j >= 0) & (j < m)
        d = np.where(valid, dist[i, np.clip(j, 0, m - 1)], np.inf)
        up = np.concatenate([[np.inf], prev[:-1]])
        diag = np.concatenate([[np.inf], prev2[:-1]])
        best = np.minimum(np.minimum(up, prev), diag)
        if k == 0:
            best[0] = -np.inf
        cur = np.where(valid, np.maximum(best, d), np.inf)
        prev2, prev = prev, cur
    return float(prev[n - 1])


def timed(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, seconds."""
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def walks(rng, k, t):
    return np.cumsum(rng.normal(scale=0.1, size=(k, t, 2)), axis=1).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--python-pairs", type=int, default=45)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; median of {args.repeats}")

    # --- pairwise [10, 10], 512 steps ---------------------------------------------------------
    k, t = 10, 512
    trajs = walks(rng, k, t)
    lengths = np.full(k, t, np.int32)
    fn = jax.jit(frechet.pairwise)
    c0 = time.perf_counter()
    compiled = fn.lower(trajs, lengths).compile()
    compile_pw = time.perf_counter() - c0
    dist = np.asarray(compiled(trajs, lengths))
    jax_pw = timed(lambda: compiled(trajs, lengths).block_until_ready(), args.repeats)
    fn_seq = jax.jit(lambda t, n: frechet.pairwise(t, n, batch_size=1))
    c0 = time.perf_counter()
    compiled_seq = fn_seq.lower(trajs, lengths).compile()
    compile_seq = time.perf_counter() - c0
    jax_seq = timed(lambda: compiled_seq(trajs, lengths).block_until_ready(), args.repeats)
    assert np.allclose(np.asarray(compiled_seq(trajs, lengths)), dist, rtol=1e-6)

    pairs = [(a, b) for a in range(k) for b in range(a + 1, k)]
    np_pw = timed(lambda: [numpy_dp(trajs[a], trajs[b]) for a, b in pairs], 1)
    n_py = min(args.python_pairs, len(pairs))
    c0 = time.perf_counter()
    py = [python_dp(trajs[a], trajs[b]) for a, b in pairs[:n_py]]
    py_pw = (time.perf_counter() - c0) * len(pairs) / n_py
    err = max(abs(py[i] - dist[a, b]) for i, (a, b) in enumerate(pairs[:n_py]))

    # --- one pair, 1024 steps -----------------------------------------------------------------
    p, q = walks(rng, 2, 1024)
    f1 = jax.jit(frechet.frechet)
    c0 = time.perf_counter()
    c1 = f1.lower(p, q).compile()
    compile_one = time.perf_counter() - c0
    jax_one = timed(lambda: c1(p, q).block_until_ready(), args.repeats)
    np_one = timed(lambda: numpy_dp(p, q), max(1, args.repeats // 2))
    c0 = time.perf_counter()
    py_one_val = python_dp(p, q)
    py_one = time.perf_counter() - c0
    err = max(err, abs(py_one_val - float(c1(p, q))))

    print(
        f"{'workload':<34}{'jax (jit)':>12}{'numpy':>12}{'python':>12}"
        f"{'python/jax':>12}{'numpy/jax':>11}"
    )
    for name, j, n, pyt in (
        (f"pairwise {k}x{k}, {t} steps, vmap", jax_pw, np_pw, py_pw),
        ("  the same, batch_size=1 (lax.map)", jax_seq, np_pw, py_pw),
        ("one pair, 1024 x 1024 steps", jax_one, np_one, py_one),
    ):
        print(
            f"{name:<34}{j * 1e3:>10.1f}ms{n * 1e3:>10.1f}ms{pyt:>11.2f}s"
            f"{pyt / j:>11.0f}x{n / j:>10.1f}x"
        )
    print(
        f"compile: pairwise {compile_pw:.2f} s (batch_size=1: {compile_seq:.2f} s), "
        f"one pair {compile_one:.2f} s"
    )
    scaled = f" (scaled from {n_py} pairs)" if n_py < len(pairs) else ""
    print(f"python pairwise{scaled}; max |jax - python| = {err:.2e}")


if __name__ == "__main__":
    main()
