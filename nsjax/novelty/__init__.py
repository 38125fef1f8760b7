"""Novelty terms that rewrite the task reward before GAE (thesis sections 6, 7 and 8).

Each term is an object with ``init(key) -> state``, ``score(state, transition, iteration) ->
(state, score [T, N], weight, metrics)``, ``update(state, transition, key, fitness) -> (state,
metrics)`` and ``start_policy(old, fresh) -> state``. Its state rides in
``TrainState.novelty[name]``. ``mix_rewards`` is the one place the scores meet the task reward.
"""

from nsjax.novelty.archive import ArchiveNovelty, archive_window_mse, novelty_fn
from nsjax.novelty.base import NoveltyTerm, mix_rewards
from nsjax.novelty.lstm import LSTMNovelty, lstm_novelty_score, normalise_errors

__all__ = [
    "ArchiveNovelty",
    "NoveltyTerm",
    "mix_rewards",
    "LSTMNovelty",
    "archive_window_mse",
    "lstm_novelty_score",
    "normalise_errors",
    "novelty_fn",
]
