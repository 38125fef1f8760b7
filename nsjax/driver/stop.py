"""A stop the main thread cannot take: Ctrl-C or SIGTERM while it waits inside a compiled call
(a UR5 chunk, the archive's collection between two policies, thesis section 6: minutes), where
Python runs no signal handler. ``stop_promptly`` ends the process after a short grace with
``128 + signal`` (130, 143) and one line: like a kill, it keeps the last checkpoint, and
``train.py --resume`` continues (``nsjax.driver.launch.train`` runs the runner inside it).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from pathlib import Path

#: seconds the main thread has to take a stop itself before ``stop_promptly`` ends the process
STOP_GRACE_S = 10.0


@contextlib.contextmanager
def stop_promptly(run_path: str | Path, grace_s: float = STOP_GRACE_S):
    """SIGINT and SIGTERM within the body still go to their Python handlers
    (KeyboardInterrupt; a caller's SIGTERM handler, such as nsjax.reproduce's), but when the
    main thread has not left the body ``grace_s`` after the signal (it waits inside a compiled
    call, where Python runs no handler), a watcher thread says one line and ends the process
    with ``128 + signal``. The signal's arrival is seen through ``signal.set_wakeup_fd``, which
    CPython's C-level handler writes at once. A signal without a Python handler (SIGTERM by
    default: the kernel ends the process at once) is left alone, and outside the main thread
    the body runs as is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stops = tuple(s for s in (signal.SIGINT, signal.SIGTERM) if callable(signal.getsignal(s)))
    if not stops:
        yield
        return
    r, w = os.pipe()
    os.set_blocking(w, False)
    old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    left = threading.Event()

    def watch():
        while not left.is_set():
            try:
                got = os.read(r, 64)
            except OSError:
                return
            for signum in got:
                if signum not in stops or left.is_set():
                    continue
                if left.wait(grace_s):
                    return
                name = signal.Signals(signum).name
                print(
                    f"stopped by {name} inside a compiled step, which Python cannot interrupt; "
                    f"the run keeps its last checkpoint: train.py --resume {run_path} (or the "
                    "same nsjax.reproduce command) goes on",
                    file=sys.stderr,
                    flush=True,
                )
                os._exit(128 + signum)

    thread = threading.Thread(target=watch, name="nsjax-stop", daemon=True)
    thread.start()
    try:
        yield
    finally:
        left.set()
        signal.set_wakeup_fd(old_fd)
        os.write(w, b"\0")  # wake the watcher, which sees ``left`` and returns
        thread.join()
        os.close(r)
        os.close(w)
