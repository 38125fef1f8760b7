"""MJX stepping with an exact constraint solve for models with very few constraint rows.

Shared by the Swimmer (thesis section 4.2) and the point-mass mazes (section 4.4).

MuJoCo's constraint force is the minimiser of a convex, piecewise-quadratic cost (Todorov 2014;
``engine_solver.c``):

    0.5 (a - a0)' M (a - a0) + sum_i 0.5 D_i min(J_i a - aref_i, 0)^2

with ``a0 = qacc_smooth``. MJX finds it with a Newton solver whose line search, under ``vmap``,
runs every one of its ``ls_iterations`` for every env (``jax.lax.cond`` becomes a select), so on a
CPU it costs more than the rest of the step. When a model has only a handful of inequality rows
(joint limits, frictionless contacts) the minimiser can be found exactly instead: for each of the
``2^nefc`` active sets ``S`` the stationary point is ``a = a0 + M^-1 J_S' f_S`` with
``(D_S^-1 + J_S M^-1 J_S') f_S = aref_S - J_S a0``; the candidate of least true cost is the
global minimiser (the cost is convex and one of the candidates is its minimiser). Everything else
(kinematics, inertia, passive and fluid forces, actuation, the integrators) is MJX's own code, so
the result matches ``mjx.step`` to its solver tolerance (see ``tests/test_envs.py``).

This relies on MJX internals (``mujoco.mjx._src``) of mujoco-mjx 3.17; ``check_model`` says
whether a model qualifies.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco.mjx._src import forward as mjx_forward
from mujoco.mjx._src import scan, sensor, smooth
from mujoco.mjx._src.types import IntegratorType

__all__ = ["MAX_ROWS", "check_model", "forward", "step"]

#: most constraint rows the exact solve enumerates (2^MAX_ROWS active sets)
MAX_ROWS = 6


def check_model(m: mujoco.MjModel, d: mjx.Data) -> None:
    """Raise ``ValueError`` unless the exact solve applies to model ``m`` with MJX data ``d``:
    at most ``MAX_ROWS`` rows, no equality or friction-loss rows, frictionless (or disabled)
    contacts, pyramidal cone, Euler or RK4."""
    nefc = int(d._impl.efc_J.shape[0])
    if nefc > MAX_ROWS:
        raise ValueError(f"exact solve enumerates at most {MAX_ROWS} constraint rows, got {nefc}")
    if m.neq or m.ntendon:
        raise ValueError("exact solve does not handle equality constraints or tendons")
    if np.any(m.dof_frictionloss > 0):
        raise ValueError("exact solve does not handle dof friction loss")
    contact_off = m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    if not contact_off and (np.any(m.geom_condim > 1) or m.npair):
        raise ValueError("exact solve handles only frictionless (condim 1) geom contacts")
    if m.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL:
        raise ValueError("exact solve needs the pyramidal cone")
    if m.opt.integrator not in (mujoco.mjtIntegrator.mjINT_EULER, mujoco.mjtIntegrator.mjINT_RK4):
        raise ValueError("exact step supports the Euler and RK4 integrators only")


def _spd_solve(k: jax.Array, b: jax.Array) -> jax.Array:
    """Solve ``k x = b`` for a small SPD ``k [n, n]`` by an unrolled LDL' factorisation."""
    n = b.shape[0]
    low = [[None] * n for _ in range(n)]
    diag = [None] * n
    for i in range(n):
        for j in range(i):
            low[i][j] = (k[i, j] - sum(low[i][q] * low[j][q] * diag[q] for q in range(j))) / diag[j]
        diag[i] = k[i, i] - sum(low[i][q] ** 2 * diag[q] for q in range(i))
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum(low[i][q] * y[q] for q in range(i))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / diag[i] - sum(low[q][i] * x[q] for q in range(i + 1, n))
    return jnp.stack(x)


