"""Between-policy novelty: the archive of linear autoencoders (thesis section 6, Algorithm 3).

A run trains policies one after another. After each one, a linear AE (``LinearAutoencoder``,
thesis figure 10) learns windows of 32 consecutive states that the policy's last 10 actors
produced (actions sampled; ``collect_windows``, ``train_autoencoder``), and joins the archive.
While a later policy trains, every step whose window of the env's latest 32 states is full gets

    x = min over the archive of the window's mean-squared reconstruction error,
    f_n(x) = 2 / (1 + exp(-(x - mu) / (sigma + 1e-8))) - 1            (thesis eq. 15)

with mu and sigma the mean and standard deviation of every x seen so far while training the
current policy (0 and 1 before the first rollout; refreshed at the end of each rollout). Steps
whose window is not full score 0; a window never spans two episodes, also across the seam
between rollouts (the window and its fill count ride in the term's state with the env state).
The reward is ``(1 - alpha) r + alpha f_n`` (eq. 16) through ``nsjax.novelty.mix_rewards``;
alpha follows the evaluation fitness by the rule of section 6.2 (``update_alpha``).

The archive is a fixed-capacity stack of AE parameters (``[capacity, ...]`` leaves) filled in
order, so adding an AE changes no shape and nothing recompiles between policies. Training
scores only the filled slots (a ``while_loop`` over the count), so its cost grows with the
AEs in the archive, not with its capacity. ``archive_min_mse`` is the same minimum over any
mask, for a user's own arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from envs.hooks import release
from nsjax.networks import LinearAutoencoder
from nsjax.novelty.archive_config import ArchiveConfig
from nsjax.novelty.base import NoveltyTerm, PolicyEnd
from nsjax.ppo import Params
from nsjax.rollout import Transition, first_episode, rollout, rollout_in_passes
from nsjax.starts import moved_starts, start_deltas


def novelty_fn(x: jax.Array, mu: jax.Array | float, sigma: jax.Array | float) -> jax.Array:
    """Thesis eq. 15, elementwise: ``2 / (1 + exp(-(x - mu) / (sigma + 1e-8))) - 1``.

    0 at the mean, ``2 / (1 + e^-1) - 1 = 0.462`` one sigma above it, in (-1, 1).
    """
    return 2.0 * jax.nn.sigmoid((x - mu) / (sigma + 1e-8)) - 1.0


#: the name the archive is saved under (``checkpoints/archive``, ``ArchiveNovelty.saved``):
#: what ``--block``, ``--mimic`` and ``eval.py --dead-end`` read of an earlier run
SAVED = "archive"
#: the archive's scoring precisions (``ArchiveConfig.archive_precision`` once resolved)
PRECISIONS = ("float32", "bfloat16")
#: the CPU flags of a native bfloat16 multiply (/proc/cpuinfo): AVX512-BF16, AMX
BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16")


def native_bfloat16(cpuinfo: str = "/proc/cpuinfo") -> bool:
    """Whether this machine multiplies bfloat16 natively: JAX's backend is a GPU or TPU, or a
    CPU whose flags (``cpuinfo``, Linux) name ``BF16_CPU_FLAGS``; False where they cannot be
    read."""
    if jax.default_backend() != "cpu":
        return True
    try:
        with open(cpuinfo) as f:
            flags = set(f.read().split())
    except OSError:
        return False
    return bool(flags.intersection(BF16_CPU_FLAGS))


def resolve_precision(precision: str, cpuinfo: str = "/proc/cpuinfo") -> str:
    """``auto`` -> bfloat16 where ``native_bfloat16``, else float32 (bfloat16 emulated in
    float32 would only add conversions); float32 and bfloat16 as given."""
    if precision == "auto":
        return "bfloat16" if native_bfloat16(cpuinfo) else "float32"
    if precision not in PRECISIONS:
        raise ValueError(
            f"--archive-precision must be float32, bfloat16 or auto, not {precision!r}"
        )
    return precision


#: windows of each rollout (evenly spaced among the winning AE's) on which a non-float32
#: precision's error is measured
PRECISION_SAMPLE = 64


def ae_apply(
    module: LinearAutoencoder, params: Any, windows: jax.Array, precision: str = "float32"
) -> jax.Array:
    """One AE's reconstruction ``[..., F] -> [..., F]`` (float32).

    ``precision="bfloat16"``: every matmul takes bfloat16 operands (the windows, the kernels,
    each layer's ReLU output) and accumulates in float32 (``preferred_element_type``); the
    biases, the ReLUs and the output stay float32. On a CPU with AMX/AVX512-BF16 XLA runs such
    a matmul several times faster than a float32 one (docs/BENCHMARKS.md "The archive at the
    roofline"); a bfloat16 *output* would not be (XLA converts back and multiplies in float32).
    """
    if precision == "float32":
        return module.apply(params, windows)
    if precision != "bfloat16":
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, not {precision!r}")
    layers = params["params"]
    names = sorted(layers, key=lambda n: int(n.rsplit("_", 1)[1]))  # Dense_0 .. Dense_k
    h = windows.astype(jnp.bfloat16)
    for j, name in enumerate(names):
        kernel = layers[name]["kernel"].astype(jnp.bfloat16)
        y = jnp.matmul(h, kernel, preferred_element_type=jnp.float32) + layers[name]["bias"]
        if j < len(names) - 1:
            h = jax.nn.relu(y).astype(jnp.bfloat16)
    return y


def window_mse(
    module: LinearAutoencoder, params: Any, windows: jax.Array, precision: str = "float32"
) -> jax.Array:
    """One AE's mean-squared reconstruction error per window: ``[..., F] -> [...]`` (the
    error in float32 against the float32 windows, whatever the matmuls' ``precision``)."""
    return jnp.mean((ae_apply(module, params, windows, precision) - windows) ** 2, axis=-1)


#: windows scored at a time by the archive's scoring loops (``chunked_window_mse``): a chunk's
#: activations (1,024 x 512 at the widest layer) stay in the core's cache through the AE's
#: layers, where the whole rollout's (8,192 windows) go out to memory between two layers
SCORE_CHUNK = 1024


def chunked_window_mse(
    module: LinearAutoencoder,
    params: Any,
    windows: jax.Array,
    precision: str = "float32",
    chunk: int = SCORE_CHUNK,
) -> jax.Array:
    """``window_mse`` ``chunk`` windows at a time: ``windows [..., F] -> [...]`` (each
    window's error is its own row of every matmul). A ``lax.map`` over the flattened windows,
    the last chunk padded; at most ``chunk`` windows in one piece. At the archive's sizes the
    numbers are ``window_mse``'s bit for bit on this CPU, at small ones within float32
    rounding (XLA picks other kernels; ``tests/test_archive.py``). 1.9x faster than the whole
    batch at once per AE in bfloat16, 1.2x in float32 (docs/BENCHMARKS.md, "Scoring in
    chunks")."""
    lead, f = windows.shape[:-1], windows.shape[-1]
    flat = windows.reshape(-1, f)
    n = flat.shape[0]
    if n <= chunk:
        return window_mse(module, params, windows, precision)
    flat = jnp.pad(flat, ((0, -n % chunk), (0, 0)))
    out = jax.lax.map(
        lambda c: window_mse(module, params, c, precision), flat.reshape(-1, chunk, f)
    )
    return out.reshape(-1)[:n].reshape(lead)


def archive_min_mse(
    module: LinearAutoencoder,
    params: Any,
    mask: jax.Array,
    windows: jax.Array,
    precision: str = "float32",
) -> jax.Array:
    """The lowest MSE over the archive's filled slots: ``windows [..., F] -> [...]``.

    ``params``: stacked AE parameters ``[C, ...]``; ``mask [C]``: the filled slots (an empty
    slot never wins; with no filled slot the result is ``inf``). Scores every slot.
    """
    mse = jax.vmap(window_mse, in_axes=(None, 0, None, None))(module, params, windows, precision)
    mask = jnp.reshape(mask, mask.shape + (1,) * (mse.ndim - 1))
    return jnp.min(jnp.where(mask, mse, jnp.inf), axis=0)


def filled_min_mse(
    module: LinearAutoencoder,
    params: Any,
    count: jax.Array,
    windows: jax.Array,
    precision: str = "float32",
) -> jax.Array:
    """``archive_min_mse`` of an archive whose first ``count`` slots are filled, computing
    only those (a ``while_loop``): ``windows [..., F] -> [...]`` (``inf`` when ``count`` is 0).

    Under ``vmap`` over seeds ``count`` is batched: the loop then runs to the largest count
    and selects each seed's running minimum, so with the seeds' archives filled in lockstep
    (one policy after another in every seed) it still scores only the filled slots
    (``tests/test_archive.py``, docs/BENCHMARKS.md).
    """

    def body(i, best):
        slot = jax.tree.map(lambda p: jax.lax.dynamic_index_in_dim(p, i, keepdims=False), params)
        # tie the slot to the loop index: with one slot, XLA would otherwise hoist its (then
        # loop-invariant) forward pass out of the loop and compute it even when count is 0
        slot, _ = jax.lax.optimization_barrier((slot, i))
        return jnp.minimum(best, chunked_window_mse(module, slot, windows, precision))

    init = jnp.full(windows.shape[:-1], jnp.inf, windows.dtype)
    return jax.lax.fori_loop(0, count, body, init)


def filled_min_mse_slot(
    module: LinearAutoencoder,
    params: Any,
    count: jax.Array,
    windows: jax.Array,
    precision: str = "float32",
) -> tuple[jax.Array, jax.Array]:
    """``filled_min_mse`` and the slot that gives each window's minimum (the winning AE):
    ``windows [..., F] -> (x [...], slot [...] int32)`` (slot 0 where ``count`` is 0; on a tie
    the lower slot). The same loop and the same ``x``, bit for bit; the slot rides in the carry."""

    def body(i, carry):
        best, slot = carry
        p = jax.tree.map(lambda a: jax.lax.dynamic_index_in_dim(a, i, keepdims=False), params)
        p, _ = jax.lax.optimization_barrier((p, i))  # as filled_min_mse
        mse = chunked_window_mse(module, p, windows, precision)
        return jnp.minimum(best, mse), jnp.where(mse < best, i, slot)

    init = jnp.full(windows.shape[:-1], jnp.inf, windows.dtype)
    zero = jnp.zeros(windows.shape[:-1], jnp.int32)
    return jax.lax.fori_loop(0, count, body, (init, zero))


def precision_error(
    module: LinearAutoencoder,
    params: Any,
    windows: jax.Array,
    x: jax.Array,
    slot: jax.Array,
    valid: jax.Array,
    sigma: jax.Array,
    n_sample: int = 64,
) -> jax.Array:
    """What a non-float32 precision costs the score, at a cost that does not grow with the
    archive: the bf16 error of the winning AE in units of sigma, on a sample of the windows.

    ``windows [M, F]`` a rollout's windows, ``x [M]`` their archive MSE in that precision and
    ``slot [M]`` the AE that gave it (``filled_min_mse_slot``), ``valid [M]``, ``sigma [M]`` the
    term's running standard deviation of x. The AE that wins most valid windows is read off
    ``params`` (stacked ``[C, ...]``); ``n_sample`` of the valid windows it wins, evenly
    spaced, are scored again in float32 with it alone. Returns the largest
    ``|x - x_float32| / sigma`` over them (``[]``; 0 when no window is valid).
    """
    n_slots = jax.tree.leaves(params)[0].shape[0]
    wins = jnp.zeros((n_slots,), jnp.int32).at[slot].add(valid.astype(jnp.int32))
    ae = jnp.argmax(wins)
    mine = valid & (slot == ae)
    rank = jnp.cumsum(mine.astype(jnp.int32))  # [M]: 1 .. n at the winner's windows
    n = rank[-1]
    targets = 1 + (jnp.arange(n_sample) * n) // n_sample  # evenly spaced ranks in 1 .. n
    pick = jnp.minimum(jnp.searchsorted(rank, targets), windows.shape[0] - 1)  # [n_sample]
    p = jax.tree.map(lambda a: jax.lax.dynamic_index_in_dim(a, ae, keepdims=False), params)
    exact = window_mse(module, p, windows[pick])
    err = jnp.abs(x[pick] - exact) / (sigma[pick] + 1e-8)
    return jnp.where(n > 0, jnp.max(err), 0.0)


def sliding_windows(
    buffer: jax.Array, filled: jax.Array, states: jax.Array, done: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The window of the W latest states at every step of a rollout.

    Args:
      buffer: ``[W, N, d]`` each env's W latest states before the rollout (oldest first).
      filled: ``[N]`` how many of them belong to the env's running episode (0 after an end).
      states: ``[T, N, d]`` the state each step reached (``Transition.next_obs``).
      done: ``[T, N]`` the episode ended at step t.
    Returns ``(windows [T, N, W * d], valid [T, N], buffer [W, N, d], filled [N])``: window t
    holds the W states up to and including step t, oldest first; it is valid when all W are of
    step t's episode; then the buffer and fill count to carry into the next rollout.
    """
    w = buffer.shape[0]
    t_len, n, d = states.shape
    ext = jnp.concatenate([buffer, states], axis=0)  # [W + T, N, d]
    idx = jnp.arange(t_len)[:, None] + 1 + jnp.arange(w)[None, :]  # [T, W]
    windows = jnp.transpose(ext[idx], (0, 2, 1, 3)).reshape(t_len, n, w * d)

    def count(prev, dn):
        c = jnp.minimum(prev + 1, w)
        return jnp.where(dn > 0, 0, c), c

    filled_out, c = jax.lax.scan(count, filled, done)
    return windows, c >= w, ext[t_len:], filled_out


def running_stats(stats: jax.Array, x: jax.Array, valid: jax.Array) -> jax.Array:
    """Fold the valid ``x`` into ``stats [3] = (count, mean, M2)`` (Chan et al.'s update)."""
    v = valid.astype(jnp.float32)
    n_b = v.sum()
    mean_b = jnp.sum(jnp.where(valid, x, 0.0)) / jnp.maximum(n_b, 1.0)
    m2_b = jnp.sum(jnp.where(valid, (x - mean_b) ** 2, 0.0))
    n_a, mean_a, m2_a = stats[0], stats[1], stats[2]
    n = n_a + n_b
    delta = mean_b - mean_a
    mean = mean_a + delta * n_b / jnp.maximum(n, 1.0)
    m2 = m2_a + m2_b + delta**2 * n_a * n_b / jnp.maximum(n, 1.0)
    return jnp.stack([n, mean, m2])


def running_stats_per_env(stats: jax.Array, x: jax.Array, valid: jax.Array) -> jax.Array:
    """Fold ``x [T, E]`` (``valid [T, E]``) into per-env ``stats [N, 3]``: column e into row
    ``e % N`` (the evaluation episodes run on the training envs, one each, as the thesis's
    callback ran them; E = N gives column e to env e)."""
    n = stats.shape[0]
    t_len, e = x.shape
    k = -(-e // n)
    pad = ((0, 0), (0, k * n - e))
    # column j * N + i -> row i: [T, k, N] -> [T * k, N]
    x = jnp.pad(x, pad).reshape(t_len * k, n)
    valid = jnp.pad(valid, pad).reshape(t_len * k, n)
    return jax.vmap(running_stats, in_axes=(0, 1, 1))(stats, x, valid)


def mu_sigma(stats: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(mu, sigma)`` of ``stats [..., 3]``: mean and standard deviation, ``(0, 1)`` before
    any x (``[...]`` each: per env for ``[N, 3]``)."""
    seen = stats[..., 0] > 0
    mu = jnp.where(seen, stats[..., 1], 0.0)
    sigma = jnp.where(seen, jnp.sqrt(stats[..., 2] / jnp.maximum(stats[..., 0], 1.0)), 1.0)
    return mu, sigma


def update_alpha(
    alpha: jax.Array,
    history: jax.Array,
    n_history: jax.Array,
    fitness: jax.Array,
    cfg: ArchiveConfig,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The dynamic alpha of thesis section 6.2 after one iteration's evaluation ``fitness``.

    ``history [K]``: the K previous fitness values (latest last), ``n_history`` of them real.
    Fitness below their mean: alpha += c (more novelty); above: alpha -= c (more fitness); no
    change until K previous values exist. (Eq. 17 prints the two signs swapped; the prose of
    6.2 and the thesis's code agree with this.) The reset to ``alpha_init``
    (``cfg.alpha_reset``):

    * ``early``: a step that would reach or pass ``alpha_min`` or ``alpha_max`` resets instead
      (alpha stays in 0.15-0.85 at the defaults);
    * ``code``: eq. 17 as printed and the thesis's code: an alpha that is at or past a limit
      resets on the next update (instead of stepping). The code sums float64 steps, whose drift
      leaves ``0.5 - 8 x 0.05`` just above 0.1 and ``0.5 + 8 x 0.05`` just above 0.9 on every
      path of +-0.05 steps, so the upper limit counts when reached and the lower one only once
      passed: alpha spans 0.05-0.9.

    Returns the new ``(alpha, history, n_history)``.
    """
    k = history.shape[0]
    prev = history.mean()
    step = jnp.where(fitness < prev, cfg.alpha_step, jnp.where(fitness > prev, -cfg.alpha_step, 0))
    step = jnp.where(n_history >= k, step, 0.0)
    tol = 1e-6  # alpha + n c is not exact in float32: 0.5 + 8 x 0.05 must "reach" 0.9
    if cfg.alpha_reset == "code":
        at_limit = (alpha >= cfg.alpha_max - tol) | (alpha < cfg.alpha_min - tol)
        new = jnp.where(at_limit, cfg.alpha_init, alpha + step)
    else:
        new = alpha + step
        hit = (new >= cfg.alpha_max - tol) | (new <= cfg.alpha_min + tol)
        new = jnp.where(hit, cfg.alpha_init, new)
    history = jnp.concatenate([history[1:], jnp.reshape(fitness, (1,)).astype(history.dtype)])
    return new.astype(jnp.float32), history, jnp.minimum(n_history + 1, k)


def train_autoencoder(
    module: LinearAutoencoder,
    params: Any,
    windows: jax.Array,
    key: jax.Array,
    n_batches: int,
    batch_size: int,
    lr: float,
    shuffle: bool = True,
) -> tuple[Any, jax.Array]:
    """One pass of ``n_batches`` Adam minibatches of ``batch_size`` shuffled windows
    ``[M, F]`` (M >= n_batches * batch_size) on the MSE (``shuffle=False``: the first
    ``n_batches * batch_size`` windows in their order). Returns ``(params, losses
    [n_batches])`` (each minibatch's loss before its step)."""
    opt = optax.adam(lr)
    n = n_batches * batch_size
    perm = jax.random.permutation(key, windows.shape[0])[:n] if shuffle else jnp.arange(n)
    batches = perm.reshape(n_batches, batch_size)

    def loss_fn(p, x):
        return jnp.mean(window_mse(module, p, x))

    def body(carry, idx):
        p, s = carry
        loss, grads = jax.value_and_grad(loss_fn)(p, windows[idx])
        updates, s = opt.update(grads, s, p)
        return (optax.apply_updates(p, updates), s), loss

    (params, _), losses = jax.lax.scan(body, (params, opt.init(params)), batches)
    return params, losses


def _window_starts(env: Any, key: jax.Array, n_envs: int, start_noise: float) -> Any:
    """``collect_windows``'s episode starts ``[n_envs]``: the env's resets, with ``start_noise``
    > 0 moved uniformly in ``[-start_noise, start_noise]^2`` (``nsjax.starts``)."""
    if start_noise > 0:  # its own key: with no noise the windows are those of before
        key, key_move = jax.random.split(key)
    start = jax.vmap(env.reset)(jax.random.split(key, n_envs))
    if start_noise > 0:
        start = moved_starts(start, start_deltas(key_move, n_envs, start_noise))
    return start


def collect_windows(
    env: Any,
    nets: Any,
    actors: Any,
    key: jax.Array,
    n_windows: int,
    window: int,
    length: int,
    sampled: bool = True,
    lanes: int | None = None,
    channels: tuple[int, ...] = (),
    start_noise: float = 0.0,
    stream: bool = False,
) -> tuple[jax.Array, jax.Array]:
    """Non-overlapping state windows of A actors (stacked parameters ``[A, ...]``), actions
    sampled (``sampled=False``: the mean action), for a linear AE's training (thesis section
    6.3).

    Each actor runs ``ceil(n_windows / A)`` windows' worth of fresh episodes of ``length`` steps
    (episodes that end early restart); an episode's states are cut into consecutive windows of
    ``window`` from its first step (a partial window at its end is dropped). Returns
    ``(windows [n_windows, window * obs_dim], n_valid [A])``: if an actor's episodes gave fewer
    windows than its share (many early ends), its windows repeat.

    ``lanes``: at most this many envs stepped at a time per actor, in passes
    (``nsjax.rollout.rollout_in_passes``: the windows do not depend on ``lanes``); None: all of
    an actor's envs at once (``rollout``). Every lane is released at the end (host envs are
    reused by the next pass and actor). ``channels``: the observation channels the windows keep
    (``select_channels``; empty: all), so ``obs_dim`` above is their number. ``start_noise``
    > 0 (maze envs, ``--archive-start-noise``): each env's episodes start from the reset moved
    uniformly in ``[-start_noise, start_noise]^2`` (``nsjax.starts``; an early end restarts
    from the same moved start). ``stream`` (``--archive-windows stream``, the thesis's
    ``preprocess_states``): the windows are cut from each actor's states as one stream across
    episode resets (``cut_windows``), so a window may span two episodes.
    """
    n_actors = jax.tree.leaves(actors)[0].shape[0]
    per_actor = -(-n_windows // n_actors)
    per_env = max(length // window, 1)
    n_envs = -(-per_actor // per_env)

    def one(args):
        actor, k = args
        key_reset, key_roll = jax.random.split(k)
        start = _window_starts(env, key_reset, n_envs, start_noise)
        params = Params(actor, None)
        if lanes is None:
            final, tr = rollout(env, nets, params, start, start, key_roll, length, not sampled)
            release(env, final)
        else:
            tr = rollout_in_passes(env, nets, params, start, key_roll, length, lanes, not sampled)
        states = select_channels(tr.next_obs, channels)
        return cut_windows(tr._replace(next_obs=states), window, per_actor, stream)

    keys = jax.random.split(key, n_actors)
    windows, n_valid = jax.lax.map(one, (actors, keys))  # [A, per_actor, F], [A]
    return windows.reshape(-1, windows.shape[-1])[:n_windows], n_valid


def rollout_windows(
    buffer: jax.Array, filled: jax.Array, tr: Transition, channels: tuple[int, ...]
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """The windows a term scores, of the ``channels`` of the rollout ``tr``'s states
    (``sliding_windows``): ``(flat [T * N, W * d], valid [T, N], buffer, filled)``."""
    windows, valid, buffer, filled = sliding_windows(
        buffer, filled, select_channels(tr.next_obs, channels), tr.done
    )
    t_len, n = valid.shape
    return windows.reshape(t_len * n, -1), valid, buffer, filled


def fits(tree: Any, want: Any, lead: int = 0) -> bool:
    """Whether the AE parameters ``tree`` have the structure of ``want`` (``jax.eval_shape``'s
    shapes) and its leaves' shapes after their first ``lead`` axes (1: a stack of AEs)."""
    got = [tuple(np.shape(a)[lead:]) for a in jax.tree.leaves(tree)]
    return jax.tree.structure(tree) == jax.tree.structure(want) and got == [
        tuple(a.shape) for a in jax.tree.leaves(want)
    ]


def select_channels(states: jax.Array, channels: tuple[int, ...]) -> jax.Array:
    """The observation channels ``channels`` of ``states [..., d]`` (``[..., len(channels)]``);
    all of them when ``channels`` is empty (``--archive-channels``)."""
    return states[..., jnp.asarray(channels, jnp.int32)] if channels else states


def cut_windows(
    tr: Transition, window: int, n: int, stream: bool = False
) -> tuple[jax.Array, jax.Array]:
    """The first ``n`` non-overlapping windows of ``tr.next_obs [T, B, d]`` (cycled when fewer
    exist): ``([n, window * d], n_valid [])``.

    By default episode-aligned: each episode is cut from its first step, a partial window at
    its end dropped, the windows in the order they end (row ``t * B + env``). ``stream``: lane
    0's T states, then lane 1's, ..., as one stream of ``B * T`` states across episode resets,
    cut every ``window`` states (a window may span two episodes, or two lanes; a partial window
    at the stream's end is dropped), as the thesis's ``preprocess_states`` cut its collected
    states.
    """
    t_len, b, d = tr.next_obs.shape
    if stream:
        n_valid = (t_len * b) // window
        if n_valid == 0:
            raise ValueError(f"{t_len * b} states make no window of {window}")
        flat = jnp.swapaxes(tr.next_obs, 0, 1).reshape(t_len * b, d)[: n_valid * window]
        windows = flat.reshape(n_valid, window * d)
        return windows[jnp.arange(n) % n_valid], jnp.int32(n_valid)

    def count(prev, dn):
        c = prev + 1
        return jnp.where(dn > 0, 0, c), c

    _, c = jax.lax.scan(count, jnp.zeros((b,), jnp.int32), tr.done)
    ends = (c % window == 0).reshape(-1)  # [T * B], row t * B + env
    n_valid = ends.sum()
    pos = jnp.nonzero(ends, size=t_len * b, fill_value=0)[0]
    pick = pos[jnp.arange(n) % jnp.maximum(n_valid, 1)]
    t_end, env_i = pick // b, pick % b
    steps = jnp.clip(t_end[:, None] - window + 1 + jnp.arange(window)[None, :], 0, t_len - 1)
    return tr.next_obs[steps, env_i[:, None]].reshape(n, window * d), n_valid


@flax.struct.dataclass
class ArchiveState:
    """The archive term's state: the archive, the windows, mu/sigma's statistics, alpha."""

    params: Any  # stacked linear-AE parameters, leaves [capacity, ...]
    count: jax.Array  # [] int32: slots 0 .. count - 1 are filled
    buffer: jax.Array  # [window, n_envs, obs_dim] each env's latest states
    filled: jax.Array  # [n_envs] int32: how many of them are of the env's running episode
    stats: jax.Array  # [3] (count, mean, M2) of the x seen while training this policy; [N, 3]
    # per env with --novelty-stats per-env
    alpha: jax.Array  # [] the novelty weight of the next rollout
    history: jax.Array  # [alpha_history] the previous evaluation fitness values, latest last
    n_history: jax.Array  # [] int32: how many of them are real

    def mask(self) -> jax.Array:
        """``[capacity]`` bool: the filled slots."""
        return jnp.arange(jax.tree.leaves(self.params)[0].shape[0]) < self.count


class ArchiveNovelty(NoveltyTerm):
    """The between-policy novelty term (``nsjax.novelty.NoveltyTerm``).

    ``share``: the part of the reward the alpha-weighted mix gets (1 for ``ae``, 2/3 for
    ``both``); the term's weight in ``mix_rewards`` is ``share * alpha`` once the archive holds
    an AE, 0 before (policy 0 trains on fitness alone). ``blocked`` (``--block``, thesis section
    9.3's selection): AEs of an earlier run, stacked ``[B, ...]``, that fill slots 0 .. B - 1
    from the start, so the novelty and alpha apply from policy 0 on and the policies' own AEs
    follow from slot B (``capacity`` counts both). At the end of a policy
    (``end_policy``) it collects windows with the policy's last actors and adds an AE trained
    on them (``add``).
    """

    name = "ae"
    ends_policy = True

    def __init__(
        self,
        cfg: ArchiveConfig,
        obs_size: int,
        n_envs: int,
        capacity: int,
        share: float = 1.0,
        blocked: Any = None,
    ):
        if any(c >= obs_size for c in cfg.archive_channels):
            raise ValueError(
                f"--archive-channels {' '.join(map(str, cfg.archive_channels))}: this env's "
                f"observations have {obs_size} channels (0 to {obs_size - 1})"
            )
        self.cfg = cfg
        self.channels = tuple(cfg.archive_channels)
        self.obs_size = len(self.channels) or obs_size  # the channels a window keeps
        self.n_envs = n_envs
        self.capacity = capacity
        self.share = share
        self.module = make_module(cfg.window * self.obs_size, cfg.archive_hidden)
        #: float32 or bfloat16: ``cfg.archive_precision`` resolved (``resolve_precision``)
        self.precision = resolve_precision(cfg.archive_precision)
        #: the AEs slots 0 .. B - 1 start with (``--block``), leaves ``[B, ...]``; None: none
        self.blocked = None
        if blocked is not None:
            if not fits(blocked, jax.eval_shape(self.new_params, jax.random.key(0)), lead=1):
                raise ValueError(
                    "the blocked AEs do not fit this archive (another --window, "
                    "--archive-channels or --archive-hidden): train with the source run's"
                )
            self.blocked = jax.tree.map(lambda a: np.asarray(a, np.float32), blocked)
            if _n_slots(self.blocked) > capacity:
                raise ValueError(f"{_n_slots(self.blocked)} blocked AEs exceed {capacity} slots")

    @property
    def n_blocked(self) -> int:
        """B, the AEs of ``--block`` in slots 0 .. B - 1 (0 without)."""
        return 0 if self.blocked is None else _n_slots(self.blocked)

    @property
    def per_env(self) -> bool:
        """mu and sigma of eq. 15 per training env (``--novelty-stats per-env``)."""
        return self.cfg.novelty_stats == "per-env"

    @property
    def stats_shape(self) -> tuple[int, ...]:
        return (self.n_envs, 3) if self.per_env else (3,)

    @property
    def scores_evaluation(self) -> bool:
        """Whether the step hands this term the evaluation episodes (``score_evaluation``):
        for ``--alpha-fitness mixed`` and for per-env statistics (which include their
        windows)."""
        return self.cfg.alpha_fitness == "mixed" or self.per_env

    def new_params(self, key: jax.Array) -> Any:
        """Freshly initialised parameters of one linear AE: PyTorch's ``nn.Linear`` default,
        every kernel and bias U(-1/sqrt(fan_in), 1/sqrt(fan_in)) (as ``LinearAutoencoder``'s
        own initialisers), drawn in one random call (compiling ``module.init``'s 22 separate
        draws under ``vmap`` took minutes on XLA's CPU backend)."""
        return torch_linear_params(self.module, key)

    def init(self, key: jax.Array) -> ArchiveState:
        params = jax.vmap(self.new_params)(jax.random.split(key, self.capacity))
        b = self.n_blocked
        if b:  # --block: slots 0 .. B - 1 hold the chosen AEs from the start
            params = jax.tree.map(lambda p, c: p.at[:b].set(c), params, self.blocked)
        k = self.cfg.alpha_history
        return ArchiveState(
            params=params,
            count=jnp.int32(b),
            buffer=jnp.zeros((self.cfg.window, self.n_envs, self.obs_size), jnp.float32),
            filled=jnp.zeros((self.n_envs,), jnp.int32),
            stats=jnp.zeros(self.stats_shape, jnp.float32),
            alpha=jnp.float32(self.cfg.alpha_init),
            history=jnp.zeros((k,), jnp.float32),
            n_history=jnp.int32(0),
        )

    def start_policy(self, old: ArchiveState, fresh: ArchiveState) -> ArchiveState:
        """A new policy keeps the archive; windows, mu/sigma and alpha start again."""
        return fresh.replace(params=old.params, count=old.count)

    def score(
        self, state: ArchiveState, tr: Transition, iteration: jax.Array
    ) -> tuple[ArchiveState, jax.Array, jax.Array, dict[str, jax.Array]]:
        del iteration
        flat, valid, buffer, filled = rollout_windows(state.buffer, state.filled, tr, self.channels)
        t_len, n = valid.shape
        precision = self.precision
        if precision == "float32":
            x = filled_min_mse(self.module, state.params, state.count, flat, precision)
        else:
            x, slot = filled_min_mse_slot(self.module, state.params, state.count, flat, precision)
        x = x.reshape(t_len, n)
        has_archive = state.count > 0
        valid = valid & has_archive
        x = jnp.where(valid, x, 0.0)
        mu, sigma = mu_sigma(state.stats)  # [] pooled, [N] per env
        score = jnp.where(valid, novelty_fn(x, mu, sigma), 0.0)
        n_valid = jnp.maximum(valid.sum(), 1)
        metrics = {
            "alpha": state.alpha,
            "ae_score_mean": score.sum() / n_valid,
            "ae_mse_mean": x.sum() / n_valid,
            "ae_mu": jnp.mean(mu),
            "ae_sigma": jnp.mean(sigma),
            "ae_archive_size": state.count.astype(jnp.float32),
        }
        if precision != "float32":  # the winning AE's error in sigma on a sample of windows
            metrics["ae_precision_error_sigma"] = precision_error(
                self.module,
                state.params,
                flat,
                x.reshape(-1),
                slot,
                valid.reshape(-1),
                jnp.broadcast_to(sigma, (t_len, n)).reshape(-1),
                PRECISION_SAMPLE,
            )
        fold = running_stats_per_env if self.per_env else running_stats
        new = state.replace(buffer=buffer, filled=filled, stats=fold(state.stats, x, valid))
        weight = jnp.where(has_archive, self.share * state.alpha, 0.0)
        return new, score, weight, metrics

    def score_evaluation(
        self, state: ArchiveState, ev: Transition, fitness: jax.Array
    ) -> tuple[ArchiveState, jax.Array, dict[str, jax.Array]]:
        """The evaluation episodes ``ev [L, E, ...]`` (each env's first episode counts) as the
        thesis's code saw them: it ran them on its training envs, inside the wrapper that
        scores windows and keeps mu and sigma.

        Each episode's windows (from an empty buffer: the episode starts fresh) get eq. 15's
        score ``r_nov`` with the current mu and sigma (episode e with env ``e % N``'s when per
        env). Per-env statistics then fold the episodes' x in (``--novelty-stats per-env``).
        Returns ``(state, fitness, metrics)``: with ``--alpha-fitness mixed`` the fitness is
        the mean over the episodes of their return of ``(1 - alpha) r + alpha r_nov`` (eq. 16;
        ``r`` alone while the archive is empty), else the given task ``fitness []``.
        """
        if not self.scores_evaluation:
            return state, fitness, {}
        t_len, e = ev.done.shape
        states = select_channels(ev.next_obs, self.channels)
        windows, valid, _, _ = sliding_windows(
            jnp.zeros((self.cfg.window, e, states.shape[-1]), jnp.float32),
            jnp.zeros((e,), jnp.int32),
            states,
            ev.done,
        )
        alive = first_episode(ev.done)  # [L, E]
        flat = windows.reshape(t_len * e, -1)
        x = filled_min_mse(self.module, state.params, state.count, flat, self.precision)
        has_archive = state.count > 0
        valid = valid & (alive > 0) & has_archive
        x = jnp.where(valid, x.reshape(t_len, e), 0.0)
        mu, sigma = mu_sigma(state.stats)
        if self.per_env:
            env_of = jnp.arange(e) % self.n_envs
            mu, sigma = mu[env_of], sigma[env_of]
        score = jnp.where(valid, novelty_fn(x, mu, sigma), 0.0)
        w = jnp.where(has_archive, state.alpha, 0.0)
        mixed = jnp.sum(alive * ((1.0 - w) * ev.reward + w * score), axis=0)  # [E]
        if self.per_env:
            state = state.replace(stats=running_stats_per_env(state.stats, x, valid))
        metrics = {
            "eval_mixed_return": mixed.mean(),
            "eval_ae_score_mean": score.sum() / jnp.maximum(valid.sum(), 1),
        }
        if self.cfg.alpha_fitness == "mixed":
            fitness = mixed.mean()
        return state, fitness, metrics

    def update(
        self, state: ArchiveState, tr: Transition, key: jax.Array, fitness: jax.Array
    ) -> tuple[ArchiveState, dict[str, jax.Array]]:
        """Alpha's step from this iteration's evaluation fitness (the AEs train per policy)."""
        del tr, key
        alpha, history, n_history = update_alpha(
            state.alpha, state.history, state.n_history, fitness, self.cfg
        )
        return state.replace(alpha=alpha, history=history, n_history=n_history), {}

    def end_policy(
        self, state: ArchiveState, actors: Any, key: jax.Array, ctx: PolicyEnd
    ) -> tuple[ArchiveState, dict[str, jax.Array]]:
        """Collect ``archive_batches * archive_batch_size`` windows with the policy's last
        ``actors`` (leaves ``[A, ...]``) and add an AE trained on them (thesis section 6.3)."""
        key_collect, key_train = jax.random.split(key)
        windows, n_valid = collect_windows(
            ctx.env,
            ctx.nets,
            actors,
            key_collect,
            self.cfg.archive_batches * self.cfg.archive_batch_size,
            self.cfg.window,
            ctx.episode_length,
            self.cfg.archive_sampled,
            ctx.lanes,
            self.channels,
            self.cfg.archive_start_noise,
            self.cfg.archive_windows == "stream",
        )
        state, metrics = self.add(state, windows, key_train)
        metrics["ae_windows_valid"] = n_valid
        return state, metrics

    def policy_entries(self, metrics: dict[str, np.ndarray], seconds: float) -> dict[str, Any]:
        """The end of a policy's time and its AE's first and last minibatch losses, per seed."""
        return {
            "archive_seconds": seconds,
            "ae_loss_first": np.asarray(metrics["ae_loss_first"]).tolist(),
            "ae_loss_last": np.asarray(metrics["ae_loss_last"]).tolist(),
            "ae_windows_valid": np.asarray(metrics["ae_windows_valid"]).tolist(),
        }

    def saved(self, state: ArchiveState) -> dict[str, Any]:
        """The archive (``checkpoints/archive``: params ``[S, C, ...]``, count ``[S]``), once it
        holds an AE (a run of one policy keeps none)."""
        if not np.any(np.asarray(state.count) > 0):
            return {}
        return {SAVED: {"params": state.params, "count": state.count}}

    def status(self, metrics: dict[str, np.ndarray]) -> dict[str, str]:
        return {"alpha": f"{np.mean(metrics['alpha']):.2f}"}

    def add(
        self, state: ArchiveState, windows: jax.Array, key: jax.Array
    ) -> tuple[ArchiveState, dict[str, jax.Array]]:
        """Train a fresh AE on ``windows [M, F]`` and put it in the next free slot (the last
        slot is overwritten when the archive is full)."""
        key_init, key_train = jax.random.split(key)
        params, losses = train_autoencoder(
            self.module,
            self.new_params(key_init),
            windows,
            key_train,
            self.cfg.archive_batches,
            self.cfg.archive_batch_size,
            self.cfg.archive_lr,
            self.cfg.archive_shuffle,
        )
        slot = jnp.minimum(state.count, self.capacity - 1)
        stacked = jax.tree.map(
            lambda s, p: jax.lax.dynamic_update_index_in_dim(s, p, slot, 0), state.params, params
        )
        new = state.replace(params=stacked, count=jnp.minimum(state.count + 1, self.capacity))
        return new, {"ae_loss_first": losses[0], "ae_loss_last": losses[-1], "ae_losses": losses}


def torch_linear_params(module: LinearAutoencoder, key: jax.Array) -> Any:
    """``module``'s parameters with every leaf U(-1/sqrt(fan_in), 1/sqrt(fan_in)), fan_in the
    input width of its layer (kernel ``[fan_in, out]``, bias ``[out]``), from one draw."""
    shapes = jax.eval_shape(module.init, key, jnp.zeros((1, module.features)))
    leaves, treedef = jax.tree.flatten(shapes)
    paths = [p for p, _ in jax.tree_util.tree_flatten_with_path(shapes)[0]]
    layers = {
        str(p[:-1]): leaf.shape[0]
        for p, leaf in zip(paths, leaves, strict=True)
        if len(leaf.shape) == 2
    }
    sizes = [math.prod(leaf.shape) for leaf in leaves]
    u = jax.random.uniform(key, (sum(sizes),), jnp.float32, -1.0, 1.0)
    out, start = [], 0
    for p, leaf, n in zip(paths, leaves, sizes, strict=True):
        bound = 1.0 / math.sqrt(layers[str(p[:-1])])
        out.append((bound * u[start : start + n]).reshape(leaf.shape))
        start += n
    return jax.tree.unflatten(treedef, out)


def make_module(features: int, hidden: Sequence[int] = (512, 256, 128, 64, 32)):
    """The linear AE for windows of ``features`` (= window * obs_dim) values."""
    return LinearAutoencoder(features, tuple(hidden))


def archive_window_mse(
    params: Any,
    mask: jax.Array,
    windows: jax.Array,
    hidden: tuple[int, ...] = (512, 256, 128, 64, 32),
    precision: str = "float32",
) -> jax.Array:
    """A user's windows against an archive: ``windows [..., W, d]`` (or ``[..., W * d]``) and
    stacked AE ``params`` ``[C, ...]`` with ``mask [C]`` -> the lowest MSE ``[...]``.

    Feed the result to ``novelty_fn(x, mu, sigma)`` for the score. Jit with ``hidden`` and
    ``precision`` (``PRECISIONS``) static.
    """
    features = _input_size(params)
    flat = windows if windows.shape[-1] == features else windows.reshape(*windows.shape[:-2], -1)
    return archive_min_mse(make_module(features, hidden), params, mask, flat, precision)


def channel_errors(
    module: LinearAutoencoder,
    params: Any,
    count: jax.Array,
    windows: jax.Array,
    channels: Sequence[Sequence[int]],
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The archive's error of each window split by state channel (a diagnostic, issue 20).

    ``windows [M, W * d]`` (W states of d values, oldest first); ``params`` stacked ``[C,
    ...]`` with slots ``0 .. count - 1`` filled; ``channels``: groups of state indices that
    together cover ``0 .. d - 1`` (the maze: ``[[0, 1], [2, 3]]``, position and velocity).
    Returns ``(x [M], parts [G, M], slot [M])``: x is the lowest window MSE over the filled
    slots (what eq. 15 scores), ``slot`` the AE that gives it, and ``parts[g]`` the share of x
    that group g's values contribute (their squared errors summed over the window, divided by
    ``W * d``), so ``parts.sum(0) == x``.
    """
    n_slots = jax.tree.leaves(params)[0].shape[0]
    m, f = windows.shape
    d = sum(len(g) for g in channels)
    sq = jax.vmap(lambda p: (module.apply(p, windows) - windows) ** 2)(params)  # [C, M, F]
    total = jnp.where((jnp.arange(n_slots) < count)[:, None], sq.mean(-1), jnp.inf)
    slot = jnp.argmin(total, axis=0)  # [M]
    err = jnp.take_along_axis(sq, slot[None, :, None], axis=0)[0].reshape(m, f // d, d)
    parts = jnp.stack([err[:, :, jnp.asarray(g)].sum((1, 2)) / f for g in channels])
    return jnp.min(total, axis=0), parts, slot


def _n_slots(params: Any) -> int:
    """The AEs of stacked parameters ``[C, ...]``."""
    return int(np.shape(jax.tree.leaves(params)[0])[0])


def _input_size(params: Any) -> int:
    """The AE's input size, read off its first layer's kernel ``[C, F, h]``."""
    return int(params["params"]["Dense_0"]["kernel"].shape[1])


__all__ = [
    "ArchiveNovelty",
    "ArchiveState",
    "PRECISIONS",
    "ae_apply",
    "archive_min_mse",
    "archive_window_mse",
    "channel_errors",
    "collect_windows",
    "chunked_window_mse",
    "filled_min_mse",
    "filled_min_mse_slot",
    "novelty_fn",
    "precision_error",
    "running_stats_per_env",
    "sliding_windows",
    "train_autoencoder",
    "update_alpha",
]
