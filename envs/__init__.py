"""nsjax environments: ``envs.make(name, **overrides)`` and the registry of names.

Names: ``maze`` (Double Deceptive Maze), ``open-maze`` (no walls), ``ls-medium`` and
``ls-hard`` (Lehman and Stanley's mazes), ``swimmer`` (Swimmer-v5 on MJX). Host envs
(``walker``, ``ur5``) join the same registry through a host-callback adapter.
Every env returned by ``make`` is wrapped in Brax's ``EpisodeWrapper`` with its time limit, so
``info['truncation']`` and ``info['steps']`` are always present.

Importing ``envs`` loads no simulator: an env's module (MJX, Box2D, PyBullet) is imported when
``make`` builds it. The facts analysis reads without a simulator are in ``envs.facts``.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import importlib
import io
import re
import sys
import types
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from envs import spec

if TYPE_CHECKING:
    from envs.base import EpisodeWrapper, NSEnv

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


_REGISTRY: dict[str, Callable[..., Any]] = {}
_NATIVE: dict[str, Callable[..., Any]] = {}
#: env name -> (the extra of nsjax that installs its simulator, the distributions it brings)
_EXTRAS: dict[str, tuple[str, tuple[str, ...]]] = {}


class MissingExtra(ValueError):
    """An env whose simulator is not installed: the line names the extra that installs it."""


def require(name: str) -> None:
    """Raise ``MissingExtra`` (one line: the extra and its pip command) when env ``name``'s
    simulator is not installed; nothing for an env of the base install or an unknown name."""
    if name not in _EXTRAS:
        return
    import importlib.metadata

    extra, packages = _EXTRAS[name]
    missing = []
    for package in packages:
        try:
            importlib.metadata.distribution(package)
        except importlib.metadata.PackageNotFoundError:
            missing.append(package)
    if missing:
        raise MissingExtra(
            f"env {name!r} needs {', '.join(missing)}, which nsjax's [{extra}] extra installs: "
            f"pip install -e '.[{extra}]' from the repository root (or pip install "
            f"'nsjax[{extra}]')"
        )


def _lazy(module: str, cls: str, mjx: bool = False) -> Callable[..., Any]:
    """``envs.<module>.<cls>``, imported when first called (``mjx``: ``mujoco.mjx`` first,
    quietly)."""

    def env_class():
        if mjx:
            _import_mjx_quietly()
        return getattr(importlib.import_module(f"envs.{module}"), cls)

    def construct(**overrides):
        return env_class()(**overrides)

    construct.__name__ = construct.__qualname__ = cls
    construct.env_class = env_class  # envs.info: the class, nothing built
    return construct


def register(
    name: str,
    constructor: Callable[..., NSEnv],
    extra: str | None = None,
    packages: tuple[str, ...] = (),
) -> None:
    """Add ``name`` to the registry; ``constructor(**overrides)`` builds the unwrapped env.
    ``extra``: the extra of nsjax that installs the ``packages`` (distributions) it needs
    (``require``)."""
    _REGISTRY[name] = constructor
    if extra is not None:
        _EXTRAS[name] = (extra, tuple(packages))


def is_host(name: str, backend: str = "mjx", **options: Any) -> bool:
    """Whether env ``name`` on ``backend`` runs on the host (``envs.host``; takes a ``workers``
    override): its lanes bind simulators outside JAX (``binds_simulators``)."""
    if spec.is_gym(name):
        return True
    return bool(info(name, backend, **options).binds_simulators)


def _constructor(name: str, backend: str) -> Callable[..., Any]:
    """The constructor of env ``name`` on ``backend``; ``ValueError`` with the known names."""
    if name not in _REGISTRY and spec.is_spec(name):
        if backend != "mjx":
            raise ValueError(f"--backend {backend} is for registered envs, not --env {name}")
        if spec.is_gym(name):
            return functools.partial(spec.gym_env, name)
        return functools.partial(spec.factory_env, name)
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, _REGISTRY, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(
            f"unknown env {name!r}{hint}; known envs: {', '.join(names())}, or gym:ID "
            "(a Gymnasium id) or module:attr (a factory of a JAX env)"
        )
    if backend not in ("mjx", "native"):
        raise ValueError(f"unknown backend {backend!r}; use mjx or native")
    if backend == "native":
        if name not in _NATIVE:
            raise ValueError(
                f"--backend native exists for {', '.join(sorted(_NATIVE))}, not {name!r}"
            )
        return _NATIVE[name]
    require(name)
    return _REGISTRY[name]


#: the facts of an env that ``info`` reads off a built one (a spec's, a function's)
FACTS = (
    "episode_length",
    "has_success",
    "deterministic_reset",
    "binds_simulators",
    "default_iterations",
    "default_n_steps",
    "start_noise",
    "outcomes",
    "configurations",
    "plot_map",
    "coverage_grid",
    "dead_end",
    "gait_joints",
    "classify",
    "configuration",
)
#: the run config's fields that a spec's constructor takes (``envs.spec``)
SPEC_OPTIONS = ("env_kwargs", "behavior", "success", "env_path")
_SPEC_FACTS: dict[str, Any] = {}


def info(name: str, backend: str = "mjx", **options: Any) -> Any:
    """What env ``name`` on ``backend`` declares (``envs.base.NSEnv``'s facts: its defaults,
    goal, start noise, outcome classifiers): its class, imported but not built. A spec
    (``gym:ID``, ``module:attr``; ``options``: its ``SPEC_OPTIONS``) and an env registered with
    a plain function are built once, unwrapped, and their facts kept. Raises as ``make`` does."""
    constructor = _constructor(name, backend)
    env_class = getattr(constructor, "env_class", None)
    if env_class is not None:
        return env_class()
    if isinstance(constructor, type):
        return constructor
    if spec.is_spec(name):
        options = {k: v for k, v in options.items() if k in SPEC_OPTIONS and v}
        if spec.is_gym(name):
            options["workers"] = 0
        else:
            options.pop("success", None)
    else:
        options = {}
    memo = f"{name} {backend} {sorted(options.items())}"
    if memo not in _SPEC_FACTS:
        from envs.base import NSEnv

        env = _as_nsenv(constructor(**options))
        try:
            facts = {k: getattr(env, k, getattr(NSEnv, k)) for k in FACTS}
        finally:
            if hasattr(env, "close"):
                env.close()
        opts = SPEC_OPTIONS if spec.is_gym(name) else SPEC_OPTIONS[:2] + SPEC_OPTIONS[3:]
        facts["config_options"] = opts if spec.is_spec(name) else ()
        facts["__name__"] = type(env).__name__
        _SPEC_FACTS[memo] = types.SimpleNamespace(**facts)
    return _SPEC_FACTS[memo]


def names() -> list[str]:
    """The registered env names, sorted."""
    return sorted(_REGISTRY)


def make(
    name: str, episode_length: int | None = None, backend: str = "mjx", **overrides
) -> EpisodeWrapper:
    """Build env ``name`` with its constructor's ``overrides``, wrapped with its time limit.

    ``backend="native"`` builds the Gymnasium reference of an MJX env on the host adapter
    (``envs.native``: ``maze``, ``swimmer``); host-only envs (``walker``, ``ur5``) take the
    default. Raises ``ValueError`` with the known names for an unknown ``name`` or backend, and
    for an ``episode_length`` below 1; ``MissingExtra`` when the env's simulator (an extra) is
    not installed.
    """
    constructor = _constructor(name, backend)
    from envs.base import EpisodeWrapper

    env = _as_nsenv(constructor(**overrides))
    length = env.episode_length if episode_length is None else int(episode_length)
    if length < 1:
        raise ValueError(f"episode_length must be at least 1, got {length}")
    if hasattr(env, "set_time_limit"):  # a host env frees its simulator at the time limit
        env.set_time_limit(length)
    return EpisodeWrapper(env, episode_length=length, action_repeat=1)


def _as_nsenv(env: Any) -> Any:
    """``env`` as an ``envs.base.NSEnv``: a plain Brax-style env gets the facts it does not
    declare (``envs.spec.UserEnv``)."""
    from envs.base import NSEnv

    return env if isinstance(env, NSEnv) else spec.UserEnv(env)


def _register_builtin() -> None:
    register("maze", _lazy("maze", "DeceptiveMaze", mjx=True))
    register("open-maze", _lazy("maze", "OpenMaze", mjx=True))
    register("ls-medium", _lazy("ls_maze", "LSMediumMaze", mjx=True))
    register("ls-hard", _lazy("ls_maze", "LSHardMaze", mjx=True))
    register("swimmer", _lazy("swimmer", "Swimmer", mjx=True))
    _register_host()


def _register_host() -> None:
    register("walker", _lazy("walker", "Walker"), extra="walker", packages=("box2d",))
    register("ur5", _lazy("ur5", "UR5"), extra="ur5", packages=("pybullet", "example-robot-data"))
    _NATIVE.update(
        maze=_lazy("native", "NativeMaze", mjx=True),
        swimmer=_lazy("native", "NativeSwimmer", mjx=True),
    )


_register_builtin()
