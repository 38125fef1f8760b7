"""train.py and eval.py end to end on the host envs (walker on Box2D, ur5 on PyBullet) with tiny
sizes: seeds are a vmap axis over host envs too. One compile (ur5, no novelty) runs by default:
the adapter is the same for both envs (tests/test_host.py holds the walker against Gymnasium)
and the novelty terms do not see the env; the walker, the LSTM and workers runs are ``slow``."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from nsjax.analysis import evaluation, ur5_ik
from nsjax.cli import evaluate as eval_cli
from nsjax.cli import train
from nsjax.driver import rundir

TINY = ["--iterations", "2", "--chunk", "1", "--n-envs", "2", "--n-steps", "32", "--quiet"]
TINY += ["--n-eval-episodes", "2", "--n-snapshots", "2", "--ae-train-steps", "2"]
TINY += ["--hidden", "16", "16"]


#: two policies against the archive, its windows collected in 4 passes of 2 lanes per actor
AE = ["--policies", "2", "--window", "8", "--archive-hidden", "16", "8", "--archive-batches", "4"]
AE += ["--archive-batch-size", "16", "--archive-actors", "2"]


def _run(out, env, novelty, *extra, policies=1, length=32):
    args = ["--env", env, "--novelty", novelty, "--seeds", "2", "--procs", "1", "--out", str(out)]
    assert train.main(args + TINY + list(extra)) == 0
    run = rundir.load(out)
    assert run.config.env == env and len(run.metrics) == 2 * 2 * policies
    ev = run.metric("eval_return")
    assert np.all(np.isfinite(ev)) and not np.allclose(ev[0], ev[1])  # seeds differ
    xy = run.trajectories["eval_xy"]
    assert xy.shape == (2, 2 * policies, length, 2) and np.all(np.isfinite(xy))
    assert np.ptp(xy[0, 0, :, 0]) > 0  # the behaviour moved
    return run


@pytest.fixture(scope="module")
def ur5_run(tmp_path_factory):
    """Two policies of ``--novelty ae`` on the UR5, its envs stepped by one worker process
    beside the run's (episodes of 24 steps in rollouts of 32, so every training lane is in its
    second episode when an iteration ends; 2 training and 2 evaluation lanes per seed; the
    archive's 64 windows need 11 envs per actor and seed)."""
    out = tmp_path_factory.mktemp("runs") / "ur5"
    extra = [*AE, "--episode-length", "24", "--host-workers", "1"]
    return _run(out, "ur5", "ae", *extra, policies=2, length=24)


def test_host_envs_stay_within_training_and_evaluation_lanes(ur5_run):
    # the evaluation lanes that restart, every collection lane (passes of 2 lanes), the first
    # policy's training envs are all released and reused: (2 training + 2 evaluation lanes) x 2
    # seeds, whatever the policies and windows (11 collection envs x 2 actors x 2 seeds were
    # bound at once before): a collection pass of 2 lanes runs while the training lanes, in
    # mid-episode, hold theirs (the UR5's 2 identical evaluation episodes step one env,
    # repeat_first, tests/test_ur5.py). The last training states (mid-episode) are released
    # when the run ends, so none is bound then: a simulator still bound was leaked by a state
    # dropped without a release (the count is the run's process's, whose table binds the
    # worker's envs too)
    assert ur5_run.config.host_workers == 1
    assert ur5_run.summary["host_envs"] == {"created": (2 + 2) * 2, "live_at_end": 0}
    valid = np.asarray(ur5_run.summary["policy_info"][0]["ae_windows_valid"])  # [seeds, actors]
    assert valid.shape == (2, 2) and np.all(valid >= 32)  # each actor's share of the 64


@pytest.mark.slow
def test_train_walker_lstm_and_its_gait_figure(tmp_path):
    run = _run(tmp_path / "walker", "walker", "lstm")
    assert np.all(np.isfinite(run.metric("lstm_loss")))
    assert eval_cli.main([str(run.path), "--out", str(tmp_path / "ev")]) == 0
    assert (tmp_path / "ev" / "gait.png").exists()


