"""A researcher's own env (``envs.spec``, ``envs.check``): ``gym:ID`` and ``module:attr`` on
every entry point, the contract checked at the start, bad specs refused in one line."""

import json
import shutil
import sys
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest

import envs
from envs.check import ContractError, check_env
from nsjax.cli import train

HERE = Path(__file__).parent
TINY = ["--iterations", "4", "--chunk", "2", "--n-envs", "2", "--n-steps", "32"]
TINY += ["--n-eval-episodes", "2", "--n-snapshots", "2", "--quiet"]


@pytest.fixture
def user_dir(tmp_path, monkeypatch):
    """A directory holding the user's env module (``nsjax_user_point.py``, a copy of
    ``tests/user_env.py``), the working directory, as a user's project would be."""
    d = tmp_path / "project"
    d.mkdir()
    shutil.copy(HERE / "user_env.py", d / "nsjax_user_point.py")
    (d / "nsjax_user_broken.py").write_text(
        textwrap.dedent(
            """
            from nsjax_user_point import PointGoal

            class Float64Obs(PointGoal):  # breaks the contract: a float64 observation
                def _obs(self, pos):
                    import jax.numpy as jnp
                    return super()._obs(pos).astype(jnp.int32)

            def make():
                return Float64Obs()
            """
        )
    )
    monkeypatch.chdir(d)
    monkeypatch.syspath_prepend(str(d))
    yield d
    for name in ("nsjax_user_point", "nsjax_user_broken"):
        sys.modules.pop(name, None)


