"""Figures of the thesis's evaluation (sections 5.2, 6.4 and 7.2) and MuJoCo GIFs.

* ``plot_trajectories``: behaviour trajectories over the maze walls, one colour per
  (intermediate) policy, like thesis figures 21-23 and 27b-29;
* ``plot_final_positions``: scatter of where the exploration episodes ended (figures 22a, 27a,
  30);
* ``plot_distance_matrix``: the Frechet distances between the policies' trajectories;
* ``plot_coupling``: one pair's Frechet coupling matrix (figure 8);
* ``plot_learning_curves``: per-iteration metrics, seed mean in bold and each seed thin;
* ``render_gif``: a ``[T, nq]`` qpos sequence through ``mujoco.Renderer`` into a GIF.

Matplotlib runs on the Agg backend (no display needed). Every ``plot_*`` returns the figure and,
given ``path``, saves it there as PNG and closes it. A maze map is a list of rows of 1 (wall),
0 (free), "r" (start) and "g" (goal), cell (i, j) centred at ``x = j + 0.5 - W / 2``,
``y = H / 2 - (i + 0.5)`` (docs/THESIS.md "Environments"); ``None`` is the open maze (no walls).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from envs.facts import DECEPTIVE_MAP, WALKER_JOINTS  # noqa: E402

#: the Deceptive Maze map, defined once, in the env
DECEPTIVE_MAZE = DECEPTIVE_MAP


#: the learning-curve panels, in order, with their titles (only keys present are drawn)
CURVES = (
    ("eval_return", "evaluation return"),
    ("eval_success", "evaluation success"),
    ("train_return", "training return"),
    ("success_rate", "training success rate"),
    ("novelty_mean", "novelty score (mean)"),
    ("epsilon", "novelty epsilon"),
    ("lstm_loss", "LSTM-AE loss"),
    ("alpha", "alpha"),
)


def cell_center(i: int, j: int, maze_map: Sequence[Sequence[Any]]) -> tuple[float, float]:
    """The (x, y) centre of cell (row i, column j) of ``maze_map``."""
    h, w = len(maze_map), len(maze_map[0])
    return j + 0.5 - w / 2, h / 2 - (i + 0.5)


def draw_maze(ax: plt.Axes, maze_map: Sequence[Sequence[Any]] | None) -> None:
    """Draw the walls (grey squares), start (circle) and goal (star) of ``maze_map`` on ``ax``;
    a map of line segments (``envs.facts.SegmentMap``) as grey lines."""
    if maze_map is None:
        return
    if hasattr(maze_map, "segments"):
        _draw_segments(ax, maze_map)
        return
    h, w = len(maze_map), len(maze_map[0])
    for i, row in enumerate(maze_map):
        for j, c in enumerate(row):
            x, y = cell_center(i, j, maze_map)
            if c == 1:
                ax.add_patch(Rectangle((x - 0.5, y - 0.5), 1, 1, color="0.35", lw=0))
            elif c == "r":
                ax.plot(x, y, "o", ms=9, mfc="none", mec="k", mew=1.5, zorder=5)
            elif c == "g":
                ax.plot(x, y, "*", ms=14, color="gold", mec="k", zorder=5)
    ax.set_xlim(-w / 2, w / 2)
    ax.set_ylim(-h / 2, h / 2)
    ax.set_aspect("equal")


def _draw_segments(ax: plt.Axes, layout: Any) -> None:
    seg = np.asarray(layout.segments, dtype=np.float64).reshape(-1, 2, 2)
    for (x1, y1), (x2, y2) in seg:
        ax.plot([x1, x2], [y1, y2], color="0.35", lw=3, solid_capstyle="round", zorder=1)
    ax.plot(*layout.start, "o", ms=9, mfc="none", mec="k", mew=1.5, zorder=5)
    ax.plot(*layout.goal, "*", ms=14, color="gold", mec="k", zorder=5)
    lo, hi = seg.reshape(-1, 2).min(axis=0), seg.reshape(-1, 2).max(axis=0)
    ax.set_xlim(lo[0] - 0.2, hi[0] + 0.2)
    ax.set_ylim(lo[1] - 0.2, hi[1] + 0.2)
    ax.set_aspect("equal")


def plot_coverage(curves: dict[str, Any], path: str | Path | None = None) -> plt.Figure:
    """Coverage against iterations (``nsjax.analysis.coverage``): ``curves`` maps a count's name
    (``end_points``, ``trajectories``) to ``[S, I]`` cells, one line per seed in each panel."""
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3.6), squeeze=False)
    for ax, (name, c) in zip(axes[0], curves.items(), strict=True):
        c = np.asarray(c)
        for s in range(c.shape[0]):
            ax.plot(np.arange(c.shape[1]), c[s], lw=1.2, label=f"seed {s}")
        ax.set_title(f"cells visited: {name.replace('_', ' ')}")
        ax.set_xlabel("iteration")
        ax.set_ylabel("cells (cumulative)")
    if np.asarray(next(iter(curves.values()))).shape[0] <= 10:
        axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return _finish(fig, path)


def plot_coverage_comparison(
    curves: Mapping[str, Any],
    name: str = "trajectories",
    path: str | Path | None = None,
    task: str = "",
) -> plt.Figure:
    """Coverage against iterations of several runs (a mode each) of ``task``: ``curves`` maps
    a label to its ``[S, I]`` cells; the mean over seeds as a line, the range as a band."""
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for label, c in curves.items():
        c = np.asarray(c, dtype=float)
        it = np.arange(c.shape[1])
        ax.plot(it, c.mean(axis=0), lw=1.6, label=f"{label} ({c.shape[0]} seeds)")
        ax.fill_between(it, c.min(axis=0), c.max(axis=0), alpha=0.2)
    ax.set_xlabel("iteration")
    ax.set_ylabel("cells visited (cumulative)")
    where = f"{task}, " if task else ""
    ax.set_title(f"{where}coverage: {name.replace('_', ' ')} (mean, range over seeds)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _finish(fig, path)


def _finish(fig: plt.Figure, path: str | Path | None) -> plt.Figure:
    if path is not None:
        fig.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(fig)
    return fig


def _axes(n: int, size: float = 4.0) -> tuple[plt.Figure, np.ndarray]:
    cols = min(n, 5)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(size * cols, size * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes.flat[:n]


def plot_trajectories(
    xy,
    lengths=None,
    labels: Sequence[str] | None = None,
    maze_map: Sequence[Sequence[Any]] | None = DECEPTIVE_MAZE,
    titles: Sequence[str] | None = None,
    path: str | Path | None = None,
) -> plt.Figure:
    """Trajectories over the maze, one colour per policy, one panel per seed.

    Args:
      xy: ``[S, K, T, 2]`` (or ``[K, T, 2]`` for one panel) planar trajectories.
      lengths: ``[S, K]`` (or ``[K]``) valid steps; ``None``: all T.
      labels: ``K`` legend entries (default "policy 1".."policy K").
      maze_map: the walls to draw under them (``None``: open maze, no walls).
      titles: ``S`` panel titles.
    """
    xy = np.asarray(xy)
    if xy.ndim == 3:
        xy = xy[None]
        lengths = None if lengths is None else np.asarray(lengths)[None]
    s, k, t = xy.shape[:3]
    lengths = np.full((s, k), t) if lengths is None else np.asarray(lengths)
    labels = list(labels) if labels is not None else [f"policy {i + 1}" for i in range(k)]
    colors = plt.get_cmap("tab10" if k <= 10 else "viridis")(
        np.linspace(0, 1, k) if k > 10 else np.arange(k)
    )
    fig, axes = _axes(s)
    for si, ax in enumerate(axes):
        draw_maze(ax, maze_map)
        for ki in range(k):
            n = int(lengths[si, ki])
            ax.plot(
                xy[si, ki, :n, 0], xy[si, ki, :n, 1], color=colors[ki], lw=1.3, label=labels[ki]
            )
            ax.plot(xy[si, ki, n - 1, 0], xy[si, ki, n - 1, 1], "o", color=colors[ki], ms=4)
        if maze_map is None:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(titles[si] if titles else f"seed {si}")
    axes[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), fontsize=8)
    return _finish(fig, path)


def plot_final_positions(
    final_xy,
    maze_map: Sequence[Sequence[Any]] | None = DECEPTIVE_MAZE,
    titles: Sequence[str] | None = None,
    path: str | Path | None = None,
) -> plt.Figure:
    """Scatter of exploration end points, coloured by iteration, one panel per seed.

    Args:
      final_xy: ``[S, I, N, 2]`` where each of the N training envs' episode ended in each of
        the I iterations (``rollout_final_xy`` of the run directory); ``[I, N, 2]`` for one.
    """
    p = np.asarray(final_xy)
    if p.ndim == 3:
        p = p[None]
    s, it, n = p.shape[:3]
    fig, axes = _axes(s)
    color = np.repeat(np.arange(it), n)
    for si, ax in enumerate(axes):
        draw_maze(ax, maze_map)
        sc = ax.scatter(
            p[si, :, :, 0].ravel(),
            p[si, :, :, 1].ravel(),
            c=color,
            s=6,
            cmap="viridis",
            vmin=0,
            vmax=max(it - 1, 1),
            zorder=4,
        )
        if maze_map is None:
            ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(titles[si] if titles else f"seed {si}")
    fig.colorbar(sc, ax=list(axes), label="iteration", shrink=0.8)
    return _finish(fig, path)


def plot_distance_matrix(
    dist,
    labels: Sequence[str] | None = None,
    threshold: float | None = None,
    titles: Sequence[str] | None = None,
    path: str | Path | None = None,
) -> plt.Figure:
    """Heatmap of Frechet distances between trajectories, values written in, one per seed.

    Args:
      dist: ``[S, K, K]`` (or ``[K, K]``) distance matrices.
      labels: ``K`` tick labels; threshold: cells at or below it are marked "x" (not unique).
    """
    d = np.asarray(dist, dtype=float)
    if d.ndim == 2:
        d = d[None]
    s, k = d.shape[:2]
    labels = list(labels) if labels is not None else [str(i + 1) for i in range(k)]
    fig, axes = _axes(s)
    vmax = float(np.nanmax(d)) if d.size else 1.0
    for si, ax in enumerate(axes):
        im = ax.imshow(d[si], cmap="magma", vmin=0, vmax=vmax or 1.0)
        for a in range(k):
            for b in range(k):
                if a == b:
                    continue
                mark = "x" if threshold is not None and d[si, a, b] <= threshold else ""
                ax.text(
                    b,
                    a,
                    f"{d[si, a, b]:.1f}{mark}",
                    ha="center",
                    va="center",
                    fontsize=6 if k > 6 else 8,
                    color="w" if d[si, a, b] < 0.6 * vmax else "k",
                )
        ax.set_xticks(range(k), labels, fontsize=7, rotation=90)
        ax.set_yticks(range(k), labels, fontsize=7)
        ax.set_title(titles[si] if titles else f"seed {si}")
    fig.colorbar(im, ax=list(axes), label="Frechet distance", shrink=0.8)
    return _finish(fig, path)


def plot_coupling(
    ca,
    title: str = "Frechet coupling matrix",
    labels=("p", "q"),
    path: str | Path | None = None,
) -> plt.Figure:
    """Heatmap of a coupling matrix ``ca [n, m]`` (``frechet.coupling_matrix``), figure 8 style:
    rows are steps of the first curve, columns of the second; the last cell is the distance."""
    ca = np.asarray(ca, dtype=float)
    rows, cols = ~np.isnan(ca).all(axis=1), ~np.isnan(ca).all(axis=0)
    if rows.any():  # crop the padding (NaN rows and columns past the valid lengths)
        ca = ca[: np.flatnonzero(rows)[-1] + 1, : np.flatnonzero(cols)[-1] + 1]
    fig, ax = plt.subplots(figsize=(5, 4.5))
    im = ax.imshow(ca, cmap="viridis", origin="upper", aspect="auto", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="Frechet distance of the prefixes")
    ax.set_xlabel(f"step of {labels[1]}")
    ax.set_ylabel(f"step of {labels[0]}")
    valid = np.argwhere(~np.isnan(ca))
    if valid.size:
        i, j = valid.max(axis=0)
        title += f"\ndistance {ca[i, j]:.3f}"
    ax.set_title(title)
    return _finish(fig, path)


def plot_learning_curves(
    metrics: Mapping[str, Any],
    keys: Sequence[tuple[str, str]] = CURVES,
    path: str | Path | None = None,
) -> plt.Figure:
    """Per-iteration curves: the mean over seeds in bold, every seed as a thin line.

    Args:
      metrics: key -> ``[S, I]`` array (NaN where not recorded), e.g. ``Run.metric(key)``.
        Keys that are absent or all NaN are skipped.
      keys: (key, title) pairs, in panel order.
    """
    present = [
        (k, t)
        for k, t in keys
        if k in metrics and np.size(metrics[k]) and not np.all(np.isnan(metrics[k]))
    ]
    fig, axes = _axes(max(len(present), 1), size=3.2)
    for ax, (key, title) in zip(axes, present, strict=False):
        m = np.asarray(metrics[key], dtype=float)
        m = m[None] if m.ndim == 1 else m
        it = np.arange(m.shape[1])
        for si in range(m.shape[0]):
            ax.plot(it, m[si], lw=0.7, alpha=0.5, color=f"C{si % 10}")
        with warnings.catch_warnings():  # all-NaN iterations give NaN, quietly
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(m, axis=0)
        ax.plot(it, mean, lw=2.0, color="k", label=f"mean of {m.shape[0]}")
        ax.set_title(title)
        ax.set_xlabel("iteration")
    if not present:
        axes[0].text(0.5, 0.5, "no metrics recorded", ha="center", va="center")
    else:
        axes[0].legend(fontsize=8)
    fig.tight_layout()
    return _finish(fig, path)


# --- GIFs --------------------------------------------------------------------------------------

GL_HINT = (
    "set MUJOCO_GL=egl (Debian/Ubuntu: apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri) "
    "or MUJOCO_GL=osmesa (apt-get install -y libosmesa6) before starting Python"
)


class RenderError(RuntimeError):
    """MuJoCo could not open an OpenGL context; the message says how to get one."""


def default_camera(mj_model: Any, aspect: float = 4 / 3) -> Any:
    """The model's first camera if it has one (the Swimmer's tracking camera), else a free
    camera looking straight down on everything but the floor planes (the mazes), framed for an
    image of ``aspect`` = width / height."""
    import mujoco

    if mj_model.ncam > 0:
        return 0
    data = mujoco.MjData(mj_model)
    mujoco.mj_forward(mj_model, data)
    solid = mj_model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
    cam = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(mj_model, cam)
    if solid.any():  # world bounding box of the solid geoms (rotated local boxes)
        rot = np.abs(data.geom_xmat[solid].reshape(-1, 3, 3))
        aabb = mj_model.geom_aabb[solid]
        mid = data.geom_xpos[solid] + np.einsum(
            "gij,gj->gi", data.geom_xmat[solid].reshape(-1, 3, 3), aabb[:, :3]
        )
        ext = np.einsum("gij,gj->gi", rot, aabb[:, 3:])
        lo, hi = (mid - ext).min(axis=0), (mid + ext).max(axis=0)
        cam.lookat = (lo + hi) / 2
        half = max((hi[1] - lo[1]) / 2, (hi[0] - lo[0]) / 2 / aspect)
        cam.distance = 1.05 * half / np.tan(np.deg2rad(mj_model.vis.global_.fovy / 2))
    cam.elevation = -90.0
    cam.azimuth = 90.0
    return cam


def _metres_per_pixel(mj_model: Any, camera: Any, height: int) -> float | None:
    """The image's metres per pixel for a free camera looking down (``default_camera``'s),
    else None (the overlay then keeps its sizes in metres)."""
    if not hasattr(camera, "distance"):
        return None
    view = 2.0 * camera.distance * np.tan(np.deg2rad(mj_model.vis.global_.fovy / 2))
    return float(view / height)


def _draw_overlay(scene, trail, t, goal, metres, marker_px) -> None:
    """Add the trail up to step ``t``, a disc at the position of step ``t`` and a goal ring to
    ``scene`` (``mujoco.MjvScene``) as visual-only geoms, lifted above the walls."""
    import mujoco

    z = 0.45  # above the maze walls (0.4 high)
    px = metres if metres is not None else 0.01

    def add(kind, size, pos, rgba):
        if scene.ngeom >= scene.maxgeom:
            return
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom],
            kind,
            np.asarray(size, np.float64),
            np.asarray(pos, np.float64),
            np.eye(3).reshape(-1),
            np.asarray(rgba, np.float32),
        )
        scene.ngeom += 1

    if goal is not None:  # a ring of small dots around the goal, and its centre
        from envs.facts import MAZE_GOAL_RADIUS

        r = max(MAZE_GOAL_RADIUS, 4 * px)
        for a in np.linspace(0, 2 * np.pi, 24, endpoint=False):
            p = (goal[0] + r * np.cos(a), goal[1] + r * np.sin(a), z)
            add(mujoco.mjtGeom.mjGEOM_SPHERE, (1.2 * px, 0, 0), p, (0.9, 0.1, 0.1, 1))
        add(mujoco.mjtGeom.mjGEOM_SPHERE, (2.5 * px, 0, 0), (*goal, z), (0.9, 0.1, 0.1, 1))
    if trail is not None:
        pts = trail[: t + 1]
        keep = max(1, len(pts) // 400)  # at most ~400 trail dots per frame
        for p in pts[::keep]:
            add(mujoco.mjtGeom.mjGEOM_SPHERE, (1.5 * px, 0, 0), (*p, z), (0.1, 0.3, 0.9, 1))
        radius = max(marker_px / 2 * px, 0.1)
        add(mujoco.mjtGeom.mjGEOM_SPHERE, (radius, 0, 0), (*trail[t], z + 0.01), (1, 0.8, 0, 1))


def _renderer(mj_model: Any, width: int, height: int) -> Any:
    """A ``mujoco.Renderer``, or ``RenderError`` saying which ``MUJOCO_GL`` to set."""
    import mujoco

    try:
        return mujoco.Renderer(mj_model, height=height, width=width)
    except Exception as e:  # FatalError, AttributeError, ImportError: no usable GL library
        gl = os.environ.get("MUJOCO_GL", "unset")
        raise RenderError(
            f"MuJoCo cannot render (MUJOCO_GL={gl}: {type(e).__name__}: "
            f"{str(e).splitlines()[0] if str(e) else ''}); {GL_HINT}"
        ) from e


def render_gif(
    mj_model: Any,
    qpos,
    path: str | Path,
    fps: float = 30.0,
    width: int = 320,
    height: int = 240,
    camera: Any = None,
    every: int = 1,
    trail: Any = None,
    goal: Any = None,
    marker_px: float = 8.0,
) -> Path:
    """Render a ``[T, nq]`` qpos sequence of ``mj_model`` into a GIF at ``path``.

    ``trail [T, 2]``: the planar position of the moving body at each qpos (the maze's ball):
    each frame draws it as a disc at least ``marker_px`` pixels across with the path so far
    behind it; ``goal (x, y)``: a ring around the goal (``envs.facts.MAZE_GOAL_RADIUS``).

    Each frame sets ``qpos`` (velocities zero), runs ``mj_forward`` and renders with
    ``mujoco.Renderer`` from ``camera`` (a camera id or name, -1 for MuJoCo's free camera, an
    ``mujoco.MjvCamera``, or ``None`` for ``default_camera``). ``every`` keeps every n-th frame;
    each frame lasts ``every / fps`` seconds (GIF stores hundredths; most viewers slow frames
    shorter than 0.02 s down to 0.1 s, so keep ``every / fps >= 0.02``). Needs an OpenGL
    backend: without one this raises ``RenderError`` whose one-line message says which
    ``MUJOCO_GL`` to set and what to install.
    """
    import imageio.v2 as imageio
    import mujoco

    qpos = np.asarray(qpos, dtype=np.float64)
    if qpos.ndim != 2 or qpos.shape[1] != mj_model.nq:
        raise ValueError(f"qpos must be [T, nq={mj_model.nq}], got shape {qpos.shape}")
    renderer = _renderer(mj_model, width, height)
    data = mujoco.MjData(mj_model)
    camera = default_camera(mj_model, width / height) if camera is None else camera
    if trail is not None:
        trail = np.asarray(trail, dtype=np.float64)
        if trail.shape != (qpos.shape[0], 2):
            raise ValueError(f"trail must be [T={qpos.shape[0]}, 2], got shape {trail.shape}")
    metres = _metres_per_pixel(mj_model, camera, height)
    frames = []
    try:
        for t in range(0, qpos.shape[0], every):
            data.qpos[:] = qpos[t]
            data.qvel[:] = 0.0
            mujoco.mj_forward(mj_model, data)
            renderer.update_scene(data, camera=camera)
            if trail is not None or goal is not None:
                _draw_overlay(renderer.scene, trail, t, goal, metres, marker_px)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    path = Path(path)
    imageio.mimsave(path, frames, duration=1000.0 / fps * every, loop=0)
    return path


def frames_gif(frames: Sequence[Any], path: str | Path, fps: float = 30.0, every: int = 1) -> Path:
    """Write RGB ``frames`` (each ``[H, W, 3]`` uint8) as a GIF at ``path``, every ``every``-th
    one, each lasting ``every / fps`` seconds."""
    import imageio.v2 as imageio

    path = Path(path)
    kept = list(frames)[::every]
    imageio.mimsave(path, kept, duration=1000.0 / fps * every, loop=0)
    return path


def plot_gait(
    hull_y: np.ndarray,
    obs: np.ndarray,
    lengths: np.ndarray,
    titles: Sequence[str] | None = None,
    path: str | Path | None = None,
    joints: dict[str, int] = WALKER_JOINTS,
) -> plt.Figure:
    """BipedalWalker gaits (thesis section 4.3): for each of P policies one column, the hull
    height ``hull_y [P, T]`` above and the hip and knee angles from ``obs [P, T, 24]`` below,
    each over its episode's first ``lengths [P]`` steps."""
    n = hull_y.shape[0]
    fig, axes = plt.subplots(2, n, figsize=(5 * n, 5), squeeze=False, sharex="col")
    for p in range(n):
        t = int(lengths[p])
        steps = np.arange(t)
        axes[0, p].plot(steps, hull_y[p, :t], color="k")
        axes[0, p].set_title(titles[p] if titles else f"policy {p}")
        axes[0, p].set_ylabel("hull height")
        for name, i in joints.items():
            axes[1, p].plot(steps, obs[p, :t, i], label=name, lw=0.8)
        axes[1, p].set_xlabel("step")
        axes[1, p].set_ylabel("joint angle (rad)")
    axes[1, 0].legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    return _finish(fig, path)
