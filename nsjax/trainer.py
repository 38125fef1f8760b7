"""The one rollout-train step, and the scanned, vmapped training built from it.

``make_train(cfg, env)`` returns a ``Trainer`` whose functions are pure:

* ``init(key) -> TrainState`` (one seed);
* ``step(state, key) -> (state, StepInfo)``: roll out ``n_envs`` envs for ``n_steps``
  (``lax.scan``), let every novelty term score the rollout, mix the scores into the rewards
  (``mix_rewards``, the one place), compute GAE, run the PPO epochs, train the novelty terms on
  the same rollout; the deterministic evaluation episodes of the policy that collected the
  rollout share the rollout's scan (thesis sections 3.2, 6.2, 7);
* ``run_chunk(state, seed_key, n) -> (state, StepInfo [n])``: ``n`` steps under ``lax.scan``,
  the key of iteration i being ``iteration_key(seed_key, i)``;
* ``start_policy(state, key) -> TrainState``: the next policy of a multi-policy run (thesis
  Algorithm 3): a fresh ``init`` (PPO parameters, optimiser, envs, iteration count, best
  actor), each novelty term restarted by its ``start_policy`` (the archive kept);
* ``restart_envs(state, key) -> TrainState``: fresh training episodes (a resumed host-env run);
* ``start_policy`` and ``restart_envs`` release the training states they drop
  (``envs.base.release``: a host env's simulator is freed for reuse);
* ``end_policy(state, actors, key) -> (state, metrics)``: after a policy, each term's
  end-of-policy work with its last actors (stacked ``[A, ...]``): the archive collects state
  windows, trains a linear AE on them and adds it (thesis section 6.3), all in one compiled
  function (``Trainer.ends_policy`` says whether any term has such work).

The novelty terms come from ``nsjax.novelty.modes`` (the one place a mode is named); this
module only calls their ``NoveltyTerm`` methods.

The state carries the best-evaluated actor so far (``BestPolicy``, updated inside the step), so
a run hands back the policy that solved the task even when the last one fell back. Beyond the
thesis (issue 20; docs/THESIS.md "A robust choice of the kept policy"): ``--eval-start-noise``
starts the evaluation episodes 1.. from moved starts (``nsjax.starts``), which only the choice
of that actor sees (``--best-by return|success``); alpha's fitness and the novelty terms see
episode 0, from the env's own start, as before.
``seed_keys(base_seed, seeds)`` gives each seed of a sweep its own keys.

Seeds are a ``vmap`` axis: ``jax.jit(jax.vmap(run_chunk, (0, 0, None)), static_argnums=2)``
trains many seeds in one program (``train.py`` does this; nothing here is jitted).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from envs.hooks import binds_simulators, release
from nsjax import config as config_lib
from nsjax import ppo
from nsjax.config import RunConfig
from nsjax.keys import iteration_key, seed_keys, step_keys
from nsjax.networks import update_obs_stats

__all__ = ["iteration_key", "make_train", "seed_keys", "step_keys"]  # the keys: nsjax.keys
from nsjax.novelty import NoveltyTerm, PolicyEnd, mix_rewards, modes
from nsjax.novelty.chosen import NONE, Chosen
from nsjax.rollout import (
    Transition,
    evaluate_transitions,
    rollout,
    rollout_and_evaluate_transitions,
    summarize_episodes,
)
from nsjax.starts import evaluation_starts, require_planar_ball


@flax.struct.dataclass
class BestPolicy:
    """The actor with the best deterministic evaluation so far (Stable-Baselines3's
    ``EvalCallback`` keeps a ``best_model`` for the same reason: a policy that escaped a
    deceptive optimum may fall back into it later, thesis figure 32).

    ``--best-by return`` (the default) compares the mean evaluation return; ``--best-by
    success`` first the fraction of evaluation episodes that reached the goal, then the
    return (``eval_success`` is ``None`` under ``return``: the state has the layout of earlier
    checkpoints). With ``--eval-start-noise`` both are over all the evaluation episodes, the
    moved starts included."""

    actor: Any  # actor parameters, as ``TrainState.params.actor``
    eval_return: jax.Array  # [] float32, its mean evaluation return (-inf before the first)
    iteration: jax.Array  # [] int32, the iteration whose rollout it collected (-1 before)
    eval_success: Any = None  # [] float32 with --best-by success (-inf before), else None


def no_best(actor: Any, by: str = "return") -> BestPolicy:
    """The ``BestPolicy`` before any evaluation (``by``: ``config.BEST_BY``): any first
    evaluation improves on it."""
    success = jnp.float32(-jnp.inf) if by == "success" else None
    return BestPolicy(
        actor=actor,
        eval_return=jnp.float32(-jnp.inf),
        iteration=jnp.int32(-1),
        eval_success=success,
    )


def update_best(
    best: BestPolicy,
    actor: Any,
    eval_return: jax.Array,
    iteration,
    eval_success: jax.Array | None = None,
) -> BestPolicy:
    """``best`` with ``actor`` in its place when its evaluation is strictly better, else as is:
    a higher ``eval_return []``; when ``best`` compares success (``no_best(..., "success")``),
    a higher ``eval_success []`` or an equal one with a higher return."""
    better = eval_return > best.eval_return
    success = None
    if best.eval_success is not None:
        success = jnp.asarray(eval_success, jnp.float32)
        tie = success == best.eval_success
        better = (success > best.eval_success) | (tie & better)
    pick = lambda new, old: jnp.where(better, new, old)
    return BestPolicy(
        actor=jax.tree.map(pick, actor, best.actor),
        eval_return=pick(eval_return, best.eval_return),
        iteration=pick(jnp.asarray(iteration, jnp.int32), best.iteration),
        eval_success=None if success is None else pick(success, best.eval_success),
    )


def best_of_policies(bests: BestPolicy) -> np.ndarray:
    """``[S]``: the index of the best of each seed's policies, from ``bests`` whose leaves are
    ``[P, S, ...]`` (NumPy), by the rule of ``update_best`` (the first of equals)."""
    ret = np.asarray(bests.eval_return)
    if bests.eval_success is None:
        return np.argmax(ret, axis=0)
    success = np.asarray(bests.eval_success)
    top = success == success.max(axis=0, keepdims=True)
    return np.argmax(np.where(top, ret, -np.inf), axis=0)


@flax.struct.dataclass
class TrainState:
    """Everything one seed carries from one iteration to the next."""

    params: ppo.Params
    opt_state: Any
    env_state: Any  # batched env State [n_envs]
    episode_return: jax.Array  # [n_envs] task return of each env's running episode
    novelty: dict[str, Any]  # each novelty term's own state, by name
    iteration: jax.Array  # [] int32, iterations done
    best: BestPolicy  # the best-evaluated actor so far


class StepInfo(NamedTuple):
    """What one iteration reports: scalar metrics and the arrays the run directory keeps."""

    metrics: dict[str, jax.Array]  # scalars (see nsjax.driver.rundir)
    eval_xy: jax.Array  # [T_ep, 2] evaluation episode 0's behaviour trajectory
    eval_len: jax.Array  # [] its length
    rollout_final_xy: jax.Array  # [n_envs, 2] where each env's first episode of the rollout ended
    actor: Any  # the actor that collected this rollout and was evaluated (for snapshots)


class Trainer(NamedTuple):
    cfg: RunConfig
    env: Any
    nets: ppo.Networks
    terms: tuple[NoveltyTerm, ...]
    init: Any
    step: Any
    run_chunk: Any
    start_policy: Any
    end_policy: Any
    restart_envs: Any
    ends_policy: bool  # some term has end-of-policy work (``end_policy`` does something)


def _first_end_xy(tr: Transition) -> jax.Array:
    """``[N, 2]``: behaviour at each env's first episode end in the rollout, else its last step."""
    t = tr.done.shape[0]
    first = jnp.argmax(tr.done > 0, axis=0)
    idx = jnp.where(jnp.any(tr.done > 0, axis=0), first, t - 1)
    return jnp.take_along_axis(tr.xy, idx[None, :, None], axis=0)[0]


