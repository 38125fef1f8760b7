"""nsjax.analysis.frechet against a plain-Python dynamic programme (thesis section 5, Algorithm
2)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nsjax.analysis import frechet

TOL = dict(rtol=1e-5, atol=1e-5)


def reference_table(p, q) -> np.ndarray:
    """The coupling table ``ca`` cell by cell, as the thesis's Algorithm 2 fills it."""
    p = np.asarray(p, dtype=np.float64).reshape(len(p), -1)
    q = np.asarray(q, dtype=np.float64).reshape(len(q), -1)
    n, m = len(p), len(q)
    ca = np.zeros((n, m))
    for i in range(n):
        for j in range(m):
            d = math.dist(p[i], q[j])
            if i == 0 and j == 0:
                ca[i, j] = d
            elif i == 0:
                ca[i, j] = max(ca[i, j - 1], d)
            elif j == 0:
                ca[i, j] = max(ca[i - 1, j], d)
            else:
                ca[i, j] = max(min(ca[i - 1, j], ca[i, j - 1], ca[i - 1, j - 1]), d)
    return ca


def reference(p, q) -> float:
    return float(reference_table(p, q)[-1, -1])


frechet_jit = jax.jit(frechet.frechet)
coupling_jit = jax.jit(frechet.coupling_matrix)


