"""Training speed with an archive of 1, 5 and 10 linear AEs (thesis section 6), side by side.

One compiled training chunk serves every archive size (the archive's count is data, not
shape), so the figures come from the same program: the plain step (no novelty) first, then
the ``ae`` step with 1, 5, 10 filled slots of a capacity-10 archive. Prints seconds per
iteration, training env steps per second, the ratios 10 AEs / 1 AE and ae / none, and the
speed against the thesis's stack on this machine (measured for this project: 1,355 steps/s with one
PyTorch linear AE, 460 with five).

    taskset -c 1 python benchmarks/bench_archive.py --env maze --iterations 2 --sizes 1 5 10

``NSJAX_MALLOC=tuned`` tunes glibc's allocator as train.py then does (``nsjax.driver.malloc``),
to compare the two.

``--precisions float32 bfloat16`` times the ``ae`` step once per ``--archive-precision`` in the
same process. Every scoring figure stands beside this core's roofline: the matmul peak of one
big ``jnp.dot`` in that precision (``matmul_peak``; bfloat16 operands, float32 accumulation).
The archive term's whole ``score`` is timed alone too (``term_alone``): what it adds to the
scoring alone is the work outside the matmuls that grows with the count.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import envs  # noqa: E402
from nsjax.config import ArchiveConfig, RunConfig, episode_length  # noqa: E402
from nsjax.driver import malloc  # noqa: E402
from nsjax.novelty import archive as ar  # noqa: E402
from nsjax.rollout import Transition  # noqa: E402
from nsjax.trainer import make_train  # noqa: E402

malloc.tune()  # as train.py: only with NSJAX_MALLOC=tuned

#: the thesis's stack on this machine (SB3 PPO + PyTorch AEs scoring every step), steps/s
THESIS = {1: 1355.0, 5: 460.0}


def best_of(fn, repeats, *args) -> float:
    """The fastest of ``repeats`` timed calls ``fn(*args)``, after one warm-up call."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def matmul_peak(precision: str, n: int = 2048, repeats: int = 5) -> float:
    """This core's matmul rate in GFLOP/s: the best of ``repeats`` ``[n, n] x [n, n]`` dots
    (``bfloat16``: bfloat16 operands, float32 accumulation, as the archive's scoring)."""
    a = jax.random.normal(jax.random.key(0), (n, n))
    b = jax.random.normal(jax.random.key(1), (n, n))
    if precision == "bfloat16":
        a, b = a.astype(jnp.bfloat16), b.astype(jnp.bfloat16)
    fn = jax.jit(lambda x, y: jnp.dot(x, y, preferred_element_type=jnp.float32))
    return 2.0 * n**3 / best_of(fn, repeats, a, b) / 1e9


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="maze")
    p.add_argument("--iterations", type=int, default=2, help="iterations per timed call")
    p.add_argument("--repeats", type=int, default=2, help="timed calls (best is kept)")
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--sizes", type=int, nargs="+", default=[1, 5, 10])
    p.add_argument("--precisions", nargs="+", default=["float32"], choices=ar.PRECISIONS)
    a = p.parse_args()
    print(f"env {a.env}, jax {jax.__version__}, {jax.devices()[0]}, {os.cpu_count()} cpus")
    peak = {prec: matmul_peak(prec) for prec in a.precisions}
    for prec, rate in peak.items():
        print(f"matmul peak, {prec}: {rate:.0f} GFLOP/s (2048^3 jnp.dot, best of 5)")
    keys = jax.random.split(jax.random.key(0), a.seeds)
    rows, terms = {}, {}
    for mode in ["none"] + [f"ae-{prec}" for prec in a.precisions]:
        cfg = RunConfig.for_env(
            a.env,
            novelty=mode[:2] if mode != "none" else mode,
            seeds=a.seeds,
            iterations=a.iterations,
            policies=max(a.sizes) + 1 if mode != "none" else 1,
            archive=ArchiveConfig(archive_precision=mode[3:] if mode != "none" else "float32"),
        )
        env = envs.make(a.env, episode_length=episode_length(cfg))
        trainer = make_train(cfg, env)
        if mode != "none":
            terms[mode[3:]] = trainer.terms[0]
        state = jax.jit(jax.vmap(trainer.init))(keys)
        fn = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
        t = time.perf_counter()
        compiled = fn.lower(state, keys, a.iterations).compile()
        print(f"{mode}: compile {time.perf_counter() - t:.1f} s", flush=True)
        steps = a.seeds * a.iterations * cfg.n_envs * cfg.n_steps
        for size in [0] if mode == "none" else a.sizes:
            if mode != "none":  # fill the first `size` slots (random AEs cost what trained ones do)
                count = jnp.full((a.seeds,), size, jnp.int32)
                ae = state.novelty["ae"].replace(count=count)
                state = state.replace(novelty={"ae": ae})
            s = best_of(compiled, a.repeats, state, keys)
            rows[(mode, size)] = s / a.iterations
            print(
                f"{mode:>4} {size:>3} AEs: {s / a.iterations:.3f} s/iteration, "
                f"{steps / s:,.0f} steps/s",
                flush=True,
            )
    base = rows[("none", 0)]
    sps = lambda sec: cfg.n_envs * cfg.n_steps * a.seeds / sec
    for prec in a.precisions:
        mode = f"ae-{prec}"
        for size in a.sizes:
            line = f"{prec}, {size} AEs: {rows[(mode, size)] / base:.2f} x the plain iteration"
            if size in THESIS:
                line += f", {sps(rows[(mode, size)]) / THESIS[size]:.1f} x the thesis's stack"
            print(line)
        if 1 in a.sizes and max(a.sizes) > 1:
            big = max(a.sizes)
            ratio = rows[(mode, big)] / rows[(mode, 1)]
            print(f"{prec}, {big} AEs / 1 AE per iteration: {ratio:.2f}")
    for prec in a.precisions:
        scoring_alone(trainer.terms[0], cfg, state.novelty["ae"], a, prec, peak[prec])
        term_alone(terms[prec], cfg, state.novelty["ae"], a, prec)


