"""The discrete Frechet distance between trajectories (thesis section 5, Algorithm 2).

The thesis measures how different two behaviour trajectories are with the discrete Frechet
distance of Eiter and Mannila ("Computing discrete Frechet distance", 1994) under the Euclidean
metric, and calls a trajectory unique when its distance is above 2.5 (sections 6.4 and 7.2;
``nsjax.analysis.metrics`` counts them). Algorithm 2 of the thesis is the memoised recursion

    ca[0, 0] = d(p_0, q_0)
    ca[i, 0] = max(ca[i - 1, 0], d(p_i, q_0))
    ca[0, j] = max(ca[0, j - 1], d(p_0, q_j))
    ca[i, j] = max(min(ca[i - 1, j], ca[i, j - 1], ca[i - 1, j - 1]), d(p_i, q_j))

and the distance is ``ca[n - 1, m - 1]``. Here the same table is filled one anti-diagonal
``k = i + j`` at a time by a ``lax.scan`` of ``n + m - 1`` steps: every cell of diagonal k needs
only diagonals k - 1 and k - 2, so each step is one vectorised ``[min(n, m)]`` operation and the
memory is O(n + m) (the whole ``[n, m]`` table is kept only by ``coupling_matrix``, for heatmaps
like the thesis's figure 8).

Padded batches: every function takes optional valid lengths. The points past a curve's length
are replaced by its last valid point before the scan, which leaves the distance unchanged (any
coupling of the extended curves, its indices clamped to the valid lengths, is a coupling of the
valid prefixes with the same point pairs, and the valid prefixes' best coupling extends by
pairing the repeated last points), so the answer is always the table's last cell and whatever
the padding held never matters. That makes ``frechet`` vmap over a batch of curves of one padded
length ``T`` with their own lengths, which is how ``pairwise`` fills a whole ``[K, K]`` matrix in
one call.

Nothing here is jitted: callers wrap with ``jax.jit`` (the shapes, and ``batch_size``, are static).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

__all__ = ["frechet", "pairwise", "consecutive", "coupling_matrix"]


def _curve(x: jax.Array) -> jax.Array:
    """``[n, d]`` floating curve from ``[n, d]`` or ``[n]`` (a 1-D curve)."""
    x = jnp.asarray(x)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"a curve must be [n, d] (or [n]), got shape {x.shape}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.float32)
    return x


def _length(length: jax.Array | int | None, n: int) -> jax.Array:
    """A valid length as an int32 scalar clipped to ``[1, n]`` (``None`` means ``n``)."""
    if length is None:
        return jnp.asarray(n, jnp.int32)
    return jnp.clip(jnp.asarray(length, jnp.int32), 1, n)


def _scan(p: jax.Array, q: jax.Array, keep: bool) -> tuple[jax.Array, jax.Array | None]:
    """Fill the coupling table of ``p [n, d]`` and ``q [m, d]`` by anti-diagonals.

    Diagonal k is held as a vector ``v[i] = ca[i, k - i]`` for ``i < n`` (``inf`` where
    ``k - i`` is outside ``[0, m)``). Then ``ca[i - 1, j]`` is ``prev[i - 1]``, ``ca[i, j - 1]``
    is ``prev[i]`` and ``ca[i - 1, j - 1]`` is ``prev2[i - 1]``. The curves are held
    coordinate-major (``[d, n]``: measured faster on CPU than ``[n, d]``), and q's out-of-range
    points are ``inf``, so cells off the table come out ``inf`` without a mask. The table is
    filled with squared distances and the square root taken at the end: max and min commute
    with the monotone square root, and the loop saves one per cell.

    Returns ``(ca[n - 1, m - 1], diagonals)``: ``diagonals`` is the ``[n + m - 1, n]`` stack of
    all diagonals when ``keep``, else None.
    """
    n, m = p.shape[0], q.shape[0]
    dtype = jnp.result_type(p.dtype, q.dtype)
    inf = jnp.asarray(jnp.inf, dtype)
    p_t = p.astype(dtype).T  # [d, n]
    # q reversed, padded by n - 1 columns of inf on both sides: the q points of diagonal k,
    # q[k - i] for i = 0..n-1, are the contiguous window starting at (m - 1 - k) + (n - 1).
    pad = jnp.full((q.shape[1], n - 1), inf, dtype)
    q_rev = jnp.concatenate([pad, q.astype(dtype)[::-1].T, pad], axis=1)  # [d, m + 2n - 2]
    first = jnp.full((1,), inf, dtype)
    shift = lambda v: jnp.concatenate([first, v[:-1]])  # v[i - 1], inf at i = 0

    def dist(k):
        qk = lax.dynamic_slice_in_dim(q_rev, m - 1 - k + n - 1, n, axis=1)
        return jnp.sum((p_t - qk) ** 2, axis=0)  # [n] squared, inf off the table

    def step(carry, k):
        prev2, prev = carry
        best = jnp.minimum(jnp.minimum(shift(prev), prev), shift(prev2))
        cur = jnp.maximum(best, dist(k))
        return (prev, cur), (cur if keep else None)

    diag0 = jnp.full((n,), inf, dtype).at[0].set(dist(0)[0])  # only cell (0, 0)
    init = (jnp.full((n,), inf, dtype), diag0)
    (_, last), rest = lax.scan(step, init, jnp.arange(1, n + m - 1))
    diagonals = jnp.sqrt(jnp.concatenate([diag0[None], rest], axis=0)) if keep else None
    return jnp.sqrt(last[n - 1]), diagonals


def _edge_pad(x: jax.Array, length: jax.Array) -> jax.Array:
    """``x [n, d]`` with the points from ``length`` on replaced by ``x[length - 1]``."""
    i = jnp.arange(x.shape[0])
    return x[jnp.minimum(i, length - 1)]


def frechet(
    p: jax.Array,
    q: jax.Array,
    len_p: jax.Array | int | None = None,
    len_q: jax.Array | int | None = None,
) -> jax.Array:
    """Discrete Frechet distance (Euclidean) between two curves.

    Args:
      p: ``[n, d]`` curve (or ``[n]`` for d = 1).
      q: ``[m, d]`` curve of the same ``d``; ``n`` and ``m`` may differ.
      len_p: valid prefix length of ``p`` (int or int scalar array, clipped to ``[1, n]``);
        ``None`` means all ``n`` points. Points past it are ignored, whatever they hold.
      len_q: the same for ``q``.

    Returns:
      ``[]`` scalar: the distance between ``p[:len_p]`` and ``q[:len_q]``, in ``p``'s float dtype.

    ``n + m - 1`` sequential steps of O(min(n, m) d) work each; vmaps over a batch of padded
    curves with per-curve lengths.
    """
    p, q = _curve(p), _curve(q)
    if p.shape[1] != q.shape[1]:
        raise ValueError(f"curves of different dimension: {p.shape} and {q.shape}")
    if len_p is not None:
        p = _edge_pad(p, _length(len_p, p.shape[0]))
    if len_q is not None:
        q = _edge_pad(q, _length(len_q, q.shape[0]))
    if p.shape[0] > q.shape[0]:  # the distance is symmetric: scan along the shorter curve
        p, q = q, p
    value, _ = _scan(p, q, keep=False)
    return value


def coupling_matrix(
    p: jax.Array,
    q: jax.Array,
    len_p: jax.Array | int | None = None,
    len_q: jax.Array | int | None = None,
) -> jax.Array:
    """The whole dynamic-programming table ``ca`` of the thesis's Algorithm 2.

    Args:
      p: ``[n, d]`` curve (or ``[n]``).
      q: ``[m, d]`` curve.
      len_p, len_q: optional valid lengths, as in ``frechet``.

    Returns:
      ``[n, m]``: ``ca[i, j]`` is the Frechet distance between ``p[:i + 1]`` and ``q[:j + 1]``;
      ``ca[len_p - 1, len_q - 1]`` equals ``frechet(p, q, len_p, len_q)``. Cells outside the
      valid lengths are NaN (blank in a heatmap). This is the "Frechet matrix" of thesis
      figure 8.
    """
    p, q = _curve(p), _curve(q)
    if p.shape[1] != q.shape[1]:
        raise ValueError(f"curves of different dimension: {p.shape} and {q.shape}")
    n, m = p.shape[0], q.shape[0]
    _, diagonals = _scan(p, q, keep=True)  # [n + m - 1, n]
    i = jnp.arange(n)[:, None]
    j = jnp.arange(m)[None, :]
    ca = diagonals[i + j, i]
    valid = (i < _length(len_p, n)) & (j < _length(len_q, m))
    return jnp.where(valid, ca, jnp.nan)


def _lengths(trajs: jax.Array, lengths: jax.Array | None) -> jax.Array:
    if lengths is None:
        return jnp.full((trajs.shape[0],), trajs.shape[1], jnp.int32)
    return jnp.asarray(lengths, jnp.int32)


def _pair_distances(trajs, lengths, a: np.ndarray, b: np.ndarray, batch_size: int | None):
    if batch_size is None:
        return jax.vmap(frechet)(trajs[a], trajs[b], lengths[a], lengths[b])

    def one(ab):
        ia, ib = ab
        return frechet(trajs[ia], trajs[ib], lengths[ia], lengths[ib])

    return lax.map(one, (jnp.asarray(a), jnp.asarray(b)), batch_size=batch_size)


def pairwise(
    trajs: jax.Array, lengths: jax.Array | None = None, *, batch_size: int | None = None
) -> jax.Array:
    """Frechet distances between all pairs of a batch of padded trajectories.

    Args:
      trajs: ``[K, T, d]`` trajectories padded to one length ``T``.
      lengths: ``[K]`` int valid lengths (``None``: all ``T``).
      batch_size: pairs computed at once (``None``: all ``K (K - 1) / 2`` upper-triangle pairs
        in one vmap; a number bounds the memory through ``lax.map``). Static under jit.

    Returns:
      ``[K, K]`` symmetric matrix with a zero diagonal.
    """
    trajs = jnp.asarray(trajs)
    if trajs.ndim != 3:
        raise ValueError(f"pairwise wants trajectories [K, T, d], got shape {trajs.shape}")
    k = trajs.shape[0]
    dtype = _curve(trajs[0]).dtype if k else jnp.float32
    if k < 2:
        return jnp.zeros((k, k), dtype)
    lengths = _lengths(trajs, lengths)
    a, b = np.triu_indices(k, 1)
    d = _pair_distances(trajs, lengths, a, b, batch_size)
    return jnp.zeros((k, k), d.dtype).at[a, b].set(d).at[b, a].set(d)


def consecutive(
    trajs: jax.Array, lengths: jax.Array | None = None, *, batch_size: int | None = None
) -> jax.Array:
    """Frechet distance of every trajectory to the one before it.

    Args:
      trajs: ``[K, T, d]`` padded trajectories (e.g. the intermediate policies in order).
      lengths: ``[K]`` valid lengths (``None``: all ``T``).
      batch_size: as in ``pairwise``.

    Returns:
      ``[K - 1]``: entry ``k - 1`` is the distance between trajectories ``k`` and ``k - 1``.
    """
    trajs = jnp.asarray(trajs)
    if trajs.ndim != 3:
        raise ValueError(f"consecutive wants trajectories [K, T, d], got shape {trajs.shape}")
    k = trajs.shape[0]
    if k < 2:
        return jnp.zeros((0,), _curve(trajs[0]).dtype if k else jnp.float32)
    lengths = _lengths(trajs, lengths)
    a = np.arange(1, k)
    return _pair_distances(trajs, lengths, a, a - 1, batch_size)
