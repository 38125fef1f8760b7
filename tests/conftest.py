"""Shared test setup: the repository root and tests/ on sys.path, compiled functions cached."""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for path in (ROOT, os.path.join(ROOT, "tests")):
    if path not in sys.path:
        sys.path.insert(0, path)

# One persistent XLA compilation cache for the session (and the train.py subprocesses the
# tests start): a program compiled by one test (a resumed run, a --procs child) loads in
# seconds in the next. A fresh folder per session, so no test depends on an earlier session.
import tempfile  # noqa: E402

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="nsjax-xla-cache-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
