"""glibc's allocator tuning (``nsjax.driver.malloc``): a 40 MB block freed and asked for again
is served from the kept heap, not faulted in afresh (``NSJAX_MALLOC=tuned``); without it glibc
is left as it is."""

import os
import platform
import subprocess
import sys
import textwrap

import pytest

from nsjax.driver import malloc

glibc = pytest.mark.skipif(
    platform.system() != "Linux" or not platform.libc_ver()[0] == "glibc", reason="glibc only"
)

CHILD = textwrap.dedent(
    """
    import ctypes, importlib.util, resource, sys
    spec = importlib.util.spec_from_file_location("malloc", sys.argv[1])  # without jax's import
    malloc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(malloc)
    tuned = malloc.tune()
    libc = ctypes.CDLL(None)
    libc.malloc.restype = ctypes.c_void_p
    libc.free.argtypes = [ctypes.c_void_p]
    size = 40 << 20
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(20):
        p = libc.malloc(size)
        ctypes.memset(p, 1, size)
        libc.free(p)
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    print(int(tuned), faults)
    """
)


def _child(setting: str) -> tuple[bool, int]:
    env = {**os.environ, "NSJAX_MALLOC": setting}
    out = subprocess.run(
        [sys.executable, "-c", CHILD, malloc.__file__],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    tuned, faults = out.stdout.split()
    return tuned == "1", int(faults)


def test_wanted_reads_the_switch():
    assert not malloc.wanted({})  # off unless asked for
    assert malloc.wanted({"NSJAX_MALLOC": "tuned"})
    assert not malloc.wanted({"NSJAX_MALLOC": "default"})
    assert not malloc.tune({"NSJAX_MALLOC": "default"})


@glibc
def test_a_freed_large_block_is_reused_not_faulted_in_again():
    tuned, faults_tuned = _child("tuned")
    plain, faults_plain = _child("default")
    assert tuned and not plain
    pages = (40 << 20) // 4096  # 10,240 pages a block
    assert faults_plain > 15 * pages  # every one of the 20 blocks faulted in afresh
    assert faults_tuned < 3 * pages  # the first one only