def _score_terms(
    terms: tuple[NoveltyTerm, ...], novelty: dict[str, Any], tr: Transition, iteration
) -> tuple[dict[str, Any], list, dict[str, jax.Array]]:
    """Step 2: every term scores the rollout ``tr`` -> (their states, ``[(score [T, N],
    weight), ...]`` for ``mix_rewards``, their metrics)."""
    metrics: dict[str, jax.Array] = {}
    scored = []
    novelty = dict(novelty)
    for term in terms:
        novelty[term.name], score, weight, m = term.score(novelty[term.name], tr, iteration)
        scored.append((score, weight))
        metrics.update(m)
    return novelty, scored, metrics


def _ppo_step(
    cfg: RunConfig,
    nets: ppo.Networks,
    optimizer: Any,
    state: TrainState,
    tr: Transition,
    reward: jax.Array,
    key: jax.Array,
) -> tuple[ppo.Params, Any, Any]:
    """Step 3: GAE on the mixed ``reward [T, N]`` (bootstrap on truncation) and the PPO update
    -> (params, optimiser state, the update's info)."""
    value = nets.critic.apply(state.params.critic, tr.obs)
    next_value = nets.critic.apply(state.params.critic, tr.next_obs)
    adv, ret = ppo.gae(
        reward, value, next_value, tr.terminated, tr.done, cfg.ppo.gamma, cfg.ppo.gae_lambda
    )
    flat = lambda x: x.reshape((-1,) + x.shape[2:])
    batch = ppo.Batch(
        obs=flat(tr.obs),
        action=flat(tr.action),
        log_prob=flat(tr.log_prob),
        advantage=flat(adv),
        ret=flat(ret),
    )
    params, opt_state, info = ppo.update(
        state.params, state.opt_state, batch, key, nets, optimizer, cfg.ppo
    )
    if cfg.ppo.normalize_observations:  # the next rollout's statistics, this one's kept
        params = ppo.Params(  # for the update above (its log-probs were taken under them)
            actor=update_obs_stats(params.actor, tr.obs),
            critic=update_obs_stats(params.critic, tr.obs),
        )
    return params, opt_state, info


