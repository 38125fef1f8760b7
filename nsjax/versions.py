"""The installed releases against the ranges nsjax is tested with (``pyproject.toml``).

nsjax reads a few packages' private internals (MJX's ``Data._impl``, ``jax._src``), so it bounds
those packages above at the newest release tested. A user who upgrades one of them by hand, or
installs nsjax's files without pip, would otherwise meet a traceback deep inside
``mjx.put_model``. ``problem()`` compares every installed requirement of the ``nsjax``
distribution with its range and says, in one line, what is out of range and the pip command
that mends it; the CLIs print that line and exit 2 (``check``).

The ranges are read from the installed distribution's own metadata, so they are written once,
in ``pyproject.toml``. Packages that move together (``mujoco``, ``mujoco-core`` and
``mujoco-mjx``; ``jax`` and ``jaxlib``) are named together in the pip command. Not an algorithm
of the thesis: the install it runs on.
"""

from __future__ import annotations

import importlib.metadata
from collections.abc import Callable

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion, Version

__all__ = ["GROUPS", "check", "problem", "requirements"]

#: packages installed together: a pip command that moves one names them all
GROUPS: tuple[frozenset[str], ...] = (
    frozenset({"mujoco", "mujoco-core", "mujoco-mjx"}),
    frozenset({"jax", "jaxlib"}),
)


def requirements(dist: str = "nsjax") -> list[Requirement] | None:
    """The base requirements of the installed ``dist`` that apply on this platform (an extra's
    are left out: a package such as ruff or torch may be installed for other reasons), or None
    when ``dist`` is not installed (its files run from a checkout: nothing to compare)."""
    try:
        lines = importlib.metadata.requires(dist) or []
    except importlib.metadata.PackageNotFoundError:
        return None
    reqs = [Requirement(line) for line in lines]
    return [r for r in reqs if r.marker is None or r.marker.evaluate({"extra": ""})]


def _installed(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def _range(req: Requirement) -> str:
    """``req``'s range with its lower bound first: ``>=4.1,<4.3``."""
    return ",".join(sorted((str(s) for s in req.specifier), key=lambda s: (s[0] == "<", s)))


def problem(
    dist: str = "nsjax", version_of: Callable[[str], str | None] | None = None
) -> str | None:
    """One line on the installed packages outside ``dist``'s tested ranges, with the pip command
    that mends it; None when every one is in range (or ``dist`` is not installed).
    ``version_of(name)``: a package's installed version or None (default: importlib.metadata's;
    tests fake it)."""
    version_of = version_of or _installed
    reqs = requirements(dist)
    if reqs is None:
        return None
    bad: list[str] = []  # "mujoco-mjx 4.3.0 (tested: >=4.1,<4.3)"
    names: set[str] = set()
    specs: dict[str, str] = {}
    for req in reqs:
        name = canonicalize_name(req.name)
        specs[name] = _range(req)
        have = version_of(req.name)
        if have is None:
            bad.append(f"{req.name} is not installed (needs {specs[name] or 'any version'})")
            names.add(name)
            continue
        try:
            ok = req.specifier.contains(Version(have), prereleases=True)
        except InvalidVersion:
            ok = False
        if not ok:
            bad.append(f"{req.name} {have} is installed (tested: {specs[name]})")
            names.add(name)
    if not bad:
        return None
    for group in GROUPS:
        if names & group:
            names |= {n for n in group if n in specs}
    command = " ".join(f"'{n}{specs[n]}'" for n in sorted(names))
    return f"nsjax: {'; '.join(bad)}; mend it with: pip install {command}"


def check(dist: str = "nsjax") -> int:
    """Print ``problem()``'s line to stderr and return 2 when there is one, else 0 (the CLIs
    call it first and exit with it)."""
    import sys

    line = problem(dist)
    if line is None:
        return 0
    print(f"error: {line}", file=sys.stderr)
    return 2
