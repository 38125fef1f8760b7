"""glibc's allocator tuned for XLA's per-step buffers (issue 21; docs/BENCHMARKS.md, "a fifth
of a long archive run's CPU is kernel time").

XLA on the CPU asks for its largest intermediates afresh at every loop step: the archive's
``[seeds, windows, 512]`` activation is about 42 MB for 5 seeds. glibc serves a block that large
with ``mmap`` and returns it with ``munmap`` at once, so every step faults 10,000 fresh zeroed
pages in. Long archive runs spent 19-27% of their CPU in the kernel that way.

``tune()`` sets, with ``mallopt`` at the start of the process (before XLA's threads exist):

- ``M_MMAP_MAX = 0``: large blocks come from the heap, not from their own mappings;
- ``M_TRIM_THRESHOLD`` at its largest: freed heap is kept for the next step, not trimmed;
- ``M_ARENA_MAX = 1``: one heap, so a block freed by one thread serves the next on another.

The same as ``GLIBC_TUNABLES=glibc.malloc.arena_max=1:glibc.malloc.mmap_max=0:
glibc.malloc.trim_threshold=...``, which a process cannot give itself after it has started.
Numbers do not change (XLA's results do not depend on where its buffers lie); the resident
size stays near the run's high-water mark instead of falling between steps.

Off unless asked for: ``NSJAX_MALLOC=tuned`` turns it on (any other value, or none, leaves
glibc as it is). It cut a probe's page faults 45x and its wall 23% (``benchmarks/
probe_alloc.py``), and a 10-seed archive run's system time 5x (27 s to 5 s), but that run's
wall did not move on the shared machine; docs/BENCHMARKS.md has the figures. Not glibc (macOS,
musl): nothing is done.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
M_ARENA_MAX = -8
INT_MAX = 2**31 - 1  # mallopt takes an int: 2**34 would wrap to 0 and trim at every free

SETTINGS = ((M_ARENA_MAX, 1), (M_MMAP_MAX, 0), (M_TRIM_THRESHOLD, INT_MAX))


def wanted(environ: dict[str, str] | None = None) -> bool:
    """Whether ``NSJAX_MALLOC`` asks for the tuning (``tuned``; unset: no)."""
    env = os.environ if environ is None else environ
    return env.get("NSJAX_MALLOC", "default").strip().lower() == "tuned"


def _libc():
    name = ctypes.util.find_library("c")
    if not name:
        return None
    try:
        libc = ctypes.CDLL(name)
        libc.gnu_get_libc_version  # glibc only  # noqa: B018
    except (OSError, AttributeError):
        return None
    return libc


def tune(environ: dict[str, str] | None = None) -> bool:
    """Apply ``SETTINGS`` with ``mallopt``; True when glibc took all of them, False when not
    asked for or not glibc."""
    if not wanted(environ):
        return False
    libc = _libc()
    if libc is None:
        return False
    return all(libc.mallopt(param, value) == 1 for param, value in SETTINGS)
