"""A watchdog for the chunk loop: a run that stops making progress ends with its stacks.

A training process that waits forever (a deadlock in a native library, a host env that never
answers) is worse than one that fails: a sweep or CI sits at 0% CPU and nobody learns why.
``Watchdog(timeout_s, run_path)`` is kicked after every chunk; when no kick comes for
``timeout_s`` seconds it writes every thread's Python stack (``faulthandler``) to
``<run_path>/hang.txt`` and to stderr, prints one line saying what to try, and ends the process
with exit code ``HANG_EXIT_CODE``. Nothing the run already wrote is touched.

It runs on a Python thread, which needs the GIL; JAX releases it while it compiles and while it
waits for a result, which is where a run stalls. As a second line, ``faulthandler``'s own C
watchdog (no GIL needed) dumps the stacks and exits ``BACKUP_GRACE_S`` seconds later.
"""

from __future__ import annotations

import faulthandler
import os
import sys
import threading
import time
from pathlib import Path

#: exit code of a process the watchdog ended
HANG_EXIT_CODE = 3
#: the C-level backup fires this many seconds after the Python watchdog should have
BACKUP_GRACE_S = 60.0
HANG_FILE = "hang.txt"


class Watchdog:
    """Ends the process with every thread's stack when ``kick`` is not called for ``timeout_s``.

    Use as a context manager around the chunk loop; ``timeout_s <= 0`` disables it.
    """

    def __init__(self, timeout_s: float, run_path: str | Path, what: str = "chunk"):
        self.timeout_s = float(timeout_s)
        self.path = Path(run_path) / HANG_FILE
        self.what = what
        self._last = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._backup_file = None

    def __enter__(self) -> Watchdog:
        if self.timeout_s > 0:
            self._last = time.monotonic()
            self._arm_backup()
            self._thread = threading.Thread(target=self._watch, name="nsjax-watchdog", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            faulthandler.cancel_dump_traceback_later()
            self._thread.join()
            self._thread = None

    def kick(self) -> None:
        """Progress was made: restart the countdown."""
        self._last = time.monotonic()
        if self._thread is not None:
            self._arm_backup()

    def _arm_backup(self) -> None:
        # the process's own fd 2: sys.stderr may be a stream without a file descriptor (pytest)
        faulthandler.dump_traceback_later(
            self.timeout_s + BACKUP_GRACE_S, repeat=False, file=sys.__stderr__, exit=True
        )

    def _watch(self) -> None:
        poll = min(1.0, self.timeout_s / 4)
        while not self._stop.wait(poll):
            waited = time.monotonic() - self._last
            if waited > self.timeout_s:
                self._fire(waited)
                return

    def _fire(self, waited: float) -> None:
        header = (
            f"nsjax watchdog: no {self.what} finished for {waited:.0f} s "
            f"(limit {self.timeout_s:.0f} s); the stacks of every thread follow\n"
        )
        try:
            with open(self.path, "w") as fh:
                fh.write(header)
                fh.flush()
                faulthandler.dump_traceback(file=fh, all_threads=True)
        except OSError:
            pass
        sys.stderr.write(header)
        sys.stderr.flush()
        faulthandler.dump_traceback(file=sys.__stderr__, all_threads=True)
        sys.stderr.write(
            f"error: the run stalled (stacks in {self.path}); if it was only slow (or starved "
            f"of CPU), resume it with a larger --watchdog (train.py and nsjax.reproduce take "
            f"it; 0 turns it off); if it hung, try --pin 0 or report the stacks\n"
        )
        sys.stderr.flush()
        os._exit(HANG_EXIT_CODE)
