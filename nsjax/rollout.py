"""Rollouts: the scanned training rollout and the deterministic evaluation episodes.

Thesis section 3.2 (PPO's data collection, Stable-Baselines3 semantics) and section 6.2 (the
evaluation episodes whose mean return is the "fitness" the dynamic alpha compares).

Env state is carried across rollouts, as Stable-Baselines3 carries its vectorised envs: an
episode that ends inside a rollout is replaced by a fresh start (drawn once per rollout), and
the transition keeps the true final observation so GAE can bootstrap on truncation.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.base import ACTION_HIGH, ACTION_LOW, State, park, release, repeat_first, terminated
from nsjax.networks import gaussian_log_prob
from nsjax.ppo import Networks, Params


class Transition(NamedTuple):
    """One rollout, every field ``[T, N, ...]`` (T steps of N envs)."""

    obs: jax.Array  # [T, N, obs_dim]  s_t
    action: jax.Array  # [T, N, act_dim] the unclipped Gaussian sample
    log_prob: jax.Array  # [T, N]
    reward: jax.Array  # [T, N]          task reward r_t
    done: jax.Array  # [T, N]            the episode ended at t (any reason)
    terminated: jax.Array  # [T, N]      the task ended it (no bootstrap)
    next_obs: jax.Array  # [T, N, obs_dim] s_{t+1} before any auto-reset
    xy: jax.Array  # [T, N, 2]           behaviour coordinates after the step (before reset)
    success: jax.Array  # [T, N]         the goal was reached at t (0 for envs without one)


def episode_starts(done: jax.Array) -> jax.Array:
    """``[T, N]`` flags of the steps that begin an episode segment of the rollout: step 0 and
    every step after a ``done [T, N]``."""
    return jnp.concatenate([jnp.ones_like(done[:1]), done[:-1]], axis=0)


def _where_done(done: jax.Array, new: Any, old: Any) -> Any:
    def pick(n, o):
        d = jnp.reshape(done, done.shape + (1,) * (n.ndim - done.ndim)).astype(bool)
        return jnp.where(d, n, o)

    return jax.tree.map(pick, new, old)


def _success(state: State) -> jax.Array:
    return state.metrics.get("success", jnp.zeros_like(state.reward))


def _scan(
    env: Any,
    nets: Networks,
    params: Params,
    state: State,
    reset_state: State,
    key: jax.Array,
    n_steps: int,
    sample: jax.Array,
    noise: jax.Array | None = None,
) -> tuple[State, Transition]:
    """``n_steps`` of B envs; env b samples its action where ``sample [B]`` is 1, else takes the
    mean. Actions are clipped to the action bounds for the env; an env whose episode ends is
    replaced by its ``reset_state`` (the transition keeps the true final observation).

    The standard-normal noise of step t is ``normal(split(key, n_steps)[t], [B, act_dim])``,
    or, when given, ``noise [n_steps, B, act_dim]`` (``key`` unused): drawn up front, so lanes
    can be rolled out in passes with the same numbers."""
    step_fn = jax.vmap(env.step)
    behavior = jax.vmap(env.behavior)

    def body(state, x_t):
        mean, log_std = nets.actor.apply(params.actor, state.obs)
        z = jax.random.normal(x_t, mean.shape) if noise is None else x_t
        noise_t = z * sample[:, None]
        action = mean + jnp.exp(log_std) * noise_t
        log_prob = gaussian_log_prob(action, mean, log_std)
        nstate = step_fn(state, jnp.clip(action, ACTION_LOW, ACTION_HIGH))
        tr = Transition(
            obs=state.obs,
            action=action,
            log_prob=log_prob,
            reward=nstate.reward,
            done=nstate.done,
            terminated=terminated(nstate),
            next_obs=nstate.obs,
            xy=behavior(nstate),
            success=_success(nstate),
        )
        return _where_done(nstate.done, reset_state, nstate), tr

    xs = jax.random.split(key, n_steps) if noise is None else noise
    return jax.lax.scan(body, state, xs)


def rollout(
    env: Any,
    nets: Networks,
    params: Params,
    env_state: State,
    reset_state: State,
    key: jax.Array,
    n_steps: int,
    deterministic: bool = False,
) -> tuple[State, Transition]:
    """Roll ``n_steps`` of N envs with sampled actions (clipped to the action bounds for the env;
    ``deterministic``: the mean action).

    ``env_state`` and ``reset_state`` are batched states ``[N]``; an env whose episode ends is
    replaced by its ``reset_state``. Returns the env state after the rollout and the
    ``Transition`` of ``[n_steps, N, ...]`` arrays.
    """
    sample = jnp.full((env_state.obs.shape[0],), 0.0 if deterministic else 1.0, jnp.float32)
    return _scan(env, nets, params, env_state, reset_state, key, n_steps, sample)


def rollout_in_passes(
    env: Any,
    nets: Networks,
    params: Params,
    start: State,
    key: jax.Array,
    n_steps: int,
    lanes: int,
    deterministic: bool = False,
) -> Transition:
    """The ``Transition [n_steps, B, ...]`` of ``rollout(env, nets, params, start, start, key,
    n_steps, deterministic)``, stepping at most ``lanes`` of the B envs at a time.

    The B lanes (``start [B]``) run in ``P = ceil(B / lanes)`` passes of ``ceil(B / P)`` lanes,
    one after the other (a ``lax.scan``); each pass's final state is released
    (``envs.base.release``), so a host env serves one lane of every pass. The action noise of
    all B lanes is drawn up front (the values ``rollout`` draws), so the result does not depend
    on ``lanes`` to the bit; it may differ from ``rollout``'s in the last bit, where XLA fuses
    the in-scan draw with the action's arithmetic. The few lanes that pad the last pass are
    stepped and dropped.
    """
    b = start.obs.shape[0]
    n_passes = -(-b // max(lanes, 1))
    width = -(-b // n_passes)
    pad = n_passes * width
    act = env.action_size
    draw = lambda k: jax.random.normal(k, (b, act))  # rollout's draw of one step, [B, act]
    noise = jax.vmap(draw)(jax.random.split(key, n_steps))  # [T, B, act]
    noise = jnp.concatenate([noise, jnp.zeros((n_steps, pad - b, act), noise.dtype)], axis=1)
    noise = jnp.swapaxes(noise.reshape(n_steps, n_passes, width, act), 0, 1)  # [P, T, w, act]
    lane = jnp.arange(pad) % b  # the padding lanes repeat the first starts
    starts = jax.tree.map(lambda x: x[lane].reshape((n_passes, width) + x.shape[1:]), start)
    sample = jnp.full((width,), 0.0 if deterministic else 1.0, jnp.float32)

    def one_pass(carry, xs):
        s0, z = xs
        final, tr = _scan(env, nets, params, s0, s0, key, n_steps, sample, noise=z)
        release(env, final)
        return carry, tr

    _, tr = jax.lax.scan(one_pass, None, (starts, noise))  # leaves [P, T, w, ...]
    merge = lambda x: jnp.swapaxes(x, 0, 1).reshape((n_steps, pad) + x.shape[3:])[:, :b]
    return jax.tree.map(merge, tr)


class EvalResult(NamedTuple):
    """Deterministic evaluation episodes (thesis 6.2's fitness)."""

    ret: jax.Array  # [E] episode returns
    success: jax.Array  # [E] 1 where the goal was reached
    length: jax.Array  # [E] steps until the episode ended
    xy: jax.Array  # [T, 2] behaviour trajectory of episode 0 (frozen after it ends)


def first_episode(done: jax.Array) -> jax.Array:
    """``[T, E]`` 1.0 at the steps of each env's first episode in ``done [T, E]`` (its last
    step, the one that ends it, included), 0.0 after."""
    alive = jnp.cumprod(1.0 - done, axis=0)
    return jnp.concatenate([jnp.ones_like(alive[:1]), alive[:-1]], axis=0)  # before step t


def summarize_episodes(tr: Transition) -> EvalResult:
    """The first episode of each of E envs in ``tr`` (fields ``[T, E, ...]``): steps after its
    end do not count."""
    alive = first_episode(tr.done)
    length = alive.sum(axis=0)
    t = tr.done.shape[0]
    idx = jnp.minimum(jnp.arange(t), length[0].astype(jnp.int32) - 1)
    return EvalResult(
        ret=(alive * tr.reward).sum(axis=0),
        success=(alive * tr.success).max(axis=0),
        length=length,
        xy=tr.xy[idx, 0],
    )


def evaluate_transitions(
    env: Any, nets: Networks, params: Params, key: jax.Array, n_episodes: int, length: int
) -> Transition:
    """``evaluate``'s episodes before ``summarize_episodes``: ``Transition [length, E, ...]``
    (each env's first episode, then a parked lane: ``envs.base.park``). Lanes still in an
    episode at the end are released (``envs.base.release``)."""
    state = jax.vmap(env.reset)(jax.random.split(key, n_episodes))
    state = repeat_first(env, state)
    sample = jnp.zeros((n_episodes,), jnp.float32)
    final, tr = _scan(env, nets, params, state, park(env, state), key, length, sample)
    release(env, final)
    return tr


def evaluate(
    env: Any, nets: Networks, params: Params, key: jax.Array, n_episodes: int, length: int
) -> EvalResult:
    """Run ``n_episodes`` episodes of at most ``length`` steps with the mean action; episode e
    starts from ``env.reset(jax.random.split(key, n_episodes)[e])``. Lanes still in an episode
    at the end are released (``envs.base.release``); on an env whose every reset is the same
    start they are one episode, stepped once (``envs.base.repeat_first``)."""
    return summarize_episodes(evaluate_transitions(env, nets, params, key, n_episodes, length))


def rollout_and_evaluate(
    env: Any,
    nets: Networks,
    params: Params,
    env_state: State,
    reset_state: State,
    eval_state: State,
    key: jax.Array,
    n_steps: int,
    eval_length: int,
) -> tuple[State, Transition, EvalResult]:
    """``rollout`` of N envs and ``evaluate`` of E fresh envs (``eval_state [E]``) of the same
    policy in one scan, so the two share each sequential step (``eval_length <= n_steps``).

    Returns the N envs' state after the rollout, their ``Transition [n_steps, N, ...]`` and the
    evaluation of the E episodes' first ``eval_length`` steps. The E lanes' final states are
    released (``envs.base.release``: an evaluation lane that restarted is mid-episode). On an
    env whose every reset is the same start, the E episodes are one: lanes 1.. repeat lane 0's
    steps (``envs.base.repeat_first``), which alone is stepped.
    """
    state, train, ev = rollout_and_evaluate_transitions(
        env, nets, params, env_state, reset_state, eval_state, key, n_steps, eval_length
    )
    return state, train, summarize_episodes(ev)


def rollout_and_evaluate_transitions(
    env: Any,
    nets: Networks,
    params: Params,
    env_state: State,
    reset_state: State,
    eval_state: State,
    key: jax.Array,
    n_steps: int,
    eval_length: int,
) -> tuple[State, Transition, Transition]:
    """``rollout_and_evaluate`` with the evaluation episodes before ``summarize_episodes``:
    ``(state [N], train Transition [n_steps, N, ...], eval Transition [eval_length, E, ...])``
    (the archive scores the evaluation episodes' windows, ``--alpha-fitness mixed``)."""
    n, e = env_state.obs.shape[0], eval_state.obs.shape[0]
    eval_state = repeat_first(env, eval_state)
    cat = lambda a, b: jax.tree.map(lambda x, y: jnp.concatenate([x, y]), a, b)
    sample = jnp.concatenate([jnp.ones((n,)), jnp.zeros((e,))]).astype(jnp.float32)
    state, tr = _scan(
        env,
        nets,
        params,
        cat(env_state, eval_state),
        cat(reset_state, park(env, eval_state)),  # a finished evaluation lane is parked
        key,
        n_steps,
        sample,
    )
    train = jax.tree.map(lambda x: x[:, :n], tr)
    ev = jax.tree.map(lambda x: x[:eval_length, n:], tr)
    release(env, jax.tree.map(lambda x: x[n:], state))
    return jax.tree.map(lambda x: x[:n], state), train, ev


def episode_qpos(env: Any, nets: Networks, params: Params, key: jax.Array) -> np.ndarray:
    """One deterministic episode's MuJoCo ``qpos``, ``[T, nq]`` (host side, for GIFs)."""

    @jax.jit
    def run(key):
        state = env.reset(key)

        def body(state, _):
            mean, _ = nets.actor.apply(params.actor, state.obs)
            nstate = env.step(state, jnp.clip(mean, ACTION_LOW, ACTION_HIGH))
            return nstate, (nstate.pipeline_state.qpos, nstate.done)

        _, (qpos, done) = jax.lax.scan(body, state, None, length=env.episode_length)
        return jnp.concatenate([state.pipeline_state.qpos[None], qpos]), done

    qpos, done = jax.device_get(run(key))
    ends = np.flatnonzero(done)
    return qpos if ends.size == 0 else qpos[: ends[0] + 2]
