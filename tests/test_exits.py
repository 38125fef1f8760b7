"""The one exception -> exit code table of the CLIs (nsjax.cli.exits)."""

import pytest

from nsjax import rundir
from nsjax.cli import exits
from nsjax.driver import checkpoint, runner, sweep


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
