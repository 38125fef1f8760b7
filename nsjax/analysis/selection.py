"""Whether selection and mimicry worked (thesis section 9.3): a ``--block`` or ``--mimic`` run's
policies against the chosen ones.

For each seed of the new run and each of its policies, the discrete Frechet distance
(``nsjax.analysis.frechet``, thesis section 5) of the policy's trajectory to each chosen
policy's: its final trajectory (``trajectories.npz``'s ``policy_xy``, the episode of the actor
it ended with) and its best-evaluated iteration's (summary.json's ``policy_best_iteration``).
A blocked run is pushed away from the chosen trajectories (larger distances than an unblocked
run's), a mimic run toward its chosen one (smaller than a fitness-only run's). Where the env
has an outcome classifier (``classify``/``outcomes``: the maze's path), each trajectory's label
beside the chosen ones', and whether it is one of theirs.

The chosen trajectories come from the run's own copy (``nsjax.driver.selection``): the source
run need not exist any more.
"""

from __future__ import annotations

import functools
from typing import Any


@functools.cache
def _all_to_all():
    """``frechet`` of every curve of one batch against every curve of another, jitted once."""
    import jax

    from nsjax.analysis.frechet import frechet

    one_to_all = jax.vmap(frechet, in_axes=(None, 0, None, 0))
    return jax.jit(jax.vmap(one_to_all, in_axes=(0, None, 0, None)))


def frechet_to(xy: Any, lengths: Any, chosen_xy: Any, chosen_len: Any) -> Any:
    """``[N, K]``: the Frechet distance of each of the trajectories ``xy [N, T, 2]`` (valid
    ``lengths [N]``) to each of ``chosen_xy [K, T', 2]`` (``chosen_len [K]``)."""
    import numpy as np

    return np.asarray(
        _all_to_all()(
            np.asarray(xy, np.float32),
            np.asarray(chosen_xy, np.float32),
            np.asarray(lengths, np.int32),
            np.asarray(chosen_len, np.int32),
        ),
        dtype=np.float64,
    )


def box_share(xy: Any, lengths: Any, box: Any) -> Any:
    """``[N]``: the share of each trajectory's valid steps (``xy [N, T, 2]``, ``lengths [N]``)
    that lie in ``box = ((x0, x1), (y0, y1))`` (edges included); 0 for an empty one."""
    import numpy as np

    from nsjax.analysis.metrics import in_dead_end

    xy, lengths = np.asarray(xy, np.float64), np.asarray(lengths, int)
    inside = in_dead_end(xy, box)
    valid = np.arange(xy.shape[1])[None, :] < lengths[:, None]
    return (inside & valid).sum(axis=1) / np.maximum(lengths, 1)


