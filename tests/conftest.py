"""Shared test setup: the repository root and tests/ on sys.path, compiled functions cached."""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for path in (ROOT, os.path.join(ROOT, "tests")):
    if path not in sys.path:
        sys.path.insert(0, path)

# One persistent XLA compilation cache for the session (and the train.py subprocesses the
# tests start): a program compiled by one test (a resumed run, a --procs child) loads in
# seconds in the next. A fresh folder per session, so no test depends on an earlier session;
# under pytest-xdist (`-n 2`, the default) one folder for all the workers of the run.
import tempfile  # noqa: E402


def _cache_dir() -> str:
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if not run:
        return tempfile.mkdtemp(prefix="nsjax-xla-cache-")
    path = os.path.join(tempfile.gettempdir(), f"nsjax-xla-cache-{run}")
    os.makedirs(path, exist_ok=True)
    return path


#: XLA's CPU backend without LLVM's optimisation passes (-O0) and without its fusion emitters
#: (the older loop emitters): the tests' seconds are compile seconds, their runs milliseconds.
#: -O0 took a tiny run's init + chunk from 58 s of CPU to 43 s; the emitters, on one core, from
#: 32-36 s to 20-22 s of compile and its peak RSS from 1.5 GB to 0.72 GB (jax 0.10.2). The same
#: XLA programs, compiled another way (results differ from the default's in the last bits); the
#: whole session and the train.py processes it starts use it, so runs compared bit for bit are
#: compiled alike. An XLA_FLAGS that sets the level itself is kept.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", _cache_dir())
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")


# --- the tiny train.py runs several test files read (each trained once per session) --------
import pytest  # noqa: E402

#: the session fixtures below -> their xdist group: under pytest-xdist (``--dist loadgroup``)
#: the tests that read a group's runs run on one worker, so each tiny run is trained once, not
#: once per worker (the --procs run is compared with the one-process run: one group)
SHARED_RUNS = {"tiny_run": "lstm-runs", "tiny_procs_run": "lstm-runs", "tiny_ae_run": "ae-run"}


#: modules whose module-scoped fixtures are expensive (a tiny suite, MJX references, trained
#: AEs): their tests run on one worker, so each fixture is built once, not once per worker
MODULE_GROUPS = ("test_reproduce.py", "test_envs.py", "test_archive.py")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in MODULE_GROUPS:
            item.add_marker(pytest.mark.xdist_group(item.path.stem))
            continue
        defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        groups = [
            g
            for f, g in SHARED_RUNS.items()
            if f in defs and defs[f][-1].func.__module__ == __name__  # these, not a namesake
        ]
        if groups:
            item.add_marker(pytest.mark.xdist_group(groups[0]))


TINY = ["--iterations", "4", "--chunk", "2", "--n-envs", "2", "--n-steps", "32", "--quiet"]
TINY += ["--procs", "1"]  # in this process (test_sweep tests --procs)
TINY += ["--n-eval-episodes", "2", "--n-snapshots", "2", "--ae-train-steps", "2"]
AE_TINY = ["--policies", "2", "--window", "8", "--archive-hidden", "16", "8"]
AE_TINY += ["--archive-batches", "4", "--archive-batch-size", "16", "--archive-actors", "2"]
#: 2 seeds of the LSTM-AE on the open maze
TINY_LSTM_ARGS = ["--env", "open-maze", "--novelty", "lstm", "--seeds", "2"] + TINY
#: 2 seeds x 2 policies against the archive, a checkpoint after every chunk but a policy's last
TINY_AE_ARGS = ["--env", "open-maze", "--novelty", "ae", "--seeds", "2"] + TINY + AE_TINY
TINY_AE_ARGS += ["--checkpoint-every", "2"]


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """A finished tiny LSTM run (read it; do not change its files)."""
    from nsjax.cli import train

    out = tmp_path_factory.mktemp("runs") / "tiny"
    assert train.main(TINY_LSTM_ARGS + ["--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def tiny_ae_run(tmp_path_factory):
    """A finished tiny two-policy archive run (read it; do not change its files)."""
    from nsjax.cli import train

    out = tmp_path_factory.mktemp("runs") / "tiny-ae"
    assert train.main(TINY_AE_ARGS + ["--out", str(out)]) == 0
    return out


@pytest.fixture(scope="session")
def tiny_procs_run(tmp_path_factory):
    """``tiny_run``'s flags trained with ``--procs 2`` (one seed per process), merged."""
    from nsjax.cli import train

    out = tmp_path_factory.mktemp("runs") / "tiny-procs"
    assert train.main(TINY_LSTM_ARGS + ["--procs", "2", "--out", str(out)]) == 0
    return out
