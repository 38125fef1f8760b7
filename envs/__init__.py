"""nsjax environments: ``envs.make(name, **overrides)`` and the registry of names.

Names: ``maze`` (Double Deceptive Maze), ``open-maze`` (no walls), ``swimmer`` (Swimmer-v5 on
MJX). Host envs (``walker``, ``ur5``) join the same registry through a host-callback adapter.
Every env returned by ``make`` is wrapped in Brax's ``EpisodeWrapper`` with its time limit, so
``info['truncation']`` and ``info['steps']`` are always present.
"""

from __future__ import annotations

import contextlib
import difflib
import io
import re
import sys
from collections.abc import Callable

#: what ``mujoco.mjx`` prints on import when the optional NVIDIA Warp backend is not installed
_WARP_ABSENT = re.compile(
    r"^Failed to import (warp|mujoco_warp): No module named '(warp|mujoco_warp)'$"
)


def _import_mjx_quietly() -> None:
    """Import ``mujoco.mjx`` without its two "Failed to import warp" lines (Warp is an optional
    GPU backend nsjax does not use). Any other line it prints, and any error, still shows."""
    if "mujoco.mjx" in sys.modules:
        return
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            import mujoco.mjx  # noqa: F401
    finally:
        for line in out.getvalue().splitlines():
            if not _WARP_ABSENT.match(line):
                print(line)


_import_mjx_quietly()

from envs.base import EpisodeWrapper, NSEnv  # noqa: E402

_REGISTRY: dict[str, Callable[..., NSEnv]] = {}


def register(name: str, constructor: Callable[..., NSEnv]) -> None:
    """Add ``name`` to the registry; ``constructor(**overrides)`` builds the unwrapped env."""
    _REGISTRY[name] = constructor


def names() -> list[str]:
    """The registered env names, sorted."""
    return sorted(_REGISTRY)


def make(name: str, episode_length: int | None = None, **overrides) -> EpisodeWrapper:
    """Build env ``name`` with its constructor's ``overrides``, wrapped with its time limit.

    Raises ``ValueError`` with the known names for an unknown ``name``, and for an
    ``episode_length`` below 1.
    """
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, _REGISTRY, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown env {name!r}{hint}; known envs: {', '.join(names())}")
    env = _REGISTRY[name](**overrides)
    length = env.episode_length if episode_length is None else int(episode_length)
    if length < 1:
        raise ValueError(f"episode_length must be at least 1, got {length}")
    return EpisodeWrapper(env, episode_length=length, action_repeat=1)


def _register_builtin() -> None:
    from envs import maze, swimmer

    register("maze", maze.DeceptiveMaze)
    register("open-maze", maze.OpenMaze)
    register("swimmer", swimmer.Swimmer)


_register_builtin()
