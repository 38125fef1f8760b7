"""nsjax.analysis.plots: the figures draw and save; render_gif renders or fails with a one-line
fix."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from nsjax.analysis import plots

ROOT = Path(__file__).resolve().parents[1]
TINY_XML = """
<mujoco>
  <worldbody>
    <light pos="0 0 3"/>
    <camera name="top" pos="0 0 4" xyaxes="1 0 0 0 1 0"/>
    <geom type="plane" size="2 2 .1"/>
    <body name="ball" pos="0 0 .2">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <geom type="sphere" size=".1" rgba="1 0 0 1"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_figures_save(tmp_path):
    rng = np.random.default_rng(0)
    xy = np.cumsum(rng.normal(size=(3, 50, 2)) * 0.1, axis=1)
    plots.plot_trajectories(xy, [50, 20, 1], maze_map=None, path=tmp_path / "open.png")
    plots.plot_trajectories(xy[None], maze_map=plots.DECEPTIVE_MAZE, path=tmp_path / "maze.png")
    plots.plot_final_positions(rng.normal(size=(2, 4, 3, 2)), path=tmp_path / "final.png")
    d = np.abs(rng.normal(size=(3, 3))) * 3
    plots.plot_distance_matrix(
        (d + d.T) * (1 - np.eye(3)), threshold=2.5, path=tmp_path / "dist.png"
    )
    ca = np.full((6, 5), np.nan)
    ca[:4, :3] = np.arange(12.0).reshape(4, 3)
    plots.plot_coupling(ca, path=tmp_path / "ca.png")
    plots.plot_learning_curves(
        {"eval_return": rng.normal(size=(2, 7)), "alpha": np.full((2, 7), np.nan)},
        path=tmp_path / "curves.png",
    )
    plots.plot_learning_curves({}, path=tmp_path / "empty.png")
    from envs.ls_maze import HARD_MAP

    plots.plot_trajectories(xy[None], maze_map=HARD_MAP, path=tmp_path / "segments.png")
    cells = np.maximum.accumulate(rng.integers(1, 9, size=(2, 6)), axis=1)
    plots.plot_coverage({"end_points": cells, "trajectories": cells}, path=tmp_path / "cov.png")
    plots.plot_coverage_comparison({"a": cells, "b": cells + 1}, path=tmp_path / "covs.png")
    names = ("open", "maze", "final", "dist", "ca", "curves", "empty", "segments", "cov", "covs")
    for name in names:
        assert (tmp_path / f"{name}.png").stat().st_size > 1000


def test_render_gif_without_gl_says_how_to_fix(monkeypatch, tmp_path):
    import mujoco

    def no_context(*a, **kw):
        raise mujoco.FatalError(
            "an OpenGL platform library has not been loaded into this process\nsecond line"
        )

    monkeypatch.setattr(mujoco, "Renderer", no_context)
    model = mujoco.MjModel.from_xml_string(TINY_XML)
    with pytest.raises(plots.RenderError) as err:
        plots.render_gif(model, np.zeros((3, model.nq)), tmp_path / "x.gif")
    msg = str(err.value)
    assert "\n" not in msg
    assert "MUJOCO_GL=egl" in msg and "MUJOCO_GL=osmesa" in msg and "libosmesa6" in msg
    with pytest.raises(ValueError, match="nq"):
        plots.render_gif(model, np.zeros((3, model.nq + 1)), tmp_path / "x.gif")


