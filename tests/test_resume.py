"""Checkpoints and resume (nsjax.driver.checkpoint, nsjax.driver.runner): a run killed with SIGKILL
and resumed
ends exactly as the run that was never interrupted; damaged checkpoints are refused."""

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY_AE_ARGS as ARGS  # the session's tiny_ae_run

from nsjax.cli import train
from nsjax.config import RunConfig
from nsjax.driver import checkpoint, rundir
from nsjax.driver import runner as loop

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_schedule_covers_every_iteration_once():
    cfg = RunConfig.for_env("open-maze", novelty="ae", policies=3, iterations=7, chunk=3)
    ev = loop.schedule(cfg)
    assert [e.kind for e in ev[:5]] == ["chunk", "chunk", "chunk", "end", "start"]
    assert sum(e.n for e in ev) == 3 * 7 and [e.n for e in ev[:3]] == [3, 3, 1]
    assert [e.policy for e in ev if e.kind == "end"] == [0, 1, 2]


@pytest.fixture
def uninterrupted(tiny_ae_run):
    return tiny_ae_run


def _killed_run(out, after_event: int):
    env = dict(os.environ, **{loop.KILL_AFTER_EVENT: str(after_event), "PYTHONPATH": ROOT})
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), *ARGS, "--out", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    assert not (out / rundir.SUMMARY).exists()


def _rows(path):
    out = {}
    for line in (path / rundir.METRICS).read_text().splitlines():
        row = json.loads(line)
        row.pop("steps_per_second")
        key = (row["iteration"], row["seed"])
        assert key not in out, f"iteration {key[0]} seed {key[1]} written twice"
        out[key] = row
    return out


def _same_run(a, b):
    ra, rb = _rows(a), _rows(b)
    assert ra.keys() == rb.keys() and len(ra) == 2 * 8
    for key in ra:
        for name, v in ra[key].items():
            w = rb[key][name]
            assert v == w or (np.isnan(v) and np.isnan(w)), (key, name, v, w)
    ta, tb = rundir.read_trajectories(a), rundir.read_trajectories(b)
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
    for name in ("final", "best", "policies", "archive", "snapshots"):
        pa, pb = rundir.load_params(a, name), rundir.load_params(b, name)
        for x, y in zip(_leaves(pa), _leaves(pb), strict=True):
            np.testing.assert_array_equal(x, y, err_msg=name)
    sa, sb = rundir.read_summary(a), rundir.read_summary(b)
    assert sa["seeds"] == sb["seeds"]


def _leaves(tree):
    import jax

    return jax.tree.leaves(tree)


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    out = tmp_path_factory.mktemp("resume") / "killed"
    # events: chunk (ckpt 1), chunk, end (ckpt 3), start, chunk (ckpt 5), chunk [killed], end
    _killed_run(out, after_event=5)
    assert checkpoint.steps(out) == [1, 3, 5]
    assert len(_rows(out)) == 2 * 8  # iterations 6, 7 were written after the last checkpoint
    return out


@pytest.mark.parametrize(
    "damage_newest",
    # resuming from the newest checkpoint (mid-policy) is slow-only to keep the default run
    # under 10 minutes; the default one resumes from the policy-end checkpoint before it
    [pytest.param(False, marks=pytest.mark.slow), True],
    ids=["mid-policy", "newest-damaged"],
)
def test_sigkill_then_resume_equals_the_uninterrupted_run(
    uninterrupted, killed, tmp_path, capsys, damage_newest
):
    import shutil

    out = tmp_path / "killed"
    shutil.copytree(killed, out)
    if damage_newest:  # a checkpoint cut short: refused, and the one before it loads
        arrays = checkpoint.root(out) / "step_000005" / "arrays"
        big = max((p for p in arrays.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
        big.write_bytes(big.read_bytes()[: big.stat().st_size // 2])
    assert train.main(["--resume", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert ("step_000005 is damaged" in err) == damage_newest
    _same_run(uninterrupted, out)


def test_damaged_checkpoints_are_refused_one_line(uninterrupted, tmp_path, capsys):
    import shutil

    run = tmp_path / "copy"
    shutil.copytree(uninterrupted, run)
    steps = checkpoint.steps(run)
    assert len(steps) == 3  # --keep-checkpoints 3
    newest = checkpoint.root(run) / f"step_{steps[-1]:06d}"
    meta = (newest / "meta.json").read_bytes()
    (newest / "meta.json").write_bytes(meta.replace(b"0", b"1"))  # edited, same size
    with pytest.raises(checkpoint.CheckpointError, match="meta.json differs"):
        checkpoint.verify(newest)
    (newest / checkpoint.MANIFEST).unlink()  # never finished
    with pytest.raises(checkpoint.CheckpointError, match="not written to the end"):
        checkpoint.verify(newest)
    checkpoint.verify(checkpoint.root(run) / f"step_{steps[-2]:06d}")  # the others are whole
    # a finished run is not resumed; a run without checkpoints says so
    assert train.main(["--resume", str(run)]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    (run / rundir.SUMMARY).unlink()
    shutil.rmtree(checkpoint.root(run))
    before = (run / rundir.METRICS).read_bytes()
    assert train.main(["--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no training checkpoint" in err[0]
    assert (run / rundir.METRICS).read_bytes() == before  # nothing changed
    assert train.main(["--resume", str(run), "--lr", "0.1"]) == 2
    assert "--lr cannot change it" in capsys.readouterr().err


def test_truncate_metrics_keeps_earlier_rows(tmp_path):
    rows = [{"iteration": i, "seed": s} for i in range(4) for s in range(2)]
    rundir.append_metrics(tmp_path, rows)
    with open(tmp_path / rundir.METRICS, "a") as fh:
        fh.write('{"iteration": 4, "se')  # a write cut short by the kill
    assert rundir.truncate_metrics(tmp_path, 2) == 4
    lines = (tmp_path / rundir.METRICS).read_text().splitlines()
    assert [json.loads(x)["iteration"] for x in lines] == [0, 0, 1, 1]


def test_nan_loss_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path):
    import jax.numpy as jnp
    from brax.envs.wrappers.training import EpisodeWrapper
    from probe_env import Probe

    from nsjax.config import PPOConfig
    from nsjax.trainer import make_train

    cfg = RunConfig.for_env(
        "maze",
        novelty="none",
        iterations=8,
        chunk=2,
        n_envs=2,
        n_steps=16,
        n_snapshots=2,
        ppo=PPOConfig(n_eval_episodes=2),
    )
    trainer = make_train(cfg, EpisodeWrapper(Probe(), 16, 1))

    def poisoned(state, key, n):  # value loss NaN from iteration 4 on
        state, info = trainer.run_chunk(state, key, n)
        it = state.iteration - n + jnp.arange(n)
        m = dict(info.metrics, value_loss=jnp.where(it >= 4, jnp.nan, info.metrics["value_loss"]))
        return state, info._replace(metrics=m)

    run = rundir.create(tmp_path / "nan")
    bad = trainer._replace(run_chunk=poisoned)
    with pytest.raises(loop.Diverged) as e:
        loop.run(cfg, bad.env, run, checkpoint_every=2, trainer=bad)
    msg = str(e.value)
    assert "value_loss of seed 0 is nan at iteration 4" in msg
    assert "last good checkpoint (iteration 4)" in msg
    assert checkpoint.steps(run) == [1, 2]  # after iterations 2 and 4; none of the NaN chunk
    assert not (run / rundir.SUMMARY).exists()
    assert max(json.loads(x)["iteration"] for x in (run / rundir.METRICS).open()) == 5
