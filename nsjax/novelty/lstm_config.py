"""The LSTM-AE term's config (thesis section 7; the term: ``nsjax.novelty.lstm``).

JAX-free, so ``nsjax.config`` (whose ``RunConfig.lstm`` it is) loads no JAX; its fields are
``train.py``'s flags (``nsjax.config.add_arguments``).
"""

from __future__ import annotations

from dataclasses import dataclass

from nsjax.options import option as _f

#: the LSTM recurrence's implementations (nsjax.networks.LSTM_KERNELS)
LSTM_KERNELS = ("auto", "jax", "numba")
#: the thesis's code's differences (docs/THESIS.md "The thesis's code as options", issue 36):
#: the LSTM-AE's scored window, its Adam state
LSTM_SCORE_WINDOWS = ("nsjax", "thesis")
LSTM_OPTIMIZERS = ("persistent", "fresh")


@dataclass(frozen=True)
class LSTMConfig:
    """On-policy LSTM-AE novelty (thesis section 7, docs/THESIS.md "LSTM novelty")."""

    enc_hidden: int = _f(8, "LSTM encoder width; its last output is the code")
    dec_hidden: int = _f(16, "LSTM decoder width (followed by a linear layer to obs_dim)")
    ae_lr: float = _f(1e-3, "LSTM-AE Adam learning rate")
    ae_grad_clip: float = _f(1.0, "LSTM-AE gradient-norm clip")
    ae_train_steps: int = _f(10, "at most this many Adam steps per rollout")
    ae_loss_stop: float = _f(1e-3, "stop the LSTM-AE training once its loss is below this")
    ae_per_env: bool = _f(
        True,
        "train env by env, up to ae_train_steps each, as the thesis's loop (--no-ae-per-env: "
        "one batched step over all envs' sequences, n_envs times fewer sequential steps)",
    )
    eps_decay: float = _f(0.01, "novelty scale eps = exp(-eps_decay * iteration)")
    novelty_weight: float = _f(0.5, "reward = (1 - w) r_task + w * eps * score")
    lstm_kernel: str = _f(
        "auto",
        "the LSTM-AE recurrence's implementation: jax (pure JAX), numba (its backward loop in "
        "numba, nsjax/lstm_numba.py; CPU; needs numba), auto (numba when it imports and the "
        "backend is a CPU, else jax); the same result to float32 rounding",
        choices=LSTM_KERNELS,
    )
    lstm_score_window: str = _f(
        "nsjax",
        "the rollout the LSTM-AE scores and trains on: nsjax (its states as collected) or thesis "
        "(the last step's state a row of zeros, as the thesis's SB3 callback read the rollout "
        "buffer before the newest step was added: that row's error is in the rollout's "
        "maximum)",
        choices=LSTM_SCORE_WINDOWS,
    )
    lstm_optimizer: str = _f(
        "persistent",
        "the LSTM-AE's Adam state: persistent (carried from one training call to the next, "
        "within a policy) or fresh (each training call, each env's with --ae-per-env, starts "
        "a new Adam, as the thesis's combined_LSTM.py made its optimiser in the call)",
        choices=LSTM_OPTIMIZERS,
    )
