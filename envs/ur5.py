"""The UR5 reach task (thesis section 4.5) on PyBullet, through the host-callback adapter.

A UR5 arm (``ur_description`` of the ``example-robot-data`` package: its URDF and meshes are read
from the installed package, not copied) with a fixed base under position control. An action in
``[-1, 1]^6`` times 0.1 rad is added to the current joint angles and sent as targets
(``setJointMotorControlArray``, ``POSITION_CONTROL``, forces = the URDF's joint efforts); the
physics steps 5 times at 1/500 s per env step. Every reset puts the arm in the neutral pose
``[0, -pi/2, 0, -pi/2, 0, 0]``. The end effector (EE) is the flange, ``tool0``; the target is
the position ``[0.6, 0.0, 0.5]`` with orientation Euler ``(-90, 0, -90)`` degrees (the tool
pointing along +x).

Observation ``[12]``: EE position (3), EE Euler angles (3), joint angles (6). Reward (thesis
eq. 13) ``exp(-d) - 1.0 * o + 5 (d_prev - d)``, ``d`` the distance to the target position and
``o = 2 arccos |q . q_target|`` the angle between the EE and target orientations; success when
``d < 0.05`` and ``o < 0.2617`` rad: a bonus of 2000 and the episode ends. 512 steps per episode.
Behaviour: the EE's (x, y). No ground plane (nothing to collide with; resets are exact).

Two options give the thesis's code (docs/THESIS.md "The thesis's code as options"), the run
config's ``ur5_base`` and ``ur5_collision_penalty`` (``UR5.config_options``):

* ``base="thesis"``: the arm turned by pi about z in the world, so the UR controller's base
  frame (this URDF's ``base``, which is ``base_link`` turned by pi) is the world's, as the
  thesis loaded ``ur5e.urdf`` with base rpy 0. The same world poses are reached with the
  shoulder pan turned by pi (the IK configuration of the joint angles does not change), and the
  EE yaw of the neutral pose is pi, where PyBullet's Euler angles wrap to -pi: the yaw of the
  observation jumps between +-pi near it (nsjax's neutral yaw is 0, far from the wrap);
* ``collision_penalty=P > 0``: a table under the arm (``TABLE``: panda-gym's, the thesis's env's
  ancestor, placed under the arm as PandaReach places it; its top the base's plane z = 0) and
  the URDF's self-collision (adjacent links excepted); a step after which a link touches the
  table (the base link, which stands on it, excepted) or another link gets the reward -P and
  ends the episode (``info['collision']``), as the thesis's code gave -500.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import sys

import gymnasium as gym
import numpy as np

from envs.facts import UR5_JOINTS
from envs.host import GymSpec, HostEnv

__all__ = ["UR5", "UR5Reach", "ur5_urdf_path", "ee_xy", "NEUTRAL", "TARGET_POS"]

NEUTRAL = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
TARGET_POS = np.array([0.6, 0.0, 0.5])
TARGET_EULER_DEG = np.array([-90.0, 0.0, -90.0])
JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
EE_LINK = "tool0"
#: the link fixed to the world that stands on the table (its contacts with it do not count)
BASE_LINK = "base_link"
#: the arm's base orientations (``UR5Reach(base=...)``): nsjax's, or turned by pi about z
BASES = ("nsjax", "thesis")
#: the table of ``collision_penalty``: half extents and centre (metres, world frame)
TABLE = {"half_extents": (0.55, 0.35, 0.2), "centre": (0.3, 0.0, -0.2)}


def ur5_urdf_path() -> tuple[str, str]:
    """(the UR5 URDF, the folder its ``package://`` mesh paths are relative to), from the
    installed ``example-robot-data`` package."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise ImportError(
            "the UR5 model needs the example-robot-data package: pip install example-robot-data"
        ) from e
    rel = "cmeel.prefix/share/example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    for f in dist.files or []:
        if str(f).replace(os.sep, "/").endswith(rel):
            path = str(dist.locate_file(f))
            share = path[: path.index("example-robot-data" + os.sep + "robots")]
            return path, share
    raise FileNotFoundError(f"{rel} is not in the installed example-robot-data package")


