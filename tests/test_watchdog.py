"""The watchdog (nsjax/driver/watchdog.py) and the deadlock it guards against (issue 13).

* A stalled jitted step ends the process with exit code 3, the stacks in ``hang.txt`` and a
  one-line hint; a loop that keeps kicking it is never stopped.
* No LAPACK kernel in the compiled initialisation or training step of the default envs: the
  batched QR of the old orthogonal initialiser is what deadlocked XLA's CPU pool.
* (slow) The train.py start-up sequence in many fresh unpinned 3-seed processes
  (``benchmarks/stress_startup.py``): none hangs.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest

import envs
from nsjax import networks
from nsjax.config import RunConfig
from nsjax.driver.watchdog import HANG_EXIT_CODE, HANG_FILE
from nsjax.trainer import make_train

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=ROOT)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )


def test_watchdog_ends_a_stalled_step_with_its_stacks(tmp_path):
    r = _run(
        f"""
        import time, jax, jax.numpy as jnp
        from nsjax.driver.watchdog import Watchdog

        def stall_forever(x):
            time.sleep(600)
            return x

        step = jax.jit(lambda x: jax.pure_callback(stall_forever, x, x, vmap_method="sequential"))
        with Watchdog(1.5, {str(tmp_path)!r}) as dog:
            dog.kick()
            jax.block_until_ready(step(jnp.zeros(3)))
        print("not reached")
        """
    )
    assert r.returncode == HANG_EXIT_CODE, r.stderr
    assert "not reached" not in r.stdout
    stacks = (tmp_path / HANG_FILE).read_text()
    assert "no chunk finished" in stacks and "stall_forever" in stacks
    assert "stall_forever" in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: the run stalled") and "--watchdog" in last


def test_watchdog_leaves_a_loop_that_makes_progress(tmp_path):
    r = _run(
        f"""
        import time
        from nsjax.driver.watchdog import Watchdog
        with Watchdog(0.6, {str(tmp_path)!r}) as dog:
            for _ in range(15):
                time.sleep(0.1)
                dog.kick()
        time.sleep(1.0)  # stopped: no longer watching
        print("finished")
        """
    )
    assert r.returncode == 0, r.stderr
    assert "finished" in r.stdout and not (tmp_path / HANG_FILE).exists()


def test_train_cli_watchdog_fires_during_a_long_compile(tmp_path):
    out = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "train.py", "--env", "open-maze", "--novelty", "none", "--n-envs", "2",
         "--n-steps", "16", "--iterations", "1", "--quiet", "--watchdog", "0.5", "--out", str(out)],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=ROOT),
    )  # fmt: skip
    assert r.returncode == HANG_EXIT_CODE, r.stderr
    assert (out / HANG_FILE).is_file() and "Thread" in (out / HANG_FILE).read_text()
    assert not (out / "summary.json").exists()


def test_orthogonal_init_matches_flax_without_lapack():
    import flax.linen as nn

    for shape in [(4, 64), (64, 64), (64, 2), (3, 5)]:
        key = jax.random.key(sum(shape))
        ours = networks.orthogonal(np.sqrt(2))(key, shape)
        ref = nn.initializers.orthogonal(np.sqrt(2))(key, shape)
        np.testing.assert_allclose(ours, ref, atol=2e-5)
        gram = ours.T @ ours if shape[0] >= shape[1] else ours @ ours.T
        np.testing.assert_allclose(gram, 2.0 * np.eye(min(shape)), atol=1e-4)


_LAPACK = re.compile(r"lapack_\w+")


# the swimmer's check (20 s) runs with -m slow: the maze's covers the networks' init, the same
@pytest.mark.parametrize("env_name", ["maze", pytest.param("swimmer", marks=pytest.mark.slow)])
def test_no_lapack_kernel_in_the_vmapped_init_and_step(env_name):
    cfg = RunConfig.for_env(env_name, novelty="lstm", seeds=3, n_envs=2, n_steps=16)
    trainer = make_train(cfg, envs.make(env_name, episode_length=16))
    keys = jax.random.split(jax.random.key(0), 3)
    init_hlo = jax.jit(jax.vmap(trainer.init)).lower(keys).as_text()
    state = jax.eval_shape(jax.vmap(trainer.init), keys)
    chunk = jax.jit(jax.vmap(trainer.run_chunk, (0, 0, None)), static_argnums=2)
    step_hlo = chunk.lower(state, keys, 1).as_text()
    assert _LAPACK.findall(init_hlo) == [] and _LAPACK.findall(step_hlo) == []


@pytest.mark.slow
def test_startup_never_hangs_in_fresh_unpinned_processes():
    """The train.py start-up of 3 seeds in many fresh processes (NSJAX_STRESS_RUNS, default 40),
    each free to use every core; before the fix most of them hung forever."""
    sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
    import stress_startup

    runs = int(os.environ.get("NSJAX_STRESS_RUNS", "40"))
    r = stress_startup.stress(runs, timeout=900, lapack=False)
    assert r["ok"] == runs, r
