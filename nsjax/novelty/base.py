"""The novelty-term interface and the reward mix (thesis sections 6.2, 7.1 and 8.1).

``mix_rewards(r, [(s_1, w_1), ...]) = (1 - sum w_k) r + sum w_k s_k``. The thesis's modes are
weights of this one mix:

* on-policy LSTM-AE (7.1): w_lstm = 1/2 (the score already carries eps);
* between-policy archive (6.2): w_ae = alpha;
* both (8.1): w_ae = 2 alpha / 3 and w_lstm = 1/3, so r gets (2/3)(1 - alpha).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import jax


class NoveltyTerm(Protocol):
    """A novelty term whose own state rides in the training carry."""

    name: str

    def init(self, key: jax.Array) -> Any:
        """The term's initial state (parameters, optimiser state, statistics)."""

    def score(
        self, state: Any, transition: Any, iteration: jax.Array
    ) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        """``(score [T, N], weight [], metrics)`` for a rollout, before the term trains on it."""

    def update(
        self, state: Any, transition: Any, key: jax.Array
    ) -> tuple[Any, dict[str, jax.Array]]:
        """Train the term on the rollout it just scored."""


def mix_rewards(
    task_reward: jax.Array, terms: Sequence[tuple[jax.Array, jax.Array | float]]
) -> jax.Array:
    """``(1 - sum w) task_reward + sum w score``; ``task_reward`` and every score ``[T, N]``."""
    total = task_reward
    for score, weight in terms:
        total = total + weight * (score - task_reward)
    return total
