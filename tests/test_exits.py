"""The one exception -> exit code table of the CLIs (nsjax.cli.exits), and the prompt stop
inside a compiled call (nsjax.driver.stop)."""

import pytest

from nsjax.cli import exits
from nsjax.driver import checkpoint, rundir, runner, stop, sweep


def test_the_table():
    assert exits.exit_code(runner.Diverged("nan")) == 4
    assert exits.exit_code(sweep.SweepError("p1 failed")) == 1
    # a damaged checkpoint is bad input, found before training or while resuming
    assert exits.exit_code(checkpoint.CheckpointError("damaged")) == 2
    assert exits.exit_code(rundir.RunDirError("no config")) == 2
    # a ValueError is bad input only while the input is read; later it is a bug
    assert exits.exit_code(ValueError("--seeds 0"), reading_input=True) == 2
    assert exits.exit_code(ValueError("shape")) is None
    assert exits.exit_code(KeyError("x"), reading_input=True) is None


def test_report_prints_one_line_or_raises(capsys):
    assert exits.report(runner.Diverged("loss is nan")) == 4
    assert capsys.readouterr().err == "error: loss is nan\n"
    with pytest.raises(TypeError):
        exits.report(TypeError("a bug"))


_STUCK = """
import signal
signal.signal(signal.SIGINT, signal.default_int_handler)  # as from a shell (xdist ignores it)
import jax, jax.numpy as jnp
from nsjax.driver import stop
spin = jax.jit(lambda v: jax.lax.while_loop(lambda v: v < 1e30, lambda v: v + 1e-30, v))
with stop.stop_promptly("RUN", grace_s=1.0):
    print("ready", flush=True)
    spin(jnp.float32(0.0)).block_until_ready()  # never returns: only a kill ends it
"""


def test_ctrl_c_inside_a_compiled_call_ends_the_process_in_one_line():
    """``stop_promptly``: the main thread waits inside a compiled loop that never ends, where
    Python runs no signal handler; a SIGINT still ends the process within the grace, with exit
    130 and one line that says how to go on."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen(
        [sys.executable, "-c", _STUCK], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(1.0)  # inside the compiled loop (its compile is well under a second)
        t = time.monotonic()
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        took = time.monotonic() - t
    finally:
        proc.kill()
    err = proc.stderr.read().strip().splitlines()
    assert code == 130 and took < 30
    assert len(err) == 1 and err[0].startswith("stopped by SIGINT inside a compiled step")
    assert "train.py --resume RUN" in err[0]


def test_stop_promptly_leaves_the_handlers_and_the_wakeup_fd_as_they_were():
    import signal

    outer = signal.signal(signal.SIGINT, signal.default_int_handler)  # (xdist ignores SIGINT)
    try:
        before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
        with stop.stop_promptly("RUN"):
            fd = signal.set_wakeup_fd(-1)
            assert fd != -1  # the watcher's fd is installed...
            signal.set_wakeup_fd(fd)
        assert signal.set_wakeup_fd(-1) == -1  # ...and removed after
        assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    finally:
        signal.signal(signal.SIGINT, outer)
