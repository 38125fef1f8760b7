"""PPO with Stable-Baselines3 semantics (thesis section 3.2; docs/THESIS.md "PPO").

Pure functions, shapes in the docstrings:

* ``gae``: generalised advantage estimation that bootstraps with V(s') on time-limit truncation
  and not on termination.
* ``ppo_loss``: the clipped surrogate, the unclipped value MSE and the entropy term, with
  advantages normalised per minibatch.
* ``update``: ``n_epochs`` passes over shuffled minibatches of the rollout, one Adam step (with
  global gradient-norm clipping) each.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import optax

from nsjax.config import PPOConfig
from nsjax.networks import Actor, Critic, gaussian_entropy, gaussian_log_prob


@flax.struct.dataclass
class Params:
    """Policy and value parameters, optimised together (one Adam, one gradient clip)."""

    actor: Any
    critic: Any


class Batch(NamedTuple):
    """Flat PPO training samples, all ``[B, ...]``."""

    obs: jax.Array  # [B, obs_dim]
    action: jax.Array  # [B, act_dim], the unclipped sample the log-prob refers to
    log_prob: jax.Array  # [B]
    advantage: jax.Array  # [B]
    ret: jax.Array  # [B], advantage + value: the value target


class Networks(NamedTuple):
    """The Flax modules (static; parameters live in ``Params``)."""

    actor: Actor
    critic: Critic


def make_networks(cfg: PPOConfig, action_size: int) -> Networks:
    return Networks(
        actor=Actor(action_size, tuple(cfg.hidden), cfg.log_std_init, cfg.normalize_observations),
        critic=Critic(tuple(cfg.hidden), cfg.normalize_observations),
    )


def init_params(nets: Networks, key: jax.Array, obs_size: int) -> Params:
    key_actor, key_critic = jax.random.split(key)
    obs = jnp.zeros((obs_size,), jnp.float32)
    return Params(actor=nets.actor.init(key_actor, obs), critic=nets.critic.init(key_critic, obs))


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    """Adam (eps 1e-5, as Stable-Baselines3 sets it) after global-norm clipping."""
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=1e-5))


def gae(
    reward: jax.Array,
    value: jax.Array,
    next_value: jax.Array,
    terminated: jax.Array,
    done: jax.Array,
    gamma: float,
    lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation over a rollout.

    Args (all ``[T, N]``): ``reward`` r_t; ``value`` V(s_t); ``next_value`` V(s_{t+1}) where
    s_{t+1} is the true next state (before any auto-reset, so on truncation it is the last
    state of the episode); ``terminated`` 1 where the task ended the episode at t (no
    bootstrap); ``done`` 1 where the episode ended at t for any reason (the advantage
    recursion stops there). The last step of the rollout bootstraps with ``next_value``.

    Returns ``(advantage [T, N], return [T, N])`` with return = advantage + value.
    """
    not_term = 1.0 - terminated
    not_done = 1.0 - done
    delta = reward + gamma * next_value * not_term - value

    def body(adv_next, inp):
        d, nd = inp
        adv = d + gamma * lam * nd * adv_next
        return adv, adv

    _, adv = jax.lax.scan(body, jnp.zeros_like(delta[0]), (delta, not_done), reverse=True)
    return adv, adv + value


def clipped_surrogate_loss(ratio: jax.Array, adv: jax.Array, clip_eps: float) -> jax.Array:
    """``-mean(min(ratio A, clip(ratio, 1 - eps, 1 + eps) A))`` over ``[M]`` samples."""
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return -jnp.mean(jnp.minimum(ratio * adv, clipped * adv))


class LossInfo(NamedTuple):
    policy_loss: jax.Array
    value_loss: jax.Array
    entropy: jax.Array
    approx_kl: jax.Array
    clip_frac: jax.Array


def ppo_loss(
    params: Params, nets: Networks, batch: Batch, cfg: PPOConfig
) -> tuple[jax.Array, LossInfo]:
    """The PPO loss of one minibatch (``batch`` fields ``[M, ...]``): scalar and diagnostics.

    loss = -mean(min(ratio A, clip(ratio, 1 - eps, 1 + eps) A)) + vf_coef mean((R - V)^2)
           - ent_coef entropy, with A normalised over the minibatch when configured.
    """
    mean, log_std = nets.actor.apply(params.actor, batch.obs)
    log_prob = gaussian_log_prob(batch.action, mean, log_std)
    value = nets.critic.apply(params.critic, batch.obs)
    adv = batch.advantage
    if cfg.normalize_advantages:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    log_ratio = log_prob - batch.log_prob
    ratio = jnp.exp(log_ratio)
    policy_loss = clipped_surrogate_loss(ratio, adv, cfg.clip_eps)
    value_loss = jnp.mean((batch.ret - value) ** 2)
    entropy = gaussian_entropy(log_std)
    loss = policy_loss + cfg.vf_coef * value_loss - cfg.ent_coef * entropy
    info = LossInfo(
        policy_loss=policy_loss,
        value_loss=value_loss,
        entropy=entropy,
        approx_kl=jnp.mean((ratio - 1.0) - log_ratio),
        clip_frac=jnp.mean((jnp.abs(ratio - 1.0) > cfg.clip_eps).astype(jnp.float32)),
    )
    return loss, info


def update(
    params: Params,
    opt_state: optax.OptState,
    batch: Batch,
    key: jax.Array,
    nets: Networks,
    optimizer: optax.GradientTransformation,
    cfg: PPOConfig,
) -> tuple[Params, optax.OptState, LossInfo]:
    """``n_epochs`` passes over ``batch`` (fields ``[B, ...]``) in shuffled minibatches.

    Each epoch draws a fresh permutation and drops the last ``B mod minibatch_size`` samples
    (a fixed shape under ``jit``). Returns the new parameters, optimiser state and the
    diagnostics averaged over all minibatches.
    """
    n = batch.obs.shape[0]
    n_mb = n // cfg.minibatch_size
    grad_fn = jax.value_and_grad(ppo_loss, has_aux=True)

    def minibatch_step(carry, mb):
        params, opt_state = carry
        (_, info), grads = grad_fn(params, nets, mb, cfg)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), info

    def epoch(carry, key_perm):
        perm = jax.random.permutation(key_perm, n)[: n_mb * cfg.minibatch_size]
        mbs = jax.tree.map(
            lambda x: x[perm].reshape((n_mb, cfg.minibatch_size) + x.shape[1:]), batch
        )
        return jax.lax.scan(minibatch_step, carry, mbs)

    (params, opt_state), infos = jax.lax.scan(
        epoch, (params, opt_state), jax.random.split(key, cfg.n_epochs)
    )
    return params, opt_state, jax.tree.map(jnp.mean, infos)
