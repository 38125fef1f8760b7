"""The figures of a finished run: PNG plots, GIFs of MuJoCo envs, the Walker's gaits.

``write_figures`` draws ``learning_curves.png``, ``trajectories.png`` (snapshots over the walls, a
panel per seed), ``final_positions.png`` (where the training episodes ended), ``frechet.png``
(distance matrices), ``coupling.png`` (seed 0's first against last snapshot, thesis figure 8)
and ``best_vs_final.png``; ``write_gifs`` renders each seed's final and best policy for MuJoCo
envs (``final_seed<s>.gif``, ``best_seed<s>.gif``). The plots themselves are
``nsjax.analysis.plots``'s.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any


def _headless_gl() -> None:
    """Without a display, point MuJoCo's renderer at EGL, else OSMesa, whichever library is
    installed (MUJOCO_GL is read when mujoco is imported, so this runs first; a MUJOCO_GL
    already set is kept)."""
    import ctypes.util

    if os.environ.get("DISPLAY") or "MUJOCO_GL" in os.environ:
        return
    for backend, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            return


_headless_gl()


def _save_selection(save, run, tr, maze_map, chosen: dict) -> None:
    """``selection.png``: each seed's final policies beside the chosen policies' trajectories
    (the run's own copy, ``nsjax.driver.selection``, and ``--against``'s), over the walls."""
    import numpy as np

    from nsjax.analysis import plots
    from nsjax.analysis.selection import chosen_trees

    against = chosen["groups"].get("against", {})
    trees, _ = chosen_trees(run, against.get("spec", ""), against.get("seed", 0))

    xy = np.asarray(tr["policy_xy"], np.float32)  # [S, P, T, 2]
    lengths = np.asarray(tr["policy_len"], np.int32)  # [S, P]
    s_n, p_n, t_n = xy.shape[:3]
    chosen_xy, chosen_len, names = [], [], []
    for group, tree in trees.items():
        c_xy, c_len = np.asarray(tree["xy"], np.float32), np.asarray(tree["len"], np.int32)
        for k in range(c_len.shape[0]):
            t = min(int(c_len[k]), t_n, c_xy.shape[1])
            padded = np.repeat(c_xy[k, max(t - 1, 0)][None], t_n, axis=0)
            padded[:t] = c_xy[k, :t]
            chosen_xy.append(padded)
            chosen_len.append(t)
            names.append(f"{group} {k}")
    all_xy = np.concatenate(
        [xy, np.broadcast_to(np.stack(chosen_xy)[None], (s_n, len(names), t_n, 2))], axis=1
    )
    all_len = np.concatenate(
        [lengths, np.broadcast_to(np.asarray(chosen_len)[None], (s_n, len(names)))], axis=1
    )
    labels = [f"policy {p}" for p in range(p_n)] + [f"chosen: {n}" for n in names]
    titles = [f"seed {s}: its policies and the chosen" for s in range(s_n)]
    save(
        "selection.png",
        plots.plot_trajectories,
        all_xy,
        all_len,
        labels=labels,
        maze_map=maze_map,
        titles=titles,
    )


def write_figures(run, result: dict[str, Any], out: Path) -> list[str]:
    """The PNG figures of a run (the walker's gait.png too); returns their file names."""
    import numpy as np

    from nsjax.analysis import plots
    from nsjax.analysis import policy as policy_lib

    cfg, tr = run.config, run.trajectories
    facts = policy_lib.run_facts(cfg)
    maze_map = facts.plot_map  # the walls under the trajectories, where the env has some
    prefix, snap_iters, labels, titles = _snapshot_labels(cfg, tr, result["per_seed"])
    per_seed = result["per_seed"]
    written = []

    def save(name, fn, *a, **kw):
        fn(*a, path=out / name, **kw)
        written.append(name)

    keys = [k for k, _ in plots.CURVES]
    save("learning_curves.png", plots.plot_learning_curves, {k: run.metric(k) for k in keys})
    save(
        "trajectories.png",
        plots.plot_trajectories,
        tr[f"{prefix}_xy"],
        tr[f"{prefix}_len"],
        labels=labels,
        maze_map=maze_map,
        titles=titles,
    )
    save(
        "final_positions.png", plots.plot_final_positions, tr["rollout_final_xy"], maze_map=maze_map
    )
    if "coverage_end_points_curve" in per_seed[0]:
        curves = {
            k: np.stack([np.asarray(r[f"coverage_{k}_curve"]) for r in per_seed])
            for k in ("end_points", "trajectories")
        }
        save("coverage.png", plots.plot_coverage, curves)
    dist = np.stack([np.asarray(r["frechet"]) for r in per_seed])
    save(
        "frechet.png",
        plots.plot_distance_matrix,
        dist,
        labels=[str(i) for i in snap_iters],
        threshold=result["threshold"],
    )
    if all(r["best"] is not None for r in per_seed):
        _save_best_vs_final(save, cfg, tr, per_seed, maze_map)
    _save_coupling(save, tr, prefix, snap_iters)
    if result.get("selection") is not None:  # --block, --mimic, --against: the chosen ones
        _save_selection(save, run, tr, maze_map, result["selection"])
    if facts.gait_joints:  # the final policies' gaits (eval.py and the reproduction suite)
        written += write_gaits(run, out)
    return written


def _snapshot_labels(cfg, tr, per_seed: list[dict[str, Any]]) -> tuple[str, list[int], list, list]:
    """``(prefix, iterations, labels, titles)`` of the compared actors: the policies of a
    multi-policy run, else the snapshots; a title per seed with its unique count."""
    prefix = "policy" if cfg.policies > 1 else "snapshot"
    snap_iters = [int(i) for i in tr[f"{prefix}_iterations"]]
    if cfg.policies > 1:
        labels = [f"policy {n}" for n in range(len(snap_iters))]
    else:
        labels = [f"{n + 1}: it {i}" for n, i in enumerate(snap_iters)]
    rule = "unique_vs_all" if cfg.policies > 1 else "unique_consecutive"
    titles = [
        f"seed {r['seed']}: {r[rule]}/{len(snap_iters)} unique ({rule.split('_', 1)[1]})"
        for r in per_seed
    ]
    return prefix, snap_iters, labels, titles


def _save_best_vs_final(save, cfg, tr, per_seed: list[dict[str, Any]], maze_map) -> None:
    """``best_vs_final.png``: each seed's final and best evaluation episodes."""
    import numpy as np

    from nsjax import config as config_lib
    from nsjax.analysis import plots

    last = config_lib.total_iterations(cfg) - 1
    its = np.array([[last, r["best"]["iteration"]] for r in per_seed])
    rows = np.arange(len(per_seed))[:, None]
    save(
        "best_vs_final.png",
        plots.plot_trajectories,
        tr["eval_xy"][rows, its],
        tr["eval_len"][rows, its],
        labels=["final", "best"],
        maze_map=maze_map,
        titles=[f"seed {r['seed']}: best at iteration {r['best']['iteration']}" for r in per_seed],
    )


def _save_coupling(save, tr, prefix: str, snap_iters: list[int]) -> None:
    """``coupling.png``: seed 0's first against last compared actor (thesis figure 8)."""
    from nsjax.analysis import frechet, plots

    xy, ln = tr[f"{prefix}_xy"][0], tr[f"{prefix}_len"][0]
    last = len(snap_iters) - 1
    ca = frechet.coupling_matrix(xy[0], xy[last], ln[0], ln[last])
    save(
        "coupling.png",
        plots.plot_coupling,
        ca,
        title=f"seed 0: {prefix} at iteration {snap_iters[0]} vs {snap_iters[last]}",
        labels=(f"iteration {snap_iters[0]}", f"iteration {snap_iters[last]}"),
    )


def _gif_options(env, qpos) -> dict[str, Any]:
    """``render_gif``'s options for an episode of ``env``: about 200 frames at 50 fps; for an
    env whose qpos gives a planar position (the mazes' ``qpos_xy``), its trail and its goal."""
    import numpy as np

    opts: dict[str, Any] = {"fps": 50, "every": -(-len(qpos) // 200)}
    qpos_xy = getattr(env, "qpos_xy", None)
    if callable(qpos_xy):
        opts["trail"] = np.asarray(qpos_xy(np.asarray(qpos)))
        goal = getattr(env, "goal", None)
        if goal is not None:
            opts["goal"] = tuple(float(v) for v in goal)
    return opts


def write_gifs(run, out: Path) -> list[str]:
    """Render one deterministic episode of each seed's final policy (``final_seed<s>.gif``) and
    of its best one (``best_seed<s>.gif``, when the run kept one)."""
    import jax

    from nsjax import ppo, rollout
    from nsjax.analysis import plots
    from nsjax.analysis import policy as policy_lib
    from nsjax.driver import rundir

    cfg = run.config
    env = policy_lib.run_env(cfg)
    mj_model = getattr(env, "mj_model", None)
    if mj_model is None:
        return _host_gifs(run, env, out)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    final = rundir.load_params(run.path, "final")
    written = []
    for s in range(cfg.seeds):
        pick = lambda x, s=s: x[s]
        params = ppo.Params(
            actor=jax.tree.map(pick, final["actor"]), critic=jax.tree.map(pick, final["critic"])
        )
        qpos = rollout.episode_qpos(env, nets, params, jax.random.key(cfg.seed + s))
        name = f"final_seed{s}.gif"
        plots.render_gif(mj_model, qpos, out / name, **_gif_options(env, qpos))
        written.append(name)
    if (run.path / rundir.CHECKPOINTS / "best").exists():
        best = policy_lib.load_actors(run.path, "best")
        for s in range(cfg.seeds):
            params = ppo.Params(actor=jax.tree.map(lambda x, s=s: x[s], best), critic=None)
            qpos = rollout.episode_qpos(env, nets, params, jax.random.key(cfg.seed + s))
            name = f"best_seed{s}.gif"
            plots.render_gif(mj_model, qpos, out / name, **_gif_options(env, qpos))
            written.append(name)
    return written


def write_gaits(run, out: Path) -> list[str]:
    """Walker: one deterministic episode of each seed's final policy, its hull height and joint
    angles over time (``gait.png``)."""
    import jax
    import numpy as np

    from nsjax import config as config_lib
    from nsjax import ppo
    from nsjax.analysis import plots
    from nsjax.analysis import policy as policy_lib
    from nsjax.driver import rundir
    from nsjax.rollout import mean_act, unroll

    cfg = run.config
    env = policy_lib.run_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    actors = rundir.load_params(run.path, "final")["actor"]  # leaves [seeds, ...]
    length = config_lib.episode_length(cfg)

    def episode(actor, key):
        first = env.reset(key)
        act = mean_act(nets, actor)  # a host env ends with its episode: restart from first
        _, tr = unroll(env, act, first, key, length, reset_state=first, batched=False)
        return tr.next_obs, tr.xy, tr.done

    keys = jax.vmap(lambda s: jax.random.key(cfg.seed + s))(np.arange(cfg.seeds))
    try:
        obs, xy, done = jax.device_get(jax.jit(jax.vmap(episode))(actors, keys))
    finally:
        env.close()
    ends = np.where(done.any(axis=1), np.argmax(done > 0, axis=1) + 1, length)
    titles = [
        f"seed {s}: {int(ends[s])} steps, x {xy[s, ends[s] - 1, 0]:.1f}" for s in range(len(ends))
    ]
    joints = policy_lib.run_facts(cfg).gait_joints
    plots.plot_gait(xy[..., 1], obs, ends, titles, out / "gait.png", joints=joints)
    return ["gait.png"]


def _host_gifs(run, env, out: Path) -> list[str]:
    """GIFs of a host env that draws itself (``episode_frames``: a Gymnasium env's
    ``render_mode="rgb_array"``): one episode of each seed's final and best actor from the
    reset of seed ``cfg.seed + s``; none, with a note, for an env that cannot draw."""
    import jax
    import numpy as np

    from nsjax import config as config_lib
    from nsjax.analysis import plots
    from nsjax.analysis import policy as policy_lib
    from nsjax.driver import rundir

    cfg = run.config
    frames_of = getattr(getattr(env, "unwrapped", env), "episode_frames", None)
    actors = {"final": rundir.load_params(run.path, "final")["actor"]}
    if (run.path / rundir.CHECKPOINTS / "best").exists():
        actors["best"] = policy_lib.load_actors(run.path, "best")
    written = []
    length = config_lib.episode_length(cfg)
    one = jax.tree.map(lambda x: x[0], actors["final"])
    module = policy_lib.actor_module(cfg, one)
    act = jax.jit(lambda params, obs: policy_lib.deterministic_act(module, params)(obs))
    for which, stacked in actors.items() if frames_of is not None else ():
        for s in range(cfg.seeds):
            actor = jax.tree.map(lambda x, s=s: x[s], stacked)
            frames = frames_of(lambda o, a=actor: np.asarray(act(a, o)), cfg.seed + s, length)
            if frames is None:
                break
            name = f"{which}_seed{s}.gif"
            plots.frames_gif(frames, out / name, fps=50, every=max(1, -(-len(frames) // 200)))
            written.append(name)
    if not written:
        print(
            f"note: {cfg.env} draws no frames (no MuJoCo model, no rgb_array); no GIFs",
            file=sys.stderr,
        )
    env.close()
    return written