def _train_terms(
    terms: tuple[NoveltyTerm, ...],
    novelty: dict[str, Any],
    tr: Transition,
    ev_tr: Transition,
    fitness: jax.Array,
    key: jax.Array,
    metrics: dict[str, jax.Array],
) -> dict[str, Any]:
    """Step 4: the terms train on the rollout they just scored (alpha: on the ``fitness []``);
    their metrics go into ``metrics``."""
    for term, k in zip(terms, jax.random.split(key, max(len(terms), 1)), strict=False):
        novelty[term.name], f, m = term.score_evaluation(novelty[term.name], ev_tr, fitness)
        metrics.update(m)
        novelty[term.name], m = term.update(novelty[term.name], tr, k, f)
        metrics.update(m)
    return novelty


def _finished_episodes(episode_return: jax.Array, tr: Transition) -> tuple[jax.Array, jax.Array]:
    """Episode bookkeeping -> (each env's running task return ``[N]`` after the rollout, the
    mean task return ``[]`` of the episodes that finished in it, NaN if none did)."""

    def ep_body(running, inp):
        r, d = inp
        running = running + r
        return running * (1.0 - d), (running * d, d)

    episode_return, (finished, ends) = jax.lax.scan(ep_body, episode_return, (tr.reward, tr.done))
    n_ends = ends.sum()
    train_return = jnp.where(n_ends > 0, finished.sum() / jnp.maximum(n_ends, 1), jnp.nan)
    return episode_return, train_return


def _new_state(
    state: TrainState, params, opt_state, env_state, episode_return, novelty, ev_all
) -> TrainState:
    """The state after one iteration; the best actor compared on every evaluation episode."""
    return TrainState(
        params=params,
        opt_state=opt_state,
        env_state=env_state,
        episode_return=episode_return,
        novelty=novelty,
        iteration=state.iteration + 1,
        best=update_best(
            state.best,
            state.params.actor,
            ev_all.ret.mean(),
            state.iteration,
            ev_all.success.mean(),
        ),
    )


