"""Where a run's numbers come from (``summary.json``'s ``provenance``, the reproduction
report's heading): the code's commit and whether its tree was dirty, the versions of the
field's libraries, the machine."""

from __future__ import annotations

import functools
import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: the distributions whose versions a run records
PACKAGES = (
    "jax",
    "jaxlib",
    "flax",
    "optax",
    "mujoco",
    "mujoco-mjx",
    "brax",
    "gymnasium",
    "numpy",
    "orbax-checkpoint",
)


def commit() -> dict:
    def git(*a):
        try:
            return subprocess.run(
                ["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=20
            ).stdout.strip()
        except (OSError, subprocess.TimeoutExpired):
            return ""

    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain"))}


def machine() -> dict:
    import jax

    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "host": platform.node(),
        "cpu": cpu,
        "cores_available": len(os.sched_getaffinity(0)),
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "python": platform.python_version(),
    }


def versions() -> dict[str, str | None]:
    """The installed version of each of ``PACKAGES`` (None where one is not installed)."""
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


@functools.cache
def loaded() -> dict:
    """``commit()`` as it was when this process first asked: a run asks at its start, so a
    checkout that moves on while a long run trains does not rename the code that trained it."""
    return commit()


def record() -> dict:
    """``summary.json``'s ``provenance``: the commit and dirty flag of the code this process
    runs (``loaded``), versions, machine."""
    return {**loaded(), "versions": versions(), "machine": machine()}
