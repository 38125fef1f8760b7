"""Novelty terms that rewrite the task reward before GAE (thesis sections 1.1, 6, 7 and 8).

Each term is a ``NoveltyTerm`` (``base.py``): ``init(key) -> state``, ``score(state,
transition, iteration) -> (state, score [T, N], weight, metrics)``, ``update(state, transition,
key, fitness) -> (state, metrics)``, ``start_policy(old, fresh) -> state``, ``end_policy(state,
actors, key, ctx) -> (state, metrics)`` (when ``ends_policy``), and what the driver reports and
keeps (``policy_entries``, ``saved``, ``status``). Its state rides in
``TrainState.novelty[name]``. ``mix_rewards`` is the one place the scores meet the task reward;
``modes.py`` the one place a ``--novelty`` mode becomes terms and weights.
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> its module, imported on first use: importing this package (as
#: ``nsjax.config`` does for the terms' configs, ``*_config.py``) loads no JAX
_PUBLIC = {
    "ArchiveNovelty": "nsjax.novelty.archive",
    "archive_window_mse": "nsjax.novelty.archive",
    "novelty_fn": "nsjax.novelty.archive",
    "NoveltyTerm": "nsjax.novelty.base",
    "PolicyEnd": "nsjax.novelty.base",
    "mix_rewards": "nsjax.novelty.base",
    "KNNNovelty": "nsjax.novelty.knn",
    "knn_novelty": "nsjax.novelty.knn",
    "LSTMNovelty": "nsjax.novelty.lstm",
    "lstm_novelty_score": "nsjax.novelty.lstm",
    "normalise_errors": "nsjax.novelty.lstm",
}

__all__ = list(_PUBLIC)


def __getattr__(name: str) -> Any:
    if name not in _PUBLIC:
        raise AttributeError(f"module 'nsjax.novelty' has no attribute {name!r}")
    return getattr(importlib.import_module(_PUBLIC[name]), name)
