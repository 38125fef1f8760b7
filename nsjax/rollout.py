"""Rollouts: the one episode loop (``unroll``), the scanned training rollout and the
deterministic evaluation episodes.

Thesis section 3.2 (PPO's data collection, Stable-Baselines3 semantics) and section 6.2 (the
evaluation episodes whose mean return is the "fitness" the dynamic alpha compares).

``unroll(env, act, state, key, n_steps, ...)`` is the only loop over env steps (as Brax's
``acting.generate_unroll``): ``act(obs, key) -> (action, log_prob)`` is the policy, the action
is clipped to the env's bounds, and an env whose episode ends restarts from ``reset_state``
(``where_done``). Training (``rollout``), evaluation (``evaluate``, ``rollout_and_evaluate``),
the GIF episodes (``episode_qpos``) and eval.py's UR5 IK counting and walker gaits all call it.

Env state is carried across rollouts, as Stable-Baselines3 carries its vectorised envs: an
episode that ends inside a rollout is replaced by a fresh start (drawn once per rollout), and
the transition keeps the true final observation so GAE can bootstrap on truncation.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from envs.facts import ACTION_HIGH, ACTION_LOW, terminated
from envs.hooks import park, release, repeat_first
from nsjax.networks import gaussian_log_prob
from nsjax.ppo import Networks, Params

if TYPE_CHECKING:
    from envs.base import State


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
    extra: Any = None  # [T, N, ...]     ``unroll``'s ``extra(state)`` after the step, if asked


def episode_starts(done: jax.Array) -> jax.Array:
    """``[T, N]`` flags of the steps that begin an episode segment of the rollout: step 0 and
    every step after a ``done [T, N]``."""
    return jnp.concatenate([jnp.ones_like(done[:1]), done[:-1]], axis=0)


def where_done(done: jax.Array, new: Any, old: Any) -> Any:
    """``new`` where ``done [B]`` (or ``[]``), else ``old``, leaf by leaf (states of ``[B, ...]``
    leaves): the auto-reset of an env whose episode ended."""

    def pick(n, o):
        d = jnp.reshape(done, done.shape + (1,) * (n.ndim - done.ndim)).astype(bool)
        return jnp.where(d, n, o)

    return jax.tree.map(pick, new, old)


def _success(state: State) -> jax.Array:
    return state.metrics.get("success", jnp.zeros_like(state.reward))


#: a policy for ``unroll``: ``(obs [B, obs_dim], key) -> (action [B, act_dim], log_prob [B])``
Act = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]


def unroll(
    env: Any,
    act: Act,
    state: State,
    key: jax.Array,
    n_steps: int,
    reset_state: State | None = None,
    extra: Callable[[State], Any] | None = None,
    batched: bool = True,
    xs: Any = None,
) -> tuple[State, Transition]:
    """``n_steps`` env steps of ``act`` from ``state`` under ``lax.scan``.

    ``act(obs, key_t)`` gives ``(action, log_prob)`` (``key_t``: step t's key, split from
    ``key``); the env gets the action clipped to its bounds, the transition the unclipped one.
    An env whose episode ends restarts from ``reset_state`` (None: it steps on as it is);
    ``extra(next_state)`` adds what else a caller records (``Transition.extra``, e.g. MuJoCo's
    ``qpos``). ``batched``: ``state`` holds ``[B]`` envs (``vmap`` of ``env.step``), else one.
    ``xs``: what ``act`` gets at step t instead of a key (leaves ``[n_steps, ...]``, e.g. noise
    drawn up front; ``key`` is then unused).
    Returns the state after the last step and the ``Transition`` (``[n_steps, B, ...]``).
    """
    step_fn = jax.vmap(env.step) if batched else env.step
    behavior = jax.vmap(env.behavior) if batched else env.behavior

    def body(state, key_t):
        action, log_prob = act(state.obs, key_t)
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
            extra=None if extra is None else extra(nstate),
        )
        carry = nstate if reset_state is None else where_done(nstate.done, reset_state, nstate)
        return carry, tr

    return jax.lax.scan(body, state, jax.random.split(key, n_steps) if xs is None else xs)


def gaussian_act(
    nets: Networks, actor: Any, noise_scale: jax.Array | float = 1.0, drawn: bool = False
) -> Act:
    """The PPO actor as an ``unroll`` policy: ``mean + exp(log_std) * N(0, 1) * noise_scale``
    (``noise_scale`` ``[B]`` per env, or a scalar; 0: the mean action) and its log-probability.
    ``drawn``: the policy gets step t's standard-normal noise ``[B, act_dim]`` itself in place
    of a key (``unroll``'s ``xs``)."""

    def act(obs, key_t):
        mean, log_std = nets.actor.apply(actor, obs)
        scale = jnp.asarray(noise_scale)
        scale = scale[:, None] if scale.ndim == 1 else scale
        z = key_t if drawn else jax.random.normal(key_t, mean.shape)
        noise = z * scale
        action = mean + jnp.exp(log_std) * noise
        return action, gaussian_log_prob(action, mean, log_std)

    return act


def mean_act(nets: Networks, actor: Any) -> Act:
    """The PPO actor's mean action as an ``unroll`` policy (log-probability 0: not used)."""

    def act(obs, key_t):
        del key_t
        mean, _ = nets.actor.apply(actor, obs)
        return mean, jnp.zeros(mean.shape[:-1], mean.dtype)

    return act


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
    act = gaussian_act(nets, params.actor, sample, drawn=noise is not None)
    return unroll(env, act, state, key, n_steps, reset_state, xs=noise)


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
    env: Any,
    nets: Networks,
    params: Params,
    key: jax.Array,
    n_episodes: int,
    length: int,
    start: State | None = None,
) -> Transition:
    """``evaluate``'s episodes before ``summarize_episodes``: ``Transition [length, E, ...]``
    (each env's first episode, then a parked lane: ``envs.base.park``). Lanes still in an
    episode at the end are released (``envs.base.release``). ``start``: the episodes' starts
    ``[E]`` (default: ``env.reset`` of ``jax.random.split(key, E)``)."""
    if start is None:
        start = jax.vmap(env.reset)(jax.random.split(key, n_episodes))
    state = start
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
        qpos = lambda s: s.pipeline_state.qpos
        act = mean_act(nets, params.actor)
        _, tr = unroll(env, act, state, key, env.episode_length, extra=qpos, batched=False)
        return jnp.concatenate([state.pipeline_state.qpos[None], tr.extra]), tr.done

    qpos, done = jax.device_get(run(key))
    ends = np.flatnonzero(done)
    return qpos if ends.size == 0 else qpos[: ends[0] + 2]
