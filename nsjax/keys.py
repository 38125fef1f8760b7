"""Every PRNG key a run uses, derived in one place (thesis Algorithm 3's seeds and policies).

A sweep's seed s has ``fold_in(key(base_seed), s)``, split into an init key and a run key
(``seed_keys``); iteration i of a policy uses ``iteration_key(run_key_p, i)``, split into the
named ``StepKeys``. The driver folds the per-seed keys with these offsets (values fixed: runs
stay bit-identical):

* policy p > 0 runs on ``fold_in(run_key, p)`` and starts from ``fold_in(init_key, p)``;
* the end of policy p (its AE) uses ``fold_in(run_key, END_POLICY_OFFSET + p)``;
* a resumed host-env run restarts its envs at iteration i with
  ``fold_in(run_key, RESTART_ENVS_OFFSET + i)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

#: the end of policy p folds the run key with END_POLICY_OFFSET + p
END_POLICY_OFFSET = 10_000
#: a resumed host-env run's fresh episodes at iteration i: RESTART_ENVS_OFFSET + i
RESTART_ENVS_OFFSET = 20_000


class StepKeys(NamedTuple):
    """The keys one iteration uses (``step_keys(iteration_key(run_key, iteration))``)."""

    reset: jax.Array  # fresh starts for the training envs whose episode ends
    rollout: jax.Array  # action noise
    update: jax.Array  # minibatch permutations
    terms: jax.Array  # the novelty terms' training
    eval: jax.Array  # the evaluation episodes' starts (``evaluate``'s key)


def iteration_key(run_key: jax.Array, iteration) -> jax.Array:
    """The key of ``iteration`` for a seed whose run key is ``run_key``."""
    return jax.random.fold_in(run_key, iteration)


def step_keys(key: jax.Array) -> StepKeys:
    """The named keys an iteration splits from its ``iteration_key``."""
    return StepKeys(*jax.random.split(key, 5))


def seed_keys(base_seed: int, seeds: int, first: int = 0) -> tuple[jax.Array, jax.Array]:
    """``(init_keys [S], run_keys [S])`` of seeds ``first .. first + S - 1``: seed s of a sweep
    with ``--seed base_seed`` uses ``fold_in(key(base_seed), s)``, so its keys do not depend on
    how many seeds run beside it, nor in which process (``--procs``)."""
    base = jax.random.key(base_seed)
    keys = jax.vmap(lambda s: jax.random.fold_in(base, s))(np.arange(first, first + seeds))
    init_keys, run_keys = jax.vmap(jax.random.split, out_axes=1)(keys)
    return init_keys, run_keys


def end_policy_fold(policy: int) -> int:
    """What the run key is folded with for the end of ``policy``."""
    return END_POLICY_OFFSET + policy


def restart_envs_fold(iteration: int) -> int:
    """What the run key is folded with for a resumed host-env run's fresh episodes."""
    return RESTART_ENVS_OFFSET + iteration
