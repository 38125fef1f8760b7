"""nsjax environments: ``envs.make(name, **overrides)`` and the registry of names.

Names: ``maze`` (Double Deceptive Maze), ``open-maze`` (no walls), ``swimmer`` (Swimmer-v5 on
MJX). Host envs (``walker``, ``ur5``) join the same registry through a host-callback adapter.
Every env returned by ``make`` is wrapped in Brax's ``EpisodeWrapper`` with its time limit, so
``info['truncation']`` and ``info['steps']`` are always present.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable

from envs.base import EpisodeWrapper, NSEnv

_REGISTRY: dict[str, Callable[..., NSEnv]] = {}
_HOST: set[str] = set()


def register(name: str, constructor: Callable[..., NSEnv]) -> None:
    """Add ``name`` to the registry; ``constructor(**overrides)`` builds the unwrapped env."""
    _REGISTRY[name] = constructor


def is_host(name: str) -> bool:
    """Whether env ``name`` runs on the host (``envs.host``; takes a ``workers`` override)."""
    return name in _HOST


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
    if hasattr(env, "set_time_limit"):  # a host env frees its simulator at the time limit
        env.set_time_limit(length)
    return EpisodeWrapper(env, episode_length=length, action_repeat=1)


def _register_builtin() -> None:
    from envs import maze, swimmer

    register("maze", maze.DeceptiveMaze)
    register("open-maze", maze.OpenMaze)
    register("swimmer", swimmer.Swimmer)
    _register_host()


def _register_host() -> None:
    from envs import ur5, walker

    register("walker", walker.Walker)
    register("ur5", ur5.UR5)
    _HOST.update({"walker", "ur5"})


_register_builtin()
