"""Tests of the UR5 kinematics (envs/ur5_kinematics.py) and the UR5 reach task (envs/ur5.py).

Forward kinematics is held against PyBullet's own link pose of the example-robot-data URDF; the
8 closed-form IK solutions against forward kinematics; the task through the host adapter
against the same Gymnasium env stepped by hand.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import envs
from envs import ur5_kinematics as kin
from envs.host import host_seed
from envs.ur5 import NEUTRAL, UR5Reach
from nsjax.rollout import where_done


@pytest.fixture(scope="module")
def arm():
    env = UR5Reach()
    yield env
    env.close()


def _set(arm, q):
    for j, qi in zip(arm.joints, q, strict=True):
        arm.p.resetJointState(arm.robot, j, qi, 0.0)


def _target_pose(arm):
    pose = np.eye(4)
    pose[:3, 3] = arm.target_pos
    pose[:3, :3] = np.asarray(arm.p.getMatrixFromQuaternion(arm.target_quat)).reshape(3, 3)
    return pose


def test_forward_kinematics_equals_pybullet(arm):
    rng = np.random.default_rng(0)
    for q in rng.uniform(-np.pi, np.pi, (20, 6)):
        _set(arm, q)
        pos, quat = arm.ee_pose()
        rot = np.asarray(arm.p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        pose = kin.forward_kinematics(q)
        np.testing.assert_allclose(pose[:3, 3], pos, atol=1e-6)
        np.testing.assert_allclose(pose[:3, :3], rot, atol=1e-6)


def test_all_eight_ik_solutions_reach_the_target_and_are_named(arm):
    pose = _target_pose(arm)
    sols = kin.inverse_kinematics(pose)
    assert sols.shape == (8, 6) and np.all(np.isfinite(sols))
    assert len({tuple(np.round(s, 6)) for s in sols}) == 8  # 8 distinct configurations
    for k, q in enumerate(sols):
        np.testing.assert_allclose(kin.forward_kinematics(q), pose, atol=1e-9)
        assert kin.ik_configuration(q) == k
        _set(arm, q)  # PyBullet agrees that the flange is on the target
        pos, quat = arm.ee_pose()
        np.testing.assert_allclose(pos, arm.target_pos, atol=1e-6)
        assert orientation_error(quat, arm.target_quat) < 1e-3


def orientation_error(qa, qb):
    return 2 * np.arccos(min(1.0, abs(float(np.dot(qa, qb)))))


def test_ik_of_random_configurations_contains_them():
    rng = np.random.default_rng(1)
    for q in rng.uniform(-np.pi, np.pi, (200, 6)):
        sols = kin.inverse_kinematics(kin.forward_kinematics(q))
        k = kin.ik_configuration(q)
        np.testing.assert_allclose(kin.wrap_angle(sols[k] - q), 0.0, atol=1e-7)
        ok = np.isfinite(sols).all(axis=1)
        assert [kin.ik_configuration(s) for s in sols[ok]] == list(np.flatnonzero(ok))


def test_unreachable_pose_is_nan():
    pose = np.eye(4)
    pose[:3, 3] = [2.0, 0.0, 0.5]  # beyond the UR5's 0.85 m reach
    assert np.all(np.isnan(kin.inverse_kinematics(pose)))


def test_reset_is_the_neutral_pose_and_reaching_the_target_pays_the_bonus(arm):
    obs, _ = arm.reset(seed=0)
    np.testing.assert_allclose(obs[6:], NEUTRAL, atol=1e-6)
    q = kin.inverse_kinematics(_target_pose(arm))[0]
    _set(arm, q)
    arm.p.setJointMotorControlArray(
        arm.robot, arm.joints, arm.p.POSITION_CONTROL, list(q), forces=arm.forces
    )
    arm.observe()  # the arm was moved by hand
    obs, reward, terminated, truncated, info = arm.step(np.zeros(6))
    assert info["success"] and terminated and not truncated
    assert 2000.0 < reward < 2000.0 + 1.0 + 5 * 2.0
    assert info["distance"] < 0.01


def test_ur5_through_the_adapter_equals_by_hand():
    env = envs.make("ur5", episode_length=20)
    assert env.observation_size == 12 and env.action_size == 6 and env.has_success
    keys = jax.random.split(jax.random.key(0), 2)
    acts = np.random.default_rng(2).uniform(-1, 1, (25, 2, 6)).astype(np.float32)

    @jax.jit
    def run(keys, acts):
        first = jax.vmap(env.reset)(keys)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            out = (s.obs, s.reward, s.done, s.info["truncation"], s.metrics["success"])
            return where_done(s.done, first, s), out

        return first, jax.lax.scan(body, first, acts)[1]

    first, (obs, rew, done, trunc, succ) = jax.device_get(run(keys, acts))
    np.testing.assert_array_equal(done, trunc)  # no success under random actions: time limit
    assert done[19].all() and not done[:19].any()
    for b in range(2):
        ref = UR5Reach()
        seed = host_seed(np.asarray(jax.random.key_data(keys[b])))
        o, _ = ref.reset(seed=seed)
        np.testing.assert_array_equal(first.obs[b], o)
        for t in range(25):
            o, r, *_ = ref.step(acts[t, b])
            np.testing.assert_array_equal(obs[t, b], o)
            assert np.float32(r) == rew[t, b]
            if t == 19:
                ref.reset(seed=seed)
        ref.close()
    env.close()


def test_identical_evaluation_episodes_run_once_with_the_same_numbers():
    # the UR5's reset is the neutral pose whatever the key (thesis 4.5), so its deterministic
    # evaluation episodes are one: lane 0 runs, counted 3 times; the training lanes keep their
    # noise (drawn as for 2 + 3 lanes)
    from nsjax import ppo
    from nsjax.config import PPOConfig
    from nsjax.rollout import rollout_and_evaluate

    nets = ppo.make_networks(PPOConfig(hidden=(8,)), 6)
    params = ppo.init_params(nets, jax.random.key(0), 12)

    def run(twins):
        env = envs.make("ur5", episode_length=8)
        raw = env.unwrapped
        if not twins:
            raw.deterministic_reset = False  # as any env: every evaluation lane runs

        @jax.jit
        def go(key):
            k_train, k_eval, k_roll = jax.random.split(key, 3)
            start = jax.vmap(env.reset)(jax.random.split(k_train, 2))
            ev0 = jax.vmap(env.reset)(jax.random.split(k_eval, 3))
            return rollout_and_evaluate(env, nets, params, start, start, ev0, k_roll, 8, 8)[1:]

        try:
            return jax.device_get(go(jax.random.key(4))), raw.pool.lanes_stepped
        finally:
            env.close()

    (tr, ev), stepped = run(twins=True)
    (tr_ref, ev_ref), stepped_ref = run(twins=False)
    for a, b in zip(jax.tree.leaves((tr, ev)), jax.tree.leaves((tr_ref, ev_ref)), strict=True):
        np.testing.assert_array_equal(a, b)
    assert ev.ret.shape == (3,) and np.all(ev.ret == ev_ref.ret[0]) and np.ptp(tr.reward) > 0
    assert stepped == (2 + 1) * 8 and stepped_ref == (2 + 3) * 8


def test_the_thesis_base_and_collisions(arm):
    """``base="thesis"``: the arm turned by pi about z, so the neutral pose's EE is the
    default's turned by pi (x, y negated) and its Euler yaw 0 + pi, at PyBullet's wrap (+-pi);
    the joint angles' IK configuration is the same. ``collision_penalty=500``: at the neutral
    pose nothing touches (the base link stands on the table), a pose with the forearm through
    the table top gives -500 and ends the episode, as one folding the arm onto itself does."""
    thesis = UR5Reach(base="thesis", collision_penalty=500.0)
    try:
        default_obs, _ = arm.reset()
        obs, _ = thesis.reset()
        np.testing.assert_allclose(obs[:2], -default_obs[:2], atol=1e-6)
        np.testing.assert_allclose(obs[2], default_obs[2], atol=1e-6)
        assert abs(default_obs[5]) < 1e-6 and abs(abs(obs[5]) - np.pi) < 1e-5
        np.testing.assert_array_equal(obs[6:], default_obs[6:])  # the same joint angles
        assert kin.ik_configuration(obs[6:]) == kin.ik_configuration(default_obs[6:])
        obs, reward, term, _, info = thesis.step(np.zeros(6))
        assert not term and not info["collision"] and reward > -10
        # the upper arm level towards +x (the pan turned by pi on the turned base), the forearm
        # down through the table top; then the elbow folded onto the upper arm
        for q in ([np.pi, 0.0, np.pi / 2, 0.0, 0.0, 0.0], [0.0, -np.pi / 2, 2.8, 0.0, 0.0, 0.0]):
            thesis.reset()
            _set(thesis, q)
            thesis.observe()
            obs, reward, term, trunc, info = thesis.step(np.zeros(6))
            assert info["collision"] and term and not trunc and not info["success"]
            assert reward == -500.0
        # the default has no table: the same pose is no collision, and no key says so
        arm.reset()
        _set(arm, [0.0, 0.0, np.pi / 2, 0.0, 0.0, 0.0])
        arm.observe()
        _, _, term, _, info = arm.step(np.zeros(6))
        assert "collision" not in info and not term
    finally:
        thesis.close()
    with pytest.raises(ValueError, match="base must be one of"):
        UR5Reach(base="rotated")


def test_the_ur5_options_reach_the_env_from_the_run_config():
    """The run config's ``ur5_base`` and ``ur5_collision_penalty`` are the UR5's
    ``config_options``; on another env they are refused in one line."""
    from nsjax import config as config_lib
    from nsjax.novelty import modes

    assert envs.info("ur5").config_options == ("ur5_base", "ur5_collision_penalty")
    cfg = config_lib.RunConfig.for_env("ur5", ur5_base="thesis", ur5_collision_penalty=500.0)
    modes.validate(cfg)
    env = config_lib.make_env(cfg, workers=0).unwrapped  # the UR5, nothing stepped yet
    assert env.spec.kwargs == {"base": "thesis", "collision_penalty": 500.0}
    default = config_lib.make_env(config_lib.RunConfig.for_env("ur5"), workers=0).unwrapped
    assert default.spec.kwargs == {}  # the defaults: UR5Reach() as before
    for bad in ({"ur5_base": "thesis"}, {"ur5_collision_penalty": 500.0}):
        with pytest.raises(ValueError, match="drop it"):
            modes.validate(config_lib.RunConfig.for_env("maze", **bad))
    with pytest.raises(ValueError, match="0 \\(off\\) or more"):
        modes.validate(config_lib.RunConfig.for_env("ur5", ur5_collision_penalty=-1.0))
