"""train.py end to end on a tiny open maze, and its clear errors on bad input."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY  # the tiny_run and tiny_ae_run fixtures' flags

from nsjax.cli import train
from nsjax.config import RunConfig, snapshot_iterations
from nsjax.driver import progress, rundir
from nsjax.novelty.modes import validate


def test_run_directory_is_complete(tiny_run, capsys):
    run = rundir.load(tiny_run)
    assert run.config.env == "open-maze" and run.config.seeds == 2 and run.config.n_steps == 32
    assert len(run.metrics) == 4 * 2
    assert {"eval_return", "lstm_loss", "epsilon", "novelty_mean", "steps_per_second"} <= set(
        run.metrics[0]
    )
    eps = run.metric("epsilon")
    np.testing.assert_allclose(eps[0], np.exp(-0.01 * np.arange(4)), rtol=1e-5)
    t = run.trajectories
    assert t["eval_xy"].shape == (2, 4, 32, 2)
    assert t["rollout_final_xy"].shape == (2, 4, 2, 2)
    assert list(t["snapshot_iterations"]) == [1, 3]
    assert t["snapshot_xy"].shape == (2, 2, 32, 2)
    assert np.all(np.isfinite(t["eval_xy"]))
    assert run.summary["steps_per_second"] > 0 and run.summary["compile_seconds"] > 0
    snaps = rundir.load_params(tiny_run, "snapshots")
    kernel = snaps["params"]["MLP_0"]["Dense_0"]["kernel"]
    assert kernel.shape[:2] == (2, 2)  # [seeds, snapshots, ...]


def test_seeds_differ_and_same_seed_repeats(tiny_run, tiny_procs_run):
    run = rundir.load(tiny_run)
    ev = run.metric("eval_return")
    assert not np.allclose(ev[0], ev[1])
    alone = tiny_procs_run / "procs" / "p0"  # seed 0 trained by itself, in its own process
    assert rundir.read_config(alone).seeds == 1
    np.testing.assert_allclose(rundir.load(alone).metric("eval_return")[0], ev[0], rtol=1e-4)


def test_existing_run_directory_is_refused_and_kept(tiny_run, capsys):
    before = (tiny_run / rundir.METRICS).read_text()
    rc = train.main(["--env", "open-maze", "--out", str(tiny_run)] + TINY)
    assert rc == 2
    err = capsys.readouterr().err
    assert "already exists" in err and err.count("\n") == 1
    assert (tiny_run / rundir.METRICS).read_text() == before


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--env", "mazee"], "unknown env 'mazee'"),
        (["--env", "maze", "--n-envs", "0"], "--n-envs must be at least 1"),
        (["--env", "maze", "--iterations", "0"], "--iterations must be at least 1"),
        (["--env", "maze", "--novelty", "shiny"], "--novelty must be one of"),
        (["--env", "maze", "--novelty", "lstm", "--policies", "2"], "needs --novelty ae or both"),
        (["--env", "maze", "--novelty", "ae", "--window", "2000"], "--window (2000) must be"),
        (["--env", "maze", "--n-steps", "2", "--n-envs", "1"], "must be at least --minibatch-size"),
    ],
)
def test_bad_input_is_one_clear_line(args, needle, tmp_path, capsys):
    out = tmp_path / "never"
    assert train.main(args + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.startswith("error: ") and err.count("\n") == 1
    assert not out.exists()


def test_help_states_each_envs_own_iterations_and_steps(capsys):
    """``train.py --help`` gives ``--iterations``' and ``--n-steps``' default of every env as the
    env declares it (thesis Table 10, ``envs.info``), not one number for all."""
    import envs

    with pytest.raises(SystemExit):
        train.parse_args(["--help"])
    blocks = re.split(r"\n  (?=--)", capsys.readouterr().out)
    helps = {b.split()[0]: " ".join(b.split()) for b in blocks if b.startswith("--")}
    declared = set()
    for flag, fact in (("--iterations", "default_iterations"), ("--n-steps", "default_n_steps")):
        assert "(default 100)" not in helps[flag] and "(default 1024)" not in helps[flag]
        for name in envs.names():
            try:
                value = getattr(envs.info(name), fact)
            except envs.MissingExtra:
                continue
            declared.add((fact, value))
            assert re.search(rf"(?<![\w-]){re.escape(name)} {value}\b", helps[flag]), (flag, name)
    assert len(declared) > 2  # the envs differ: one number could not state them


def test_snapshot_iterations_even_and_last_included():
    cfg = RunConfig(iterations=100)
    assert snapshot_iterations(cfg) == [9, 19, 29, 39, 49, 59, 69, 79, 89, 99]
    assert snapshot_iterations(RunConfig(iterations=3, n_snapshots=10)) == [0, 1, 2]
    validate(RunConfig.for_env("swimmer"))
    assert RunConfig.for_env("swimmer").iterations == 200


def test_config_json_round_trips(tiny_run):
    d = json.loads((tiny_run / rundir.CONFIG).read_text())
    assert d["lstm"]["ae_train_steps"] == 2 and d["ppo"]["n_eval_episodes"] == 2


def test_best_policy_is_kept_saved_and_reproduces_its_return(tiny_run, capsys):
    import shutil

    from nsjax import load_policy
    from nsjax.analysis import evaluation
    from nsjax.cli import evaluate as eval_cli

    run = rundir.load(tiny_run)
    ev = run.metric("eval_return")
    for s, row in enumerate(run.summary["seeds"]):
        # strictly better only: the first iteration that reached the maximum
        assert row["best_iteration"] == int(np.argmax(ev[s]))
        assert row["best_eval_return"] == pytest.approx(float(ev[s].max()), rel=1e-6)
    pol = load_policy(tiny_run, seed=1, which="best")
    action = np.asarray(pol.act(np.zeros(4, np.float32)))
    assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
    # the saved actors, re-run from the starts training drew, give the recorded returns
    rows = evaluation.rerun(run)
    assert {(r["seed"], r["which"]) for r in rows} == {(0, "best"), (0, "last"), (1, "best"),
                                                        (1, "last")}  # fmt: skip
    for r in rows:
        assert r["rerun_return"] == pytest.approx(r["recorded_return"], rel=1e-4, abs=1e-4)
    assert eval_cli.main([str(tiny_run), "--no-plots", "--rerun"]) == 0
    out = capsys.readouterr().out
    assert "best it" in out and "re-run" in out
    # a snapshot that was never saved, and a run directory without a best policy
    with pytest.raises(rundir.RunDirError, match="no snapshot after iteration 2"):
        load_policy(tiny_run, which=2)
    old = tiny_run.parent / "old-format"
    shutil.copytree(tiny_run, old)
    shutil.rmtree(old / rundir.CHECKPOINTS / "best")
    with pytest.raises(rundir.RunDirError, match="has no best policy"):
        load_policy(old)
    assert eval_cli.main([str(old), "--no-plots", "--rerun"]) == 2
    assert "has no best policy" in capsys.readouterr().err


def test_two_policies_against_the_archive(tiny_ae_run, tmp_path):
    from nsjax.cli import evaluate as eval_cli

    run = rundir.load(tiny_ae_run)
    assert run.config.policies == 2 and len(run.metrics) == 2 * 4 * 2
    row = run.metrics[-1]
    assert {"policy", "alpha", "ae_score_mean", "ae_mu", "ae_sigma"} <= set(row)
    size = run.metric("ae_archive_size")
    assert np.all(size[:, :4] == 0) and np.all(size[:, 4:] == 1)  # policy 0: fitness alone
    assert np.all(run.metric("ae_score_mean")[:, :4] == 0)
    assert np.all(run.metric("alpha") == 0.5)  # fewer than 5 previous fitness values
    assert np.any(run.metric("ae_score_mean")[:, 4:] != 0)
    pol = rundir.load_params(tiny_ae_run, "policies")
    assert pol["params"]["MLP_0"]["Dense_0"]["kernel"].shape[:2] == (2, 2)
    archive = rundir.load_params(tiny_ae_run, "archive")
    assert list(archive["count"]) == [1, 1]
    kernel = archive["params"]["params"]["Dense_0"]["kernel"]
    assert kernel.shape[:3] == (2, 1, 8 * 4)  # [seeds, capacity, window x obs_dim, ...]
    assert not np.allclose(kernel[0], kernel[1])  # independent archives per seed
    t = run.trajectories
    assert list(t["policy_iterations"]) == [3, 7] and t["policy_xy"].shape == (2, 2, 32, 2)
    assert [e["policy"] for e in run.summary["policy_info"]] == [0, 1]
    assert len(run.summary["seeds"][0]["policy_eval_return"]) == 2
    # phase.json: the work between the two policies, ended, timed (progress lines read it)
    phase = rundir.read_phase(tiny_ae_run)
    assert phase["active"] is False and (phase["policy"], phase["policies"]) == (0, 2)
    assert [e["policy"] for e in phase["ends"]] == [0] and phase["ends"][0]["seconds"] > 0
    out = tmp_path / "eval"
    assert eval_cli.main([str(tiny_ae_run), "--out", str(out)]) == 0
    res = json.loads((out / "eval.json").read_text())
    assert res["aggregate"]["compared"] == "policies" and res["aggregate"]["snapshots"] == 2
    assert len(res["per_seed"][0]["frechet"]) == 2 and (out / "trajectories.png").exists()


def test_the_work_between_policies_says_a_line_when_it_starts_and_while_it_runs():
    """``PhaseTicker`` (the runner's ``phase`` hook): a line when the archive's collection
    starts, one every ``every_s`` while it runs, none after it ends; the line says which policy
    ended, the time in, and how long the last one took."""
    import threading
    import time

    now = time.time()
    info = {"active": True, "policy": 2, "policies": 8, "started": now - 240, "ends": []}
    first = "policy 3/8 done; before policy 4: collecting the archive's data and training its AE"
    assert progress.phase_line(info, now) == f"{first}, 4 min in"
    info["ends"] = [{"policy": 1, "seconds": 540.0}]
    assert progress.phase_line(info, now) == f"{first}, 4 min in (policy 2's took 9 min)"
    lines, three = [], threading.Event()

    def say(line):
        lines.append(line)
        if len(lines) >= 3:
            three.set()

    ticker = progress.PhaseTicker(say, every_s=0.01)
    ticker(info)
    assert lines and lines[0].startswith(first)  # at once
    assert three.wait(5.0)  # and again while it runs
    ticker(None)
    n = len(lines)
    time.sleep(0.05)
    assert len(lines) == n  # not after it ended


def test_the_procs_parent_says_its_processes_work_between_policies(tmp_path):
    """``SweepPhases`` (``--procs`` > 1) reads every process's phase.json: a line when one's
    work starts, then one per ``every_s`` while any runs, on the process furthest behind;
    nothing while none runs."""
    parts = [tmp_path / "p0", tmp_path / "p1"]
    for p in parts:
        p.mkdir()
    lines = []
    phases = progress.SweepPhases(parts, lines.append, every_s=60)
    assert phases.poll(1000.0) is None  # no phase.json yet
    rundir.write_phase(parts[1], {"active": True, "policy": 1, "policies": 4, "started": 900.0})
    line = phases.poll(1000.0)
    assert line and line.startswith("policy 2/4 done; before policy 3") and "1 of 2" in line
    assert phases.poll(1030.0) is None  # within the minute, nothing new
    rundir.write_phase(parts[0], {"active": True, "policy": 0, "policies": 4, "started": 1020.0})
    line = phases.poll(1040.0)  # a new work started: at once, on the one furthest behind
    assert line.startswith("policy 1/4 done; before policy 2") and "2 of 2" in line
    assert phases.poll(1101.0) is not None  # a minute later, again
    for p in parts:
        rundir.write_phase(p, {"active": False, "policy": 1, "policies": 4, "started": 1.0})
    assert phases.poll(1300.0) is None and len(lines) == 3


def test_the_summary_records_where_its_numbers_come_from(tiny_run):
    """summary.json's ``provenance``: the code's commit and dirty flag, the installed
    versions of the field's libraries, the machine."""
    import importlib.metadata

    import jax

    prov = rundir.read_summary(tiny_run)["provenance"]
    assert set(prov) >= {"commit", "dirty", "versions", "machine"}
    assert prov["versions"]["jax"] == jax.__version__
    assert prov["versions"]["mujoco"] == importlib.metadata.version("mujoco")
    assert prov["machine"]["cores_available"] >= 1 and prov["machine"]["python"]
    assert isinstance(prov["dirty"], bool) and isinstance(prov["commit"], str)


def test_the_recorded_commit_is_the_one_the_process_started_with(monkeypatch):
    """A checkout that moves on while a run trains: the summary names the commit read when the
    run started (``provenance.loaded``), not the one at its end."""
    from nsjax.driver import provenance

    heads = iter([{"commit": "a" * 40, "dirty": False}, {"commit": "b" * 40, "dirty": True}])
    monkeypatch.setattr(provenance, "commit", lambda: next(heads))
    provenance.loaded.cache_clear()
    try:
        assert provenance.loaded()["commit"] == "a" * 40  # the run's start
        assert provenance.record()["commit"] == "a" * 40  # its summary, after HEAD moved
    finally:
        provenance.loaded.cache_clear()


def test_load_policy_loads_each_policy_of_an_archive_run(tiny_ae_run):
    """``which="policy:P"``: policy P's final actor of a run of several policies (the one the
    archive kept), which acts as its saved parameters say; a P out of range is refused."""
    from nsjax import load_policy

    saved = rundir.load_params(tiny_ae_run, "policies")
    for p in (0, 1):
        pol = load_policy(tiny_ae_run, seed=1, which=f"policy:{p}")
        kernel = pol.params["params"]["MLP_0"]["Dense_0"]["kernel"]
        np.testing.assert_array_equal(kernel, saved["params"]["MLP_0"]["Dense_0"]["kernel"][1, p])
        assert np.asarray(pol.act(np.zeros(4, np.float32))).shape == (2,)
    with pytest.raises(ValueError, match="policy:0 .. policy:1"):
        load_policy(tiny_ae_run, which="policy:2")


@pytest.mark.slow  # 17 s of compile on the busiest xdist group's worker
def test_the_readme_library_example_is_train_py(tiny_run):
    """The README's library example (``seed_keys``, ``jit(vmap(init))``, ``jit(vmap(run_chunk))``)
    on the tiny run's config gives train.py's metrics rows, iteration by iteration."""
    import jax

    from nsjax import config
    from nsjax.keys import seed_keys
    from nsjax.trainer import make_train

    cfg = rundir.read_config(tiny_run)
    trainer = make_train(cfg, config.make_env(cfg))
    init_keys, run_keys = seed_keys(cfg.seed, cfg.seeds)
    state = jax.jit(jax.vmap(trainer.init))(init_keys)
    run = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
    state, info = run(state, run_keys, cfg.iterations)
    rows = rundir.load(tiny_run).metric("eval_return")  # [seeds, iterations]
    np.testing.assert_allclose(np.asarray(info.metrics["eval_return"]), rows, rtol=1e-5)
    lstm = rundir.load(tiny_run).metric("lstm_loss")
    np.testing.assert_allclose(np.asarray(info.metrics["lstm_loss"]), lstm, rtol=1e-4)


def test_importing_nsjax_its_config_and_train_py_loads_no_jax():
    """``import nsjax`` and the config with the terms' configs (``nsjax/novelty/*_config.py``,
    through the novelty package) load no JAX, so train.py sets the compile cache first."""
    root = Path(__file__).resolve().parents[1]
    code = (
        "import sys, nsjax, nsjax.config, nsjax.cli.train; "
        "print(sorted(m for m in ('jax', 'flax', 'mujoco') if m in sys.modules))"
    )
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=root, env=env
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
