"""The kNN novelty term's config (Lehman and Stanley 2011; the term: ``nsjax.novelty.knn``).

JAX-free, so ``nsjax.config`` (whose ``RunConfig.knn`` it is) loads no JAX; its fields are
``train.py``'s flags (``nsjax.config.add_arguments``).
"""

from __future__ import annotations

from dataclasses import dataclass

from nsjax.options import option as _f


@dataclass(frozen=True)
class KNNConfig:
    """Classic novelty search (Lehman and Stanley 2011): the mean distance of an episode's
    behaviour to its k nearest in an archive of behaviours and the rollout's other episodes
    (``nsjax.novelty.knn``)."""

    knn_k: int = _f(15, "neighbours the novelty averages over (Lehman and Stanley: 15)")
    knn_points: int = _f(
        1,
        "positions in the behaviour: 1 the episode's final (x, y) (Lehman and Stanley's maze); "
        "K > 1 the position every episode_length / K steps, the last one final",
    )
    knn_capacity: int = _f(1000, "behaviours the archive holds (the oldest replaced when full)")
    knn_add: int = _f(4, "each rollout's most novel episodes added to the archive")
    knn_ends: int = _f(
        16, "episode ends per env per rollout that are scored (later ones in a rollout score 0)"
    )
    knn_credit: str = _f(
        "episode",
        "how an episode's novelty becomes rewards: episode (every step of the episode inside "
        "the rollout gets it) or last (its last step only, a sparse reward)",
    )
    knn_weight: float = _f(0.5, "reward = (1 - w) r_task + w * score")
