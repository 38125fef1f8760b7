"""The one pool of ``train.py`` child processes: ``--procs P`` (``nsjax.driver.sweep``, seed
slices of one run) and the reproduction command (``nsjax.reproduction.schedule``, one run per
experiment) both start them here.

Each child is ``python -m nsjax.cli.train ARGV`` with its output in its own log, this checkout
first on its ``PYTHONPATH`` and the persistent XLA compilation cache of ``cache``
(``nsjax.driver.runtime.cache_env``). Leaving the pool (``with``; a SIGTERM turned into an exit,
an error) terminates every child still running, and kills one that has not stopped within
``grace_s``: each is resumable from its last checkpoint.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from nsjax.driver import runtime


def pythonpath() -> str:
    """A child's PYTHONPATH: this checkout's root first, so ``-m nsjax.cli.train`` runs this
    copy of nsjax whatever the working directory and whether or not it is installed."""
    root = str(Path(__file__).resolve().parents[2])
    rest = os.environ.get("PYTHONPATH", "")
    return root + (os.pathsep + rest if rest else "")


def child_env(cache: Path, **extra: str) -> dict[str, str]:
    """The environment of a child: this process's, unbuffered, ``pythonpath()``, the compile
    cache of ``cache`` (an existing ``JAX_COMPILATION_CACHE_DIR`` is kept) and ``extra``."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", PYTHONPATH=pythonpath())
    return {**runtime.cache_env(cache, env), **extra}


class TrainProcs:
    """``train.py`` children by key: ``start``, ``poll``, ``finish``; all stopped on exit."""

    def __init__(self, cache: Path, grace_s: float = 10.0):
        self.cache, self.grace_s = Path(cache), grace_s
        self.running: dict[Any, tuple[subprocess.Popen, Any]] = {}

    def start(self, key: Any, argv: list[str], log: Path, mode: str = "w", **env: str) -> None:
        """Start ``train.py argv`` as child ``key``, its output in ``log`` (``mode``: ``"w"``
        or ``"a"``), ``env`` added to its environment."""
        out = open(log, mode)
        cmd = [sys.executable, "-m", "nsjax.cli.train", *argv]
        proc = subprocess.Popen(
            cmd, stdout=out, stderr=subprocess.STDOUT, env=child_env(self.cache, **env)
        )
        self.running[key] = (proc, out)

    def poll(self, key: Any) -> int | None:
        """Child ``key``'s exit code, or None while it runs (or was never started)."""
        return self.running[key][0].poll() if key in self.running else None

    def finish(self, key: Any) -> None:
        """Forget the ended child ``key`` and close its log."""
        _, out = self.running.pop(key)
        out.close()

    def stop(self) -> None:
        """Terminate every child still running (kill after ``grace_s``); close the logs."""
        for proc, out in self.running.values():
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(self.grace_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
            out.close()
        self.running.clear()

    def __enter__(self) -> TrainProcs:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
