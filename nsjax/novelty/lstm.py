"""On-policy novelty with an LSTM autoencoder (thesis section 7; docs/THESIS.md "LSTM novelty").

After each rollout every env's state sequence is reconstructed by the LSTM-AE; the per-step
mean absolute error e_t, normalised by the rollout's largest error (all envs), is the score
``2 e_t / max(e) - 1`` in [-1, 1], scaled by eps = exp(-eps_decay * iteration) and mixed 50/50
into the rewards. The LSTM-AE then trains on the same sequences (up to ``ae_train_steps`` Adam
steps with gradient clipping, stopping once the loss is below ``ae_loss_stop``), so the policy
must keep moving away from what it just did.

Episodes that end inside a rollout are separate segments (``starts`` flags): no state of the
next episode leaks into the code or the reconstruction of the one before it.

By default (``ae_per_env``) it trains env by env, up to ``ae_train_steps`` each, as the thesis's
loop did; ``ae_per_env=False`` takes the steps on the mean loss over all envs' sequences at
once, ``n_envs`` times less sequential work but a weaker novelty signal
(docs/notes/open-maze.md: 4.6 against 8.0 unique trajectories of 10 in the Open Maze).

Two options give the thesis's code (docs/THESIS.md "The thesis's code as options"):
``lstm_score_window="thesis"`` scores and trains on the rollout with its last step's state a
row of zeros (``thesis_window``: the SB3 callback read the rollout buffer before the newest step
was added), and ``lstm_optimizer="fresh"`` starts every training call (each env's with
``ae_per_env``) from a new Adam state.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from nsjax.networks import LSTMAutoencoder, resolve_lstm_kernel
from nsjax.novelty.base import NoveltyTerm
from nsjax.novelty.lstm_config import LSTMConfig
from nsjax.rollout import Transition, episode_starts


@flax.struct.dataclass
class LSTMState:
    params: Any
    opt_state: Any
    #: [] float32 the term's weight in the reward mix, when it changes between policies
    #: (``LSTMNovelty(first_weight=...)``); None (no leaf): ``LSTMConfig.novelty_weight``
    weight: Any = None


def normalise_errors(errors: jax.Array) -> jax.Array:
    """``2 e / max(e) - 1`` over the whole array (``[T, N]`` -> ``[T, N]``, values in [-1, 1])."""
    return 2.0 * errors / (jnp.max(errors) + 1e-12) - 1.0


def thesis_window(obs: jax.Array) -> jax.Array:
    """``obs [T, N, d]`` with its last step's row zeroed (``[T, N, d]``): the rollout buffer as
    the thesis's SB3 callback read it, in ``on_step`` before the newest step was added (the
    buffer's rows start as zeros)."""
    return obs.at[-1].set(0.0)


def epsilon(iteration: jax.Array, decay: float) -> jax.Array:
    """The novelty scale ``exp(-decay * iteration)``: 1.0 at the first rollout (iteration 0)."""
    return jnp.exp(-decay * jnp.asarray(iteration, jnp.float32))


def reconstruct(
    module: LSTMAutoencoder, params: Any, obs: jax.Array, starts: jax.Array
) -> jax.Array:
    """Each env's reconstruction: ``obs [T, N, d], starts [T, N] -> [T, N, d]``."""
    return jax.vmap(module.apply, in_axes=(None, 1, 1), out_axes=1)(params, obs, starts)


def reconstruction_errors(
    module: LSTMAutoencoder, params: Any, obs: jax.Array, starts: jax.Array
) -> jax.Array:
    """Per-step mean absolute reconstruction error: ``obs [T, N, d], starts [T, N] -> [T, N]``."""
    return jnp.mean(jnp.abs(reconstruct(module, params, obs, starts) - obs), axis=-1)


def lstm_novelty_score(
    params: Any,
    obs: jax.Array,
    starts: jax.Array | None = None,
    iteration: jax.Array | int = 0,
    enc_hidden: int = 8,
    dec_hidden: int = 16,
    eps_decay: float = 0.01,
) -> jax.Array:
    """The LSTM novelty score of a rollout, ``[T, N]``, for a user's own arrays.

    ``params``: LSTM-AE parameters (``LSTMNovelty.init(key).params``); ``obs [T, N, obs_dim]``;
    ``starts [T, N]`` episode-start flags (default: one episode per env). Returns
    ``eps(iteration) * (2 e / max(e) - 1)``. Jit it with ``enc_hidden``, ``dec_hidden`` static.
    """
    module = LSTMAutoencoder(obs.shape[-1], enc_hidden, dec_hidden)
    if starts is None:
        starts = jnp.zeros(obs.shape[:2]).at[0].set(1.0)
    errors = reconstruction_errors(module, params, obs, starts)
    return epsilon(iteration, eps_decay) * normalise_errors(errors)


