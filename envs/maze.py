"""Point-mass mazes on MJX: the Deceptive Maze and the Open Maze (thesis section 4.4).

The physics is Gymnasium-Robotics' PointMaze (``gymnasium_robotics/envs/assets/point/point.xml``
and ``maze_v4.Maze.make_maze``): a sphere of radius 0.1 on two slide joints (x, y) with damping 1,
two motors with gear 100 and ctrl in [-1, 1], gravity 0, the Euler integrator with timestep 0.01,
one physics step per env step, and the joint velocities clipped to [-5, 5] *before* every step
(``PointEnv._clip_velocity``). Walls are boxes of 1 m cells, 0.4 m high, built from a map given
as data: a list of rows with ``1`` wall, ``0`` free, ``"r"`` start and ``"g"`` goal; cell
``(i, j)`` is centred at ``x = j + 0.5 - W/2``, ``y = H/2 - (i + 0.5)``.

Three things make it fast under MJX while keeping the reference's dynamics (``tests/test_envs.py``
steps it beside Gymnasium-Robotics' PointMaze: within 2e-4 m over 100 steps of random or bang-bang
control, until float32 rounding meets a wall corner):

* MJX's broad phase keeps only the ``max_geom_pairs`` sphere-box pairs that are closest by bounding
  sphere (``<custom><numeric name="max_geom_pairs">``, read by
  ``mujoco/mjx/_src/collision_driver.py``). The cap is not guessed: ``required_geom_pairs``
  checks on a fine grid of ball positions that every box in contact range always ranks inside
  the cap, and the cap is set to that number (3 for one box per cell, 4 for merged walls, on the
  Deceptive Maze).
* The few contact rows are solved exactly (``envs.mjx_exact``) instead of by MJX's Newton solver.
* The reference's sphere-ground contact is dropped: with gravity 0 and no z joint its Jacobian is
  zero, so it never exerts a generalized force (its ``qfrc_constraint`` stays 0 in the reference).

One change makes it *match* the reference: MJX's sphere-box collider ignores geom margins (it
reports nothing until the shapes overlap), whereas MuJoCo makes a contact once the distance is
below both margins (0.004) and balances it at that distance. The ball therefore collides through a
massless sphere 0.004 larger with margin 0, which gives the same constraint rows as native MuJoCo.

Walls stay one box per wall cell by default, like the reference: a ball sliding along a wall over
the seam between two cells gets a small sideways kick from the next box's edge there, and merging
cells into rectangles (``merge=True``, greedy ``merge_walls``) removes that kick, which moved one
of 8 test trajectories by 0.4 m within 100 steps. With the cap and the exact solve, one box per
cell is also the faster choice (cap 3 against 4; ``docs/BENCHMARKS.md``).
"""

from __future__ import annotations

# isort: off
import envs.base  # noqa: F401  (first: it imports mujoco.mjx without the warp lines)

# isort: on

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from envs import facts, mjx_exact
from envs.base import NSEnv, State
from envs.facts import DECEPTIVE_MAP, MAZE_GOAL_RADIUS

__all__ = [
    "DECEPTIVE_MAP",
    "OPEN_MAP",
    "Maze",
    "DeceptiveMaze",
    "OpenMaze",
    "parse_map",
    "merge_walls",
    "maze_xml",
    "required_geom_pairs",
]

#: no walls: one free start cell centred on the origin
OPEN_MAP: list[list[Any]] = [["r"]]

BALL_RADIUS = 0.1
WALL_HEIGHT = 0.4
#: geom margin of point.xml; there a sphere-wall pair is a contact when its distance is below the
#: sum of both margins (0.004), and the contact's equilibrium is at that distance
GEOM_MARGIN = 0.002
#: MJX's sphere-box collider ignores margins (it reports no contact until the shapes overlap), so
#: the ball collides through a massless sphere enlarged by both margins, with margin 0: the same
#: contact distance ``dist - margin`` as native MuJoCo, hence the same constraint rows
COLLISION_RADIUS = BALL_RADIUS + 2 * GEOM_MARGIN

_REWARDS = ("distance", "forward", "none")


