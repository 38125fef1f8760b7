"""UR5 kinematics: forward, the 8 closed-form inverse solutions, and which of the 8 a joint
configuration is (thesis section 4.5 and Table 11: novelty found several IK solutions of one
reach).

NumPy on the host (used by the UR5 env and by ``eval.py``, never inside ``jit``). Standard
Denavit-Hartenberg parameters of the UR5 (d1 0.089159, a2 -0.425, a3 -0.39225, d4 0.10915,
d5 0.09465, d6 0.0823; alpha = pi/2, 0, 0, pi/2, -pi/2, 0) and the analytic IK of Hawkins,
"Analytic Inverse Kinematics for the Universal Robots UR-5/UR-10 Arms" (2013).

Frames: poses are of the flange (``tool0`` of the ``ur_description`` URDF) in the robot's
``base_link`` frame, which is the DH base frame turned by pi about z (the URDF's
``base_link-base_fixed_joint``). Joint angles are the URDF's (the same as the DH angles).

IK row order, ``index = 4 * shoulder + 2 * elbow + wrist``: ``shoulder`` 0/1 takes the + / -
branch of the base angle's arccos (shoulder left / right), ``elbow`` 0/1 an elbow angle
``q3`` in [0, pi] / (-pi, 0) (elbow up / down), ``wrist`` 0/1 a wrist angle ``q5`` in
[0, pi] / (-pi, 0) (wrist not flipped / flipped).
"""

from __future__ import annotations

import numpy as np

__all__ = ["DH_D", "DH_A", "DH_ALPHA", "forward_kinematics", "inverse_kinematics"]
__all__ += ["ik_configuration", "wrap_angle"]

DH_D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
DH_A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0])
#: base_link <- DH base: a turn of pi about z
BASE_LINK_FROM_DH = np.diag([-1.0, -1.0, 1.0, 1.0])


def wrap_angle(q: np.ndarray) -> np.ndarray:
    """Angles wrapped to ``(-pi, pi]``."""
    w = np.mod(np.asarray(q, np.float64) + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _dh(i: int, theta: float) -> np.ndarray:
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(DH_ALPHA[i]), np.sin(DH_ALPHA[i])
    return np.array(
        [
            [ct, -st * ca, st * sa, DH_A[i] * ct],
            [st, ct * ca, -ct * sa, DH_A[i] * st],
            [0.0, sa, ca, DH_D[i]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _fk_dh(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for i in range(6):
        t = t @ _dh(i, q[i])
    return t


def forward_kinematics(q: np.ndarray) -> np.ndarray:
    """The flange pose in ``base_link`` for joint angles ``q [6]``: ``[4, 4]``."""
    return BASE_LINK_FROM_DH @ _fk_dh(np.asarray(q, np.float64))


def _inv(t: np.ndarray) -> np.ndarray:
    r, p = t[:3, :3], t[:3, 3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ p
    return out


def inverse_kinematics(pose: np.ndarray) -> np.ndarray:
    """The 8 joint configurations ``[8, 6]`` (angles in ``(-pi, pi]``) that put the flange at
    ``pose [4, 4]`` (in ``base_link``), rows in the order of the module docstring; a row is NaN
    where its branch cannot reach the pose. At a wrist singularity (``sin q5 = 0``) ``q6 = 0``.
    """
    t06 = BASE_LINK_FROM_DH @ np.asarray(pose, np.float64)  # the turn is its own inverse
    a2, a3, d4, d6 = DH_A[1], DH_A[2], DH_D[3], DH_D[5]
    out = np.full((8, 6), np.nan)
    p05 = t06 @ np.array([0.0, 0.0, -d6, 1.0])
    r05 = np.hypot(p05[0], p05[1])
    if r05 < abs(d4):
        return out
    psi = np.arctan2(p05[1], p05[0])
    phi = np.arccos(np.clip(d4 / r05, -1.0, 1.0))
    t60 = _inv(t06)
    for shoulder in (0, 1):
        q1 = psi + (phi if shoulder == 0 else -phi) + np.pi / 2
        s1, c1 = np.sin(q1), np.cos(q1)
        c5 = (t06[0, 3] * s1 - t06[1, 3] * c1 - d4) / d6
        if abs(c5) > 1.0 + 1e-9:
            continue
        for wrist in (0, 1):
            q5 = np.arccos(np.clip(c5, -1.0, 1.0)) * (1.0 if wrist == 0 else -1.0)
            s5 = np.sin(q5)
            if abs(s5) < 1e-12:
                q6 = 0.0
            else:
                q6 = np.arctan2(
                    (-t60[1, 0] * s1 + t60[1, 1] * c1) / s5,
                    (t60[0, 0] * s1 - t60[0, 1] * c1) / s5,
                )
            t14 = _inv(_dh(0, q1)) @ t06 @ _inv(_dh(4, q5) @ _dh(5, q6))
            x, y = t14[0, 3], t14[1, 3]
            c3 = (x * x + y * y - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1.0 + 1e-9:
                continue
            for elbow in (0, 1):
                q3 = np.arccos(np.clip(c3, -1.0, 1.0)) * (1.0 if elbow == 0 else -1.0)
                q2 = np.arctan2(y, x) - np.arctan2(a3 * np.sin(q3), a2 + a3 * np.cos(q3))
                q4 = np.arctan2(t14[1, 0], t14[0, 0]) - q2 - q3
                row = 4 * shoulder + 2 * elbow + wrist
                out[row] = wrap_angle([q1, q2, q3, q4, q5, q6])
    return out


def ik_configuration(q: np.ndarray) -> int:
    """Which of the 8 IK solutions (0..7, module docstring) the joint angles ``q [6]`` are."""
    q = np.asarray(q, np.float64)
    t = np.eye(4)
    for i in range(5):
        t = t @ _dh(i, q[i])
    p05 = t[:3, 3]  # the wrist centre (origin of frame 5) in the DH base frame
    psi = np.arctan2(p05[1], p05[0]) + np.pi / 2
    shoulder = int(wrap_angle(q[0] - psi) < 0)
    elbow = int(wrap_angle(q[2]) < 0)
    wrist = int(wrap_angle(q[4]) < 0)
    return 4 * shoulder + 2 * elbow + wrist
