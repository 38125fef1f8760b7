"""Flax networks: the PPO actor and critic (thesis section 3.2) and the LSTM-AE (section 7).

* ``Actor``: MLP of tanh layers (default [64, 64]) to the Gaussian mean, plus a
  state-independent ``log_std`` parameter; orthogonal init with gain sqrt(2), 0.01 on the head
  (Stable-Baselines3's ``ortho_init``), computed without LAPACK (``orthogonal``).
* ``Critic``: the same MLP, separate weights, to one value; head gain 1.
* ``LSTMAutoencoder``: encoder = one LSTM layer (hidden 8) whose output at the end of each
  episode segment is the code; decoder = that code repeated over the segment into one LSTM
  layer (hidden 16) and a linear layer to ``obs_dim``. Sequences may hold several episodes
  (an early-terminated one and the start of the next): ``starts`` marks each episode's first
  step, and no state crosses that boundary in either direction. ``kernel="numba"`` runs the
  recurrence's backward loop in numba (``nsjax.lstm_numba``, ``--lstm-kernel``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from nsjax import config as config_lib
from nsjax.lstm_cell import lstm_recurrence


def _householder_q(a: jax.Array) -> jax.Array:
    """The orthonormal factor ``Q [m, k]`` of ``a [m, k]`` (m >= k) whose ``R`` has a positive
    diagonal, by Householder reflections in plain XLA ops (no LAPACK call).

    It is the matrix ``jax.random.orthogonal`` returns (LAPACK's ``geqrf``/``orgqr``, then the
    sign of ``diag(R)`` folded in), up to float rounding.
    """
    m, k = a.shape
    rows = jnp.arange(m)

    def reflect(j, carry):
        r, vs = carry
        x = jnp.where(rows >= j, r[:, j], 0.0)
        norm = jnp.sqrt(jnp.sum(x * x))
        sign = jnp.where(x[j] >= 0, 1.0, -1.0)
        v = x.at[j].add(sign * norm)  # reflect x onto -sign * norm * e_j
        v = v / jnp.maximum(jnp.sqrt(jnp.sum(v * v)), 1e-30)
        r = r - 2.0 * jnp.outer(v, v @ r)
        return r, vs.at[j].set(v)

    r, vs = jax.lax.fori_loop(0, k, reflect, (a, jnp.zeros((k, m), a.dtype)))

    def apply(i, q):  # Q = H_0 H_1 ... H_{k-1} I[:, :k], applied from the last reflection
        v = vs[k - 1 - i]
        return q - 2.0 * jnp.outer(v, v @ q)

    q = jax.lax.fori_loop(0, k, apply, jnp.eye(m, k, dtype=a.dtype))
    return q * jnp.sign(jnp.diagonal(r))[None, :]


def orthogonal(scale: float = 1.0):
    """Flax initializer: a uniformly distributed orthogonal ``[fan_in, fan_out]`` kernel times
    ``scale``, the same values as ``nn.initializers.orthogonal(scale)`` for the same key (up to
    float rounding), computed without LAPACK.

    Why: under ``jax.vmap`` over seeds, the LAPACK QR of ``nn.initializers.orthogonal`` is a
    batched kernel that splits its batch over XLA's CPU thread pool and waits for the parts;
    two of them running at once (the actor's and the critic's) can take every pool thread and
    wait on each other forever (issue 13, docs/BENCHMARKS.md "Initialisation without LAPACK").
    """

    def init(key: jax.Array, shape: Sequence[int], dtype=jnp.float32) -> jax.Array:
        n_rows, n_cols = math.prod(shape) // shape[-1], shape[-1]
        z = jax.random.normal(key, (max(n_rows, n_cols), min(n_rows, n_cols)), dtype)
        q = _householder_q(z)
        q = q.T if n_rows < n_cols else q
        return jnp.asarray(scale, dtype) * q.reshape(shape)

    return init


def _dense(features: int, gain: float) -> nn.Dense:
    return nn.Dense(features, kernel_init=orthogonal(gain), bias_init=nn.initializers.zeros)


class MLP(nn.Module):
    """tanh MLP with orthogonal init: ``[..., in] -> [..., out]``."""

    hidden: Sequence[int]
    out: int
    head_gain: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for h in self.hidden:
            x = nn.tanh(_dense(h, math.sqrt(2.0))(x))
        return _dense(self.out, self.head_gain)(x)


#: the running observation statistics of ``normalize`` networks (parameters PPO never moves:
#: their gradient is stopped; ``update_obs_stats`` updates them after each rollout)
OBS_STATS = ("obs_mean", "obs_var", "obs_count")
#: normalised observations are clipped to this many standard deviations (as VecNormalize)
OBS_CLIP = 10.0


def _normalized(module: nn.Module, obs: jax.Array) -> jax.Array:
    """``obs`` by the running statistics held as ``module``'s parameters ``OBS_STATS``."""
    d = obs.shape[-1]
    mean = module.param("obs_mean", nn.initializers.zeros, (d,))
    var = module.param("obs_var", nn.initializers.ones, (d,))
    module.param("obs_count", nn.initializers.zeros, ())
    mean, var = jax.lax.stop_gradient(mean), jax.lax.stop_gradient(var)
    return jnp.clip((obs - mean) / jnp.sqrt(var + 1e-8), -OBS_CLIP, OBS_CLIP)


