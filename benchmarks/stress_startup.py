"""Start-up stress: the train.py start-up sequence in many fresh processes, counting hangs.

Each child process initialises a small 3-seed maze training with ``jax.jit(jax.vmap(init))``
(dispatched asynchronously), compiles the vmapped chunk while that runs, runs one chunk and
prints ``ok``: the sequence that deadlocked XLA's CPU thread pool when the orthogonal
initialiser used a batched LAPACK QR (issue 13). ``--lapack`` puts Flax's LAPACK initialiser
back, to show the hazard the default no longer has. The initialisation's own cost, both ways,
is printed by ``--time-init`` (one process, pinned to one core so the LAPACK variant cannot
deadlock).

A run counts as hung when its process is alive but uses no CPU time for ``--stall`` seconds (a
deadlock sits at 0% CPU; a slow, busy machine does not), and as slow past ``--timeout``.

    python benchmarks/stress_startup.py --runs 40             # the fix: expect 0 hung
    python benchmarks/stress_startup.py --runs 10 --lapack    # before the fix
    python benchmarks/stress_startup.py --time-init
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def use_lapack_init() -> None:
    """Swap the networks' orthogonal initialiser for Flax's LAPACK one (the code before)."""
    import flax.linen as nn

    from nsjax import networks

    networks._dense = lambda features, gain: nn.Dense(
        features, kernel_init=nn.initializers.orthogonal(gain), bias_init=nn.initializers.zeros
    )


def _trainer(seeds: int, n_envs: int = 8, n_steps: int = 16):
    import envs
    from nsjax.config import RunConfig
    from nsjax.trainer import make_train

    cfg = RunConfig.for_env(
        "maze", novelty="lstm", seeds=seeds, n_envs=n_envs, n_steps=n_steps, iterations=1
    )
    return make_train(cfg, envs.make("maze", episode_length=n_steps))


def child(seeds: int, n_steps: int = 16) -> None:
    import jax

    trainer = _trainer(seeds, n_steps=n_steps)
    keys = jax.random.split(jax.random.key(0), seeds)
    state = jax.jit(jax.vmap(trainer.init))(keys)  # asynchronous, as in train.py
    chunk = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
    compiled = chunk.lower(state, keys, 1).compile()
    state, info = compiled(state, keys)
    jax.device_get(info.metrics)
    print("ok", flush=True)


def _wait(proc: subprocess.Popen, timeout: float, stall_s: float) -> str:
    """``ok``, ``failed``, ``hung`` (alive, but no CPU time used for ``stall_s`` seconds: a
    deadlock, not a slow machine) or ``slow`` (still working after ``timeout``)."""
    import psutil

    ps = psutil.Process(proc.pid)
    start = last_move = time.monotonic()
    last_cpu = 0.0
    while proc.poll() is None:
        time.sleep(2.0)
        now = time.monotonic()
        try:
            t = ps.cpu_times()
            cpu = t.user + t.system
        except psutil.NoSuchProcess:
            break
        if cpu > last_cpu + 0.2:
            last_cpu, last_move = cpu, now
        if now - last_move > stall_s or now - start > timeout:
            proc.kill()
            proc.wait()
            return "hung" if now - last_move > stall_s else "slow"
    out = proc.stdout.read() if proc.stdout else ""
    return "ok" if proc.returncode == 0 and "ok" in out else "failed"


def stress(
    runs: int,
    timeout: float,
    lapack: bool,
    seeds: int = 3,
    stall_s: float = 60.0,
    n_steps: int = 16,
) -> dict:
    """Run ``runs`` fresh child processes (unpinned) one after another and count how each
    ended: ok, failed, hung (no CPU time for ``stall_s`` s) or slow (past ``timeout``)."""
    counts = {"ok": 0, "hung": 0, "slow": 0, "failed": 0}
    seconds = []
    cmd = [sys.executable, os.path.abspath(__file__), "--child", "--seeds", str(seeds)]
    cmd += ["--n-steps", str(n_steps)] + (["--lapack"] if lapack else [])
    for _ in range(runs):
        t = time.perf_counter()
        proc = subprocess.Popen(
            cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
        )
        how = _wait(proc, timeout, stall_s)
        counts[how] += 1
        if how == "ok":
            seconds.append(time.perf_counter() - t)
    counts["median_ok_seconds"] = round(sorted(seconds)[len(seconds) // 2], 1) if seconds else None
    return counts


def time_init(seeds: int, repeats: int) -> None:
    """Compile and run time of ``jax.jit(jax.vmap(init))`` with each initialiser, one process."""
    import jax

    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    from nsjax import networks

    results = {}
    default_dense = networks._dense
    for name in ("householder", "lapack"):
        networks._dense = default_dense
        if name == "lapack":
            use_lapack_init()
        trainer = _trainer(seeds, n_envs=8, n_steps=1024)
        keys = jax.random.split(jax.random.key(0), seeds)
        fn = jax.jit(jax.vmap(trainer.init))
        t = time.perf_counter()
        compiled = fn.lower(keys).compile()
        compile_s = time.perf_counter() - t
        runs = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(compiled(keys))
            runs.append(time.perf_counter() - t)
        results[name] = (compile_s, min(runs))
        print(
            f"{name:>12}: compile {compile_s * 1e3:8.1f} ms, run {min(runs) * 1e3:8.2f} ms "
            f"(best of {repeats}, {seeds} seeds)",
            flush=True,
        )
    (hc, hr), (lc, lr) = results["householder"], results["lapack"]
    print(f"householder / lapack: compile {hc / lc:.2f}x, run {hr / lr:.2f}x")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=40, help="fresh processes (default 40)")
    p.add_argument("--timeout", type=float, default=900, help="seconds before a run counts slow")
    p.add_argument(
        "--stall", type=float, default=60, help="seconds without CPU time before a run counts hung"
    )
    p.add_argument("--seeds", type=int, default=3, help="vmapped seeds (default 3)")
    p.add_argument(
        "--n-steps", type=int, default=16, help="steps per env (1024: train.py's maze compile)"
    )
    p.add_argument("--lapack", action="store_true", help="Flax's LAPACK initialiser (before)")
    p.add_argument("--time-init", action="store_true", help="time the initialisation both ways")
    p.add_argument("--repeats", type=int, default=5, help="timing repeats for --time-init")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ns = p.parse_args()
    if ns.child:
        if ns.lapack:
            use_lapack_init()
        child(ns.seeds, ns.n_steps)
    elif ns.time_init:
        time_init(ns.seeds, ns.repeats)
    else:
        r = stress(ns.runs, ns.timeout, ns.lapack, ns.seeds, ns.stall, ns.n_steps)
        init = "lapack (before)" if ns.lapack else "householder (default)"
        print(
            f"{init}: {ns.runs} fresh {ns.seeds}-seed start-ups (n_steps {ns.n_steps}): "
            f"{r['ok']} ok, {r['hung']} hung "
            f"(no CPU time for {ns.stall:.0f} s), {r['slow']} slow (> {ns.timeout:.0f} s), "
            f"{r['failed']} failed; median ok {r['median_ok_seconds']} s"
        )


if __name__ == "__main__":
    main()
