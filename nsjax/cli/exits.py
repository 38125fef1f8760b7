"""The one table from exceptions to the CLIs' exit codes (``train.py``, ``eval.py``).

* 0: done;
* 1: a ``--procs`` child process failed (``nsjax.driver.sweep.SweepError``);
* 2: bad input: a flag, a config, a run directory or a checkpoint to mend (the message says
  how), nothing overwritten (any ``ValueError`` while the input is read;
  ``nsjax.driver.rundir.RunDirError`` and its ``nsjax.driver.checkpoint.CheckpointError`` at any
  time; ``envs.MissingExtra``, an env whose extra is not installed, ``envs.spec.SpecError`` and
  ``envs.check.ContractError``, an env spec that does not build or keep the contract, at any
  time); a release
  outside the tested ranges (``nsjax.versions``), before anything else;
* 3: a picture could not be rendered (``nsjax.analysis.plots.RenderError``);
* 4: training diverged, a loss is not finite; the last good checkpoint is kept
  (``nsjax.driver.runner.Diverged``);
* 5: a host env failed (a worker killed, a simulator that raised: ``envs.host.HostEnvError``,
  which JAX re-raises from inside the jitted step as a runtime error carrying its message);
  the last checkpoint is kept and ``--resume`` continues the run.

A damaged or missing checkpoint is bad input (2) whether it is found before training starts or
when ``--resume`` loads it (train.py mapped the second to 1 before). An exception the table does
not name is a bug and keeps its traceback.

A stop (Ctrl-C, SIGTERM) that the main thread cannot take because it waits inside a compiled
call (a UR5 chunk, the archive's collection: minutes) ends the process after a short grace with
``128 + signal`` (130, 143) and one line (``stop_promptly``): like a kill, it keeps the last
checkpoint, and ``--resume`` continues.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from pathlib import Path

BAD_INPUT = 2
HOST_FAILURE = 5

#: (module, exception class, exit code), most specific first. Looked up in ``sys.modules`` only:
#: an exception of a module that was never imported cannot have been raised, and the CLIs do
#: not pay for importing the simulators or matplotlib to check.
TABLE: tuple[tuple[str, str, int], ...] = (
    ("nsjax.driver.runner", "Diverged", 4),
    ("nsjax.analysis.plots", "RenderError", 3),
    ("nsjax.driver.sweep", "SweepError", 1),
    ("nsjax.driver.rundir", "RunDirError", BAD_INPUT),  # CheckpointError is a RunDirError
    ("envs", "MissingExtra", BAD_INPUT),  # an env whose extra is not installed
    ("envs.spec", "SpecError", BAD_INPUT),  # a gym: or module:attr env that does not build
    ("envs.check", "ContractError", BAD_INPUT),  # an env that breaks the env contract
)


def exit_code(error: BaseException, reading_input: bool = False) -> int | None:
    """The exit code of ``error``, or None where it is not one the CLIs report in a line (a
    bug: let it raise). ``reading_input``: any ``ValueError`` is bad input (2)."""
    for module, name, code in TABLE:
        mod = sys.modules.get(module)
        if mod is not None and isinstance(error, getattr(mod, name)):
            return code
    if reading_input and isinstance(error, ValueError):
        return BAD_INPUT
    if _host_line(error) is not None:
        return HOST_FAILURE
    return None


def _host_line(error: BaseException) -> str | None:
    host = sys.modules.get("envs.host")
    return None if host is None else host.host_error(error)


def report(
    error: BaseException, reading_input: bool = False, run_path: str | Path | None = None
) -> int:
    """Print ``error: <message>`` to stderr and return its exit code; re-raise an error the
    table does not name. ``run_path``: the run a host failure stopped (its line then says
    whether ``--resume`` can continue it)."""
    code = exit_code(error, reading_input)
    if code is None or os.environ.get("NSJAX_TRACEBACK"):  # NSJAX_TRACEBACK=1: the traceback
        raise error
    message = str(error)
    if code == HOST_FAILURE:
        message = _host_line(error)
        if run_path is not None:
            from nsjax.driver import checkpoint

            message += (
                f" (the last checkpoint is kept: train.py --resume {run_path} continues the run)"
                if checkpoint.steps(Path(run_path))
                else " (no checkpoint was taken yet: train it again)"
            )
    print(f"error: {message}", file=sys.stderr)
    return code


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