@pytest.mark.parametrize("seed", range(12))
def test_random_curves_match_reference(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(1, 20, size=2)
    d = int(rng.choice([1, 2, 3, 5]))
    p = rng.normal(size=(n, d)).astype(np.float32) * 3
    q = rng.normal(size=(m, d)).astype(np.float32) * 3 + 1
    ref = reference(p, q)
    np.testing.assert_allclose(float(frechet_jit(p, q)), ref, **TOL)
    np.testing.assert_allclose(float(frechet_jit(q, p)), ref, **TOL)  # symmetry
    ca = np.asarray(coupling_jit(p, q))
    np.testing.assert_allclose(ca, reference_table(p, q), **TOL)
    np.testing.assert_allclose(ca[-1, -1], float(frechet_jit(p, q)), **TOL)


@pytest.mark.parametrize(
    "p, q, expected",
    [
        ([[0, 0], [1, 0]], [[0, 1], [1, 1]], 1.0),  # parallel segments one apart
        ([[0.0]], [[0.0], [3.0]], 3.0),  # one point against a segment: its far end
        ([[0.0], [2.0]], [[1.0]], 1.0),
        ([[0, 0], [1, 0], [2, 0]], [[0, 0], [2, 0]], 1.0),  # the middle point waits
        ([[0, 0], [2, 0], [4, 0]], [[0, 1], [4, 1]], math.sqrt(5)),
        ([[0.0], [10.0], [0.0]], [[0.0], [0.0]], 10.0),  # a detour is not forgiven
        ([[0, 0], [1, 1]], [[0, 0], [1, 1]], 0.0),  # identical
        ([[1, 2, 3]], [[4, 6, 3]], 5.0),  # one point each, 3-D
    ],
)
def test_hand_worked_cases(p, q, expected):
    p, q = np.asarray(p, np.float32), np.asarray(q, np.float32)
    assert reference(p, q) == pytest.approx(expected)
    assert float(frechet_jit(p, q)) == pytest.approx(expected, rel=1e-6, abs=1e-6)


def test_translated_curve_is_its_offset():
    """Thesis figure 8a: a trajectory and the same one offset by 2.5 are 2.5 apart."""
    t = np.linspace(0, 2 * np.pi, 40, dtype=np.float32)
    p = np.stack([t, np.sin(t)], axis=1)
    q = p + np.array([0.0, 2.5], np.float32)
    assert float(frechet_jit(p, q)) == pytest.approx(2.5, abs=1e-5)


def test_one_dimensional_input_and_integer_dtype():
    p, q = np.array([0, 1, 2]), np.array([0, 2])
    assert float(frechet.frechet(p, q)) == pytest.approx(1.0)


def test_dimension_mismatch_is_an_error():
    with pytest.raises(ValueError, match="dimension"):
        frechet.frechet(np.zeros((3, 2)), np.zeros((3, 3)))


def test_padded_form_equals_unpadded():
    rng = np.random.default_rng(7)
    p = rng.normal(size=(9, 2)).astype(np.float32)
    q = rng.normal(size=(6, 2)).astype(np.float32)
    pad = lambda x, t: np.concatenate([x, np.full((t - len(x), 2), 1e6, np.float32)])
    want = float(frechet_jit(p, q))
    got = float(frechet_jit(pad(p, 16), pad(q, 16), 9, 6))
    np.testing.assert_allclose(got, want, **TOL)
    # NaN padding does not leak either
    nan_pad = lambda x, t: np.concatenate([x, np.full((t - len(x), 2), np.nan, np.float32)])
    got = float(frechet_jit(nan_pad(p, 12), nan_pad(q, 12), 9, 6))
    np.testing.assert_allclose(got, want, **TOL)
    # the coupling matrix with lengths: same valid block, NaN outside
    ca = np.asarray(coupling_jit(pad(p, 12), pad(q, 10), 9, 6))
    np.testing.assert_allclose(ca[:9, :6], reference_table(p, q), **TOL)
    assert np.isnan(ca[9:]).all() and np.isnan(ca[:, 6:]).all()


def test_vmap_over_padded_batch():
    rng = np.random.default_rng(3)
    t, b = 14, 5
    ps = rng.normal(size=(b, t, 3)).astype(np.float32)
    qs = rng.normal(size=(b, t, 3)).astype(np.float32)
    lp, lq = rng.integers(1, t + 1, size=b), rng.integers(1, t + 1, size=b)
    got = np.asarray(jax.jit(jax.vmap(frechet.frechet))(ps, qs, lp, lq))
    want = [reference(ps[i, : lp[i]], qs[i, : lq[i]]) for i in range(b)]
    np.testing.assert_allclose(got, want, **TOL)


def test_pairwise_equals_per_pair_calls():
    rng = np.random.default_rng(11)
    k, t = 6, 15
    trajs = rng.normal(size=(k, t, 2)).astype(np.float32) * 2
    lengths = np.array([15, 4, 1, 10, 15, 7])
    dist = np.asarray(jax.jit(frechet.pairwise)(trajs, lengths))
    assert dist.shape == (k, k)
    np.testing.assert_array_equal(dist, dist.T)
    np.testing.assert_array_equal(np.diag(dist), 0.0)
    for a in range(k):
        for b in range(a + 1, k):
            one = float(frechet_jit(trajs[a], trajs[b], lengths[a], lengths[b]))
            np.testing.assert_allclose(dist[a, b], one, **TOL)
            np.testing.assert_allclose(
                dist[a, b], reference(trajs[a, : lengths[a]], trajs[b, : lengths[b]]), **TOL
            )
    batched = jax.jit(frechet.pairwise, static_argnames="batch_size")(trajs, lengths, batch_size=4)
    np.testing.assert_allclose(np.asarray(batched), dist, **TOL)
    cons = np.asarray(jax.jit(frechet.consecutive)(trajs, lengths))
    np.testing.assert_allclose(cons, dist[np.arange(1, k), np.arange(k - 1)], **TOL)


def test_pairwise_small_k():
    assert frechet.pairwise(jnp.zeros((1, 5, 2))).shape == (1, 1)
    assert frechet.consecutive(jnp.zeros((1, 5, 2))).shape == (0,)


def test_float64_when_enabled():
    """With x64 on, the result is float64 and exact to double precision."""
    rng = np.random.default_rng(5)
    p, q = rng.normal(size=(13, 2)), rng.normal(size=(8, 2))
    with jax.enable_x64(True):
        got = frechet.frechet(jnp.asarray(p), jnp.asarray(q))
        assert got.dtype == jnp.float64
        np.testing.assert_allclose(float(got), reference(p, q), rtol=1e-12)