@contextlib.contextmanager
def _quiet_stdout():
    """PyBullet's C code prints a line on every connect; keep it off stdout (file descriptor
    1, process-wide, only while a client starts)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def orientation_angle(qa: np.ndarray, qb: np.ndarray) -> float:
    """The angle between two orientations (unit quaternions): ``2 arccos |qa . qb|``."""
    return float(2.0 * np.arccos(np.clip(abs(float(np.dot(qa, qb))), 0.0, 1.0)))


class UR5Reach(gym.Env):
    """The UR5 reach task as a Gymnasium env (module docstring); one PyBullet DIRECT client."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        target_pos=tuple(TARGET_POS),
        target_euler_deg=tuple(TARGET_EULER_DEG),
        action_scale: float = 0.1,
        substeps: int = 5,
        timestep: float = 1.0 / 500.0,
        success_distance: float = 0.05,
        success_angle: float = 0.2617,
        success_bonus: float = 2000.0,
        orientation_weight: float = 1.0,
        progress_weight: float = 5.0,
        base: str = "nsjax",
        collision_penalty: float = 0.0,
    ):
        if base not in BASES:
            raise ValueError(f"base must be one of {', '.join(BASES)}, not {base!r}")
        if not collision_penalty >= 0:
            raise ValueError(f"collision_penalty must be 0 (off) or more, not {collision_penalty}")
        self.collision_penalty = float(collision_penalty)
        self._load(timestep, base)
        self.target_pos = np.asarray(target_pos, np.float64)
        self.target_quat = np.asarray(
            self.p.getQuaternionFromEuler(np.deg2rad(np.asarray(target_euler_deg)))
        )
        self.action_scale, self.substeps = action_scale, substeps
        self.success_distance, self.success_angle = success_distance, success_angle
        self.success_bonus = success_bonus
        self.orientation_weight, self.progress_weight = orientation_weight, progress_weight
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (12,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6,), np.float32)
        self.d_prev = 0.0
        self.q, self.pos, self.quat = NEUTRAL.copy(), np.zeros(3), np.array([0.0, 0, 0, 1])

    def _load(self, timestep: float, base: str) -> None:
        """The PyBullet DIRECT client, the robot (turned by ``base``), the table with collision
        penalties, the joints and links by name."""
        with _quiet_stdout():
            import pybullet
            from pybullet_utils import bullet_client

            self.p = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        # the hot path calls the pybullet module with the client id (``self.p`` wraps every
        # call in a Python partial that adds it)
        self.pb, self.cid = pybullet, self.p._client
        urdf, share = ur5_urdf_path()
        self.p.setAdditionalSearchPath(share)
        self.p.setTimeStep(timestep)
        self.p.setGravity(0, 0, -9.81)
        # DIRECT mode draws nothing (10x faster load without the visual meshes); the URDF's
        # inertia tensors, not ones recomputed from the collision meshes
        flags = self.p.URDF_IGNORE_VISUAL_SHAPES | self.p.URDF_USE_INERTIA_FROM_FILE
        if self.collision_penalty > 0:
            flags |= self.p.URDF_USE_SELF_COLLISION  # parent-child pairs excluded (PyBullet)
        yaw = np.pi if base == "thesis" else 0.0
        self.robot = self.p.loadURDF(
            urdf,
            baseOrientation=self.p.getQuaternionFromEuler([0.0, 0.0, yaw]),
            useFixedBase=True,
            flags=flags,
        )
        self.table = None
        if self.collision_penalty > 0:
            shape = self.p.createCollisionShape(
                self.p.GEOM_BOX, halfExtents=list(TABLE["half_extents"])
            )
            self.table = self.p.createMultiBody(
                baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=list(TABLE["centre"])
            )
        names = {}
        for j in range(self.p.getNumJoints(self.robot)):
            info = self.p.getJointInfo(self.robot, j)
            names[info[1].decode()] = j
            names[info[12].decode()] = j  # child link name -> its joint index (= link index)
        self.joints = [names[n] for n in JOINTS]
        self.ee = names[EE_LINK]
        self.base_link = names[BASE_LINK]
        self.forces = [self.p.getJointInfo(self.robot, j)[10] for j in self.joints]

    def joint_angles(self) -> np.ndarray:
        """The six joint angles ``[6]`` (read from PyBullet)."""
        states = self.pb.getJointStates(self.robot, self.joints, physicsClientId=self.cid)
        return np.asarray([s[0] for s in states])

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The flange's world position ``[3]`` and quaternion ``[4]`` (x, y, z, w)."""
        s = self.pb.getLinkState(
            self.robot, self.ee, computeForwardKinematics=True, physicsClientId=self.cid
        )
        return np.asarray(s[4]), np.asarray(s[5])

    def observe(self) -> np.ndarray:
        """Read the arm once (joint states, one link-state query), keep what ``step`` and
        ``ee_xy`` reuse until the physics steps again, and return the observation. ``reset``
        and ``step`` call it; call it after changing the arm's state by hand."""
        self.q = self.joint_angles()
        self.pos, self.quat = self.ee_pose()
        euler = self.pb.getEulerFromQuaternion(self.quat, physicsClientId=self.cid)
        return np.concatenate([self.pos, euler, self.q]).astype(np.float32)

    def collided(self) -> bool:
        """Whether, after the last physics step, a link touches the table (the base link
        excepted) or another link (False without ``collision_penalty``)."""
        if self.table is None:
            return False
        pb, cid = self.pb, self.cid
        table = pb.getContactPoints(self.robot, self.table, physicsClientId=cid)
        if any(c[3] != self.base_link for c in table):
            return True
        return bool(pb.getContactPoints(self.robot, self.robot, physicsClientId=cid))

    def _drive(self, target) -> None:
        self.pb.setJointMotorControlArray(
            self.robot,
            self.joints,
            self.pb.POSITION_CONTROL,
            targetPositions=list(target),
            forces=self.forces,
            physicsClientId=self.cid,
        )

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        for j, q in zip(self.joints, NEUTRAL, strict=True):
            self.pb.resetJointState(self.robot, j, q, 0.0, physicsClientId=self.cid)
        self._drive(NEUTRAL)
        obs = self.observe()
        self.d_prev = float(np.linalg.norm(self.pos - self.target_pos))
        return obs, {}

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        self._drive(self.q + self.action_scale * a)  # the angles read after the last step
        for _ in range(self.substeps):
            self.pb.stepSimulation(physicsClientId=self.cid)
        obs = self.observe()
        d = float(np.linalg.norm(self.pos - self.target_pos))
        o = orientation_angle(self.quat, self.target_quat)
        reward = np.exp(-d) - self.orientation_weight * o + self.progress_weight * (self.d_prev - d)
        self.d_prev = d
        success = d < self.success_distance and o < self.success_angle
        if success:
            reward += self.success_bonus
        collision = self.collided()
        if collision:  # the thesis's code: -500, and the episode ends
            success, reward = False, -self.collision_penalty
        info = {"success": success, "distance": d, "orientation_error": o}
        if self.table is not None:
            info["collision"] = collision
        return obs, float(reward), success or collision, False, info

    def close(self):
        if self.p is not None:
            self.p.disconnect()
            self.p = None