class LSTMNovelty(NoveltyTerm):
    """The on-policy novelty term (``nsjax.novelty.NoveltyTerm``).

    Its weight in the reward mix is ``cfg.novelty_weight``; with ``first_weight`` the first
    policy uses that weight instead and every later one ``cfg.novelty_weight`` (the weight then
    rides in the state: set at ``init``, changed by ``start_policy``).
    """

    name = "lstm"

    def __init__(self, cfg: LSTMConfig, obs_size: int, first_weight: float | None = None):
        self.cfg = cfg
        self.first_weight = first_weight
        #: ``jax`` or ``numba``: ``cfg.lstm_kernel`` resolved (``resolve_lstm_kernel``)
        self.kernel = resolve_lstm_kernel(cfg.lstm_kernel)
        self.module = LSTMAutoencoder(obs_size, cfg.enc_hidden, cfg.dec_hidden, kernel=self.kernel)
        self.optimizer = optax.chain(
            optax.clip_by_global_norm(cfg.ae_grad_clip), optax.adam(cfg.ae_lr)
        )
        self.obs_size = obs_size

    def init(self, key: jax.Array) -> LSTMState:
        params = self.module.init(
            key, jnp.zeros((2, self.obs_size)), jnp.array([1.0, 0.0], jnp.float32)
        )
        weight = None if self.first_weight is None else jnp.float32(self.first_weight)
        return LSTMState(params=params, opt_state=self.optimizer.init(params), weight=weight)

    def start_policy(self, old: LSTMState, fresh: LSTMState) -> LSTMState:
        """The LSTM-AE restarts with each policy (thesis section 8.1), with the later
        policies' weight."""
        del old
        if fresh.weight is None:
            return fresh
        return fresh.replace(weight=jnp.float32(self.cfg.novelty_weight))

    def weight(self, state: LSTMState) -> jax.Array:
        """``[]`` this policy's weight in the reward mix."""
        if state.weight is None:
            return jnp.asarray(self.cfg.novelty_weight, jnp.float32)
        return state.weight

    def observed(self, tr: Transition) -> jax.Array:
        """``[T, N, d]``: the states the term scores and trains on (``lstm_score_window``)."""
        return thesis_window(tr.obs) if self.cfg.lstm_score_window == "thesis" else tr.obs

    def score(
        self, state: LSTMState, tr: Transition, iteration: jax.Array
    ) -> tuple[LSTMState, jax.Array, jax.Array, dict[str, jax.Array]]:
        obs = self.observed(tr)
        errors = reconstruction_errors(self.module, state.params, obs, episode_starts(tr.done))
        eps = epsilon(iteration, self.cfg.eps_decay)
        score = eps * normalise_errors(errors)
        metrics = {"epsilon": eps, "novelty_mean": jnp.mean(score), "lstm_error": errors.mean()}
        return state, score, self.weight(state), metrics

    def loss(self, params: Any, obs: jax.Array, starts: jax.Array) -> jax.Array:
        """Mean-squared reconstruction error over ``obs [T, N, d]``."""
        return jnp.mean((reconstruct(self.module, params, obs, starts) - obs) ** 2)

    def update(
        self, state: LSTMState, tr: Transition, key: jax.Array, fitness: jax.Array | None = None
    ) -> tuple[LSTMState, dict[str, jax.Array]]:
        del key, fitness
        obs, starts = self.observed(tr), episode_starts(tr.done)
        if not self.cfg.ae_per_env:
            return self._fit(state, obs, starts)

        def one_env(state, seq):
            return self._fit(state, seq[0][:, None], seq[1][:, None])

        state, metrics = jax.lax.scan(one_env, state, (jnp.swapaxes(obs, 0, 1), starts.T))
        return state, {
            "lstm_loss": metrics["lstm_loss"][-1],
            "lstm_steps": metrics["lstm_steps"].sum(),
        }

    def _fit(
        self, state: LSTMState, obs: jax.Array, starts: jax.Array
    ) -> tuple[LSTMState, dict[str, jax.Array]]:
        """Up to ``ae_train_steps`` Adam steps on ``obs [T, B, d]``, stopping below the loss;
        from the state's Adam moments, or new ones (``lstm_optimizer="fresh"``)."""
        grad_fn = jax.value_and_grad(self.loss)
        stop = self.cfg.ae_loss_stop

        def cond(c):
            i, _, _, loss = c
            return (i < self.cfg.ae_train_steps) & (loss >= stop)

        def body(c):
            i, params, opt_state, _ = c
            loss, grads = grad_fn(params, obs, starts)
            updates, new_opt = self.optimizer.update(grads, opt_state, params)
            new_params = optax.apply_updates(params, updates)
            keep = loss < stop  # already good enough: stop without stepping
            params, opt_state = jax.tree.map(
                lambda old, new: jnp.where(keep, old, new),
                (params, opt_state),
                (new_params, new_opt),
            )
            return i + jnp.where(keep, 0, 1), params, opt_state, loss

        opt_state = state.opt_state
        if self.cfg.lstm_optimizer == "fresh":
            opt_state = self.optimizer.init(state.params)
        init = (jnp.int32(0), state.params, opt_state, jnp.float32(jnp.inf))
        steps, params, opt_state, loss = jax.lax.while_loop(cond, body, init)
        metrics = {"lstm_loss": loss, "lstm_steps": steps.astype(jnp.float32)}
        return state.replace(params=params, opt_state=opt_state), metrics