def parse_map(maze_map: Sequence[Sequence[Any]]) -> tuple[np.ndarray, tuple | None, tuple | None]:
    """Read a map: ``(walls [H, W] bool, start (x, y) or None, goal (x, y) or None)``.

    Cells are ``1``/``"1"`` (wall), ``0``/``"0"`` (free), ``"r"`` (start) or ``"g"`` (goal). At most
    one ``"r"`` and one ``"g"``. Raises ``ValueError`` for ragged maps or unknown cells.
    """
    rows = [list(r) for r in maze_map]
    if not rows or not rows[0]:
        raise ValueError("maze map must have at least one row and one column")
    width = len(rows[0])
    if any(len(r) != width for r in rows):
        raise ValueError("maze map rows must all have the same length")
    height = len(rows)
    walls = np.zeros((height, width), dtype=bool)
    starts, goals = [], []
    for i, row in enumerate(rows):
        for j, cell in enumerate(row):
            key = str(cell).strip().lower()
            xy = (j + 0.5 - width / 2, height / 2 - (i + 0.5))
            if key == "1":
                walls[i, j] = True
            elif key == "r":
                starts.append(xy)
            elif key == "g":
                goals.append(xy)
            elif key != "0":
                raise ValueError(f"unknown maze cell {cell!r} at ({i}, {j}); use 1, 0, 'r' or 'g'")
    if len(starts) > 1 or len(goals) > 1:
        raise ValueError("maze map may hold at most one 'r' and one 'g'")
    return walls, (starts[0] if starts else None), (goals[0] if goals else None)


def merge_walls(walls: np.ndarray, max_len: int | None = None) -> list[tuple[int, int, int, int]]:
    """Greedy rectangle cover of the wall cells: a list of ``(i0, j0, rows, cols)``.

    Row-major scan; from each uncovered wall cell take the longest run to the right (at most
    ``max_len``), then grow it down while the whole run below is uncovered wall. The rectangles
    are disjoint and cover exactly the wall cells.
    """
    walls = np.asarray(walls, dtype=bool)
    height, width = walls.shape
    limit = max(height, width) if max_len is None else int(max_len)
    used = np.zeros_like(walls)
    rects = []
    for i in range(height):
        for j in range(width):
            if not walls[i, j] or used[i, j]:
                continue
            cols = 1
            while (
                cols < limit and j + cols < width and walls[i, j + cols] and not used[i, j + cols]
            ):
                cols += 1
            rows = 1
            while (
                rows < limit
                and i + rows < height
                and walls[i + rows, j : j + cols].all()
                and not used[i + rows, j : j + cols].any()
            ):
                rows += 1
            used[i : i + rows, j : j + cols] = True
            rects.append((i, j, rows, cols))
    return rects


def maze_xml(
    rects: Sequence[tuple[int, int, int, int]],
    shape: tuple[int, int],
    goal: tuple | None = None,
    max_geom_pairs: int | None = None,
) -> str:
    """The MJCF of the point mass with wall boxes ``rects`` on a map of ``shape = (H, W)``.

    Options, defaults, ball and motors are those of Gymnasium-Robotics' ``point.xml``; walls are
    boxes like ``Maze.make_maze`` writes them (0.4 m high, resting on z = 0), one per rectangle.
    The ground plane is kept for rendering only (no collisions).
    """
    height, width = shape
    walls = []
    for k, (i0, j0, rows, cols) in enumerate(rects):
        x = j0 + cols / 2 - width / 2
        y = height / 2 - (i0 + rows / 2)
        walls.append(
            f'    <geom name="wall_{k}" type="box" pos="{x} {y} {WALL_HEIGHT / 2}" '
            f'size="{cols / 2} {rows / 2} {WALL_HEIGHT / 2}" margin="0" contype="1" '
            f'conaffinity="1" rgba="0.7 0.5 0.3 1.0"/>'
        )
    return point_xml("\n".join(walls), goal, max_geom_pairs)