def update_obs_stats(params: dict, obs: jax.Array) -> dict:
    """``params`` (an actor's or critic's) with its ``OBS_STATS`` merged with the batch
    ``obs [..., obs_dim]`` (Chan et al.'s parallel mean and variance, as SB3's
    RunningMeanStd)."""
    p = params["params"]
    x = obs.reshape((-1, obs.shape[-1])).astype(jnp.float32)
    n_b = jnp.float32(x.shape[0])
    mean_b, var_b = x.mean(axis=0), x.var(axis=0)
    n_a, mean_a, var_a = p["obs_count"], p["obs_mean"], p["obs_var"]
    n = n_a + n_b
    delta = mean_b - mean_a
    mean = mean_a + delta * n_b / n
    var = (var_a * n_a + var_b * n_b + delta**2 * n_a * n_b / n) / n
    return {**params, "params": {**p, "obs_mean": mean, "obs_var": var, "obs_count": n}}


class Actor(nn.Module):
    """Gaussian policy: ``obs [..., obs_dim] -> (mean [..., act_dim], log_std [act_dim])``;
    ``normalize``: the observations normalised by running statistics first (``OBS_STATS``)."""

    action_size: int
    hidden: Sequence[int] = (64, 64)
    log_std_init: float = 0.0
    normalize: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.normalize:
            obs = _normalized(self, obs)
        mean = MLP(self.hidden, self.action_size, 0.01)(obs)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.log_std_init), (self.action_size,)
        )
        return mean, log_std


class Critic(nn.Module):
    """State value: ``obs [..., obs_dim] -> [...]`` (``normalize``: as the actor's)."""

    hidden: Sequence[int] = (64, 64)
    normalize: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        if self.normalize:
            obs = _normalized(self, obs)
        return MLP(self.hidden, 1, 1.0)(obs)[..., 0]


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Diagonal Gaussian log-density summed over the last axis: ``[..., d] -> [...]``."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian with these log-stds: ``[d] -> []``."""
    return jnp.sum(log_std + 0.5 * jnp.log(2.0 * jnp.pi * jnp.e))


def _torch_uniform(hidden: int):
    """PyTorch's LSTM init (the thesis's stack): U(-1/sqrt(hidden), 1/sqrt(hidden))."""
    k = 1.0 / math.sqrt(hidden)
    return lambda key, shape, dtype=jnp.float32: jax.random.uniform(key, shape, dtype, -k, k)


#: the LSTM recurrence's implementations (``--lstm-kernel``): ``jax`` the pure-JAX
#: ``lstm_recurrence`` above, ``numba`` the same with its backward loop in numba
#: (``nsjax.lstm_numba``; CPU only, numba optional), ``auto`` numba when it imports and the
#: backend is a CPU, else jax
LSTM_KERNELS = config_lib.LSTM_KERNELS


def resolve_lstm_kernel(kernel: str) -> str:
    """``auto`` -> ``numba`` when numba imports and JAX's default backend is a CPU, else
    ``jax``; ``jax`` and ``numba`` as given (``numba`` without numba installed is an error)."""
    from nsjax import lstm_numba

    if kernel not in LSTM_KERNELS:
        raise ValueError(f"--lstm-kernel must be one of {', '.join(LSTM_KERNELS)}, not {kernel!r}")
    if kernel == "auto":
        cpu = jax.default_backend() == "cpu"
        return "numba" if cpu and lstm_numba.available() else "jax"
    if kernel == "numba" and not lstm_numba.available():
        raise ValueError(
            "--lstm-kernel numba needs numba (pip install numba) and a jaxlib whose FFI it "
            "speaks; use --lstm-kernel jax or auto"
        )
    return kernel