def _make_collect(cfg: RunConfig, env: Any, nets: ppo.Networks, ep_len: int) -> Any:
    """Step 1 as ``collect(state, key_reset, key_roll, key_eval) -> (env_state, tr [T, N],
    ev_tr, ev, ev_all)``: the rollout (env state carried over; episodes that end restart from a
    fresh state) and the deterministic evaluation of the same policy (the fitness of thesis
    6.2, taken at the end of each rollout as the thesis's callback did), in one scan when the
    evaluation episodes fit in it; ``ev``: what alpha, the terms and the record see, ``ev_all``:
    what ``--best-by`` compares (every episode)."""
    reset_batch = jax.vmap(env.reset)
    fused_eval = ep_len <= cfg.n_steps  # evaluation episodes fit in the rollout's scan
    n_eval = cfg.ppo.n_eval_episodes
    start_noise = cfg.eval_start_noise
    if start_noise > 0:
        require_planar_ball(env)

    def eval_reset(key: jax.Array) -> Any:
        """The evaluation episodes' starts ``[n_eval]``: the env's resets, or with
        ``--eval-start-noise`` episode 0's and the others moved (``nsjax.starts``)."""
        if start_noise > 0:
            return evaluation_starts(env, key, n_eval, start_noise)
        return reset_batch(jax.random.split(key, n_eval))

    def collect(state: TrainState, key_reset, key_roll, key_eval):
        if fused_eval:  # (first: a host env pool resets these on the free envs they bind)
            eval_state = eval_reset(key_eval)
        reset_state = reset_batch(jax.random.split(key_reset, cfg.n_envs))
        if fused_eval:
            env_state, tr, ev_tr = rollout_and_evaluate_transitions(
                env,
                nets,
                state.params,
                state.env_state,
                reset_state,
                eval_state,
                key_roll,
                cfg.n_steps,
                ep_len,
            )
        else:
            env_state, tr = rollout(
                env, nets, state.params, state.env_state, reset_state, key_roll, cfg.n_steps
            )
            starts = eval_reset(key_eval) if start_noise > 0 else None
            ev_tr = evaluate_transitions(
                env, nets, state.params, key_eval, n_eval, ep_len, start=starts
            )
        ev_all = summarize_episodes(ev_tr)  # what --best-by compares: every episode
        if start_noise > 0:
            # alpha's fitness, the novelty terms and the run's record see episode 0 alone, from
            # the env's own start, n_eval times: the thesis's deterministic evaluation (its
            # 8 episodes are one), so the moved starts change which actor is kept, not training
            ev_tr = jax.tree.map(lambda x: jnp.broadcast_to(x[:, :1], x.shape), ev_tr)
            ev = summarize_episodes(ev_tr)
        else:
            ev = ev_all
        return env_state, tr, ev_tr, ev, ev_all

    return collect


def _make_end_policy(cfg: RunConfig, env: Any, nets, terms, ep_len: int) -> tuple[Any, bool]:
    """``(end_policy(state, actors, key) -> (state, metrics), whether any term ends a
    policy)``: each ending term's work with the policy's last actors."""
    ending = [t for t in terms if t.ends_policy]
    # an env whose lanes bind simulators (host envs): the AE's windows are collected in passes
    # of as many lanes as the evaluation has, so no more of them live than training and
    # evaluation use (MJX: all at once)
    collect_lanes = cfg.ppo.n_eval_episodes if binds_simulators(env) else None
    policy_end = PolicyEnd(env=env, nets=nets, episode_length=ep_len, lanes=collect_lanes)

    def end_policy(
        state: TrainState, actors: Any, key: jax.Array
    ) -> tuple[TrainState, dict[str, jax.Array]]:
        if not ending:
            raise ValueError(f"--novelty {cfg.novelty} has no term with end-of-policy work")
        # one ending term takes the key itself (the archive's numbers as before); several
        # split it
        keys = [key] if len(ending) == 1 else list(jax.random.split(key, len(ending)))
        novelty, metrics = dict(state.novelty), {}
        for term, k in zip(ending, keys, strict=True):
            novelty[term.name], m = term.end_policy(novelty[term.name], actors, k, policy_end)
            metrics.update(m)
        return state.replace(novelty=novelty), metrics

    return end_policy, bool(ending)


