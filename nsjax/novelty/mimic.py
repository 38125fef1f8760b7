"""Mimicry: reward behaving like a chosen archived policy (thesis section 9.3).

The thesis's last section proposes inverting one archived linear AE's score, so that a policy
is rewarded for the windows the AE reconstructs well: those like the windows of the policy it
learned from. (The thesis's own env wrapper has a ``mimic`` flag that negates the novelty
reward, never used in its results, and broken by a trailing comma that makes it a tuple.)
Here, for every step whose window of the env's latest W states is full (the archive's
``sliding_windows``: a window never spans two episodes, nor the seam between rollouts),

    x = the chosen AE's mean-squared reconstruction error of the window,
    r_mimic = -f_n(x) = 1 - 2 / (1 + exp(-(x - mu) / (sigma + 1e-8)))   (eq. 15, inverted)

with mu and sigma the mean and standard deviation of every x seen so far (0 and 1 before the
first rollout; refreshed at the end of each rollout), as the archive keeps them. r_mimic is in
(-1, 1), positive for a window reconstructed better than the policy's average so far; steps
whose window is not full score 0. The reward is ``(1 - w) r + w r_mimic`` through
``nsjax.novelty.mix_rewards``, ``w = SelectionConfig.mimic_weight`` (``--mimic-weight``).

``--novelty mimic --mimic RUN:POLICY`` is a mode of its own, of one policy (the choice
docs/SELECTION.md explains): mimicry does not mix with an archive that pushes the policy away,
nor with the LSTM-AE's on-policy novelty. The AE is read from the earlier run and copied into
the new one by ``nsjax.driver.selection``; it rides in the term's state and never trains.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from nsjax.config import RunConfig
from nsjax.novelty.archive import (
    chunked_window_mse,
    fits,
    make_module,
    mu_sigma,
    novelty_fn,
    resolve_precision,
    rollout_windows,
    running_stats,
)
from nsjax.novelty.base import NoveltyTerm
from nsjax.rollout import Transition


def mimic_score(x: jax.Array, mu: jax.Array | float, sigma: jax.Array | float) -> jax.Array:
    """``-f_n(x)`` of eq. 15, elementwise: 0 at the mean error, ``-0.462`` one sigma above it,
    ``+0.462`` one sigma below, in (-1, 1)."""
    return -novelty_fn(x, mu, sigma)


@flax.struct.dataclass
class MimicState:
    """The mimic term's state: the chosen AE, the windows, mu/sigma's statistics."""

    params: Any  # the chosen linear AE's parameters (fixed)
    buffer: jax.Array  # [window, n_envs, obs_dim] each env's latest states
    filled: jax.Array  # [n_envs] int32: how many of them are of the env's running episode
    stats: jax.Array  # [3] (count, mean, M2) of the x seen so far


class MimicNovelty(NoveltyTerm):
    """The mimicry term (``nsjax.novelty.NoveltyTerm``): weight ``mimic_weight`` from the first
    rollout on; ``params`` the chosen AE (``nsjax.novelty.chosen.Chosen.mimic``) of windows of
    ``cfg.archive.window`` states of the ``--archive-channels`` (all when none) of
    ``obs_size``."""

    name = "mimic"

    def __init__(self, cfg: RunConfig, obs_size: int, params: Any):
        arch = cfg.archive
        self.channels = tuple(arch.archive_channels)
        self.obs_size = len(self.channels) or obs_size
        self.window = arch.window
        self.n_envs = cfg.n_envs
        self.weight = float(cfg.selection.mimic_weight)
        self.module = make_module(arch.window * self.obs_size, arch.archive_hidden)
        self.precision = resolve_precision(arch.archive_precision)
        want = jax.eval_shape(
            self.module.init, jax.random.key(0), jnp.zeros((1, self.module.features))
        )
        if not fits(params, want):
            raise ValueError(
                "the --mimic AE does not fit this run (another --window, --archive-channels or "
                "--archive-hidden): train with the source run's"
            )
        self.params = jax.tree.map(lambda a: np.asarray(a, np.float32), params)

    def init(self, key: jax.Array) -> MimicState:
        del key
        return MimicState(
            params=jax.tree.map(jnp.asarray, self.params),
            buffer=jnp.zeros((self.window, self.n_envs, self.obs_size), jnp.float32),
            filled=jnp.zeros((self.n_envs,), jnp.int32),
            stats=jnp.zeros((3,), jnp.float32),
        )

    def score(
        self, state: MimicState, tr: Transition, iteration: jax.Array
    ) -> tuple[MimicState, jax.Array, jax.Array, dict[str, jax.Array]]:
        """``r_mimic [T, N]`` of the rollout ``tr`` (module docstring), weight ``mimic_weight``."""
        del iteration
        flat, valid, buffer, filled = rollout_windows(state.buffer, state.filled, tr, self.channels)
        t_len, n = valid.shape
        x = chunked_window_mse(self.module, state.params, flat, self.precision)
        x = jnp.where(valid, x.reshape(t_len, n), 0.0)
        mu, sigma = mu_sigma(state.stats)
        score = jnp.where(valid, mimic_score(x, mu, sigma), 0.0)
        n_valid = jnp.maximum(valid.sum(), 1)
        metrics = {
            "mimic_score_mean": score.sum() / n_valid,
            "mimic_mse_mean": x.sum() / n_valid,
            "mimic_mu": mu,
            "mimic_sigma": sigma,
        }
        stats = running_stats(state.stats, x, valid)
        new = state.replace(buffer=buffer, filled=filled, stats=stats)
        return new, score, jnp.float32(self.weight), metrics

    def status(self, metrics: dict[str, np.ndarray]) -> dict[str, str]:
        return {"mimic_mse": f"{np.mean(metrics['mimic_mse_mean']):.3g}"}


__all__ = ["MimicNovelty", "MimicState", "mimic_score"]