def point_xml(wall_text: str, goal: tuple | None = None, max_geom_pairs: int | None = None) -> str:
    """The MJCF of point.xml's ball and motors among the wall geoms ``wall_text`` (MJCF lines),
    with the target site at ``goal`` and MJX's ``max_geom_pairs`` cap."""
    gx, gy = goal if goal is not None else (0.0, 0.0)
    target_rgba = "1 0 0 0.7" if goal is not None else "1 0 0 0"
    custom = ""
    if max_geom_pairs is not None:
        custom = (
            f'  <custom>\n    <numeric name="max_geom_pairs" data="{int(max_geom_pairs)}"/>\n'
            "  </custom>\n"
        )
    return f"""<mujoco model="point_maze">
  <compiler inertiafromgeom="true" angle="radian" coordinate="local"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>
{custom}  <default>
    <joint damping="1" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="{GEOM_MARGIN}" condim="1" contype="2"
          conaffinity="1"/>
  </default>
  <asset>
    <texture type="2d" name="groundplane" builtin="checker" rgb1="0.2 0.3 0.4"
             rgb2="0.1 0.2 0.3" width="100" height="100"/>
    <material name="groundplane" texture="groundplane" texrepeat="20 20"/>
  </asset>
  <visual>
    <headlight ambient=".4 .4 .4" diffuse=".8 .8 .8" specular="0.1 0.1 0.1"/>
    <map znear=".01"/>
  </visual>
  <worldbody>
    <light pos="0 0 10" dir="0 0 -1" directional="true"/>
    <geom name="ground" size="40 40 0.25" pos="0 0 -0.1" type="plane" contype="0"
          conaffinity="0" material="groundplane"/>
{wall_text}
    <site name="target" pos="{gx} {gy} {WALL_HEIGHT / 2}" size="0.2" rgba="{target_rgba}"
          type="sphere"/>
    <body name="particle" pos="0 0 0">
      <geom name="particle_geom" type="sphere" size="{BALL_RADIUS}" rgba="0.3 0.6 0.3 1"
            contype="0" conaffinity="0"/>
      <geom name="particle_collision" type="sphere" size="{COLLISION_RADIUS}" density="0"
            margin="0" contype="1" conaffinity="1" group="3" rgba="0 0 0 0"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor_x" joint="ball_x" ctrlrange="-1.0 1.0" ctrllimited="true" gear="100"/>
    <motor name="motor_y" joint="ball_y" ctrlrange="-1.0 1.0" ctrllimited="true" gear="100"/>
  </actuator>
</mujoco>
"""