def selection(run, against: str = "", against_seed: int = 0) -> dict[str, Any] | None:
    """For a loaded ``rundir.Run`` made with ``--block`` or ``--mimic``, or any run with
    ``against`` (``RUN[:POLICY,...]``, the policies of seed ``against_seed`` of an earlier
    archive run: group ``"against"``, so an unblocked or fitness-only run is measured against
    the same policies as a blocked or mimic one): ``{"groups": {group:
    the chosen source, seed, policies, slots and (where the env classifies) paths}, "per_seed":
    [{"seed", "final_paths", "best_paths", group: {"final": [P][K], "best": [P][K] Frechet
    distances, "final_in_chosen", "best_in_chosen": [P] bools or None}}], "aggregate": {group:
    {"final_min_mean", "best_min_mean": each policy's distance to its nearest chosen one,
    averaged over seeds and policies; "final_in_chosen", "best_in_chosen": how many
    policies' path is a chosen one's, or None}}}``; where the env declares a ``dead_end``,
    the share of each chosen trajectory's steps in it (``groups[g]["dead_end_share"] [K]``) and
    of each final one's (``per_seed[]["final_dead_end_share"] [P]``, its mean over seeds and
    policies in ``"final_dead_end_share"``); None for a run that chose nothing."""
    import numpy as np

    from nsjax.analysis import policy as policy_lib
    from nsjax.analysis.evaluation import read_summary

    got = chosen_trees(run, against, against_seed)
    if got is None:
        return None
    trees, info = got
    cfg, tr, summary = run.config, run.trajectories, read_summary(run)
    facts = policy_lib.run_facts(cfg)
    classify = bool(facts.outcomes)
    xy = np.asarray(tr["policy_xy"], np.float32)  # [S, P, T, 2]
    lengths = np.asarray(tr["policy_len"], np.int32)
    s_n, p_n = xy.shape[:2]
    best_xy, best_len = _best_episodes(tr, summary, s_n)
    label = lambda a, n: policy_lib.outcomes_of(facts, a, n) if classify else None
    groups, dists = {}, {}
    for group, tree in trees.items():
        c_xy, c_len = np.asarray(tree["xy"]), np.asarray(tree["len"])
        groups[group] = {**info[group], "paths": label(c_xy, c_len)}
        if facts.dead_end is not None:  # where the chosen behaviours spend their steps
            groups[group]["dead_end_share"] = box_share(c_xy, c_len, facts.dead_end).tolist()
        flat = lambda a: a.reshape((s_n * p_n,) + a.shape[2:])
        dists[group] = {
            "final": frechet_to(flat(xy), flat(lengths), c_xy, c_len).reshape(s_n, p_n, -1),
            "best": frechet_to(flat(best_xy), flat(best_len), c_xy, c_len).reshape(s_n, p_n, -1),
        }
    per_seed = [
        _seed_row(s, label(xy[s], lengths[s]), label(best_xy[s], best_len[s]), groups, dists)
        for s in range(s_n)
    ]
    count = lambda key, g: None if not classify else int(sum(sum(r[g][key]) for r in per_seed))
    aggregate = {
        g: {
            "final_min_mean": float(d["final"].min(axis=-1).mean()),
            "best_min_mean": float(d["best"].min(axis=-1).mean()),
            "final_in_chosen": count("final_in_chosen", g),
            "best_in_chosen": count("best_in_chosen", g),
            "policies": s_n * p_n,
        }
        for g, d in dists.items()
    }
    out: dict[str, Any] = {"groups": groups, "per_seed": per_seed, "aggregate": aggregate}
    if facts.dead_end is not None:
        share = box_share(xy.reshape(-1, *xy.shape[2:]), lengths.ravel(), facts.dead_end)
        share = share.reshape(s_n, p_n)
        for r, sh in zip(per_seed, share, strict=True):
            r["final_dead_end_share"] = sh.tolist()
        out["final_dead_end_share"] = float(share.mean())
    return out


def chosen_trees(run, against: str = "", against_seed: int = 0) -> tuple[dict, dict] | None:
    """The chosen policies' trajectories by group (``{group: {"xy" [K, T, 2], "len" [K]}}``,
    the run's own copy for ``"block"`` and ``"mimic"``, ``against``'s source for
    ``"against"``) and what they are (``{group: {"run", "seed", "policies", "slots"}}``);
    None when the run chose nothing and ``against`` is empty."""
    from nsjax.driver import selection as sel

    chose = sel.read_info(run.path) is not None
    if not chose and not against:
        return None
    record = sel.read(run.path) if chose else None
    trees = dict(record.trees) if record else {}
    info = dict(record.info) if record else {}
    if against:
        trees["against"], info["against"] = sel.against(run.config, against, against_seed)
        info["against"]["spec"] = against
    return trees, info


def _best_episodes(tr, summary, s_n: int) -> tuple[Any, Any]:
    """Each policy's best iteration's evaluation episode: ``(xy [S, P, T, 2], lengths [S, P])``
    (a run that recorded no best iterations: the policies' last)."""
    import numpy as np

    best_its = np.asarray(
        [
            summary.seeds[s].policy_best_iteration or list(tr["policy_iterations"])
            for s in range(s_n)
        ],
        int,
    )  # [S, P]
    seeds_idx = np.arange(s_n)[:, None]
    best_xy = np.asarray(tr["eval_xy"], np.float32)[seeds_idx, best_its]
    best_len = np.asarray(tr["eval_len"], np.int32)[seeds_idx, best_its]
    return best_xy, best_len


def _seed_row(s: int, final_paths, best_paths, groups, dists) -> dict[str, Any]:
    """Seed ``s``'s row: its policies' paths, and per group their distances to the chosen
    policies and whether each path is a chosen one's."""
    row: dict[str, Any] = {"seed": s, "final_paths": final_paths, "best_paths": best_paths}
    for group, d in dists.items():
        chosen_paths = set(groups[group]["paths"] or ()) - {"none"}
        inside = lambda paths, chosen=chosen_paths: (
            None if paths is None else [p in chosen for p in paths]
        )
        row[group] = {
            "final": d["final"][s],
            "best": d["best"][s],
            "final_in_chosen": inside(row["final_paths"]),
            "best_in_chosen": inside(row["best_paths"]),
        }
    return row


__all__ = ["box_share", "chosen_trees", "frechet_to", "selection"]
