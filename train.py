"""Train PPO with novelty search: ``python train.py --env maze --novelty lstm``.

A thin CLI over ``nsjax.train.make_train``: parse the typed config, build the env and the
trainer, compile one vmapped chunk of iterations, run the chunks with a progress bar, and
write the run directory (``nsjax.rundir``). All seeds train side by side in one program.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import datetime
from pathlib import Path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    from nsjax import config as config_lib

    p = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--env", default="maze", help="maze, open-maze, swimmer")
    p.add_argument(
        "--novelty",
        default="lstm",
        help=f"novelty mode: {', '.join(config_lib.NOVELTY_MODES)}",
    )
    p.add_argument("--out", default="", help="run directory (must not exist yet)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument(
        "--pin",
        type=int,
        nargs="+",
        default=None,
        metavar="CPU",
        help="run on these CPU cores only (like taskset -c); on small CPUs one core is faster "
        "than XLA's threading (docs/BENCHMARKS.md)",
    )
    config_lib.add_arguments(p)
    return p.parse_args(argv)


def build(ns: argparse.Namespace):
    """Config and env from the arguments; ValueError with a one-line fix on bad input."""
    import envs
    from nsjax import config as config_lib

    if ns.env not in envs.names():
        raise ValueError(f"unknown env {ns.env!r}; choose one of: {', '.join(envs.names())}")
    out = ns.out or os.path.join(
        "runs", f"{ns.env}-{ns.novelty}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    )
    cfg = config_lib.from_arguments(ns, ns.env, ns.novelty, out)
    config_lib.validate(cfg)
    overrides = {"fitness": cfg.fitness} if cfg.env == "open-maze" else {}
    env = envs.make(cfg.env, episode_length=config_lib.episode_length(cfg), **overrides)
    return cfg, env


def main(argv: list[str] | None = None) -> int:
    ns = parse_args(argv)
    if ns.pin:
        try:
            os.sched_setaffinity(0, set(ns.pin))
        except (OSError, ValueError) as e:
            print(f"error: --pin {' '.join(map(str, ns.pin))}: {e}", file=sys.stderr)
            return 2
    try:
        cfg, env = build(ns)
        from nsjax import rundir

        run_path = rundir.create(cfg.out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    result = train(cfg, env, run_path, progress=not ns.quiet)
    print_summary(result, run_path)
    return 0


def train(cfg, env, run_path: Path, progress: bool = True) -> dict:
    """Train ``cfg.seeds`` seeds in one vmapped program and fill ``run_path``."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    from nsjax import config as config_lib
    from nsjax import rundir
    from nsjax.train import make_train

    rundir.write_config(run_path, cfg)
    trainer = make_train(cfg, env)
    base_key = jax.random.key(cfg.seed)
    seed_keys = jax.vmap(lambda s: jax.random.fold_in(base_key, s))(np.arange(cfg.seeds))
    init_keys, run_keys = jax.vmap(jax.random.split, out_axes=1)(seed_keys)
    state = jax.jit(jax.vmap(trainer.init))(init_keys)

    chunk_fn = jax.jit(jax.vmap(trainer.run_chunk, in_axes=(0, 0, None)), static_argnums=2)
    sizes = [cfg.chunk] * (cfg.iterations // cfg.chunk)
    if cfg.iterations % cfg.chunk:
        sizes.append(cfg.iterations % cfg.chunk)
    t0 = time.perf_counter()
    compiled = {n: chunk_fn.lower(state, run_keys, n).compile() for n in sorted(set(sizes))}
    compile_s = time.perf_counter() - t0
    n_pol = cfg.policies
    fold = jax.vmap(jax.random.fold_in, in_axes=(0, None))
    n_actors = config_lib.archive_actors(cfg)
    if n_pol > 1:  # the between-policy functions, compiled once for the whole run
        t0 = time.perf_counter()
        actors = jax.tree.map(lambda x: jnp.repeat(x[:, None], n_actors, 1), state.params.actor)
        start_fn = jax.jit(jax.vmap(trainer.start_policy)).lower(state, init_keys).compile()
        end_fn = jax.jit(jax.vmap(trainer.end_policy)).lower(state, actors, run_keys).compile()
        compile_s += time.perf_counter() - t0

    snap_iters = [
        p * cfg.iterations + i for p in range(n_pol) for i in config_lib.snapshot_iterations(cfg)
    ]
    snapshots: list = []
    policy_params: list = []
    policy_info: list[dict] = []
    eval_xy, eval_len, final_xy = [], [], []
    writer = SummaryWriter(str(run_path / "tb"))
    steps_per_iter = cfg.seeds * cfg.n_envs * cfg.n_steps
    run_s = 0.0
    it = 0
    metric_chunks: list[dict] = []
    interactive = sys.stderr.isatty()
    total = config_lib.total_iterations(cfg)
    bar = tqdm(
        total=total,
        disable=not (progress and interactive),
        unit="it",
        desc=f"{cfg.env}/{cfg.novelty}",
    )
    for p in range(n_pol):
        keys_p = run_keys
        if p > 0:  # the next policy: fresh PPO and envs, the archive kept (Algorithm 3)
            t = time.perf_counter()
            state = start_fn(state, fold(init_keys, p))
            keys_p = fold(run_keys, p)
            run_s += time.perf_counter() - t
        recent = None  # the policy's last n_actors actors, [S, A, ...]
        for n in sizes:
            t = time.perf_counter()
            state, info = compiled[n](state, keys_p)
            info = jax.device_get(info)
            dt = time.perf_counter() - t
            run_s += dt
            sps = n * steps_per_iter / dt
            rows = []
            for j in range(n):
                for s in range(cfg.seeds):
                    row = {"iteration": it + j, "seed": s, "policy": p, "steps_per_second": sps}
                    row.update({k: float(v[s, j]) for k, v in info.metrics.items()})
                    rows.append(row)
                    for k, v in row.items():
                        if k not in ("iteration", "seed") and np.isfinite(v):
                            writer.add_scalar(f"seed{s}/{k}", v, it + j)
                if it + j in snap_iters:
                    snapshots.append(jax.tree.map(lambda x, j=j: x[:, j], info.actor))
            recent = info.actor if recent is None else jax.tree.map(_cat, recent, info.actor)
            recent = jax.tree.map(lambda x: x[:, -n_actors:], recent)
            rundir.append_metrics(run_path, rows)
            metric_chunks.append(info.metrics)
            eval_xy.append(info.eval_xy)
            eval_len.append(info.eval_len)
            final_xy.append(info.rollout_final_xy)
            it += n
            m = info.metrics
            status = {"eval": f"{np.mean(m['eval_return'][:, -1]):.1f}", "sps": f"{sps:,.0f}"}
            if n_pol > 1:
                status["policy"] = f"{p + 1}/{n_pol}"
                status["alpha"] = f"{np.mean(m['alpha'][:, -1]):.2f}"
            if env.has_success:
                status["succ"] = f"{np.mean(m['success_rate'][:, -1]):.2f}"
            bar.set_postfix(status)
            bar.update(n)
            if progress and not interactive:  # a log file: one plain line per chunk
                print(
                    f"iteration {it}/{total} " + " ".join(f"{k}={v}" for k, v in status.items()),
                    flush=True,
                )
        final = jax.device_get(state.params)
        # the policy's last evaluated actor (its trajectory is policy_xy, as with snapshots)
        policy_params.append(jax.tree.map(lambda x: x[:, -1], recent))
        entry: dict = {"policy": p, "last_iteration": it - 1}
        if p < n_pol - 1:  # the AE of this policy joins the archive (the last one is not needed)
            t = time.perf_counter()
            state, em = end_fn(state, recent, fold(run_keys, 10_000 + p))
            em = jax.device_get(em)
            entry["archive_seconds"] = time.perf_counter() - t
            run_s += entry["archive_seconds"]
            entry.update(
                ae_loss_first=em["ae_loss_first"].tolist(),
                ae_loss_last=em["ae_loss_last"].tolist(),
                ae_windows_valid=em["ae_windows_valid"].tolist(),
            )
        policy_info.append(entry)
    bar.close()
    writer.close()

    eval_xy = np.concatenate(eval_xy, axis=1)
    eval_len = np.concatenate(eval_len, axis=1)
    snap_idx = np.asarray(snap_iters)
    pol_idx = np.asarray([e["last_iteration"] for e in policy_info])
    rundir.write_trajectories(
        run_path,
        eval_xy=eval_xy.astype(np.float32),
        eval_len=eval_len.astype(np.int32),
        rollout_final_xy=np.concatenate(final_xy, axis=1).astype(np.float32),
        snapshot_iterations=snap_idx,
        snapshot_xy=eval_xy[:, snap_idx].astype(np.float32),
        snapshot_len=eval_len[:, snap_idx].astype(np.int32),
        policy_iterations=pol_idx,
        policy_xy=eval_xy[:, pol_idx].astype(np.float32),
        policy_len=eval_len[:, pol_idx].astype(np.int32),
    )
    stack = lambda *xs: np.stack(xs, axis=1)
    rundir.save_params(run_path, "snapshots", jax.tree.map(stack, *snapshots))
    rundir.save_params(run_path, "final", {"actor": final.actor, "critic": final.critic})
    if n_pol > 1:
        rundir.save_params(run_path, "policies", jax.tree.map(stack, *policy_params))
        ae = jax.device_get(state.novelty["ae"])
        rundir.save_params(run_path, "archive", {"params": ae.params, "count": ae.count})
    metrics = {k: np.concatenate([m[k] for m in metric_chunks], axis=1) for k in metric_chunks[0]}
    ev, ev_succ, tr_succ = (metrics[k] for k in ("eval_return", "eval_success", "success_rate"))
    seeds = []
    for s in range(cfg.seeds):
        first_tr = np.flatnonzero(tr_succ[s] > 0)
        first_ev = np.flatnonzero(ev_succ[s] > 0)
        seeds.append(
            {
                "seed": s,
                "final_eval_return": float(ev[s, -1]),
                "best_eval_return": float(np.nanmax(ev[s])),
                "first_success_iteration": int(first_tr[0]) if first_tr.size else None,
                "first_eval_success_iteration": int(first_ev[0]) if first_ev.size else None,
                "policy_eval_return": [float(ev[s, i]) for i in pol_idx],
            }
        )
    summary = {
        "env": cfg.env,
        "novelty": cfg.novelty,
        "seeds": seeds,
        "iterations": cfg.iterations,
        "policies": n_pol,
        "policy_info": policy_info,
        "env_steps": total * steps_per_iter,
        "steps_per_second": total * steps_per_iter / run_s,
        "run_seconds": run_s,
        "compile_seconds": compile_s,
        "has_success": bool(env.has_success),
        "device": str(jax.devices()[0]),
    }
    rundir.write_summary(run_path, summary)
    return summary


def _cat(a, b):
    import numpy as np

    return np.concatenate([a, b], axis=1)


def print_summary(summary: dict, run_path: Path) -> None:
    print(f"\nrun directory: {run_path}")
    if summary.get("policies", 1) > 1:
        print(f"{summary['policies']} policies of {summary['iterations']} iterations each")
    print(
        f"{summary['env_steps']:,} training env steps in {summary['run_seconds']:.1f} s: "
        f"{summary['steps_per_second']:,.0f} steps/s (compile {summary['compile_seconds']:.1f} s, "
        "excluded)"
    )
    head = f"{'seed':>4}  {'final eval':>11}  {'best eval':>10}"
    if summary["has_success"]:
        head += f"  {'first success (train / eval)':>29}"
    print(head)
    for s in summary["seeds"]:
        line = f"{s['seed']:>4}  {s['final_eval_return']:>11.2f}  {s['best_eval_return']:>10.2f}"
        if summary["has_success"]:
            a = s["first_success_iteration"]
            b = s["first_eval_success_iteration"]
            line += (
                f"  {str(a if a is not None else '-'):>14} / {str(b if b is not None else '-'):<12}"
            )
        if summary.get("policies", 1) > 1:
            line += "  per policy: " + " ".join(f"{r:.1f}" for r in s["policy_eval_return"])
        print(line)
    if summary["has_success"]:
        solved = sum(s["first_success_iteration"] is not None for s in summary["seeds"])
        print(f"goal reached in {solved} of {len(summary['seeds'])} seeds")


if __name__ == "__main__":
    sys.exit(main())