def _box_distance(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Signed distance from sphere centres ``points [P, 2]`` to boxes ``[B, 4]`` (cx, cy, hx, hy)
    minus the collision radius: ``[P, B]`` (the centre's height lies within the walls')."""
    dx = np.abs(points[:, None, 0] - boxes[None, :, 0]) - boxes[None, :, 2]
    dy = np.abs(points[:, None, 1] - boxes[None, :, 1]) - boxes[None, :, 3]
    outside = np.sqrt(np.square(np.maximum(dx, 0.0)) + np.square(np.maximum(dy, 0.0)))
    return outside + np.minimum(np.maximum(dx, dy), 0.0) - COLLISION_RADIUS


def required_geom_pairs(
    mj_model: mujoco.MjModel,
    resolution: float = 0.02,
    reach: float = 0.03,
    max_penetration: float = 0.1,
) -> int:
    """The smallest MJX ``max_geom_pairs`` that never drops a wall the ball could touch.

    MJX keeps the ``k`` sphere-box pairs with the smallest ``|c_ball - c_box| - (r_ball + r_box)``
    (bounding spheres ``geom_rbound``). On a grid of ball positions (``resolution`` m, over the
    map and one cell around it) this finds how many pairs must be kept so that every box in
    contact, or within ``reach`` of it, is kept, counting ties against us. Positions deeper than
    ``max_penetration`` in a wall are skipped (the soft contacts let a ball at 5 m/s about
    0.05 m deep). Returns 0 when there are no walls.
    """
    ball = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, "particle_collision")
    kinds = (int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_CAPSULE))
    ids = [g for g in range(mj_model.ngeom) if int(mj_model.geom_type[g]) in kinds]
    if not ids:
        return 0
    ids = np.array(ids)
    data = mujoco.MjData(mj_model)
    mujoco.mj_kinematics(mj_model, data)
    pos = data.geom_xpos[ids]
    distance = _wall_distance(mj_model, data, ids)
    rbound = mj_model.geom_rbound[ids] + mj_model.geom_rbound[ball]
    lo = (pos[:, :2] - mj_model.geom_rbound[ids, None]).min(axis=0) - 1.0
    hi = (pos[:, :2] + mj_model.geom_rbound[ids, None]).max(axis=0) + 1.0
    xs = np.arange(lo[0], hi[0] + resolution, resolution)
    ys = np.arange(lo[1], hi[1] + resolution, resolution)
    grid = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2).astype(np.float32)
    need = 1
    for chunk in np.array_split(grid, max(1, len(grid) // 20000)):
        dist = distance(chunk)
        keep = (dist.min(axis=1) >= -max_penetration) & (dist.min(axis=1) < reach)
        dist, pts = dist[keep], chunk[keep]
        if not len(pts):
            continue
        est = np.sqrt(
            np.square(pts[:, None, 0] - pos[None, :, 0])
            + np.square(pts[:, None, 1] - pos[None, :, 1])
            + np.square(pos[None, :, 2])
        )
        est = est - rbound[None]
        worst = np.where(dist < reach, est, -np.inf).max(axis=1)
        rank = (est <= worst[:, None]).sum(axis=1)
        need = max(need, int(rank.max()))
    return need


def _wall_distance(mj_model: mujoco.MjModel, data: mujoco.MjData, ids: np.ndarray):
    """``points [P, 2] -> [P, G]``: the ball's signed distance to the walls ``ids`` (boxes
    aligned with the axes, as ``maze_xml`` writes them, and capsules in the plane, as
    ``envs.ls_maze`` writes them), with the ball's centre in the walls' plane."""
    is_box = mj_model.geom_type[ids] == mujoco.mjtGeom.mjGEOM_BOX
    pos = data.geom_xpos[ids, :2].astype(np.float32)
    size = mj_model.geom_size[ids].astype(np.float32)
    boxes = np.concatenate([pos, size[:, :2]], axis=1)
    axes = data.geom_xmat[ids].reshape(-1, 3, 3)[:, :2, 2].astype(np.float32)  # capsule axis
    ends_a = pos - axes * size[:, 1:2]
    ends_b = pos + axes * size[:, 1:2]

    def distance(points: np.ndarray) -> np.ndarray:
        box = _box_distance(points, boxes)
        cap = _segment_distance(points, ends_a, ends_b) - size[None, :, 0] - COLLISION_RADIUS
        return np.where(is_box[None], box, cap)

    return distance


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from ``points [P, 2]`` to the segments ``a [S, 2]`` - ``b [S, 2]``: ``[P, S]``."""
    ab = b - a
    t = np.einsum("psk,sk->ps", points[:, None] - a[None], ab) / np.maximum(
        np.einsum("sk,sk->s", ab, ab), 1e-12
    )
    near = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - near, axis=-1)


