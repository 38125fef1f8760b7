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
and a jitted deterministic ``act(obs) -> action``.
"""

import jax

from nsjax.analysis import frechet as _frechet
from nsjax.analysis.policy import Policy, load_policy
from nsjax.config import ArchiveConfig, LSTMConfig, PPOConfig, RunConfig
from nsjax.novelty import archive as _archive
from nsjax.novelty.lstm import lstm_novelty_score as _lstm_novelty_score
from nsjax.trainer import TrainState, make_train

lstm_novelty_score = jax.jit(_lstm_novelty_score, static_argnames=("enc_hidden", "dec_hidden"))
novelty_fn = jax.jit(_archive.novelty_fn)
archive_window_mse = jax.jit(_archive.archive_window_mse, static_argnames=("hidden", "precision"))
frechet_distance = jax.jit(_frechet.frechet)
frechet_matrix = jax.jit(_frechet.pairwise, static_argnames=("batch_size",))
frechet_coupling = jax.jit(_frechet.coupling_matrix)

__all__ = [
    "ArchiveConfig",
    "LSTMConfig",
    "PPOConfig",
    "RunConfig",
    "Policy",
    "TrainState",
    "load_policy",
    "make_train",
    "lstm_novelty_score",
    "novelty_fn",
    "archive_window_mse",
    "frechet_distance",
    "frechet_matrix",
    "frechet_coupling",
]
