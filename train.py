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
    import envs
    from nsjax import config as config_lib

    # every help text states its own default, once (the config fields' come from config.py)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--env", default="maze", help=f"environment: {', '.join(envs.names())} (default maze)"
    )
    p.add_argument(
        "--novelty",
        default="lstm",
        help=f"novelty mode: {', '.join(config_lib.NOVELTY_MODES)} (default lstm)",
    )
    p.add_argument(
        "--out",
        default="",
        help="run directory, which must not exist yet (default runs/<env>-<novelty>-<time>)",
    )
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
    p.add_argument(
        "--watchdog",
        type=float,
        default=1800.0,
        metavar="SECONDS",
        help="end the run with every thread's stack (written to <run>/hang.txt) when the "
        "compile or a chunk takes longer than this; 0 turns it off (default 1800)",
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
    if envs.is_host(cfg.env, cfg.backend):
        overrides["workers"] = cfg.host_workers
    backend = {"backend": cfg.backend} if cfg.backend != "mjx" else {}
    env = envs.make(cfg.env, episode_length=config_lib.episode_length(cfg), **backend, **overrides)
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
    result = train(cfg, env, run_path, progress=not ns.quiet, watchdog_s=ns.watchdog)
    print_summary(result, run_path)
    return 0


def train(cfg, env, run_path: Path, progress: bool = True, watchdog_s: float = 0.0) -> dict:
    """Train ``cfg.seeds`` seeds in one vmapped program and fill ``run_path``; a compile or
    chunk that takes longer than ``watchdog_s`` ends the process (``nsjax.watchdog``)."""
    from nsjax.watchdog import Watchdog

    with Watchdog(watchdog_s, run_path) as dog:
        return _train(cfg, env, run_path, progress, dog)


def _train(cfg, env, run_path: Path, progress: bool, dog) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from tensorboardX import SummaryWriter
    from tqdm import tqdm

    from nsjax import config as config_lib
    from nsjax import rundir
    from nsjax.train import make_train, seed_keys

    rundir.write_config(run_path, cfg)
    trainer = make_train(cfg, env)
    init_keys, run_keys = seed_keys(cfg.seed, cfg.seeds)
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
    dog.kick()

    snap_iters = [
        p * cfg.iterations + i for p in range(n_pol) for i in config_lib.snapshot_iterations(cfg)
    ]
    snapshots: list = []
    policy_params: list = []
    policy_best: list = []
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
            dog.kick()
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
        # the policy's last evaluated actor (its trajectory is policy_xy, as with snapshots)
        policy_params.append(jax.tree.map(lambda x: x[:, -1], recent))
        best_p = jax.device_get(state.best)  # the best of this policy (reset at its start)
        policy_best.append(best_p.replace(iteration=best_p.iteration + p * cfg.iterations))
        entry: dict = {"policy": p, "last_iteration": it - 1}
        if p < n_pol - 1:  # the AE of this policy joins the archive (the last one is not needed)
            t = time.perf_counter()
            state, em = end_fn(state, recent, fold(run_keys, 10_000 + p))
            em = jax.device_get(em)
            dog.kick()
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
    final = jax.device_get(state.params)
    rundir.save_params(run_path, "final", {"actor": final.actor, "critic": final.critic})
    # the best-evaluated actor of the run: of one policy, or the best of all the policies' bests
    pick = np.argmax(np.stack([b.eval_return for b in policy_best]), axis=0)  # [S]
    best = jax.tree.map(lambda *xs: np.stack(xs)[pick, np.arange(cfg.seeds)], *policy_best)
    rundir.save_params(run_path, "best", best.actor)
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
        best_it = int(best.iteration[s])
        seeds.append(
            {
                "seed": s,
                "final_eval_return": float(ev[s, -1]),
                "final_eval_success": float(ev_succ[s, -1]),
                "best_eval_return": float(best.eval_return[s]),
                "best_iteration": best_it,
                "best_eval_success": float(ev_succ[s, best_it]),
                "first_success_iteration": int(first_tr[0]) if first_tr.size else None,
                "first_eval_success_iteration": int(first_ev[0]) if first_ev.size else None,
                "policy_eval_return": [float(ev[s, i]) for i in pol_idx],
                "policy_best_eval_return": [float(b.eval_return[s]) for b in policy_best],
                "policy_best_iteration": [int(b.iteration[s]) for b in policy_best],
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


def print_summary(summary: dict, run_path: Path) -> None:
    print(f"\nrun directory: {run_path}")
    if summary.get("policies", 1) > 1:
        print(f"{summary['policies']} policies of {summary['iterations']} iterations each")
    print(
        f"{summary['env_steps']:,} training env steps in {summary['run_seconds']:.1f} s: "
        f"{summary['steps_per_second']:,.0f} steps/s (compile {summary['compile_seconds']:.1f} s, "
        "excluded)"
    )
    succ = summary["has_success"]
    head = f"{'seed':>4}  {'final eval':>11}  {'best eval':>10}  {'at iter':>7}"
    if succ:
        head += f"  {'best at goal':>12}  {'first success (train / eval)':>29}"
    print(head)
    dash = lambda v: "-" if v is None else str(v)
    for s in summary["seeds"]:
        line = (
            f"{s['seed']:>4}  {s['final_eval_return']:>11.2f}  {s['best_eval_return']:>10.2f}"
            f"  {s['best_iteration']:>7}"
        )
        if succ:
            at_goal = "yes" if s["best_eval_success"] > 0 else "no"
            a, b = dash(s["first_success_iteration"]), dash(s["first_eval_success_iteration"])
            line += f"  {at_goal:>12}  {a:>14} / {b:<12}"
        if summary.get("policies", 1) > 1:
            line += "  per policy: " + " ".join(f"{r:.1f}" for r in s["policy_eval_return"])
        print(line)
    if succ:
        n = len(summary["seeds"])
        solved = sum(s["first_success_iteration"] is not None for s in summary["seeds"])
        best_ok = sum(s["best_eval_success"] > 0 for s in summary["seeds"])
        final_ok = sum(s["final_eval_success"] > 0 for s in summary["seeds"])
        print(f"goal reached during training in {solved} of {n} seeds")
        print(
            f"the best policy reaches the goal in {best_ok} of {n} seeds "
            f"(the final one in {final_ok})"
        )


def _cat(a, b):
    import numpy as np

    return np.concatenate([a, b], axis=1)


if __name__ == "__main__":
    sys.exit(main())
