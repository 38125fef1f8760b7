"""train.py and eval.py end to end on the host envs (walker on Box2D, ur5 on PyBullet) with tiny
sizes: seeds are a vmap axis over host envs too. One compile (ur5, no novelty) runs by default:
the adapter is the same for both envs (tests/test_host.py holds the walker against Gymnasium)
and the novelty terms do not see the env; the walker, the LSTM and workers runs are ``slow``."""

from __future__ import annotations

import numpy as np
import pytest

from nsjax import rundir
from nsjax.cli import evaluate as eval_cli
from nsjax.cli import train

TINY = ["--iterations", "2", "--chunk", "1", "--n-envs", "2", "--n-steps", "32", "--quiet"]
TINY += ["--n-eval-episodes", "2", "--n-snapshots", "2", "--ae-train-steps", "2"]
TINY += ["--hidden", "16", "16"]


def _run(out, env, novelty, *extra):
    args = ["--env", env, "--novelty", novelty, "--seeds", "2", "--procs", "1", "--out", str(out)]
    assert train.main(args + TINY + list(extra)) == 0
    run = rundir.load(out)
    assert run.config.env == env and len(run.metrics) == 2 * 2
    ev = run.metric("eval_return")
    assert np.all(np.isfinite(ev)) and not np.allclose(ev[0], ev[1])  # seeds differ
    xy = run.trajectories["eval_xy"]
    assert xy.shape == (2, 2, 32, 2) and np.all(np.isfinite(xy))
    assert np.ptp(xy[0, 0, :, 0]) > 0  # the behaviour moved
    return run


@pytest.fixture(scope="module")
def ur5_run(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("runs") / "ur5", "ur5", "none")


@pytest.mark.slow
def test_train_walker_lstm_and_its_gait_figure(tmp_path):
    run = _run(tmp_path / "walker", "walker", "lstm")
    assert np.all(np.isfinite(run.metric("lstm_loss")))
    assert eval_cli.main([str(run.path), "--out", str(tmp_path / "ev")]) == 0
    assert (tmp_path / "ev" / "gait.png").exists()


def test_eval_counts_ur5_ik_configurations(ur5_run, capsys):
    result = eval_cli.evaluate(ur5_run, ik_sampled=2)
    for row in result["per_seed"]:
        cfgs = row["ik_configurations"]
        assert len(cfgs) == 2 and all(c is None or 0 <= c < 8 for c in cfgs)
        assert row["distinct_ik_configurations"] == len({c for c in cfgs if c is not None})
        assert all(0 <= c < 8 for c in row["ik_configurations_sampled"])
    assert "distinct_ik_configurations_mean" in result["aggregate"]
    eval_cli.print_table(result)
    assert "IK configurations" in capsys.readouterr().out


@pytest.mark.slow
@pytest.mark.parametrize("env, novelty", [("ur5", "lstm"), ("walker", "none")])
def test_train_host_envs_with_workers(tmp_path, env, novelty):
    _run(tmp_path / env, env, novelty, "--host-workers", "2")