def _recurrence(kernel: str, dtype):
    if kernel == "numba" and dtype == jnp.float32:  # the kernel is float32 only
        from nsjax.lstm_numba import lstm_recurrence_numba

        return lstm_recurrence_numba
    if kernel in ("jax", "numba"):
        return lstm_recurrence
    raise ValueError(f"an LSTM module's kernel is jax or numba (resolved), not {kernel!r}")


class _SegmentLSTM(nn.Module):
    """One LSTM layer (gates as thesis eq. 18) over ``x [T, d]``; the carry is zeroed where
    ``starts [T]`` is 1. The input projection of all T steps is one matmul outside the
    recurrence, so each sequential step is one small matmul and the gates
    (``lstm_recurrence``; with ``kernel="numba"`` the same with its backward loop in numba)."""

    features: int
    kernel: str = "jax"

    @nn.compact
    def __call__(self, x: jax.Array, starts: jax.Array) -> jax.Array:
        h = self.features
        init = _torch_uniform(h)
        x_proj = nn.Dense(4 * h, kernel_init=init, bias_init=init, name="input")(x)  # [T, 4h]
        w_h = self.param("recurrent", init, (h, 4 * h))
        keep = 1.0 - starts.astype(x_proj.dtype)
        return _recurrence(self.kernel, x_proj.dtype)(x_proj, w_h, keep)


def segment_ends(starts: jax.Array) -> jax.Array:
    """``[T]`` flags of each episode segment's last step, from its first-step flags ``[T]``."""
    return jnp.concatenate([starts[1:], jnp.ones_like(starts[:1])]).astype(bool)


def segment_last(starts: jax.Array) -> jax.Array:
    """``[T]`` int32: the index of the last step of each step's episode segment (a reverse
    running minimum of the end indices: no sequential loop)."""
    t_len = starts.shape[0]
    steps = jnp.arange(t_len, dtype=jnp.int32)
    ends = jnp.where(segment_ends(starts), steps, t_len)
    return jax.lax.cummin(ends, axis=0, reverse=True)


def broadcast_segment_last(y: jax.Array, starts: jax.Array) -> jax.Array:
    """Give every step the value ``y [T, d]`` had at the last step of its episode segment
    (a gather; its gradient a scatter-add)."""
    return jnp.take(y, segment_last(starts), axis=0)


class LSTMAutoencoder(nn.Module):
    """LSTM-AE over one env's sequence: ``(x [T, obs_dim], starts [T]) -> recon [T, obs_dim]``.

    Each episode segment (a run of steps from a ``starts`` flag to the next) is encoded to the
    encoder's output at its last step and decoded from that code alone. ``kernel``: the
    recurrence's implementation, ``jax`` or ``numba`` (``resolve_lstm_kernel``); both give the
    same result and gradient to float32 rounding.
    """

    obs_dim: int
    enc_hidden: int = 8
    dec_hidden: int = 16
    kernel: str = "jax"

    @nn.compact
    def __call__(self, x: jax.Array, starts: jax.Array) -> jax.Array:
        starts = starts.astype(bool).at[0].set(True)
        enc = _SegmentLSTM(self.enc_hidden, kernel=self.kernel, name="encoder")(x, starts)
        code = broadcast_segment_last(enc, starts)
        dec = _SegmentLSTM(self.dec_hidden, kernel=self.kernel, name="decoder")(code, starts)
        return nn.Dense(self.obs_dim, name="output")(dec)


def _torch_linear_init(fan_in: int):
    """PyTorch's default ``nn.Linear`` init (the thesis's stack): weights and biases
    U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (kaiming-uniform with a = sqrt 5). No LAPACK, so it is
    safe under ``vmap`` on XLA's CPU backend."""
    return _torch_uniform(fan_in)


class LinearAutoencoder(nn.Module):
    """The between-policy linear AE (thesis section 6.3, figure 10): ``[..., in] -> [..., in]``.

    Encoder ``hidden`` (default 512-256-128-64-32), decoder the mirror (64-128-256-512) and a
    linear layer back to ``in`` (= window x obs_dim, the window's states concatenated, no input
    normalisation); ReLU after every layer except the decoder's output.
    """

    features: int  # the input size: window * obs_dim
    hidden: Sequence[int] = (512, 256, 128, 64, 32)

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        widths = list(self.hidden) + list(self.hidden[-2::-1])
        fan_in = x.shape[-1]
        for w in widths:
            init = _torch_linear_init(fan_in)
            x = nn.relu(nn.Dense(w, kernel_init=init, bias_init=init)(x))
            fan_in = w
        init = _torch_linear_init(fan_in)
        return nn.Dense(self.features, kernel_init=init, bias_init=init)(x)
