"""Diagnostics of a finished archive run: what the archive says at the Deceptive Maze's dead end.

Thesis section 8.2 explains the deceptive maze's failures by the archive (eq. 15): a policy that
stops at the dead end scores as novel as one that moves on. ``dead_end`` re-runs each policy's
deterministic episode and scores its windows with the archive of the policies before it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def dead_end(run, result: dict[str, Any]) -> None:
    """The archive's view of the dead end (a diagnostic, issue 20), added to ``result`` as
    ``dead_end`` rows: for each seed and each policy p >= 1, its final actor's deterministic
    episode is re-run and cut into its windows (every step whose W latest states are of the
    episode); those whose W positions all lie in the dead end (the env's ``dead_end``) are
    scored against the archive policy p trained with (AEs 0 .. p - 1; after a ``--block`` run's
    B blocked AEs, 0 .. B + p - 1, and policy 0 too): the lowest MSE x, its
    position (x, y) and velocity (vx, vy) parts (``archive.channel_errors``), and eq. 15's
    score of x with the mu and sigma of the policy's last rollout (metrics ``ae_mu``,
    ``ae_sigma``; pooled over envs), beside the score x_position alone would get (as if the
    velocities were reconstructed perfectly) and the mean score of the episode's other
    windows."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from nsjax.analysis import policy as policy_lib
    from nsjax.driver import rundir, selection
    from nsjax.novelty.archive import SAVED

    cfg = run.config
    facts = policy_lib.run_facts(cfg)
    has_archive = (Path(run.path) / rundir.CHECKPOINTS / SAVED).is_dir()
    blocked = selection.blocked_count(run.path)  # --block: slots 0 .. B - 1, from policy 0 on
    if facts.dead_end is None or not has_archive or cfg.policies + (blocked > 0) < 2:
        raise rundir.RunDirError(
            f"--dead-end takes a run with an archive (--novelty ae or both, --policies 2 or "
            f"more) of an env with a dead end (the Deceptive Maze); {run.path} is {cfg.env} / "
            f"{cfg.novelty} with {cfg.policies} policies"
        )
    archive = rundir.load_params(run.path, SAVED)
    if cfg.policies > 1:
        finals = rundir.load_params(run.path, "policies")
    else:  # a one-policy --block run: its final actor, as policy 0 of [S, 1, ...]
        finals = jax.tree.map(lambda x: x[:, None], rundir.load_params(run.path, "final")["actor"])
    score = _make_score(cfg)
    mu_all, sigma_all = run.metric("ae_mu"), run.metric("ae_sigma")
    rows = []
    for s in range(cfg.seeds):
        params = jax.tree.map(lambda x, s=s: x[s], archive["params"])
        for p in range(0 if blocked else 1, cfg.policies):
            actor = jax.tree.map(lambda x, s=s, p=p: x[s, p], finals)
            count = jnp.int32(blocked + p)
            scored = [np.asarray(a) for a in score(actor, params, count)]
            last = (p + 1) * cfg.iterations - 1
            mu, sigma = float(mu_all[s, last]), float(sigma_all[s, last])
            rows.append({"seed": s, "policy": p, **_row(facts, *scored, mu, sigma)})
    result["dead_end"] = rows


def _make_score(cfg) -> Any:
    """``score(actor, archive params, AE count) -> (windows [T, W, D], valid [T], x [T],
    parts [2, T])`` (jitted): the actor's deterministic episode cut into its windows (all
    channels, for the dead-end test), which of them are whole windows of the first episode,
    each window's lowest MSE x over the archive's first ``count`` AEs and its position and
    velocity parts."""
    import jax
    import jax.numpy as jnp

    from nsjax import config as config_lib
    from nsjax import ppo
    from nsjax.analysis import policy as policy_lib
    from nsjax.novelty import archive as ar
    from nsjax.rollout import first_episode, rollout

    env = policy_lib.run_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    length = config_lib.episode_length(cfg)
    w, d = cfg.archive.window, env.observation_size
    kept = tuple(cfg.archive.archive_channels) or tuple(range(d))  # the AE's channels
    module = ar.make_module(w * len(kept), cfg.archive.archive_hidden)
    # position (x, y) and velocity (vx, vy) as indices into the kept channels; a group the
    # archive does not see (--archive-channels 0 1: the velocities) contributes 0
    groups = [tuple(i for i, c in enumerate(kept) if c in g) for g in ((0, 1), (2, 3))]
    key = jax.random.key(0)

    def windows_of(states, done):
        return ar.sliding_windows(
            jnp.zeros((w, 1, states.shape[-1])), jnp.zeros((1,), jnp.int32), states, done
        )[:2]

    @jax.jit
    def score(actor, params, count):
        start = jax.vmap(env.reset)(jax.random.split(key, 1))
        _, tr = rollout(env, nets, ppo.Params(actor, None), start, start, key, length, True)
        full, valid = windows_of(tr.next_obs, tr.done)  # all channels: the dead-end test
        seen, _ = windows_of(ar.select_channels(tr.next_obs, kept), tr.done)
        valid = valid[:, 0] & (first_episode(tr.done)[:, 0] > 0)
        x, seen_parts, _ = ar.channel_errors(
            module, params, count, seen[:, 0], [g for g in groups if g]
        )
        it = iter(seen_parts)
        parts = jnp.stack([next(it) if g else jnp.zeros_like(x) for g in groups])
        return full[:, 0].reshape(length, w, d), valid, x, parts

    return score


def _row(facts: Any, win, valid, x, parts, mu: float, sigma: float) -> dict[str, Any]:
    """One policy's dead-end row from its scored windows (NumPy) and its last rollout's mu and
    sigma: the means over the windows in the dead end, eq. 15's scores."""
    import numpy as np

    from nsjax.analysis import metrics
    from nsjax.novelty import archive as ar

    at = valid & metrics.in_dead_end(win[..., :2], facts.dead_end).all(axis=1)
    f_n = lambda v: np.asarray(ar.novelty_fn(v, mu, sigma))  # eq. 15
    mean = lambda v, m: float(v[m].mean()) if m.any() else None
    return {
        "windows": int(valid.sum()),
        "dead_end_windows": int(at.sum()),
        "x": mean(x, at),
        "x_position": mean(parts[0], at),
        "x_velocity": mean(parts[1], at),
        "mu": mu,
        "sigma": sigma,
        "score": mean(f_n(x), at),
        "score_position_only": mean(f_n(parts[0]), at),
        "score_elsewhere": mean(f_n(x), valid & ~at),
    }