def _solve(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """The exact constraint solve (module docstring); fills ``qacc``, ``qfrc_constraint`` and
    ``efc_force``. Rows that MJX marks inactive have ``J = 0`` and ``aref = 0`` and get no force."""
    jac, dinv, aref = d._impl.efc_J, d._impl.efc_D, d._impl.efc_aref
    n = jac.shape[0]
    a0 = d.qacc_smooth
    w = jax.vmap(lambda col: smooth.solve_m(m, d, col), in_axes=1, out_axes=1)(jac.T)  # [nv, n]
    a = jac @ w  # J M^-1 J'
    b = aref - jac @ a0
    masks = jnp.asarray(list(itertools.product([0.0, 1.0], repeat=n)), dtype=a.dtype)

    def candidate(mask):
        k = mask[:, None] * mask[None, :] * a + jnp.diag(mask / dinv + (1.0 - mask))
        f = _spd_solve(k, mask * b)
        jar = a @ f - b  # J a - aref at a = a0 + M^-1 J' f
        cost = 0.5 * jnp.dot(f, a @ f) + 0.5 * jnp.sum(dinv * jnp.minimum(jar, 0.0) ** 2)
        return cost, f

    costs, forces = jax.vmap(candidate)(masks)
    f = forces[jnp.argmin(costs)]
    qacc = a0 + w @ f
    force = -dinv * jnp.minimum(jac @ qacc - aref, 0.0)
    return d.tree_replace(
        {"qacc": qacc, "qfrc_constraint": jac.T @ force, "_impl.efc_force": force}
    )


def forward(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.forward`` with the exact constraint solve."""
    d = mjx_forward.fwd_position(m, d)
    d = sensor.sensor_pos(m, d)
    d = mjx_forward.fwd_velocity(m, d)
    d = sensor.sensor_vel(m, d)
    d = mjx_forward.fwd_actuation(m, d)
    d = mjx_forward.fwd_acceleration(m, d)
    if d._impl.efc_J.size == 0:
        return d.replace(qacc=d.qacc_smooth)
    d = _solve(m, d)
    return sensor.sensor_acc(m, d)


def _rungekutta4(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``rungekutta4`` (same tableau and order of operations) calling ``forward``; its
    three stages run in a ``lax.scan`` without unrolling, which halves the compile time."""
    rk_a, rk_b = mjx_forward._RK4_A, mjx_forward._RK4_B
    dt = m.opt.timestep
    d0 = d

    def integrate(*args):
        return mjx_forward._integrate_pos(*args, dt=dt)

    def stage(carry, x):
        qvel, qacc, act_dot, kqvel, d = carry
        a, b, t = x
        kqpos = scan.flat(m, integrate, "jqv", "q", m.jnt_type, d0.qpos, a * kqvel)
        kact = d0.act + a * d.act_dot * dt
        kqvel = d0.qvel + a * d.qacc * dt
        d = forward(m, d.replace(qpos=kqpos, qvel=kqvel, act=kact, time=t))
        return (qvel + b * kqvel, qacc + b * d.qacc, act_dot + b * d.act_dot, kqvel, d), None

    times = d.time + jnp.asarray(np.tril(rk_a).sum(axis=0), d.qpos.dtype) * dt
    abt = jnp.stack(
        [jnp.asarray(np.diag(rk_a), d.qpos.dtype), jnp.asarray(rk_b[1:], d.qpos.dtype), times],
        axis=1,
    )
    init = (rk_b[0] * d.qvel, rk_b[0] * d.qacc, rk_b[0] * d.act_dot, d.qvel, d)
    (qvel, qacc, act_dot, _, d), _ = jax.lax.scan(stage, init, abt)
    d = d.replace(qpos=d0.qpos, qvel=d0.qvel, act=d0.act, time=d0.time)
    return mjx_forward._advance(m, d, act_dot, qacc, qvel)


def step(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.step`` (Euler or RK4) with the exact constraint solve; one physics step."""
    d = forward(m, d)
    if m.opt.integrator == IntegratorType.EULER:
        return mjx_forward.euler(m, d)
    if m.opt.integrator == IntegratorType.RK4:
        return _rungekutta4(m, d)
    raise NotImplementedError(f"integrator {m.opt.integrator} not supported")
