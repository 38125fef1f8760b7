"""The novelty-term interface and the reward mix (thesis sections 6.2, 7.1 and 8.1).

``mix_rewards(r, [(s_1, w_1), ...]) = (1 - sum w_k) r + sum w_k s_k``. The thesis's modes are
weights of this one mix:

* on-policy LSTM-AE (7.1): w_lstm = 1/2 (the score already carries eps);
* between-policy archive (6.2, eq. 16): w_ae = alpha once the archive holds an AE, 0 for
  policy 0 (fitness alone);
* both (8.1): w_ae = 2 alpha / 3 and w_lstm = 1/3, so r gets (2/3)(1 - alpha):
  ``(2/3)[(1 - alpha) r + alpha r_ae] + (1/3) r_lstm``; for policy 0 (empty archive) the
  thesis's code trains on ``r/2 + r_lstm/2``, section 7's mix (w_lstm =
  ``ArchiveConfig.both_lstm_first``, ``nsjax.trainer.policy0_weights``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import jax


class NoveltyTerm(Protocol):
    """A novelty term whose own state rides in the training carry.

    Per iteration the step calls ``score`` on the rollout (before GAE), then ``update`` after
    the PPO update with the iteration's evaluation fitness (the mean return of the
    deterministic evaluation episodes). A run of several policies calls ``start_policy`` when
    a new policy starts from fresh PPO parameters.
    """

    name: str

    def init(self, key: jax.Array) -> Any:
        """The term's initial state (parameters, optimiser state, statistics)."""

    def score(
        self, state: Any, transition: Any, iteration: jax.Array
    ) -> tuple[Any, jax.Array, jax.Array, dict[str, jax.Array]]:
        """``(state, score [T, N], weight [], metrics)`` for a rollout, before the term trains
        on it; the state may carry what scoring advances (windows, running statistics)."""

    def update(
        self, state: Any, transition: Any, key: jax.Array, fitness: jax.Array
    ) -> tuple[Any, dict[str, jax.Array]]:
        """Train the term on the rollout it just scored; ``fitness []`` is the evaluation
        return of the policy that collected it."""

    def start_policy(self, old: Any, fresh: Any) -> Any:
        """The state a new policy starts with, from the last policy's and a fresh ``init``."""


def mix_rewards(
    task_reward: jax.Array, terms: Sequence[tuple[jax.Array, jax.Array | float]]
) -> jax.Array:
    """``(1 - sum w) task_reward + sum w score``; ``task_reward`` and every score ``[T, N]``."""
    total = task_reward
    for score, weight in terms:
        total = total + weight * (score - task_reward)
    return total
