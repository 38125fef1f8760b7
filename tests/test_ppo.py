"""PPO: GAE against a plain-Python loop, the clipped loss by hand, learning a probe task, and
the novelty term reaching the advantages the update sees."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from probe_env import Probe

from envs.base import EpisodeWrapper
from nsjax import ppo
from nsjax.config import LSTMConfig, PPOConfig, RunConfig
from nsjax.novelty import mix_rewards
from nsjax.trainer import make_train


def gae_python(reward, value, next_value, terminated, done, gamma, lam):
    t_len, n = reward.shape
    adv = np.zeros_like(reward)
    for j in range(n):
        last = 0.0
        for t in reversed(range(t_len)):
            boot = 0.0 if terminated[t, j] else next_value[t, j]
            delta = reward[t, j] + gamma * boot - value[t, j]
            last = delta + (0.0 if done[t, j] else gamma * lam * last)
            adv[t, j] = last
    return adv, adv + value


def test_gae_matches_python_loop_with_truncation_and_termination():
    rng = np.random.default_rng(0)
    t_len, n = 12, 3
    reward, value, next_value = (rng.normal(size=(t_len, n)).astype(np.float32) for _ in range(3))
    done = np.zeros((t_len, n), np.float32)
    terminated = np.zeros((t_len, n), np.float32)
    done[4, 0] = terminated[4, 0] = 1.0  # termination: no bootstrap
    done[7, 1] = 1.0  # truncation: bootstrap with V(s'), recursion cut
    done[2, 2] = terminated[2, 2] = 1.0
    done[9, 2] = 1.0
    adv, ret = ppo.gae(*map(jnp.asarray, (reward, value, next_value, terminated, done)), 0.99, 0.95)
    adv_ref, ret_ref = gae_python(reward, value, next_value, terminated, done, 0.99, 0.95)
    np.testing.assert_allclose(adv, adv_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, ret_ref, rtol=1e-5, atol=1e-5)
    # truncation differs from termination only by the bootstrap term at that step
    adv_term, _ = ppo.gae(
        *map(jnp.asarray, (reward, value, next_value, np.maximum(terminated, done), done)),
        0.99,
        0.95,
    )
    assert float(adv_term[7, 1]) == pytest.approx(
        float(adv[7, 1]) - 0.99 * float(next_value[7, 1]), abs=1e-5
    )


def test_clipped_surrogate_by_hand():
    ratio = jnp.array([0.5, 1.0, 1.5, 0.7])
    adv = jnp.array([1.0, -1.0, 1.0, -2.0])
    # min(0.5, 0.8) = 0.5; min(-1, -1) = -1; min(1.5, 1.2) = 1.2; min(-1.4, -1.6) = -1.6
    expected = -(0.5 - 1.0 + 1.2 - 1.6) / 4
    assert float(ppo.clipped_surrogate_loss(ratio, adv, 0.2)) == pytest.approx(expected, abs=1e-6)


def test_ppo_loss_zero_at_old_policy_and_value_mse():
    cfg = PPOConfig(normalize_advantages=False)
    nets = ppo.make_networks(cfg, 1)
    params = ppo.init_params(nets, jax.random.key(0), 2)
    obs = jax.random.normal(jax.random.key(1), (5, 2))
    mean, log_std = nets.actor.apply(params.actor, obs)
    action = mean + 0.3
    from nsjax.networks import gaussian_log_prob

    logp = gaussian_log_prob(action, mean, log_std)
    adv = jnp.arange(5.0)
    ret = jnp.ones(5) * 2.0
    batch = ppo.Batch(obs=obs, action=action, log_prob=logp, advantage=adv, ret=ret)
    loss, info = ppo.ppo_loss(params, nets, batch, cfg)
    value = nets.critic.apply(params.critic, obs)
    # ratio is 1: the surrogate is -mean(A); the value loss is the plain MSE
    assert float(info.policy_loss) == pytest.approx(-2.0, abs=1e-5)
    assert float(info.value_loss) == pytest.approx(float(jnp.mean((ret - value) ** 2)), rel=1e-5)
    assert float(info.approx_kl) == pytest.approx(0.0, abs=1e-6)
    assert float(loss) == pytest.approx(-2.0 + 0.5 * float(info.value_loss), rel=1e-5)


def test_mix_rewards_weights():
    r = jnp.array([[1.0, 2.0]])
    s = jnp.array([[-1.0, 1.0]])
    np.testing.assert_allclose(mix_rewards(r, []), r)
    np.testing.assert_allclose(mix_rewards(r, [(s, 0.5)]), 0.5 * r + 0.5 * s)
    a = 0.3
    s2 = jnp.array([[0.2, 0.4]])
    both = mix_rewards(r, [(s2, 2 * a / 3), (s, 1 / 3)])
    np.testing.assert_allclose(both, (2 / 3) * ((1 - a) * r + a * s2) + s / 3, rtol=1e-6)


def _probe_cfg(novelty, iterations=40):
    return RunConfig(
        env="probe",
        novelty=novelty,
        iterations=iterations,
        n_envs=4,
        n_steps=64,
        ppo=PPOConfig(n_eval_episodes=4, n_epochs=4),
        lstm=LSTMConfig(ae_train_steps=3),
    )


@pytest.fixture(scope="module")
def probe_env():
    return EpisodeWrapper(Probe(), 16, 1)


def test_ppo_learns_probe_task(probe_env):
    cfg = _probe_cfg("none")
    tr = make_train(cfg, probe_env)
    keys = jax.random.split(jax.random.key(0), 2)
    state = jax.vmap(tr.init)(keys)
    run = jax.jit(jax.vmap(tr.run_chunk, (0, 0, None)), static_argnums=2)
    state, info = run(state, jax.random.split(jax.random.key(1), 2), cfg.iterations)
    ev = np.asarray(info.metrics["eval_return"])
    assert np.all(np.isfinite(ev))
    # start: about -8 (mean |x - 0.5| ~ 0.5 over 16 steps); optimum about -1.5
    assert np.all(ev[:, -5:].mean(axis=1) > ev[:, :3].mean(axis=1) + 2.0)
    assert np.all(ev[:, -5:].mean(axis=1) > -4.0)
    assert np.all(np.asarray(state.iteration) == cfg.iterations)


def test_novelty_changes_what_the_update_sees(probe_env):
    """The same rollout (same key, same params) with the LSTM term on gives other rewards and so
    another PPO update (the SB3 pitfall: rewards rewritten after GAE do nothing)."""
    outs = {}
    for nov in ("none", "lstm"):
        tr = make_train(_probe_cfg(nov, iterations=1), probe_env)
        state = tr.init(jax.random.key(3))
        new_state, info = jax.jit(tr.step)(state, jax.random.key(4))
        outs[nov] = (state, new_state, info.metrics)
    m_none, m_lstm = outs["none"][2], outs["lstm"][2]
    assert float(m_none["reward_mean"]) == pytest.approx(float(m_none["task_reward_mean"]))
    assert float(m_none["task_reward_mean"]) == pytest.approx(float(m_lstm["task_reward_mean"]))
    assert abs(float(m_lstm["reward_mean"]) - float(m_lstm["task_reward_mean"])) > 1e-3
    a_none = outs["none"][1].params.actor
    a_lstm = outs["lstm"][1].params.actor
    diff = jax.tree.leaves(jax.tree.map(lambda x, y: jnp.abs(x - y).max(), a_none, a_lstm))
    assert max(float(d) for d in diff) > 1e-6
    # the starting parameters were the same
    same = jax.tree.map(
        lambda x, y: jnp.abs(x - y).max(),
        outs["none"][0].params.actor,
        outs["lstm"][0].params.actor,
    )
    assert max(float(d) for d in jax.tree.leaves(same)) == 0.0


def test_normalize_observations_keeps_running_stats_that_ppo_never_moves():
    """``--normalize-observations``: the networks hold the observations' running mean and
    variance as parameters (none without the flag); ``update_obs_stats`` over two batches gives
    the mean and variance of both together; a PPO update leaves them as they were."""
    import optax

    from nsjax.networks import update_obs_stats

    plain = ppo.init_params(ppo.make_networks(PPOConfig(), 2), jax.random.key(0), 3)
    assert "obs_mean" not in plain.actor["params"]
    cfg = PPOConfig(normalize_observations=True, minibatch_size=8, n_epochs=2)
    nets = ppo.make_networks(cfg, 2)
    params = ppo.init_params(nets, jax.random.key(0), 3)
    rng = np.random.default_rng(0)
    a = rng.normal(2.0, 3.0, (5, 4, 3)).astype(np.float32)
    b = rng.normal(-1.0, 0.5, (7, 3)).astype(np.float32)
    actor = update_obs_stats(update_obs_stats(params.actor, a), b)
    both = np.concatenate([a.reshape(-1, 3), b])
    p = actor["params"]
    np.testing.assert_allclose(p["obs_mean"], both.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(p["obs_var"], both.var(0), rtol=1e-4)
    assert float(p["obs_count"]) == len(both)
    params = ppo.Params(actor=actor, critic=update_obs_stats(params.critic, both))
    optimizer = optax.adam(1e-2)
    n = 16
    batch = ppo.Batch(
        obs=jnp.asarray(rng.normal(size=(n, 3)), jnp.float32),
        action=jnp.asarray(rng.uniform(-1, 1, (n, 2)), jnp.float32),
        log_prob=jnp.zeros((n,)),
        advantage=jnp.asarray(rng.normal(size=(n,)), jnp.float32),
        ret=jnp.asarray(rng.normal(size=(n,)), jnp.float32),
    )
    opt_state = optimizer.init(params)
    new, _, _ = ppo.update(params, opt_state, batch, jax.random.key(1), nets, optimizer, cfg)
    for net in ("actor", "critic"):
        for name in ("obs_mean", "obs_var", "obs_count"):
            old_leaf = getattr(params, net)["params"][name]
            np.testing.assert_array_equal(getattr(new, net)["params"][name], old_leaf)
    moved = jax.tree.leaves(new.actor["params"]["MLP_0"])[0]
    assert not np.array_equal(moved, jax.tree.leaves(params.actor["params"]["MLP_0"])[0])