def test_a_user_jax_env_keeps_the_contract_and_a_broken_one_is_named(user_dir):
    """``check_env`` passes the user's env (typed key, int and nested leaves in its state) and
    names the rule a broken one breaks."""
    env = envs.make("nsjax_user_point:make", env_kwargs='{"goal_x": 0.5}')
    check_env(env)
    assert env.unwrapped.has_success and env.episode_length == 40
    state = jax.jit(env.reset)(jax.random.key(1))
    assert np.asarray(env.unwrapped.behavior(state)).shape == (2,)
    with pytest.raises(ContractError, match="observation after reset is int32") as e:
        check_env(envs.make("nsjax_user_broken:make"))
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--env", "gym:NoSuchEnv-v0"], "NoSuchEnv"),
        (["--env", "gym:CartPole-v1"], "needs a Box action space"),
        (["--env", "no_such_module_xyz:make"], "module 'no_such_module_xyz' does not import"),
        (["--env", "nsjax_user_point:nope"], "has no 'nope'"),
        (["--env", "nsjax_user_point:make", "--env-kwargs", "{goal"], "must be a JSON object"),
        (["--env", "nsjax_user_broken:make"], "breaks the env contract"),
        (["--env", "maze", "--env-kwargs", "{}"], "--env-kwargs, --behavior and --success are"),
    ],
)
def test_a_bad_env_spec_is_one_line_and_writes_nothing(user_dir, args, needle, capsys):
    out = user_dir / "never"
    assert train.main([*args, *TINY, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") <= 2, err
    assert not out.exists()


def test_a_gym_env_has_its_own_limit_success_and_bounds():
    """``gym:MountainCarContinuous-v0``: its time limit (999), its flag as success
    (``success="terminated"``), its action bounds, its first two observation components as
    the behaviour; a Dict observation (Gymnasium-Robotics) is flattened."""
    from nsjax import config as config_lib

    cfg = config_lib.RunConfig.for_env("gym:MountainCarContinuous-v0", success="terminated")
    assert config_lib.episode_length(cfg) == 999 and cfg.n_steps == 1024
    env = config_lib.make_env(cfg, workers=0)
    try:
        check_env(env)
        assert env.unwrapped.has_success and envs.is_host(cfg.env)
        state = jax.jit(env.reset)(jax.random.key(0))
        np.testing.assert_array_equal(env.unwrapped.behavior(state), state.obs[:2])
    finally:
        env.close()
    maze = envs.info("gym:gymnasium_robotics:PointMaze_UMaze-v3")
    assert maze.has_success and maze.episode_length == 300


@pytest.mark.slow
def test_a_user_jax_env_trains_resumes_sweeps_and_evaluates(user_dir, tmp_path):
    """``--env module:attr``: kNN novelty on the user's env in one process and in two
    (``--procs 2``), a run cut back to its first checkpoint resumes bit for bit (the typed
    key in its state included), and eval.py and load_policy read it from another directory."""
    import nsjax
    from nsjax.cli import evaluate as eval_cli
    from nsjax.driver import checkpoint, rundir

    spec = ["--env", "nsjax_user_point:make", "--env-kwargs", '{"goal_x": 0.5}']
    args = [*spec, "--novelty", "knn", "--seeds", "2", *TINY, "--checkpoint-every", "2"]
    one = user_dir / "one"
    assert train.main([*args, "--procs", "1", "--out", str(one)]) == 0
    cfg = json.loads((one / rundir.CONFIG).read_text())
    assert cfg["env_path"][0] == str(user_dir)
    two = user_dir / "two"
    assert train.main([*args, "--procs", "2", "--out", str(two)]) == 0
    cut = user_dir / "cut"
    shutil.copytree(one, cut)
    (cut / rundir.SUMMARY).unlink()
    assert len(checkpoint.steps(cut)) >= 2  # back to the first: iterations 2..3 run again
    for step in checkpoint.steps(cut)[1:]:
        shutil.rmtree(checkpoint.root(cut) / f"step_{step:06d}")
    assert train.main(["--resume", str(cut), "--quiet"]) == 0
    rows = lambda p: [
        {k: v for k, v in json.loads(line).items() if k != "steps_per_second"}
        for line in (p / rundir.METRICS).read_text().splitlines()
    ]
    assert rows(cut) == rows(one)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    sys.modules.pop("nsjax_user_point", None)
    sys.path.remove(str(user_dir))
    import os

    os.chdir(elsewhere)
    assert eval_cli.main([str(two), "--no-plots"]) == 0
    policy = nsjax.load_policy(two, seed=1)
    assert np.asarray(policy.act(np.zeros(4, np.float32))).shape == (2,)


@pytest.mark.slow
def test_a_gym_env_trains_and_evaluates(tmp_path):
    """``--env gym:MountainCarContinuous-v0 --success terminated``: LSTM-AE novelty, trained
    and evaluated with its figures."""
    from nsjax.cli import evaluate as eval_cli

    out = tmp_path / "mc"
    args = ["--env", "gym:MountainCarContinuous-v0", "--success", "terminated"]
    assert train.main([*args, "--novelty", "lstm", *TINY, "--out", str(out)]) == 0
    assert eval_cli.main([str(out)]) == 0
    assert (out / "trajectories.png").is_file()


def test_typed_keys_and_int_leaves_survive_a_checkpoint(tmp_path):
    """A state with a typed key, int32 and bool leaves, flattened as the runner checkpoints it
    (``key_data``), saved, loaded and unflattened: the same keys and leaves, bit for bit."""
    from nsjax.driver import checkpoint
    from nsjax.driver.runner import _flat, _spec, _unflat

    state = {
        "key": jax.random.split(jax.random.key(7), 3),
        "t": np.arange(3, dtype=np.int32),
        "alive": np.array([True, False, True]),
    }
    flat = {"state": _flat(state)}
    checkpoint.save(tmp_path, 1, flat, {"events_done": 1}, keep=2)
    _, got, _ = checkpoint.latest(tmp_path, {"state": _spec(state)})
    back = _unflat(got["state"], state)
    assert jax.dtypes.issubdtype(back["key"].dtype, jax.dtypes.prng_key)
    np.testing.assert_array_equal(
        jax.random.key_data(back["key"]), jax.random.key_data(state["key"])
    )
    np.testing.assert_array_equal(back["t"], state["t"])
    np.testing.assert_array_equal(back["alive"], state["alive"])
    assert np.asarray(jax.random.normal(back["key"][0])) == np.asarray(
        jax.random.normal(state["key"][0])
    )
