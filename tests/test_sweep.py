"""Seeds over processes (--procs, nsjax.driver.sweep) and over devices (--devices,
nsjax.driver.devices): the
per-seed results equal those of one unsharded process."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY_LSTM_ARGS as ARGS  # the session's tiny_run, 1 process

from nsjax.cli import train
from nsjax.driver import rundir, sweep

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_split_and_default_procs():
    assert sweep.split(5, 2) == [(0, 3), (3, 2)]
    assert sweep.split(4, 4) == [(0, 1), (1, 1), (2, 1), (3, 1)]
    with pytest.raises(ValueError, match="--procs 3 must be between 1 and --seeds"):
        sweep.split(2, 3)
    assert sweep.default_procs(10, "gpu") == 1
    assert sweep.default_procs(1, "cpu") == 1
    assert sweep.default_procs(64, "cpu") == len(os.sched_getaffinity(0))


def test_processes_wait_for_a_compile_only_where_they_outnumber_the_cores():
    """``sweep.stages``: a core each, all start at once; more processes than cores, the first
    of each number of seeds (each program) compiles and the others of its size wait for it."""
    assert sweep.stages({0: 5, 1: 5}, 2) == {}
    assert sweep.stages({0: 3, 1: 2}, 2) == {}
    assert sweep.stages({0: 5, 1: 5}, 1) == {1: 0}
    assert sweep.stages({0: 3, 1: 3, 2: 2, 3: 2}, 2) == {1: 0, 3: 2}
    assert sweep.stages({1: 2, 3: 2, 4: 2}, 2) == {3: 1, 4: 1}  # a partial --resume


@pytest.fixture
def one_process(tiny_run):
    return tiny_run


def _rows(path):
    rows = {}
    for line in (path / rundir.METRICS).read_text().splitlines():
        row = json.loads(line)
        row.pop("steps_per_second")
        rows[(row["iteration"], row["seed"])] = row
    return rows


def _same_per_seed(a, b):
    """Per-seed equality to float32 rounding: XLA may order a reduction differently in another
    program (1 seed per program against 2, or under shard_map), as with --seeds 1 against
    --seeds 2 in one process; last-bit differences, not other keys or other work."""
    tol = {"rtol": 2e-4, "atol": 1e-6}
    check = np.testing.assert_allclose
    ra, rb = _rows(a), _rows(b)
    assert ra.keys() == rb.keys() and len(ra) == 4 * 2
    for key, row in ra.items():
        names = sorted(row)
        check(
            np.array([row[n] for n in names], float),
            np.array([rb[key][n] for n in names], float),
            err_msg=str(key),
            **tol,
        )
    ta, tb = rundir.read_trajectories(a), rundir.read_trajectories(b)
    for k in ta:
        check(ta[k], tb[k], err_msg=k, **tol)
    import jax

    for name in ("final", "best", "snapshots"):
        for x, y in zip(
            jax.tree.leaves(rundir.load_params(a, name)),
            jax.tree.leaves(rundir.load_params(b, name)),
            strict=True,
        ):
            check(x, y, err_msg=name, **tol)
    sa, sb = rundir.read_summary(a)["seeds"], rundir.read_summary(b)["seeds"]
    assert [s["best_iteration"] for s in sa] == [s["best_iteration"] for s in sb]


@pytest.fixture
def two_procs(tiny_procs_run):
    return tiny_procs_run


def test_procs_2_gives_the_same_per_seed_results(one_process, two_procs, tmp_path):
    from nsjax.cli import evaluate as eval_cli

    out = two_procs
    parts = sweep.part_dirs(out)
    assert [rundir.read_config(p).first_seed for p in parts] == [0, 1]
    assert rundir.read_config(out).seeds == 2
    assert rundir.read_summary(out)["procs"] == 2
    _same_per_seed(one_process, out)
    assert eval_cli.main([str(out), "--no-plots", "--out", str(tmp_path / "eval")]) == 0


def test_a_partial_resume_keeps_each_process_to_its_own_log(one_process, two_procs, tmp_path):
    """``--resume`` of a sweep whose process 0 finished and process 1 did not: only process 1
    runs again, its output goes to its own ``procs/p1.log`` (process 0's log is untouched) and
    the merged run is the same as the uninterrupted one."""
    import shutil

    out = tmp_path / "partial"
    shutil.copytree(two_procs, out)
    for f in (out / rundir.SUMMARY, out / sweep.PROCS / "p1" / rundir.SUMMARY):
        f.unlink()
    logs = out / sweep.PROCS
    p0_log = (logs / "p0.log").read_bytes()
    (logs / "p1.log").write_text("the interrupted run's log\n")
    assert train.main(["--resume", str(out), "--quiet"]) == 0
    assert (logs / "p0.log").read_bytes() == p0_log
    p1_log = (logs / "p1.log").read_text()
    assert "interrupted" not in p1_log and str(logs / "p1") in p1_log, p1_log[-2000:]
    assert (logs / "p1" / rundir.SUMMARY).is_file()
    _same_per_seed(one_process, out)


def _cmdline(pid: str) -> bytes:
    try:
        return open(f"/proc/{pid}/cmdline", "rb").read()
    except OSError:
        return b""


def test_a_terminated_sweep_stops_its_processes(tmp_path):
    """SIGTERM to ``train.py --procs 2`` stops its training processes too (they stay
    resumable) instead of leaving them to train on unseen; train.py exits 143."""
    import signal
    import time

    out = tmp_path / "terminated"
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), *ARGS, "--procs", "2"]
    proc = subprocess.Popen(
        cmd + ["--out", str(out)],
        env=dict(os.environ, PYTHONPATH=ROOT),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    kids = f"/proc/{proc.pid}/task/{proc.pid}/children"
    children: list[str] = []
    deadline = time.monotonic() + 300
    while not children and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        try:
            pids = open(kids).read().split()
            children = [c for c in pids if b"nsjax.cli.train" in _cmdline(c)]
        except OSError:
            pass
    assert children, "train.py --procs 2 started no process"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 143
    assert not [c for c in children if b"nsjax.cli.train" in _cmdline(c)]


def test_a_sweep_starts_its_processes_by_the_cores_it_has(tiny_procs_run):
    """``--procs 2``: each process marks its compile done (``procs/p<i>.compiled``); on one
    core process 1 (the same program) starts after process 0's mark (the config.json it writes
    first is younger), to load its programs; with a core each both start at once
    (``sweep.stages``, tested in test_sweep.py)."""
    procs = tiny_procs_run / "procs"
    marks = [procs / f"p{i}.compiled" for i in (0, 1)]
    assert all(m.is_file() for m in marks)
    assert (procs / "p0" / "config.json").stat().st_mtime <= marks[0].stat().st_mtime
    if len(sweep.cores()) == 1:
        assert (procs / "p1" / "config.json").stat().st_mtime >= marks[0].stat().st_mtime


def test_the_sweeps_cache_is_not_a_process_directory(tmp_path):
    """``procs/xla-cache`` (the sweep's compilation cache) sits beside the process runs."""
    for name in ("p0", "p1", "p10", sweep.CACHE):
        (tmp_path / sweep.PROCS / name).mkdir(parents=True)
    assert [p.name for p in sweep.part_dirs(tmp_path)] == ["p0", "p1", "p10"]


@pytest.mark.slow  # its own compile (~40 s) would take the default run past 10 minutes
def test_two_devices_give_the_same_per_seed_results(one_process, tmp_path):
    out = tmp_path / "devices"
    env = dict(
        os.environ,
        PYTHONPATH=ROOT,
        XLA_FLAGS=os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2",
    )
    cmd = [sys.executable, os.path.join(ROOT, "train.py"), *ARGS]
    cmd += ["--devices", "2", "--out", str(out)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert rundir.read_summary(out)["devices"] == 2
    _same_per_seed(one_process, out)


def test_devices_that_do_not_split_the_seeds_are_refused(tmp_path, capsys):
    rc = train.main(ARGS + ["--devices", "3", "--out", str(tmp_path / "x")])
    assert rc == 2
    assert "--devices 3: this run sees 1 device(s)" in capsys.readouterr().err


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_jax_distributed_processes_give_the_same_per_seed_results(one_process, tmp_path):
    """``--distributed``: two processes (one CPU device each) joined by jax.distributed, the
    seeds sharded over both, process 0 writing the run directory."""
    out = tmp_path / "distributed"
    port = _free_port()
    procs = []
    for i in range(2):
        env = dict(
            os.environ,
            PYTHONPATH=ROOT,
            NSJAX_COORDINATOR=f"localhost:{port}",
            NSJAX_NUM_PROCESSES="2",
            NSJAX_PROCESS_ID=str(i),
        )
        cmd = [sys.executable, os.path.join(ROOT, "train.py"), *ARGS, "--distributed"]
        cmd += ["--out", str(out)]
        procs.append(subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True))
    errs = [p.communicate(timeout=900)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs[0][-2000:] + errs[1][-2000:]
    _same_per_seed(one_process, out)


def test_the_merge_keeps_every_tree_the_parts_name(tmp_path):
    """``sweep.merge`` concatenates the per-seed checkpoints each part's summary names in
    ``saved`` (the driver's and each novelty term's, ``knn_archive`` among them), not a list
    of its own: a term's saved state reaches the merged run."""
    import dataclasses

    from test_eval import S, write_run

    out = tmp_path / "sweep"
    parts = [out / sweep.PROCS / f"p{i}" for i in range(2)]
    trees = []
    for i, part in enumerate(parts):
        write_run(part)
        cfg = rundir.read_config(part)
        rundir.write_config(part, dataclasses.replace(cfg, first_seed=i * S))
        summary = rundir.read_summary(part)
        rundir.write_summary(part, dict(summary, saved=["final", "knn_archive"], run_seconds=2.0))
        tree = {"behaviours": np.full((S, 3, 2), i, np.float32), "added": np.full((S,), i + 1)}
        rundir.save_params(part, "knn_archive", tree)
        rundir.save_params(part, "final", {"actor": {"w": np.full((S, 2), float(i))}})
        trees.append(tree)
    rundir.write_config(out, dataclasses.replace(rundir.read_config(parts[0]), seeds=2 * S))
    merged_summary = sweep.merge(out)
    merged = rundir.load_params(out, "knn_archive")
    np.testing.assert_array_equal(
        merged["behaviours"], np.concatenate([t["behaviours"] for t in trees])
    )
    np.testing.assert_array_equal(merged["added"], [1] * S + [2] * S)
    assert rundir.load_params(out, "final")["actor"]["w"].shape == (2 * S, 2)
    assert merged_summary["saved"] == ["final", "knn_archive"]
    assert [s["seed"] for s in merged_summary["seeds"]] == list(range(2 * S))


@pytest.mark.slow
def test_a_knn_sweep_keeps_its_archive_and_resumes_it_bit_for_bit(tmp_path):
    """``--novelty knn --procs 2``: the merged run holds the kNN archive (the term's saved
    state), and a sweep whose process 1 is cut back to its first checkpoint resumes to the
    same metrics and the same archive, bit for bit."""
    import shutil

    import jax

    from nsjax.driver import checkpoint

    args = ["--env", "maze", "--novelty", "knn", "--seeds", "2", "--iterations", "4"]
    args += ["--chunk", "2", "--n-envs", "2", "--n-steps", "32", "--n-eval-episodes", "2"]
    args += ["--n-snapshots", "2", "--checkpoint-every", "2", "--procs", "2", "--quiet"]
    full = tmp_path / "full"
    assert train.main([*args, "--out", str(full)]) == 0
    parts = sweep.part_dirs(full)
    merged = rundir.load_params(full, "knn_archive")
    halves = [rundir.load_params(p, "knn_archive") for p in parts]
    for name in ("behaviours", "added"):
        np.testing.assert_array_equal(merged[name], np.concatenate([h[name] for h in halves]))
    cut = tmp_path / "cut"
    shutil.copytree(full, cut)
    p1 = sweep.part_dirs(cut)[1]
    for f in (cut / rundir.SUMMARY, p1 / rundir.SUMMARY):
        f.unlink()
    steps = checkpoint.steps(p1)
    assert len(steps) >= 2, steps
    for step in steps[1:]:  # back to its first checkpoint: iterations 2..3 run again
        shutil.rmtree(checkpoint.root(p1) / f"step_{step:06d}")
    assert train.main(["--resume", str(cut), "--quiet"]) == 0
    for a, b in zip(
        jax.tree.leaves(rundir.load_params(full, "knn_archive")),
        jax.tree.leaves(rundir.load_params(cut, "knn_archive")),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    assert _rows(full) == _rows(cut)
