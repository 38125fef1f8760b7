"""Classic novelty search: kNN novelty of a hand-designed behaviour (thesis section 1.1, eq. 1;
Lehman and Stanley 2011), the baseline the thesis's learned behaviour metrics argue against.

The behaviour of an episode is its final (x, y) (``knn_points = 1``, Lehman and Stanley's
maze) or K positions sampled every ``episode_length / K`` steps, the last one final
(``knn_points = K``; an episode that ends early repeats its final position). Its novelty is

    rho(x) = (1 / k) sum_{i=1..k} dist(x, mu_i)                       (thesis eq. 1)

over the k nearest behaviours among the archive and the rollout's other ended episodes (the
"current generation"); fewer than k neighbours: the mean over those there are. After scoring,
the rollout's ``knn_add`` most novel episodes join the archive (a fixed-capacity ring of
``knn_capacity`` behaviours, masked by its count; the oldest are replaced once it is full), so
nothing changes shape inside the jitted step.

From episode novelty to per-step rewards. ``rho`` is normalised over the rollout's scored
episodes as the LSTM term normalises its errors, ``n = 2 rho / max(rho) - 1`` in [-1, 1], so
the score is on the scale of the per-step task reward. Then ``knn_credit``:

* ``"episode"`` (default): every step of the episode inside this rollout gets ``n``. An
  episode's return is then ``n`` times its (discounted) length: PPO sees the episode's novelty
  as its fitness, as novelty search's genomes do, and no step is too far from the reward for
  gamma = 0.99 to reach it (the maze's episodes are 512 to 1024 steps).
* ``"last"``: only the episode's last step gets ``n``, a sparse reward (with gamma = 0.99 it
  reaches back about 100 steps).

Steps of an episode that has not ended by the rollout's end score 0 (its novelty is not known
yet). With the default episode length equal to the rollout, episodes and rollouts line up and
every step is scored; only episodes that end early (the Deceptive Maze's goal) shift them.
Per env, the first ``knn_ends`` episode ends of a rollout are scored; later ones score 0
(``knn_ends_dropped`` counts them). The reward is ``(1 - w) r + w n`` through ``mix_rewards``.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from nsjax.novelty.base import NoveltyTerm
from nsjax.novelty.knn_config import KNNConfig
from nsjax.rollout import Transition

CREDIT = ("episode", "last")


def knn_novelty(
    queries: jax.Array,
    query_mask: jax.Array,
    archive: jax.Array,
    archive_mask: jax.Array,
    k: int,
) -> jax.Array:
    """Thesis eq. 1 for each query: the mean Euclidean distance to its ``k`` nearest among the
    valid archive entries and the other valid queries.

    ``queries [Q, D]`` with ``query_mask [Q]``, ``archive [C, D]`` with ``archive_mask [C]``.
    A query is never its own neighbour; with fewer than ``k`` neighbours the mean is over
    those there are (0 with none). Returns ``[Q]`` (invalid queries get a value too: ignore
    it). Jit with ``k`` static.
    """
    refs = jnp.concatenate([archive, queries], axis=0)  # [C + Q, D]
    ref_ok = jnp.concatenate([archive_mask, query_mask], axis=0)
    d = jnp.sqrt(jnp.sum((queries[:, None, :] - refs[None, :, :]) ** 2, axis=-1))  # [Q, C + Q]
    n_q, n_c = queries.shape[0], archive.shape[0]
    self_ = jnp.arange(n_c + n_q)[None, :] == (n_c + jnp.arange(n_q))[:, None]
    ok = ref_ok[None, :] & ~self_
    k = min(k, n_c + n_q)
    neg, _ = jax.lax.top_k(jnp.where(ok, -d, -jnp.inf), k)  # the k smallest distances
    near = -neg  # [Q, k], inf where there are fewer than k neighbours
    found = jnp.isfinite(near)
    n = found.sum(axis=-1)
    return jnp.where(n > 0, jnp.sum(jnp.where(found, near, 0.0), axis=-1) / jnp.maximum(n, 1), 0.0)


def sample_thresholds(episode_length: int, points: int) -> np.ndarray:
    """``[K]`` the episode steps (1-based) whose position fills each behaviour slot:
    ``ceil((j + 1) L / K)``, the last one ``L``."""
    return np.ceil(np.arange(1, points + 1) * episode_length / points).astype(np.int32)


def episode_behaviours(
    points: jax.Array, steps: jax.Array, xy: jax.Array, done: jax.Array, thresholds: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The behaviour each step would end its episode with.

    ``points [N, K, 2]``: the running episodes' behaviour so far; ``steps [N]``: their steps
    done; ``xy [T, N, 2]``: positions after each step; ``done [T, N]``; ``thresholds [K]``.
    Slot j holds the position at step ``thresholds[j]`` of the episode, or the latest one
    before it (every step writes the slots whose threshold is not yet passed). Returns
    ``(behaviour [T, N, K * 2], points, steps)``: the behaviour after each step and the running
    episodes' carry into the next rollout.
    """

    def body(carry, inp):
        pts, n = carry
        p, dn = inp
        n = n + 1
        write = n[:, None] <= thresholds[None, :]  # [N, K]
        pts = jnp.where(write[..., None], p[:, None, :], pts)
        out = pts.reshape(pts.shape[0], -1)
        return (pts, jnp.where(dn > 0, 0, n)), out

    (points, steps), behaviour = jax.lax.scan(body, (points, steps), (xy, done))
    return behaviour, points, steps


