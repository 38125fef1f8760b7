"""The novelty-term interface and the reward mix (thesis sections 6.2, 7.1 and 8.1).

``mix_rewards(r, [(s_1, w_1), ...]) = (1 - sum w_k) r + sum w_k s_k``. The thesis's modes are
weights of this one mix (``nsjax.novelty.modes`` maps each mode to its terms and weights):

* on-policy LSTM-AE (7.1): w_lstm = 1/2 (the score already carries eps);
* between-policy archive (6.2, eq. 16): w_ae = alpha once the archive holds an AE, 0 for
  policy 0 (fitness alone);
* both (8.1): w_ae = 2 alpha / 3 and w_lstm = 1/3, so r gets (2/3)(1 - alpha):
  ``(2/3)[(1 - alpha) r + alpha r_ae] + (1/3) r_lstm``; for policy 0 (empty archive) the
  thesis's code trains on ``r/2 + r_lstm/2``, section 7's mix (the LSTM term's weight rides in
  its state: ``ArchiveConfig.both_lstm_first`` at init, 1/3 from the next ``start_policy``);
* kNN novelty (Lehman and Stanley): w_knn = ``KNNConfig.knn_weight``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import jax
import numpy as np


class PolicyEnd(NamedTuple):
    """What a term's end-of-policy work may use besides its state, the actors and a key."""

    env: Any  # the training env (an ``envs.make`` env)
    nets: Any  # ``nsjax.ppo.Networks``: the actor that the stacked actors' parameters fit
    episode_length: int  # the env's time limit
    #: at most this many envs stepped at a time when collecting (None: all at once); host envs
    #: collect in passes so no more simulators live than training and evaluation use
    lanes: int | None = None


class NoveltyTerm:
    """A novelty term whose own state rides in the training carry (``TrainState.novelty[name]``).

    Per iteration the step calls ``score`` on the rollout (before GAE), then ``update`` after
    the PPO update with the iteration's evaluation fitness (the mean return of the
    deterministic evaluation episodes). A run of several policies calls ``end_policy`` after
    each policy but the last (only for terms with ``ends_policy``) and ``start_policy`` when a
    new policy starts from fresh PPO parameters. The driver asks the term what to report and
    keep: ``policy_entries`` (summary.json's ``policy_info``), ``saved`` (the run directory's
    arrays) and ``status`` (the progress line). The trainer and the driver know a term only
    through these methods; the defaults here are "nothing to do".
    """

    name: str = ""
    #: whether ``end_policy`` does work (the driver compiles and runs it only then)
    ends_policy: bool = False

    def init(self, key: jax.Array) -> Any:
        """The term's initial state (parameters, optimiser state, statistics)."""
        raise NotImplementedError

    def score(
        self, state: Any, transition: Any, iteration: jax.Array
    ) -> tuple[Any, jax.Array, jax.Array, dict[str, jax.Array]]:
        """``(state, score [T, N], weight [], metrics)`` for a rollout, before the term trains
        on it; the state may carry what scoring advances (windows, running statistics)."""
        raise NotImplementedError

    def score_evaluation(
        self, state: Any, evaluation: Any, fitness: jax.Array
    ) -> tuple[Any, jax.Array, dict[str, jax.Array]]:
        """The iteration's deterministic evaluation episodes (``Transition [L, E, ...]``)
        before ``update``: ``(state, fitness, metrics)``, where the term may fold the
        episodes into its state and replace the fitness ``[]`` (the mean task return) that
        ``update`` gets (the archive's ``--alpha-fitness mixed``)."""
        del evaluation
        return state, fitness, {}

    def update(
        self, state: Any, transition: Any, key: jax.Array, fitness: jax.Array
    ) -> tuple[Any, dict[str, jax.Array]]:
        """Train the term on the rollout it just scored; ``fitness []`` is the evaluation
        return of the policy that collected it."""
        del transition, key, fitness
        return state, {}

    def start_policy(self, old: Any, fresh: Any) -> Any:
        """The state a new policy starts with, from the last policy's and a fresh ``init``."""
        del old
        return fresh

    def end_policy(
        self, state: Any, actors: Any, key: jax.Array, ctx: PolicyEnd
    ) -> tuple[Any, dict[str, jax.Array]]:
        """After a policy (``actors``: its last actors, leaves ``[A, ...]``): the term's
        between-policy work, e.g. an AE added to an archive. Returns ``(state, metrics)``."""
        del actors, key, ctx
        return state, {}

    def policy_entries(self, metrics: dict[str, np.ndarray], seconds: float) -> dict[str, Any]:
        """summary.json's entries for a finished policy from ``end_policy``'s fetched
        ``metrics`` (leaves ``[S, ...]``) and the seconds the end of the policy took."""
        del metrics, seconds
        return {}

    def saved(self, state: Any) -> dict[str, Any]:
        """``{name: tree}``: the arrays of the final (fetched, ``[S, ...]``) state the run
        directory keeps (``rundir.save_params(run, name, tree)``)."""
        del state
        return {}

    def status(self, metrics: dict[str, np.ndarray]) -> dict[str, str]:
        """Progress-line entries from a chunk's last metrics (leaves ``[S]``)."""
        del metrics
        return {}


def mix_rewards(
    task_reward: jax.Array, terms: Sequence[tuple[jax.Array, jax.Array | float]]
) -> jax.Array:
    """``(1 - sum w) task_reward + sum w score``; ``task_reward`` and every score ``[T, N]``."""
    total = task_reward
    for score, weight in terms:
        total = total + weight * (score - task_reward)
    return total
