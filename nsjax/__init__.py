"""nsjax: novelty search with generalised behaviour metrics, on JAX and MJX.

The public functions a user imports. The scorers are jitted here, at the top, so they are
plain functions to call on your own arrays:

* ``lstm_novelty_score(params, obs [T, N, d], starts [T, N] | None, iteration)`` -> ``[T, N]``
  (thesis section 7);
* ``novelty_fn(x, mu, sigma)`` -> same shape: thesis eq. 15, elementwise (section 6.2);
* ``archive_window_mse(params [C, ...], mask [C], windows [..., W, d], hidden=..., precision=
  "float32")`` -> ``[...]``:
  the lowest reconstruction error over an archive of linear AEs (section 6; feed it to
  ``novelty_fn``);
* ``frechet_distance(p [n, d], q [m, d], len_p=None, len_q=None)`` -> ``[]`` (section 5);
* ``frechet_matrix(trajs [K, T, d], lengths [K] | None)`` -> ``[K, K]``;
* ``frechet_coupling(p [n, d], q [m, d])`` -> ``[n, m]`` (the heatmap of figure 8).

Training: ``make_train(cfg, env)`` (``nsjax.trainer``), configs in ``nsjax.config``. A trained
policy: ``load_policy(run_dir, seed=0, which="best")`` (``nsjax.analysis.policy``) gives its
``params``
and a jitted deterministic ``act(obs) -> action``. A ``--block`` or ``--mimic`` run against
the policies it chose: ``selection(rundir.load(run_dir))`` (``nsjax.analysis.selection``).
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> (module, attribute, static argument names to jit with, or None: not jitted)
_PUBLIC: dict[str, tuple[str, str, tuple[str, ...] | None]] = {
    "ArchiveConfig": ("nsjax.config", "ArchiveConfig", None),
    "LSTMConfig": ("nsjax.config", "LSTMConfig", None),
    "PPOConfig": ("nsjax.config", "PPOConfig", None),
    "RunConfig": ("nsjax.config", "RunConfig", None),
    "Policy": ("nsjax.analysis.policy", "Policy", None),
    "TrainState": ("nsjax.trainer", "TrainState", None),
    "load_policy": ("nsjax.analysis.policy", "load_policy", None),
    "make_train": ("nsjax.trainer", "make_train", None),
    "selection": ("nsjax.analysis.selection", "selection", None),
    "lstm_novelty_score": (
        "nsjax.novelty.lstm",
        "lstm_novelty_score",
        ("enc_hidden", "dec_hidden"),
    ),
    "novelty_fn": ("nsjax.novelty.archive", "novelty_fn", ()),
    "archive_window_mse": ("nsjax.novelty.archive", "archive_window_mse", ("hidden", "precision")),
    "frechet_distance": ("nsjax.analysis.frechet", "frechet", ()),
    "frechet_matrix": ("nsjax.analysis.frechet", "pairwise", ("batch_size",)),
    "frechet_coupling": ("nsjax.analysis.frechet", "coupling_matrix", ()),
}

__all__ = list(_PUBLIC)


def __getattr__(name: str) -> Any:
    """The public names, imported on first use: ``import nsjax.cli.train`` (and so
    ``train.py --help`` and the version check, ``nsjax.versions``) loads neither JAX nor MuJoCo."""
    if name not in _PUBLIC:
        raise AttributeError(f"module 'nsjax' has no attribute {name!r}")
    module, attr, static = _PUBLIC[name]
    value = getattr(importlib.import_module(module), attr)
    if static is not None:
        import jax

        value = jax.jit(value, static_argnames=static)
    globals()[name] = value  # once: the same jitted function on every use
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