def test_eval_counts_ur5_ik_configurations(ur5_run, capsys):
    result = evaluation.evaluate(ur5_run, ik_sampled=2)
    for row in result["per_seed"]:
        cfgs = row["ik_configurations"]
        # the snapshots of both policies (2 each)
        assert len(cfgs) == 2 * 2 and all(c is None or 0 <= c < 8 for c in cfgs)
        assert row["distinct_ik_configurations"] == len({c for c in cfgs if c is not None})
        assert all(0 <= c < 8 for c in row["ik_configurations_sampled"])
    assert "distinct_ik_configurations_mean" in result["aggregate"]
    # the thesis's protocol (Table 11): each policy's saved models, their last pose; a
    # policy's best model is the snapshot of its best iteration (both policies' 2 iterations
    # are snapshots here), so it names the snapshot's configuration
    summ = evaluation.read_summary(ur5_run).seeds
    snaps = list(ur5_run.trajectories["snapshot_iterations"])
    for s, row in enumerate(result["per_seed"]):
        models = row["ik_configurations_models"]
        assert len(models) == 2 and all(len(m) == 3 for m in models)
        for p, best_it in enumerate(summ[s].policy_best_iteration):
            assert models[p][0] == row["ik_configurations"][snaps.index(best_it)]
            if summ[s].policy_fastest_goal_iteration[p] < 0:  # never reached: never saved
                assert models[p][1] is None and models[p][2] is None
        got = {c for m in models for c in m if c is not None}
        assert row["distinct_ik_configurations_models"] == len(got)
    # 2 seeds x (4 snapshots + 2 policies x 3 models) x 3 episodes: one pass of 60 clients
    assert result["aggregate"]["ik_host_envs"] == {"created": 60, "live_at_end": 0}
    eval_cli.print_table(result)
    assert "the saved models' (best/fastest/last a policy)" in capsys.readouterr().out


def test_ur5_ik_count_in_passes_bounds_the_simulators_and_keeps_the_numbers(ur5_run, monkeypatch):
    """At most ``IK_LANES`` episodes at once (Table 11's 3,600 at once met the OOM killer): in
    passes of 2 snapshots x 3 episodes the clients are reused, and every episode is the
    one-pass run's to the bit."""
    whole = ur5_ik.ur5_ik_episodes(ur5_run, 2)
    monkeypatch.setattr(ur5_ik, "IK_LANES", 6)
    passes = ur5_ik.ur5_ik_episodes(ur5_run, 2)
    assert whole[0].shape[:3] == (2, 4, 3)
    for a, b in zip(whole[:3], passes[:3], strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.ptp(whole[0][:, :, 0, -1]) > 0  # the snapshots' episodes differ
    assert whole[3]["created"] == 24 and passes[3] == {"created": 6, "live_at_end": 0}


@pytest.mark.slow
@pytest.mark.parametrize("env, novelty", [("ur5", "lstm"), ("walker", "none")])
def test_train_host_envs_with_workers(tmp_path, env, novelty):
    _run(tmp_path / env, env, novelty, "--host-workers", "2")


@pytest.mark.slow
def test_the_default_auto_workers_train_the_same_run_as_in_process(tmp_path, monkeypatch):
    """train.py's default ``--host-workers -1`` (auto) with a free core: one worker process
    beside the run's, each stepping half of the envs; the run's numbers are those of
    ``--host-workers 0``."""
    import envs.host

    here = _run(tmp_path / "in-process", "walker", "none", "--host-workers", "0")
    made = []
    monkeypatch.setattr(envs.host, "auto_workers", lambda: made.append(1) or 1)
    auto = _run(tmp_path / "auto", "walker", "none")
    assert made  # the default went through auto_workers
    assert auto.config.host_workers == -1
    keys = [k for k in here.metrics[0] if k != "steps_per_second"]
    assert "eval_return" in keys
    for a, b in zip(auto.metrics, here.metrics, strict=True):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}


@pytest.mark.slow
def test_a_killed_host_worker_stops_the_run_and_resume_finishes_it(tmp_path):
    # the walker on one worker process, which SIGKILLs itself at its 40th batch of steps:
    # inside iteration 1 (32 batches per iteration), after the checkpoint of iteration 0
    from envs.host import KILL_WORKER_AT
    from nsjax.driver import checkpoint

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = tmp_path / "walker"
    args = ["--env", "walker", "--novelty", "none", "--seeds", "2", "--procs", "1"]
    args += TINY + ["--host-workers", "1", "--checkpoint-every", "1", "--out", str(out)]
    cmd = [sys.executable, os.path.join(root, "train.py")]
    env = dict(os.environ, PYTHONPATH=root)
    killed = subprocess.run(
        cmd + args, env={**env, KILL_WORKER_AT: "40"}, capture_output=True, text=True, timeout=900
    )
    lines = [line for line in killed.stderr.splitlines() if line.strip()]
    assert killed.returncode == 5, killed.stderr[-3000:]
    assert len(lines) == 1 and lines[0].startswith("error: HostEnvError: host env worker 0")
    assert "died" in lines[0] and f"--resume {out}" in lines[0]
    assert not (out / rundir.SUMMARY).exists()
    kept = checkpoint.steps(out)
    assert kept == [1]  # the first chunk's checkpoint (1 event done), and it verifies
    checkpoint.verify(checkpoint.root(out) / f"{checkpoint.PREFIX}{kept[0]:06d}")
    again = cmd + ["--resume", str(out), "--quiet"]
    resumed = subprocess.run(again, env=env, capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    run = rundir.load(out)
    assert len(run.metrics) == 2 * 2 and np.all(np.isfinite(run.metric("eval_return")))