def scoring_alone(term, cfg, ae, a, precision="float32", peak=None) -> None:
    """What limits the archive: the archive's scoring of an iteration's windows, timed alone,
    its arithmetic (2 flops per multiply-add of the AE's layers) and the rate it reaches."""
    features = term.module.features
    widths = [features, *cfg.archive.archive_hidden]
    widths = widths + widths[-2::-1]
    macs = sum(i * o for i, o in zip(widths[:-1], widths[1:], strict=True))
    n = a.seeds * cfg.n_envs * cfg.n_steps
    windows = jax.random.normal(jax.random.key(1), (a.seeds, cfg.n_envs * cfg.n_steps, features))
    fn = jax.jit(jax.vmap(lambda p, c, w: ar.filled_min_mse(term.module, p, c, w, precision)))
    for size in [0, *a.sizes]:
        count = jnp.full((a.seeds,), size, jnp.int32)
        best = best_of(fn, max(a.repeats, 3), ae.params, count, windows)
        flops = 2.0 * macs * n * size
        rate = flops / max(best, 1e-9) / 1e9
        line = (
            f"scoring alone, {precision}, {size} AEs: {best:.3f} s per iteration's {n:,} "
            f"windows, {flops / 1e9:.1f} GFLOP, {rate:.0f} GFLOP/s"
        )
        if peak and size:
            roof = flops / peak / 1e9
            line += f"; roofline {roof:.3f} s ({peak:.0f} GFLOP/s), {best / roof:.2f} x it"
        print(line, flush=True)


def term_alone(term, cfg, ae, a, precision) -> None:
    """The archive term's whole scoring of a rollout (``ArchiveNovelty.score``: the sliding
    windows, the scoring, the statistics and the metrics, ``ae_precision_error_sigma`` with
    bfloat16), timed alone on random states: what it adds to the scoring alone is the work
    outside the matmuls."""
    shape = (a.seeds, cfg.n_steps, cfg.n_envs)
    states = jax.random.normal(jax.random.key(2), (*shape, term.obs_size))
    done = jnp.zeros(shape)

    def score(s, x, d):
        tr = Transition(*[None] * len(Transition._fields))._replace(next_obs=x, done=d)
        return term.score(s, tr, jnp.int32(0))

    fn = jax.jit(jax.vmap(score))
    for size in [0, *a.sizes]:
        s = ae.replace(count=jnp.full((a.seeds,), size, jnp.int32))
        best = best_of(fn, max(a.repeats, 3), s, states, done)
        print(f"archive term alone, {precision}, {size} AEs: {best:.3f} s", flush=True)


if __name__ == "__main__":
    main()
