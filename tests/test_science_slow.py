"""The thesis's headline result as a regression check (slow: run with ``pytest -m slow``).

The Deceptive Maze traps fitness-only PPO at the local optimum above the goal; the on-policy
LSTM-AE novelty escapes it (thesis section 7.2; docs/notes/maze.md has the full 5-seed runs).
"""

import numpy as np
import pytest

from nsjax.cli import train
from nsjax.driver import rundir

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("novelty", ["none", "lstm"])
def test_maze_deception_and_escape(novelty, tmp_path):
    out = tmp_path / novelty
    args = [
        "--env",
        "maze",
        "--novelty",
        novelty,
        "--seeds",
        "2",
        "--procs",
        "1",
        "--iterations",
        "30",
    ]
    assert train.main(args + ["--out", str(out), "--quiet"]) == 0
    run = rundir.load(out)
    success = run.metric("success_rate")  # [seeds, iterations]
    final_xy = run.trajectories["eval_xy"][:, -1, -1]  # where the last policy's episode ended
    if novelty == "none":
        # converged to the dead end above the goal: (0, -1) is 3 m from the goal at (0, -4)
        assert np.all(np.abs(final_xy[:, 0]) < 0.6) and np.all(final_xy[:, 1] > -1.6)
        assert success[:, 5:].sum() == 0
    else:
        assert np.all(success.max(axis=1) > 0), "the LSTM-AE should reach the goal in every seed"