class Maze(NSEnv):
    """A point mass in a maze built from ``maze_map`` (see the module docstring).

    Observation ``[x, y, vx, vy]`` float32 (after the step, as the reference); action ``[2]`` in
    ``[-1, 1]`` (motor ctrl). Rewards per step, chosen by ``reward``:

    * ``"distance"``: ``1 - d / distance_scale``, ``d`` the distance to the goal;
    * ``"forward"``: ``forward_scale * vx``;
    * ``"none"``: 0.

    With a goal, ``d <= goal_radius`` adds ``goal_bonus`` to that step's reward and, when
    ``terminate_at_goal``, ends the episode. ``start``/``goal`` (x, y) override the map's ``"r"``
    and ``"g"`` cells. ``max_geom_pairs=None`` picks the smallest safe cap
    (``required_geom_pairs``); ``0`` or a negative value turns the cap off. ``merge=True`` merges
    wall cells into rectangles (not the reference's seams; see the module docstring).
    ``solver="mjx"`` uses MJX's own constraint solver instead of the exact one.

    Metrics: with a goal ``{'distance', 'success'}``; without ``{'x_velocity',
    'distance_from_start'}``.
    """

    start_noise = True  # nsjax.starts moves the ball's start (qpos and the observation)

    def __init__(
        self,
        maze_map: Sequence[Sequence[Any]] = DECEPTIVE_MAP,
        reward: str = "distance",
        *,
        start: Sequence[float] | None = None,
        goal: Sequence[float] | None = None,
        distance_scale: float = 5.0,
        forward_scale: float = 0.1,
        goal_radius: float = MAZE_GOAL_RADIUS,
        goal_bonus: float = 2500.0,
        terminate_at_goal: bool = True,
        velocity_limit: float = 5.0,
        episode_length: int = 1024,
        max_geom_pairs: int | None = None,
        merge: bool = False,
        solver: str = "exact",
    ):
        if solver not in ("exact", "mjx"):
            raise ValueError(f"solver must be 'exact' or 'mjx', got {solver!r}")
        if reward not in _REWARDS:
            raise ValueError(f"reward must be one of {_REWARDS}, got {reward!r}")
        walls, map_start, map_goal = parse_map(maze_map)
        start = map_start if start is None else tuple(float(v) for v in start)
        goal = map_goal if goal is None else tuple(float(v) for v in goal)
        if start is None:
            raise ValueError("maze map has no 'r' start cell and no start= was given")
        if reward == "distance" and goal is None:
            raise ValueError("reward='distance' needs a goal ('g' cell or goal=)")
        self.maze_map = [list(r) for r in maze_map]
        self.walls = walls
        self._set_task(
            reward,
            start,
            goal,
            distance_scale=distance_scale,
            forward_scale=forward_scale,
            goal_radius=goal_radius,
            goal_bonus=goal_bonus,
            terminate_at_goal=terminate_at_goal,
            velocity_limit=velocity_limit,
            episode_length=episode_length,
        )

        if merge:
            self.rects = merge_walls(walls)
        else:
            self.rects = [(i, j, 1, 1) for i, j in zip(*np.nonzero(walls), strict=True)]
        shape = walls.shape
        self._compile(lambda cap: maze_xml(self.rects, shape, goal, cap), max_geom_pairs, solver)

    def _set_task(
        self,
        reward: str,
        start: Sequence[float],
        goal: Sequence[float] | None,
        *,
        distance_scale: float,
        forward_scale: float,
        goal_radius: float,
        goal_bonus: float,
        terminate_at_goal: bool,
        velocity_limit: float,
        episode_length: int,
    ) -> None:
        """The reward, start, goal and limits (the class docstring's options), whatever the
        walls."""
        self.reward_type = reward
        self.start = np.asarray(start, dtype=np.float32)
        self.goal = None if goal is None else np.asarray(goal, dtype=np.float32)
        self.distance_scale = float(distance_scale)
        self.forward_scale = float(forward_scale)
        self.goal_radius = float(goal_radius)
        self.goal_bonus = float(goal_bonus)
        self.terminate_at_goal = bool(terminate_at_goal)
        self.velocity_limit = float(velocity_limit)
        self.episode_length = int(episode_length)
        self.has_success = self.goal is not None

    def _compile(
        self, xml_with_cap, max_geom_pairs: int | None, solver: str, solve_rows: int | None = None
    ) -> None:
        """Build the MuJoCo and MJX models from ``xml_with_cap(cap) -> MJCF`` with the smallest
        safe ``max_geom_pairs`` (``None``: ``required_geom_pairs``; 0 or below: no cap).
        ``solve_rows``: the exact solve over that many nearest contacts of more
        (``envs.mjx_exact``)."""
        probe = mujoco.MjModel.from_xml_string(xml_with_cap(None))
        if max_geom_pairs is None:
            max_geom_pairs = required_geom_pairs(probe)
        cap = int(max_geom_pairs) if max_geom_pairs > 0 else None
        n_walls = int(np.sum(probe.geom_contype == 1)) - 1  # less the ball's collision sphere
        if cap is not None and cap >= n_walls:
            cap = None  # no culling needed
        self.max_geom_pairs = cap
        self.xml = xml_with_cap(cap)
        self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        # on this process's own device: MJX's default, jax.devices()[0], belongs to process 0 of
        # a multi-process run (jax.distributed)
        self._mjx_model = mjx.put_model(self.mj_model, device=jax.local_devices()[0])
        self._data0 = mjx.make_data(self._mjx_model, device=jax.local_devices()[0])
        self.solver = solver
        if solver == "exact":
            mjx_exact.check_model(self.mj_model, self._data0)
            self._physics_step = functools.partial(mjx_exact.step, rows=solve_rows)
            self._forward = functools.partial(mjx_exact.forward, rows=solve_rows)
        else:
            self._physics_step, self._forward = mjx.step, mjx.forward

    # -- Env interface -------------------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return 4

    @property
    def action_size(self) -> int:
        return 2

    def _metrics(self, qpos: jax.Array, qvel: jax.Array) -> tuple[dict, jax.Array]:
        if self.goal is None:
            metrics = {
                "x_velocity": qvel[0],
                "distance_from_start": jnp.linalg.norm(qpos - self.start),
            }
            return metrics, jnp.zeros(())
        dist = jnp.linalg.norm(qpos - self.goal)
        success = (dist <= self.goal_radius).astype(jnp.float32)
        return {"distance": dist, "success": success}, success

    def _reward(self, qpos: jax.Array, qvel: jax.Array, success: jax.Array) -> jax.Array:
        if self.reward_type == "distance":
            reward = 1.0 - jnp.linalg.norm(qpos - self.goal) / self.distance_scale
        elif self.reward_type == "forward":
            reward = self.forward_scale * qvel[0]
        else:
            reward = jnp.zeros(())
        return reward + self.goal_bonus * success

    def reset(self, rng: jax.Array) -> State:
        """``rng [2]`` (unused: the start has no noise) -> State with ``obs [4]``."""
        del rng
        data = self._data0.replace(qpos=jnp.asarray(self.start), qvel=jnp.zeros(2))
        data = self._forward(self._mjx_model, data)
        obs = jnp.concatenate([data.qpos, data.qvel]).astype(jnp.float32)
        metrics, _ = self._metrics(data.qpos, data.qvel)
        metrics = {k: jnp.zeros(()) if k == "success" else v for k, v in metrics.items()}
        zero = jnp.zeros(())
        return State(data, obs, zero, zero, metrics, {})

    def step(self, state: State, action: jax.Array) -> State:
        """``action [2]`` in ``[-1, 1]`` -> the next State (one physics step)."""
        data = state.pipeline_state
        lim = self.velocity_limit
        data = data.replace(qvel=jnp.clip(data.qvel, -lim, lim), ctrl=jnp.clip(action, -1.0, 1.0))
        data = self._physics_step(self._mjx_model, data)
        qpos, qvel = data.qpos, data.qvel
        obs = jnp.concatenate([qpos, qvel]).astype(jnp.float32)
        metrics, success = self._metrics(qpos, qvel)
        reward = self._reward(qpos, qvel, success)
        done = success if self.terminate_at_goal else jnp.zeros(())
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics
        )

    def behavior(self, state: State) -> jax.Array:
        """The ball's ``(x, y)``: ``[2]`` float32."""
        return state.obs[..., :2]

    def qpos_xy(self, qpos: np.ndarray) -> np.ndarray:
        """The ball's ``(x, y)`` from MuJoCo ``qpos [..., 2]`` (its two slide joints), for
        drawing its trail on a rendered episode."""
        return np.asarray(qpos)[..., :2]