def test_render_gif_synthetic_qpos(tmp_path):
    """A real render in a fresh process (MUJOCO_GL is read when mujoco is imported)."""
    gif = tmp_path / "ball.gif"
    (tmp_path / "tiny.xml").write_text(TINY_XML)
    code = textwrap.dedent(f"""
        import numpy as np, mujoco
        from nsjax.analysis import plots
        model = mujoco.MjModel.from_xml_path({str(tmp_path / "tiny.xml")!r})
        t = np.linspace(0, 1, 12)
        qpos = np.stack([np.cos(6 * t), np.sin(6 * t)], axis=1)
        try:
            plots.render_gif(model, qpos, {str(gif)!r}, fps=20, width=64, height=48, every=2,
                              camera='top')
        except plots.RenderError as e:
            print(e)
            raise SystemExit(7)
    """)
    import ctypes.util

    # the backends whose library is installed (each try is a process that imports MuJoCo)
    found = [
        b for b, lib in (("egl", "EGL"), ("osmesa", "OSMesa")) if ctypes.util.find_library(lib)
    ]
    backends = [os.environ["MUJOCO_GL"]] if "MUJOCO_GL" in os.environ else found or ["egl"]
    for backend in backends:  # .ci/run may install either
        env = {**os.environ, "MUJOCO_GL": backend, "PYTHONPATH": str(ROOT)}
        r = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
        )
        if r.returncode != 7:
            break
    if r.returncode == 7:
        pytest.skip(f"no OpenGL backend here: {r.stdout.strip()}")
    assert r.returncode == 0, r.stderr
    from PIL import Image

    with Image.open(gif) as im:
        assert im.size == (64, 48)
        assert im.n_frames == 6
        assert im.info["duration"] == pytest.approx(100, abs=10)  # 1000 / 20 fps * every 2
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=float)
        im.seek(3)
        other = np.asarray(im.convert("RGB"), dtype=float)
    assert first.std() > 0 and np.abs(first - other).mean() > 0  # the ball moved


@pytest.mark.slow  # 17 s of MJX compile and rendering; the synthetic GIF test covers the writer
def test_maze_gif_draws_ball_trail_and_goal(tmp_path):
    """The Deceptive Maze GIF (eval.py --gif): the ball at least 6 pixels across in yellow, its
    trail in blue and the goal ring in red, on the default top-down camera."""
    png = tmp_path / "last.png"
    code = textwrap.dedent(f"""
        import numpy as np, imageio.v2 as imageio
        import envs
        from nsjax.analysis import plots
        from nsjax.analysis import figures
        env = envs.make("maze")
        t = np.linspace(0, 1, 60)[:, None]
        qpos = np.concatenate([2 * t, 2 - 3 * t], axis=1)  # inside the start corridor
        opts = figures._gif_options(env, qpos)
        assert opts["goal"] == (0.0, -4.0) and opts["trail"].shape == (60, 2)
        try:
            plots.render_gif(env.mj_model, qpos, {str(tmp_path / "m.gif")!r}, **opts)
        except plots.RenderError as e:
            print(e)
            raise SystemExit(7)
        imageio.imwrite({str(png)!r}, imageio.mimread({str(tmp_path / "m.gif")!r})[-1])
    """)
    import ctypes.util

    # the backends whose library is installed (each try is a process that imports MuJoCo)
    found = [
        b for b, lib in (("egl", "EGL"), ("osmesa", "OSMesa")) if ctypes.util.find_library(lib)
    ]
    backends = [os.environ["MUJOCO_GL"]] if "MUJOCO_GL" in os.environ else found or ["egl"]
    for backend in backends:
        env = {**os.environ, "MUJOCO_GL": backend, "PYTHONPATH": str(ROOT)}
        r = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
        )
        if r.returncode != 7:
            break
    if r.returncode == 7:
        pytest.skip(f"no OpenGL backend here: {r.stdout.strip()}")
    assert r.returncode == 0, r.stderr
    from PIL import Image

    f = np.asarray(Image.open(png).convert("RGB"), dtype=int)
    yellow = (f[..., 0] > 200) & (f[..., 1] > 150) & (f[..., 2] < 80)
    ys, xs = np.nonzero(yellow)
    assert xs.max() - xs.min() + 1 >= 6 and ys.max() - ys.min() + 1 >= 6
    assert ((f[..., 0] > 180) & (f[..., 1] < 60) & (f[..., 2] < 60)).sum() > 20  # the goal
    assert ((f[..., 2] > 180) & (f[..., 0] < 60) & (f[..., 1] < 120)).sum() > 10  # the trail
