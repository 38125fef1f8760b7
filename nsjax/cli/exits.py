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
call ends the process with ``128 + signal`` (130, 143) and one line
(``nsjax.driver.stop.stop_promptly``).
"""

from __future__ import annotations

import os
import sys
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