def make_train(cfg: RunConfig, env: Any, chosen: Chosen = NONE) -> Trainer:
    """Build the pure training functions for ``cfg`` on ``env`` (an ``envs.make`` env);
    ``chosen``: the earlier run's AEs of ``--block`` and ``--mimic`` (``nsjax.novelty.chosen``,
    read by ``nsjax.driver.selection``)."""
    modes.validate(cfg)
    obs_size, act_size = env.observation_size, env.action_size
    nets = ppo.make_networks(cfg.ppo, act_size)
    optimizer = ppo.make_optimizer(cfg.ppo)
    terms = modes.terms(cfg, obs_size, chosen)
    reset_batch = jax.vmap(env.reset)
    ep_len = config_lib.episode_length(cfg)
    collect = _make_collect(cfg, env, nets, ep_len)

    def init(key: jax.Array) -> TrainState:
        key_params, key_env, key_terms = jax.random.split(key, 3)
        params = ppo.init_params(nets, key_params, obs_size)
        term_keys = jax.random.split(key_terms, max(len(terms), 1))
        return TrainState(
            params=params,
            opt_state=optimizer.init(params),
            env_state=reset_batch(jax.random.split(key_env, cfg.n_envs)),
            episode_return=jnp.zeros((cfg.n_envs,), jnp.float32),
            novelty={t.name: t.init(k) for t, k in zip(terms, term_keys, strict=False)},
            iteration=jnp.int32(0),
            best=no_best(params.actor, cfg.best_by),
        )

    def step(state: TrainState, key: jax.Array) -> tuple[TrainState, StepInfo]:
        key_reset, key_roll, key_update, key_terms, key_eval = step_keys(key)
        env_state, tr, ev_tr, ev, ev_all = collect(state, key_reset, key_roll, key_eval)
        # novelty scores, mixed into the rewards before GAE: the one place
        novelty, scored, metrics = _score_terms(terms, state.novelty, tr, state.iteration)
        reward = mix_rewards(tr.reward, scored)
        params, opt_state, info = _ppo_step(cfg, nets, optimizer, state, tr, reward, key_update)
        novelty = _train_terms(terms, novelty, tr, ev_tr, ev.ret.mean(), key_terms, metrics)
        episode_return, train_return = _finished_episodes(state.episode_return, tr)
        metrics.update(
            train_return=train_return,
            success_rate=jnp.mean(jnp.max(tr.success, axis=0)),
            eval_return=ev.ret.mean(),
            eval_success=ev.success.mean(),
            reward_mean=reward.mean(),
            task_reward_mean=tr.reward.mean(),
            **info._asdict(),
        )
        if cfg.eval_start_noise > 0:  # every evaluation episode, the moved starts included
            metrics.update(
                eval_starts_return=ev_all.ret.mean(), eval_starts_success=ev_all.success.mean()
            )
        new_state = _new_state(state, params, opt_state, env_state, episode_return, novelty, ev_all)
        out = StepInfo(
            metrics=metrics,
            eval_xy=ev.xy,
            eval_len=ev.length[0],
            rollout_final_xy=_first_end_xy(tr),
            actor=state.params.actor,
        )
        return new_state, out

    def run_chunk(state: TrainState, seed_key: jax.Array, n: int) -> tuple[TrainState, StepInfo]:
        def body(s, _):
            return step(s, iteration_key(seed_key, s.iteration))

        return jax.lax.scan(body, state, None, length=n)

    def start_policy(state: TrainState, key: jax.Array) -> TrainState:
        release(env, state.env_state)  # the old policy's training episodes are dropped
        fresh = init(key)
        novelty = {
            t.name: t.start_policy(state.novelty[t.name], fresh.novelty[t.name]) for t in terms
        }
        return fresh.replace(novelty=novelty)

    def restart_envs(state: TrainState, key: jax.Array) -> TrainState:
        """Fresh training episodes (a resumed run on host envs, whose simulators' state is not
        part of the JAX state); the old training states are released."""
        release(env, state.env_state)
        return state.replace(
            env_state=reset_batch(jax.random.split(key, cfg.n_envs)),
            episode_return=jnp.zeros_like(state.episode_return),
        )

    end_policy, ends_policy = _make_end_policy(cfg, env, nets, terms, ep_len)
    return Trainer(
        cfg=cfg,
        env=env,
        nets=nets,
        terms=terms,
        init=init,
        step=step,
        run_chunk=run_chunk,
        start_policy=start_policy,
        end_policy=end_policy,
        restart_envs=restart_envs,
        ends_policy=ends_policy,
    )
