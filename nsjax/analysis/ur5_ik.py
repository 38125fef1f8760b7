"""The UR5's IK configurations of a finished run (thesis Table 11).

Each snapshot's episodes (the deterministic one, and ``sampled`` with sampled actions) are re-run
on the host simulator; the final joint angles of an episode that reached the target name one of
the 8 analytic inverse-kinematics configurations (``envs.ur5_kinematics.ik_configuration``).
"""

from __future__ import annotations

from typing import Any

#: the most UR5 episodes ``ur5_ik_configurations`` steps at once (one PyBullet client each,
#: about 27 MB; Table 11's 400 snapshots x 9 episodes at once held 23 GB and met the OOM killer)
IK_LANES = 64


def ur5_ik_episodes(
    run, sampled: int = 0, actors: Any = None
) -> tuple[Any, Any, Any, dict[str, int]]:
    """UR5: every snapshot's episodes (or ``actors``', leaves ``[S, K, ...]``), ``(next_obs
    [S, K, E, T, d], success [S, K, E, T], done [S, K, E, T], simulators)``: E = 1 +
    ``sampled``, episode 0 with the mean action (the
    UR5's reset is deterministic, so this is the snapshot's reach), episodes 1.. with sampled
    actions; ``simulators`` the env's ``simulator_counts``. The episodes run in passes of at
    most ``IK_LANES`` (a ``lax.scan``), each pass's envs released for the next, so the PyBullet
    clients stay within ``IK_LANES`` whatever the run's size; each episode depends on its
    snapshot and key alone, so the passes do not change a number."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from envs.hooks import release, simulator_counts
    from nsjax import config as config_lib
    from nsjax import ppo
    from nsjax.analysis import policy as policy_lib
    from nsjax.driver import rundir
    from nsjax.rollout import gaussian_act, unroll

    cfg = run.config
    env = policy_lib.run_env(cfg)
    nets = ppo.make_networks(cfg.ppo, env.action_size)
    if actors is None:
        actors = rundir.load_params(run.path, "snapshots")  # leaves [seeds, snapshots, ...]
    length = config_lib.episode_length(cfg)
    n_eps = 1 + sampled
    scale = jnp.arange(n_eps) > 0  # [E]: episode 0 deterministic
    keys = jax.random.split(jax.random.key(cfg.seed), n_eps)
    s_count, k = jax.tree.leaves(actors)[0].shape[:2]
    n = s_count * k
    per_pass = max(1, min(IK_LANES // n_eps, n))  # snapshots per pass
    n_passes = -(-n // per_pass)
    pick = np.arange(n_passes * per_pass) % n  # the last pass padded with the first snapshots
    flat = jax.tree.map(lambda x: np.asarray(x).reshape((n,) + x.shape[2:]), actors)
    passes = jax.tree.map(lambda x: x[pick].reshape((n_passes, per_pass) + x.shape[1:]), flat)

    def episode(actor, key, noisy):
        key_reset, key_noise = jax.random.split(key)
        first = env.reset(key_reset)
        act = gaussian_act(nets, actor, noisy)
        final, tr = unroll(env, act, first, key_noise, length, reset_state=first, batched=False)
        return final, (tr.next_obs, tr.success, tr.done)

    def one_pass(carry, chunk):  # chunk: leaves [per_pass, ...]
        eps = jax.vmap(lambda a: jax.vmap(episode, (None, 0, 0))(a, keys, scale))
        final, out = eps(chunk)
        release(env, final)  # episodes that restarted are mid-episode: free them for the next
        return carry, out

    try:
        _, got = jax.jit(lambda p: jax.lax.scan(one_pass, None, p))(passes)
        obs, success, done = jax.device_get(got)  # [P, per_pass, E, T, ...]
        counts = simulator_counts(env) or {}
    finally:
        env.close()
    unpad = lambda x: x.reshape((n_passes * per_pass,) + x.shape[2:])[:n]
    obs, success, done = (
        unpad(x).reshape((s_count, k) + x.shape[2:]) for x in (obs, success, done)
    )
    return obs, success, done, counts


#: the models the thesis's code saved of each policy (``checkpoints/models``), Table 11's count
MODELS = ("best", "fastest", "last")


def ur5_ik_configurations(run, sampled: int = 0) -> tuple[Any, dict[str, int], Any]:
    """UR5: ``[seeds, snapshots, 1 + sampled]`` IK configurations (0..7; -1 where the episode
    did not reach the target) of the joint angles on the step each snapshot's episode
    (``ur5_ik_episodes``) reached the target, the simulators used, and, for a run that saved
    ``checkpoints/models``, the same of each policy's saved models' deterministic episodes,
    ``[seeds, policies, len(MODELS)]`` (-1 also where a model was never saved: a policy that
    never reached the goal has no fastest or last), else None. One pass runs both."""
    import jax
    import numpy as np

    from nsjax.analysis import policy as policy_lib
    from nsjax.analysis.evaluation import read_summary
    from nsjax.driver import rundir

    facts = policy_lib.run_facts(run.config)  # the env's configuration(obs) (the UR5's IK)
    actors = rundir.load_params(run.path, "snapshots")  # leaves [S, K, ...]
    k_snap = jax.tree.leaves(actors)[0].shape[1]
    has_models = (run.path / rundir.CHECKPOINTS / "models").exists()
    if has_models:  # each policy's best, fastest and last goal-reaching: [S, P * 3, ...]
        m = rundir.load_params(run.path, "models")
        stacked = jax.tree.map(lambda *x: np.stack(x, axis=2), *(m[n] for n in MODELS))
        flat = jax.tree.map(lambda x: x.reshape(x.shape[:1] + (-1,) + x.shape[3:]), stacked)
        actors = jax.tree.map(lambda a, b: np.concatenate([a, b], axis=1), actors, flat)
    obs, success, done, counts = ur5_ik_episodes(run, sampled, actors)
    out = np.full(obs.shape[:3], -1, np.int32)
    for idx in np.ndindex(*obs.shape[:3]):
        end = int(np.argmax(done[idx] > 0))  # the first episode's last step
        if success[idx][end] > 0:
            out[idx] = facts.configuration(obs[idx][end])
    if not has_models:
        return out, counts, None
    n_s, n_p = out.shape[0], run.config.policies
    models = out[:, k_snap:, 0].reshape(n_s, n_p, len(MODELS))
    summ = read_summary(run).seeds
    for s in range(n_s):
        its = (
            summ[s].policy_best_iteration,
            summ[s].policy_fastest_goal_iteration,
            summ[s].policy_last_goal_iteration,
        )
        for j, it in enumerate(its):
            for pol in range(n_p):
                if not it or it[pol] < 0:  # never saved: its zeros are no model
                    models[s, pol, j] = -1
    return out[:, :k_snap], counts, models