class DeceptiveMaze(facts.DeceptiveMazeFacts, Maze):
    """The Double Deceptive Maze (``maze``): ``DECEPTIVE_MAP``, reward ``1 - d/5``, +2500 and
    termination at ``d <= 0.45``, 1024 steps. ``overrides`` go to ``Maze``."""

    def __init__(self, **overrides):
        kwargs = dict(maze_map=DECEPTIVE_MAP, reward="distance", episode_length=1024)
        kwargs.update(overrides)
        super().__init__(**kwargs)


class OpenMaze(Maze):
    """The Open Maze (``open-maze``): no walls, start (0, 0), 512 steps, never terminates;
    reward ``0.1 * vx`` with ``fitness`` and 0 without. ``overrides`` go to ``Maze``."""

    episode_length = 512
    default_iterations, default_n_steps = 100, 512
    has_success = False
    coverage_grid = (-0.5, -0.5, 1.0, 1.0)  # 1 m cells, the start's centred on the origin
    config_options = ("fitness",)

    def __init__(self, fitness: bool = True, **overrides):
        kwargs = dict(
            maze_map=OPEN_MAP, reward="forward" if fitness else "none", episode_length=512
        )
        kwargs.update(overrides)
        super().__init__(**kwargs)
        self.fitness = bool(fitness)
