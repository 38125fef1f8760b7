"""The scanned rollout: auto-reset keeps the true final observation, truncation and termination
stay apart, and the evaluation episodes stop counting after they end."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from probe_env import Probe

from envs.base import EpisodeWrapper
from nsjax import ppo
from nsjax.config import PPOConfig
from nsjax.rollout import evaluate, rollout


@pytest.fixture(scope="module")
def setup():
    env = EpisodeWrapper(Probe(terminate=True), 6, 1)
    nets = ppo.make_networks(PPOConfig(), 1)
    params = ppo.init_params(nets, jax.random.key(0), 2)
    # a policy that always pushes right (+1 after clipping): mean 5
    actor = jax.tree.map(jnp.zeros_like, params.actor)
    actor["params"]["MLP_0"]["Dense_2"]["bias"] = jnp.array([5.0])
    actor["params"]["log_std"] = jnp.array([-20.0])
    return env, nets, params.replace(actor=actor)


def test_rollout_resets_and_keeps_final_obs(setup):
    env, nets, params = setup
    n = 3
    start = jax.vmap(env.reset)(jax.random.split(jax.random.key(1), n))
    # fixed starts: x = 0.45 (reaches 0.5 band after one step), -1 and 0.0
    xs = jnp.array([0.3, -1.0, 0.0])
    start = start.replace(pipeline_state=xs, obs=jnp.stack([xs, jnp.abs(xs - 0.5)], -1))
    _, tr = jax.jit(lambda s, k: rollout(env, nets, params, s, s, k, 12))(start, jax.random.key(2))
    done, term = np.asarray(tr.done), np.asarray(tr.terminated)
    # env 0: 0.3 -> 0.5 hits the goal band at step 0, then restarts from 0.3 each time
    assert done[0, 0] == 1 and term[0, 0] == 1
    np.testing.assert_allclose(tr.next_obs[0, 0, 0], 0.5, atol=1e-5)  # final obs, not the reset
    np.testing.assert_allclose(tr.obs[1, 0, 0], 0.3, atol=1e-6)  # next step starts fresh
    # env 1: from -1 it needs 7.5 steps: the 6-step time limit truncates it (no termination)
    assert done[5, 1] == 1 and term[5, 1] == 0
    np.testing.assert_allclose(tr.next_obs[5, 1, 0], 0.2, atol=1e-5)
    # env 2: 0.0 -> 0.2 -> 0.4 -> 0.6: never within 0.05 of 0.5, truncated at step 5
    assert term[:, 2].sum() == 0 and done[5, 2] == 1 and done[11, 2] == 1


def test_evaluate_masks_after_the_end(setup):
    env, nets, params = setup
    ev = jax.jit(lambda k: evaluate(env, nets, params, k, 4, 6))(jax.random.key(3))
    lengths = np.asarray(ev.length)
    assert np.all((lengths >= 1) & (lengths <= 6))
    assert ev.xy.shape == (6, 2)
    # episode 0's trajectory is frozen at its last live step
    np.testing.assert_allclose(ev.xy[int(lengths[0]) - 1 :, 0], ev.xy[int(lengths[0]) - 1, 0])
    # returns are sums of -|x - 0.5| over live steps only: bounded by the episode length
    assert np.all(np.asarray(ev.ret) >= -1.5 * lengths)


def test_fused_evaluation_equals_separate(setup):
    """Evaluating inside the rollout's scan gives what a separate evaluation gives."""
    from nsjax.rollout import rollout_and_evaluate

    env, nets, params = setup
    actor = {"params": {**params.actor["params"], "log_std": jnp.array([-0.5])}}
    actor["params"]["MLP_0"] = jax.tree.map(lambda x: x + 0.1, actor["params"]["MLP_0"])
    params = params.replace(actor=actor)
    reset = jax.vmap(env.reset)
    train = reset(jax.random.split(jax.random.key(5), 3))
    k_eval, k_roll = jax.random.key(6), jax.random.key(7)

    @jax.jit
    def both():
        fused = rollout_and_evaluate(
            env, nets, params, train, train, reset(jax.random.split(k_eval, 4)), k_roll, 8, 6
        )
        plain = rollout(env, nets, params, train, train, k_roll, 8)
        return fused, plain, evaluate(env, nets, params, k_eval, 4, 6)

    (state_f, tr_f, ev_f), (state_p, tr_p), ev_p = both()
    for a, b in zip(ev_f, ev_p, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    assert tr_f.obs.shape == tr_p.obs.shape == (8, 3, 2)
    assert state_f.obs.shape == state_p.obs.shape == (3, 2)
