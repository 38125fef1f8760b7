"""The thesis's evaluation metrics: unique trajectories, maze paths, success (sections 6.4, 7.2).

Unique trajectories (thesis Tables 13 and 14; docs/THESIS.md "Frechet distance and the counts of
the tables"), with the Frechet distance of ``nsjax.analysis.frechet`` and a threshold of 2.5 m:

* ``unique_vs_all`` (between-policy novelty, Table 13): a trajectory counts when its distance
  to *every other* trajectory of the run is above the threshold.
* ``unique_consecutive`` (the LSTM-AE's intermediate policies, Table 14): policy k is compared
  with policy k - 1 only ("policy number 2 is only compared against policy 1, policy 3 against
  policy 2"). Convention: the first policy has no predecessor to resemble and counts as unique,
  so K policies give at most K unique ones. The thesis reports "x/10" for 10 intermediate
  policies; with the first policy left out the best possible score would be 9/10, so this is the
  reading under which its scale is reachable.
* ``unique_vs_later`` (the all-pairs rule the thesis's ``maze_test.py`` keeps commented out
  beside its consecutive one): trajectory k counts when no *later* trajectory (j > k) lies
  within the threshold, so a cluster of near-equal trajectories counts once (its last member),
  where ``unique_vs_all`` counts it zero; the last trajectory always counts.

All three rules use a strict ``>``. Which one produced each of the thesis's tables is not
stated; the evaluation gives the three side by side (``nsjax.analysis.evaluation``).

Deceptive Maze paths (thesis section 6.4, Table 12 "unique successful paths", of 2): the map
(thesis fig. 6) is mirror-symmetric about x = 0. The start room (x, y near (0, 2)) and the dead end
below it (down to y = -1, the local optimum above the goal) are cut off from the bottom corridor
(y < -2.5, where the goal (0, -4) is) by the wall row 7, y in [-2.5, -1.5], which has only two
gaps: cell (7, 1) at x = -6 and cell (7, 13) at x = +6. A successful trajectory therefore leaves
the upper part for the last time before it first reaches the goal through one of the two gaps, and
the sign of its x at that moment names the path: ``maze_path``.

Success over training (``[S, I]`` arrays of ``metrics.jsonl``, S seeds by I iterations):
``first_success``, ``success_rate``, ``runs_solved``.

Everything here is plain numpy on host arrays (jax arrays are accepted and converted).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from envs import facts
from nsjax.analysis import frechet as frechet_lib

#: thesis Tables 13-15: a trajectory is unique when its Frechet distance is above 2.5 (metres)
DEFAULT_THRESHOLD = 2.5
#: the Deceptive Maze's goal, radius, trajectory slack and gate: env facts, from ``envs.facts``
MAZE_GOAL, MAZE_GOAL_RADIUS = facts.MAZE_GOAL, facts.MAZE_GOAL_RADIUS
MAZE_STEP_SLACK, MAZE_GATE_Y = facts.MAZE_STEP_SLACK, facts.MAZE_GATE_Y

PATHS = facts.MAZE_PATHS
MAZE_DEAD_END = facts.MAZE_DEAD_END


# --- unique trajectories ---------------------------------------------------------------------


def _square(dist) -> np.ndarray:
    d = np.asarray(dist, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"a distance matrix must be [K, K], got shape {d.shape}")
    return d


def unique_vs_all_mask(dist, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """``[K]`` bool: trajectory k's distance to every other trajectory is above ``threshold``.

    Args:
      dist: ``[K, K]`` distance matrix (e.g. ``frechet.pairwise``); the diagonal is ignored.
    A single trajectory (K = 1) is unique.
    """
    d = _square(dist).copy()
    np.fill_diagonal(d, np.inf)
    return np.all(d > threshold, axis=1)


def unique_vs_all(dist, threshold: float = DEFAULT_THRESHOLD) -> int:
    """Number of trajectories farther than ``threshold`` from every other (thesis Table 13).

    Args:
      dist: ``[K, K]`` distance matrix.
    Returns: an int in ``[0, K]``.
    """
    return int(unique_vs_all_mask(dist, threshold).sum())


def unique_vs_later_mask(dist, threshold: float = DEFAULT_THRESHOLD) -> np.ndarray:
    """``[K]`` bool: trajectory k's distance to every *later* trajectory (j > k) is above
    ``threshold`` (the last one, with none after it, is unique).

    Args:
      dist: ``[K, K]`` distance matrix in the trajectories' order (policy or snapshot order);
        only its upper triangle ``dist[k, j], j > k`` is read.
    """
    d = _square(dist)
    later = np.triu(np.ones(d.shape, bool), k=1)
    return np.all(~later | (d > threshold), axis=1)


def unique_vs_later(dist, threshold: float = DEFAULT_THRESHOLD) -> int:
    """Number of trajectories farther than ``threshold`` from every later one (the thesis's
    commented-out all-pairs rule): a cluster counts once.

    Args:
      dist: ``[K, K]`` distance matrix.
    Returns: an int in ``[min(K, 1), K]``.
    """
    return int(unique_vs_later_mask(dist, threshold).sum())


def unique_consecutive_mask(x, threshold: float = DEFAULT_THRESHOLD, lengths=None) -> np.ndarray:
    """``[K]`` bool: policy 0 (always unique) and each k > 0 farther than ``threshold`` from k - 1.

    Args:
      x: either a ``[K, K]`` distance matrix (``dist[k, k - 1]`` is used), or ``[K, T, d]``
        trajectories in policy order, whose consecutive Frechet distances are computed.
      lengths: ``[K]`` valid lengths of the trajectories (only with ``[K, T, d]`` input).
    """
    a = np.asarray(x)
    if a.ndim == 3:
        steps = np.asarray(frechet_lib.consecutive(a, lengths), dtype=np.float64)
    elif a.ndim == 2:
        d = _square(a)
        k = np.arange(1, d.shape[0])
        steps = d[k, k - 1]
    else:
        raise ValueError(f"want a [K, K] distance matrix or [K, T, d] trajectories, got {a.shape}")
    return np.concatenate([[True], steps > threshold]) if a.shape[0] else np.zeros(0, bool)


def unique_consecutive(x, threshold: float = DEFAULT_THRESHOLD, lengths=None) -> int:
    """Number of unique intermediate policies by the consecutive rule (thesis Table 14).

    Policy 0 counts by convention (see the module docstring), so the result is in ``[1, K]``
    for K >= 1. ``x`` is a ``[K, K]`` distance matrix or ``[K, T, d]`` trajectories.
    """
    return int(unique_consecutive_mask(x, threshold, lengths).sum())


# --- Deceptive Maze paths --------------------------------------------------------------------

#: the env's classifier of a trajectory's path and its goal step (``envs.facts``)
_valid, goal_step, maze_path = facts._valid, facts.goal_step, facts.maze_path


def reached_goal(xy, length=None, goal=MAZE_GOAL, radius=MAZE_GOAL_RADIUS + MAZE_STEP_SLACK):
    """Whether the valid prefix of ``xy [T, 2]`` comes within ``radius`` of ``goal``."""
    return goal_step(xy, length, goal, radius) >= 0


def in_dead_end(xy, box=MAZE_DEAD_END) -> np.ndarray:
    """``[...]`` bool: the points ``xy [..., 2]`` inside the maze's dead end (``box``: the x and y
    ranges)."""
    p = np.asarray(xy, dtype=np.float64)
    (x0, x1), (y0, y1) = box
    return (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= y0) & (p[..., 1] <= y1)


def maze_paths(xy, lengths=None, **kw) -> list[str]:
    """``maze_path`` of every trajectory of ``xy [K, T, 2]`` with ``lengths [K]``."""
    xy = np.asarray(xy)
    lengths = [None] * xy.shape[0] if lengths is None else np.asarray(lengths)
    return [maze_path(xy[k], lengths[k], **kw) for k in range(xy.shape[0])]


def distinct_successful_paths(paths: Sequence[str]) -> int:
    """How many of the two paths ('left', 'right') occur among ``paths`` (thesis Table 12)."""
    return len({p for p in paths if p in PATHS})


#: the models the thesis's code saved of each policy and the thesis compared (Table 12)
THESIS_MODELS = ("final", "best", "fastest", "last")


def thesis_models(
    paths: Sequence[str],
    lengths,
    success,
    best_iterations: Sequence[int],
    iterations: int,
) -> list[dict[str, int | None]]:
    """The iterations of the models the thesis's code kept of each policy of a run.

    Args:
      paths: ``[P * I]`` ``maze_path`` of each iteration's deterministic evaluation episode.
      lengths: ``[P * I]`` its length (the goal ends it, so a goal-reaching episode's length is
        its time to the goal).
      success: ``[P * I]`` the evaluation success of the iteration (``eval_success``).
      best_iterations: ``[P]`` each policy's best-evaluated iteration (of the whole run).
      iterations: I, iterations per policy.
    Returns one dict per policy: ``final`` (its last iteration), ``best``, ``fastest`` (the
    goal-reaching iteration with the shortest episode, the first of equals) and ``last`` (its
    last goal-reaching iteration); ``fastest`` and ``last`` are None when the policy's
    evaluation never reached the goal. A goal-reaching iteration is one with ``success > 0``
    whose episode's path is named (the Deceptive Maze's start has no noise: its 8 evaluation
    episodes are the same episode).
    """
    lengths = np.asarray(lengths)
    success = np.nan_to_num(np.asarray(success, dtype=np.float64), nan=0.0)
    out = []
    for p, best in enumerate(best_iterations):
        its = np.arange(p * iterations, (p + 1) * iterations)
        goal = [int(i) for i in its if success[i] > 0 and paths[i] in PATHS]
        fastest = min(goal, key=lambda i: (int(lengths[i]), i)) if goal else None
        out.append(
            {
                "final": int(its[-1]),
                "best": int(best),
                "fastest": fastest,
                "last": goal[-1] if goal else None,
            }
        )
    return out


def thesis_model_paths(paths: Sequence[str], models: Sequence[dict]) -> list[str]:
    """The paths of every model of ``thesis_models`` (policy by policy, ``THESIS_MODELS``'s
    order; 'none' for a missing one): a path counts for the run when any of them took it."""
    return [
        paths[m[name]] if m[name] is not None else "none" for m in models for name in THESIS_MODELS
    ]


# --- success over training -------------------------------------------------------------------


def _runs(success) -> np.ndarray:
    s = np.asarray(success, dtype=np.float64)
    if s.ndim == 1:
        s = s[None]
    if s.ndim != 2:
        raise ValueError(f"a success array must be [S, I], got shape {s.shape}")
    return s


def first_success(success, level: float = 0.0) -> np.ndarray:
    """``[S]`` int: the first iteration (0-based) whose success is above ``level``, -1 if none.

    Args:
      success: ``[S, I]`` (or ``[I]``) per-iteration success, e.g. ``eval_success`` (fraction
        of the evaluation episodes that reached the goal) or ``success_rate`` (fraction of the
        training envs); NaN (not recorded) counts as no success.
    """
    hit = np.nan_to_num(_runs(success), nan=-np.inf) > level
    return np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)


def success_rate(success) -> np.ndarray:
    """``[S]``: the mean over iterations of ``success [S, I]`` (NaN ignored; NaN if none)."""
    s = _runs(success)
    out = np.full(s.shape[0], np.nan)
    ok = ~np.all(np.isnan(s), axis=1)
    out[ok] = np.nanmean(s[ok], axis=1)
    return out


def runs_solved(success, level: float = 0.0) -> int:
    """Number of seeds whose success rose above ``level`` at least once ("solved in N runs")."""
    return int((first_success(success, level) >= 0).sum())


def at_iterations(metric, iterations) -> np.ndarray:
    """``[S, K]``: a ``[S, I]`` metric read at the ``[K]`` snapshot iterations, e.g. the
    evaluation return of each intermediate policy."""
    m = _runs(metric)
    return m[:, np.asarray(iterations, dtype=int)]
