"""Coverage: how many cells of a grid over the behaviour plane a run has visited, per iteration.

Lehman and Stanley's readers look first at where novelty search goes: the share of the maze its
individuals reach against the evaluations spent. The thesis's section 9.3 asks whether learned
behaviour metrics explore "a broader spectrum of deceptive environments"; this is the measure of
the generality table (docs/RESULTS.md "Generality"). Two counts, each cumulative over a run's
iterations (every policy's, in order):

* **end points**: the cells where the run's episodes ended: each training env's first episode
  of each rollout (``rollout_final_xy``) and each iteration's deterministic evaluation episode;
* **trajectories**: the cells that each iteration's deterministic evaluation episode passed
  through (``eval_xy`` up to ``eval_len``).

The grid is the env's ``coverage_grid`` fact ``(x0, y0, dx, dy)``: cell ``(i, j)`` holds the
points with ``x0 + i dx <= x < x0 + (i + 1) dx`` and likewise in y (the mazes: their 1 m cells;
an env without one has no coverage). The grid is unbounded: a point outside the map's box
counts in its own cell.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def cell_index(xy, grid: Sequence[float]) -> np.ndarray:
    """The cells of points ``xy [..., 2]`` on ``grid = (x0, y0, dx, dy)``: ``[..., 2]`` int64."""
    x0, y0, dx, dy = (float(v) for v in grid)
    if dx <= 0 or dy <= 0:
        raise ValueError(f"a coverage grid's cells must have a positive size, got {grid}")
    p = np.asarray(xy, dtype=np.float64)
    return np.floor((p - np.array([x0, y0])) / np.array([dx, dy])).astype(np.int64)


def cumulative_cells(points, valid, grid: Sequence[float]) -> np.ndarray:
    """Distinct cells visited up to each iteration: ``points [I, P, 2]`` (P points per
    iteration), ``valid [I, P]`` bool -> ``[I]`` int (non-decreasing)."""
    points = np.asarray(points)
    valid = np.asarray(valid, dtype=bool)
    if points.shape[:2] != valid.shape:
        raise ValueError(f"points {points.shape} and valid {valid.shape} differ in [I, P]")
    seen: set[tuple[int, int]] = set()
    counts = np.zeros(points.shape[0], dtype=np.int64)
    cells = cell_index(points, grid)
    finite = np.isfinite(points).all(axis=-1)
    for i in range(points.shape[0]):
        keep = valid[i] & finite[i]
        seen.update(map(tuple, cells[i][keep].tolist()))
        counts[i] = len(seen)
    return counts


def seed_coverage(traj: dict[str, Any], s: int, grid: Sequence[float]) -> dict[str, np.ndarray]:
    """Seed ``s``'s cumulative coverage per iteration from a run's ``trajectories.npz``
    (``eval_xy [S, I, L, 2]``, ``eval_len [S, I]``, ``rollout_final_xy [S, I, N, 2]``):
    ``{"end_points": [I], "trajectories": [I]}``."""
    xy = np.asarray(traj["eval_xy"][s], dtype=np.float64)  # [I, L, 2]
    lengths = np.asarray(traj["eval_len"][s], dtype=np.int64)  # [I]
    steps = np.arange(xy.shape[1])[None, :]
    along = steps < lengths[:, None]  # [I, L]
    last = xy[np.arange(xy.shape[0]), np.clip(lengths - 1, 0, xy.shape[1] - 1)]  # [I, 2]
    ends = np.concatenate([np.asarray(traj["rollout_final_xy"][s]), last[:, None]], axis=1)
    ends_valid = np.concatenate(
        [np.ones(ends.shape[:2], bool)[:, :-1], (lengths > 0)[:, None]], axis=1
    )
    return {
        "end_points": cumulative_cells(ends, ends_valid, grid),
        "trajectories": cumulative_cells(xy, along, grid),
    }


def run_coverage(traj: dict[str, Any], grid: Sequence[float]) -> dict[str, np.ndarray]:
    """Every seed's ``seed_coverage``: ``{"end_points": [S, I], "trajectories": [S, I]}``."""
    seeds = [seed_coverage(traj, s, grid) for s in range(np.asarray(traj["eval_len"]).shape[0])]
    return {k: np.stack([c[k] for c in seeds]) for k in ("end_points", "trajectories")}
