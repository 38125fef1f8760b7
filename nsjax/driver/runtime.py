"""The process's runtime setup: the persistent XLA compilation cache that a run's processes and
a suite of runs share (a sweep's ``procs/xla-cache``, the reproduction command's
``<out>/xla-cache``), one setup for this process (``use_cache``) and for its children
(``cache_env``)."""

from __future__ import annotations

import os
from pathlib import Path


def cache_env(cache: Path, env: dict[str, str] | None = None) -> dict[str, str]:
    """``env`` (default this process's environment) with the persistent compilation cache at
    ``cache`` and every compile kept (an existing ``JAX_COMPILATION_CACHE_DIR`` is kept)."""
    out = dict(os.environ if env is None else env)
    out.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(cache).absolute()))
    out.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    out.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
    return out


def use_cache(cache: Path) -> None:
    """One persistent XLA compilation cache for this process and its children (an existing
    JAX_COMPILATION_CACHE_DIR is kept); before the first compile."""
    os.environ.update(cache_env(cache))
    import jax

    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs",
        float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
    )
    jax.config.update(
        "jax_persistent_cache_min_entry_size_bytes",
        int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"]),
    )
