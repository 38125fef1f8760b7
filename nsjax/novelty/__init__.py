"""Novelty terms that rewrite the task reward before GAE (thesis sections 6, 7 and 8).

Each term is an object with ``init(key) -> state``, ``score(state, transition, iteration) ->
(score [T, N], weight, metrics)`` and ``update(state, transition, key) -> (state, metrics)``.
Its state rides in ``TrainState.novelty[name]``. ``mix_rewards`` is the one place the
scores meet the task reward.
"""

from nsjax.novelty.base import NoveltyTerm, mix_rewards
from nsjax.novelty.lstm import LSTMNovelty, lstm_novelty_score, normalise_errors

__all__ = ["NoveltyTerm", "mix_rewards", "LSTMNovelty", "lstm_novelty_score", "normalise_errors"]
