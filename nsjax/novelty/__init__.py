"""Novelty terms that rewrite the task reward before GAE (thesis sections 1.1, 6, 7 and 8).

Each term is a ``NoveltyTerm`` (``base.py``): ``init(key) -> state``, ``score(state,
transition, iteration) -> (state, score [T, N], weight, metrics)``, ``update(state, transition,
key, fitness) -> (state, metrics)``, ``start_policy(old, fresh) -> state``, ``end_policy(state,
actors, key, ctx) -> (state, metrics)`` (when ``ends_policy``), and what the driver reports and
keeps (``policy_entries``, ``saved``, ``status``). Its state rides in
``TrainState.novelty[name]``. ``mix_rewards`` is the one place the scores meet the task reward;
``modes.py`` the one place a ``--novelty`` mode becomes terms and weights.
"""

from nsjax.novelty.archive import ArchiveNovelty, archive_window_mse, novelty_fn
from nsjax.novelty.base import NoveltyTerm, PolicyEnd, mix_rewards
from nsjax.novelty.knn import KNNNovelty, knn_novelty
from nsjax.novelty.lstm import LSTMNovelty, lstm_novelty_score, normalise_errors

__all__ = [
    "ArchiveNovelty",
    "KNNNovelty",
    "NoveltyTerm",
    "PolicyEnd",
    "knn_novelty",
    "mix_rewards",
    "LSTMNovelty",
    "archive_window_mse",
    "lstm_novelty_score",
    "normalise_errors",
    "novelty_fn",
]