def ee_xy(env: UR5Reach) -> np.ndarray:
    """The EE's (x, y) of an unwrapped ``UR5Reach`` after its last reset or step: ``[2]``."""
    return env.pos[:2].astype(np.float32)


def reach_success(info: dict) -> bool:
    return bool(info.get("success", False))


class UR5(HostEnv):
    """The UR5 reach task as an nsjax env; ``workers`` processes step it (0: this process).
    Metrics: ``{'success'}``. ``ur5_base`` and ``ur5_collision_penalty`` (the run config's
    fields of the same names) are ``UR5Reach``'s ``base`` and ``collision_penalty``; other
    ``overrides`` go to ``UR5Reach`` as they are."""

    episode_length = 512
    has_success = True
    #: the thesis fixes the start (section 4.5: "the initial and desired end-effector (EE)
    #: position is set to fixed values"): every reset is the neutral pose
    deterministic_reset = True
    default_iterations, default_n_steps = 250, 512
    #: the 8 analytic inverse-kinematics solutions of the final joint angles (Table 11)
    configurations = 8
    #: the run config's fields its constructor takes (the thesis's base and collisions)
    config_options = ("ur5_base", "ur5_collision_penalty")

    @classmethod
    def configuration(cls, obs) -> int:
        """The IK configuration (0..7) of the joint angles of observation ``obs [obs_dim]``."""
        from envs.ur5_kinematics import ik_configuration

        return int(ik_configuration(np.asarray(obs)[UR5_JOINTS]))

    def __init__(
        self,
        workers: int | str = 0,
        ur5_base: str = "nsjax",
        ur5_collision_penalty: float = 0.0,
        **overrides,
    ):
        if ur5_base != "nsjax":
            overrides["base"] = ur5_base
        if ur5_collision_penalty:
            overrides["collision_penalty"] = float(ur5_collision_penalty)
        spec = GymSpec(make=UR5Reach, behavior=ee_xy, kwargs=overrides, success=reach_success)
        super().__init__(spec, workers)