@flax.struct.dataclass
class KNNState:
    """The kNN term's state: the behaviour archive and the running episodes' behaviours."""

    archive: jax.Array  # [capacity, K * 2] behaviours, a ring filled in order
    added: jax.Array  # [] int32 behaviours ever added (slots < min(added, capacity) filled)
    points: jax.Array  # [n_envs, K, 2] each running episode's behaviour so far
    steps: jax.Array  # [n_envs] int32 steps done in each env's running episode

    def mask(self) -> jax.Array:
        """``[capacity]`` bool: the filled slots."""
        capacity = self.archive.shape[0]
        return jnp.arange(capacity) < jnp.minimum(self.added, capacity)


class KNNNovelty(NoveltyTerm):
    """Lehman and Stanley's kNN novelty of the episodes' behaviours (``NoveltyTerm``)."""

    name = "knn"

    def __init__(self, cfg: KNNConfig, n_envs: int, episode_length: int):
        self.cfg = cfg
        self.n_envs = n_envs
        self.thresholds = sample_thresholds(episode_length, cfg.knn_points)

    def init(self, key: jax.Array) -> KNNState:
        del key
        k = self.cfg.knn_points
        return KNNState(
            archive=jnp.zeros((self.cfg.knn_capacity, 2 * k), jnp.float32),
            added=jnp.int32(0),
            points=jnp.zeros((self.n_envs, k, 2), jnp.float32),
            steps=jnp.zeros((self.n_envs,), jnp.int32),
        )

    def score(
        self, state: KNNState, tr: Transition, iteration: jax.Array
    ) -> tuple[KNNState, jax.Array, jax.Array, dict[str, jax.Array]]:
        del iteration
        cfg = self.cfg
        t_len, n_envs = tr.done.shape
        behaviour, points, steps = episode_behaviours(
            state.points, state.steps, tr.xy, tr.done, self.thresholds
        )
        # the first knn_ends episode ends of each env: queries [E, N]
        ended = tr.done > 0
        n_ends = ended.sum(axis=0)  # [N]
        e = min(cfg.knn_ends, t_len)
        end_t = jax.vmap(lambda c: jnp.nonzero(c, size=e, fill_value=0)[0], 1, 1)(ended)  # [E, N]
        q_ok = jnp.arange(e)[:, None] < n_ends[None, :]  # [E, N]
        env_i = jnp.broadcast_to(jnp.arange(n_envs)[None, :], (e, n_envs))
        queries = behaviour[end_t, env_i]  # [E, N, D]
        rho = knn_novelty(
            queries.reshape(e * n_envs, -1),
            q_ok.reshape(-1),
            state.archive,
            state.mask(),
            cfg.knn_k,
        ).reshape(e, n_envs)
        rho = jnp.where(q_ok, rho, 0.0)
        n_scored = q_ok.sum()
        norm = jnp.clip(2.0 * rho / (jnp.max(rho) + 1e-12) - 1.0, -1.0, 1.0)  # [E, N]
        norm = jnp.where(q_ok, norm, 0.0)

        # episode j of env i covers steps (end_t[j - 1, i], end_t[j, i]] of the rollout
        t = jnp.arange(t_len)[:, None]  # [T, 1]
        seg = jnp.sum((t[None] > end_t[:, None, :]) & q_ok[:, None, :], axis=0)  # [T, N]
        seg_ok = seg < jnp.minimum(n_ends, e)[None, :]  # the step's episode ends and is scored
        per_step = jnp.take_along_axis(norm, jnp.minimum(seg, e - 1), axis=0)  # [T, N]
        if cfg.knn_credit == "last":
            score = jnp.where(ended & seg_ok, per_step, 0.0)
        else:
            score = jnp.where(seg_ok, per_step, 0.0)

        # the rollout's most novel episodes join the archive (a ring of fixed capacity)
        capacity = state.archive.shape[0]
        archive, added = state.archive, state.added
        n_add = min(cfg.knn_add, e * n_envs, capacity)
        if n_add > 0:
            _, pick = jax.lax.top_k(jnp.where(q_ok, rho, -jnp.inf).reshape(-1), n_add)
            take = jnp.arange(n_add) < jnp.minimum(n_scored, n_add)
            slot = jnp.where(take, (added + jnp.arange(n_add)) % capacity, capacity)
            new_b = queries.reshape(e * n_envs, -1)[pick]
            archive = archive.at[slot].set(new_b, mode="drop")
            added = added + take.sum().astype(jnp.int32)

        metrics = {
            "knn_novelty_mean": rho.sum() / jnp.maximum(n_scored, 1),
            "knn_novelty_max": jnp.max(rho),
            "knn_episodes": n_scored.astype(jnp.float32),
            "knn_ends_dropped": (n_ends.sum() - n_scored).astype(jnp.float32),
            "knn_archive_size": jnp.minimum(state.added, capacity).astype(jnp.float32),
        }
        new = state.replace(archive=archive, added=added, points=points, steps=steps)
        return new, score, jnp.float32(cfg.knn_weight), metrics

    def start_policy(self, old: KNNState, fresh: KNNState) -> KNNState:
        """A new policy keeps the archive; its episodes start again."""
        return fresh.replace(archive=old.archive, added=old.added)

    def saved(self, state: KNNState) -> dict[str, Any]:
        """The behaviour archive: ``checkpoints/knn_archive`` (behaviours ``[S, C, K * 2]``,
        added ``[S]``)."""
        return {"knn_archive": {"behaviours": state.archive, "added": state.added}}

    def status(self, metrics: dict[str, np.ndarray]) -> dict[str, str]:
        return {"archive": f"{np.mean(metrics['knn_archive_size']):.0f}"}


def checks(cfg: Any) -> list[tuple[bool, str]]:
    """The kNN term's config checks (``nsjax.novelty.modes``)."""
    k = cfg.knn
    return [
        (k.knn_k >= 1, f"--knn-k must be at least 1, got {k.knn_k}"),
        (k.knn_points >= 1, f"--knn-points must be at least 1, got {k.knn_points}"),
        (k.knn_capacity >= 1, f"--knn-capacity must be at least 1, got {k.knn_capacity}"),
        (k.knn_add >= 0, f"--knn-add must be 0 or more, got {k.knn_add}"),
        (k.knn_ends >= 1, f"--knn-ends must be at least 1, got {k.knn_ends}"),
        (k.knn_credit in CREDIT, f"--knn-credit must be one of {', '.join(CREDIT)}"),
        (0.0 <= k.knn_weight <= 1.0, "--knn-weight must be in [0, 1]"),
    ]
