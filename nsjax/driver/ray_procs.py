"""The ``train.py`` pool on Ray: the reproduction command's jobs past one machine
(``python -m nsjax.reproduce --executor ray [--address ADDR]``).

``RayProcs`` keeps ``TrainProcs``'s interface (``start``, ``poll``, ``finish``, ``stop``; a
context manager), so ``nsjax.reproduction.schedule.train_all`` drives either. Each job is one Ray
task that asks for ``cpus`` CPUs (or ``gpus`` GPUs) and runs the same child as the local pool,
``python -m nsjax.cli.train ARGV``, with this checkout on its ``PYTHONPATH``, the shared compile
cache, and its output in the same log: the run directory and the log are paths on a file system
that every node sees (a cluster's shared disk; one machine's own). Results land where the local
pool writes them, so a finished run is reused and a cut one resumed by the next invocation in the
same way. Stopping the pool cancels the tasks still running; each task then ends its child.

Ray is an extra (``pip install 'nsjax[ray]'``); ``ray.init`` starts a local cluster of
``num_cpus`` CPUs without ``address``, else joins the cluster at ``address`` ("auto": the one
this machine belongs to).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from nsjax.driver.procs import child_env


def _train_child(cmd: list[str], log: str, mode: str, env: dict[str, str]) -> int:
    """The Ray task: ``cmd`` with its output in ``log``; its exit code. A cancel (Ray raises
    ``KeyboardInterrupt`` in the task) terminates the child first."""
    with open(log, mode) as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)
        try:
            return proc.wait()
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(30)
                except subprocess.TimeoutExpired:
                    proc.kill()


class MissingRay(RuntimeError):
    """``--executor ray`` without Ray installed: the line names the extra."""


def require_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingRay(
            "--executor ray needs Ray, which nsjax's [ray] extra installs: pip install -e "
            "'.[ray]' (or pip install 'nsjax[ray]')"
        ) from None
    return ray


class RayProcs:
    """``train.py`` children as Ray tasks, by key (``TrainProcs``'s interface)."""

    def __init__(
        self,
        cache: Path,
        address: str | None = None,
        num_cpus: int | None = None,
        cpus: float = 1.0,
        gpus: float = 0.0,
        grace_s: float = 30.0,
    ):
        ray = require_ray()
        self.ray, self.cache, self.grace_s = ray, Path(cache), grace_s
        self.started_ray = not ray.is_initialized()
        if self.started_ray:
            kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=num_cpus, **kw)
        self.task = ray.remote(num_cpus=cpus, num_gpus=gpus, max_retries=0)(_train_child)
        self.running: dict[Any, Any] = {}
        self.codes: dict[Any, int] = {}

    def start(self, key: Any, argv: list[str], log: Path, mode: str = "w", **env: str) -> None:
        """Submit ``train.py argv`` as task ``key``, its output in ``log``."""
        cmd = [sys.executable, "-m", "nsjax.cli.train", *argv]
        self.running[key] = self.task.remote(
            cmd, str(Path(log).resolve()), mode, child_env(self.cache, **env)
        )

    def poll(self, key: Any) -> int | None:
        """Task ``key``'s exit code, or None while it runs (or was never started); a task Ray
        lost (its node died) counts as exit code 1."""
        if key in self.codes:
            return self.codes[key]
        ref = self.running.get(key)
        if ref is None:
            return None
        done, _ = self.ray.wait([ref], timeout=0)
        if not done:
            return None
        try:
            self.codes[key] = int(self.ray.get(ref))
        except self.ray.exceptions.RayError:
            self.codes[key] = 1
        return self.codes[key]

    def finish(self, key: Any) -> None:
        """Forget the ended task ``key``."""
        self.running.pop(key, None)
        self.codes.pop(key, None)

    def stop(self) -> None:
        """Cancel every task still running (each ends its child; forced after ``grace_s``),
        and leave a local cluster this pool started."""
        refs = list(self.running.values())
        for ref in refs:
            self.ray.cancel(ref)
        deadline = time.monotonic() + self.grace_s
        pending = refs
        while pending and time.monotonic() < deadline:
            _, pending = self.ray.wait(pending, num_returns=len(pending), timeout=1.0)
        for ref in pending:
            self.ray.cancel(ref, force=True)
        self.running.clear()
        if self.started_ray:
            self.ray.shutdown()

    def __enter__(self) -> RayProcs:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
