"""A trained policy as a library object: ``load_policy(run_dir, seed, which)``.

The actor of thesis section 3.2 (``nsjax.networks.Actor``) read back from a run directory's orbax
checkpoints (``nsjax.driver.rundir``): the best-evaluated one (``which="best"``), the one
training ended with (``"final"``), or the intermediate policy saved after a given iteration (an
``int``, one of ``snapshot_iterations``), or policy ``P`` of a run of several policies
(``"policy:P"``: its final actor, as the archive kept it). ``Policy.act(obs [..., obs_dim]) ->
action [..., act_dim]`` is the deterministic action the evaluation episodes take: the Gaussian
mean, clipped to the action bounds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.facts import ACTION_HIGH, ACTION_LOW
from nsjax.driver import rundir
from nsjax.networks import Actor


class Policy(NamedTuple):
    """One seed's saved actor and its jitted deterministic action."""

    params: Any  # the actor's Flax parameters
    act: Any  # jitted obs [..., obs_dim] -> action [..., act_dim]
    seed: int
    which: str | int


def actor_module(cfg, params: Any) -> Actor:
    """The ``Actor`` of run config ``cfg`` whose parameters are ``params`` (its action size is
    read off the parameters' ``log_std``)."""
    act_dim = int(np.shape(params["params"]["log_std"])[-1])
    normalize = "obs_mean" in params["params"]  # --normalize-observations: its statistics
    return Actor(act_dim, tuple(cfg.ppo.hidden), cfg.ppo.log_std_init, normalize)


def deterministic_act(module: Actor, params: Any):
    """``obs [..., obs_dim] -> action [..., act_dim]``: the mean action, clipped (not jitted)."""

    def act(obs: jax.Array) -> jax.Array:
        mean, _ = module.apply(params, obs)
        return jnp.clip(mean, ACTION_LOW, ACTION_HIGH)

    return act


def load_actors(run_dir: str | Path, which: str | int = "best") -> Any:
    """Every seed's actor parameters of ``which``, stacked ``[S, ...]``."""
    path = Path(run_dir)
    if which == "best":
        if not (path / rundir.CHECKPOINTS / "best").exists():
            raise rundir.RunDirError(
                f"{path} has no best policy (checkpoints/best): it was written by an older "
                "nsjax; use which='final' or a snapshot iteration, or train it again"
            )
        return rundir.load_params(path, "best")
    if which == "final":
        return rundir.load_params(path, "final")["actor"]
    if isinstance(which, str) and which.startswith("policy:"):  # policy P of an archive run
        run = rundir.load(path)
        p = which.partition(":")[2]
        if not p.isdigit() or not 0 <= int(p) < run.config.policies:
            raise ValueError(
                f"which={which!r}: {path} trained {run.config.policies} policies; give "
                f"policy:0 .. policy:{run.config.policies - 1}"
            )
        if run.config.policies == 1:
            return rundir.load_params(path, "final")["actor"]
        return jax.tree.map(lambda x: x[:, int(p)], rundir.load_params(path, "policies"))
    if isinstance(which, int | np.integer) and not isinstance(which, bool):
        run = rundir.load(path)
        iters = [int(i) for i in run.trajectories["snapshot_iterations"]]
        if int(which) not in iters:
            raise rundir.RunDirError(
                f"no snapshot after iteration {which} in {path}; saved: {iters}"
            )
        snaps = rundir.load_params(path, "snapshots")
        k = iters.index(int(which))
        return jax.tree.map(lambda x: x[:, k], snaps)
    raise ValueError(
        f"which must be 'best', 'final', 'policy:P' or a snapshot iteration, got {which!r}"
    )


def load_policy(run_dir: str | Path, seed: int = 0, which: str | int = "best") -> Policy:
    """Seed ``seed``'s actor of ``which`` from a finished run directory, with a jitted
    deterministic ``act``. Raises ``nsjax.driver.rundir.RunDirError`` with a fix for a missing or
    broken run and ``ValueError`` for a bad ``seed`` or ``which``."""
    run = rundir.load(run_dir)
    if not 0 <= seed < run.config.seeds:
        raise ValueError(f"seed must be in 0..{run.config.seeds - 1}, got {seed}")
    actors = load_actors(run_dir, which)
    params = jax.tree.map(lambda x: jnp.asarray(x[seed]), actors)
    act = jax.jit(deterministic_act(actor_module(run.config, params), params))
    return Policy(params=params, act=act, seed=seed, which=which)


def run_env(cfg):
    """The env of run config ``cfg`` (``nsjax.config.make_env``), host envs in this process."""
    from nsjax import config as config_lib

    return config_lib.make_env(cfg, workers=0)


def run_facts(cfg) -> Any:
    """What the env of run config ``cfg`` declares (``envs.info``: its goal, outcome classes,
    start noise, ...), or ``envs.base.NSEnv``'s defaults (no classifier, no goal) for an env
    this process does not know."""
    from nsjax import config as config_lib

    facts = config_lib.env_info(cfg.env, cfg.backend, **config_lib.spec_options(cfg))
    if facts is None:
        from envs.base import NSEnv

        return NSEnv
    return facts


def outcomes_of(facts: Any, xy: Any, lengths: Any = None) -> list[str]:
    """The env's ``classify`` of every behaviour trajectory of ``xy [K, T, 2]`` with
    ``lengths [K]`` (``None``: all T): one of ``facts.outcomes`` or ``"none"`` each."""
    xy = np.asarray(xy)
    lengths = [None] * xy.shape[0] if lengths is None else np.asarray(lengths)
    return [facts.classify(xy[k], lengths[k]) for k in range(xy.shape[0])]


def distinct_outcomes(facts: Any, outcomes: Any) -> int:
    """How many of the env's ``outcomes`` occur among ``outcomes`` (thesis Table 12: of 2)."""
    return len({o for o in outcomes if o in facts.outcomes})
