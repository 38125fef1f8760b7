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
global minimiser (the cost is convex and one of the candidates is its minimiser).

For small dense models the inertia matrix is also factorised by an unrolled Cholesky written in
plain XLA ops rather than LAPACK calls (``potrf``/``trsm``), which on a CPU cost more per call
than the few flops of a 5 x 5 matrix; the factor is stored where and how MJX keeps it (``qLD``,
upper triangle), so MJX code that reads it still works.

Everything else (kinematics, inertia, passive and fluid forces, actuation, the integrators) is
MJX's own public code (``mujoco.mjx``), called in the order of MJX's ``forward``/``step`` in
mujoco-mjx 4.1 and 4.2, so the result matches native MuJoCo as closely as ``mjx.step`` does
(``tests/test_envs.py`` checks both envs against their native references). The integrators'
last step (MJX's private ``_advance``) is written out here for the joints it allows (hinge and
slide: ``qpos += dt * qvel``). What stays private is the data MJX's JAX backend keeps in
``Data._impl`` (the inertia matrix and its factor, the constraint rows): there is no public
accessor, so ``mujoco-mjx`` is bounded above in ``pyproject.toml``. ``check_model`` says whether
a model qualifies.
"""

from __future__ import annotations

# isort: off
import envs.base  # noqa: F401  (first: it imports mujoco.mjx without the warp lines)

# isort: on

import itertools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

__all__ = ["MAX_ROWS", "check_model", "forward", "step"]

#: most constraint rows the exact solve enumerates (2^MAX_ROWS active sets)
MAX_ROWS = 6
#: largest dense inertia matrix factorised by the unrolled Cholesky (else MJX's LAPACK path)
MAX_UNROLLED_NV = 12


def check_model(m: mujoco.MjModel, d: mjx.Data) -> None:
    """Raise ``ValueError`` unless the exact solve applies to model ``m`` with MJX data ``d``:
    at most ``MAX_ROWS`` rows, no equality or friction-loss rows, frictionless (or disabled)
    contacts, pyramidal cone, Euler or RK4, hinge and slide joints only, no actuator
    activations, and a dense inertia matrix of at most ``MAX_UNROLLED_NV`` dofs."""
    nefc = int(d._impl.efc_J.shape[0])  # private: MJX's JAX data has no public efc_J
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
    planar = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    if any(int(t) not in planar for t in m.jnt_type):
        raise ValueError("exact step integrates hinge and slide joints only")
    if m.na:
        raise ValueError("exact step does not handle actuator activations")
    sparse = m.opt.jacobian == mujoco.mjtJacobian.mjJAC_SPARSE or (
        m.opt.jacobian == mujoco.mjtJacobian.mjJAC_AUTO and m.nv >= 60  # MJX's is_sparse
    )
    if sparse or not 0 < m.nv <= MAX_UNROLLED_NV:
        raise ValueError(
            f"exact solve factorises a dense inertia matrix of 1..{MAX_UNROLLED_NV} dofs only"
        )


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


def _chol_upper(mat: jax.Array) -> jax.Array:
    """Upper Cholesky factor ``u`` of a small SPD ``mat [n, n]`` (``u' u = mat``), unrolled."""
    n = mat.shape[-1]
    low = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            acc = mat[i, j] - sum(low[i][k] * low[j][k] for k in range(j))
            low[i][j] = jnp.sqrt(acc) if i == j else acc / low[j][j]
    zero = jnp.zeros_like(mat[0, 0])
    rows = [jnp.stack([low[j][i] if i <= j else zero for j in range(n)]) for i in range(n)]
    return jnp.stack(rows)


def _cho_solve_upper(u: jax.Array, b: jax.Array) -> jax.Array:
    """Solve ``u' u x = b`` for ``b [n]`` or ``[n, k]`` given the upper factor ``u [n, n]``."""
    n = u.shape[-1]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum(u[k, i] * y[k] for k in range(i))) / u[i, i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(u[i, k] * x[k] for k in range(i + 1, n))) / u[i, i]
    return jnp.stack(x)


def _solve_m(d: mjx.Data, x: jax.Array) -> jax.Array:
    """``M^-1 x`` for ``x [nv]`` or ``[nv, k]`` from the factor ``_factor_m`` stored."""
    return _cho_solve_upper(d._impl.qLD, x)


def _factor_m(d: mjx.Data) -> mjx.Data:
    """MJX's ``factor_m`` for a small dense ``M``: the upper factor in ``qLD``, where MJX keeps
    it (private: MJX's JAX data has no public ``M`` or ``qLD``)."""
    return d.tree_replace({"_impl.qLD": _chol_upper(d._impl.M)})


def _solve(m: mjx.Model, d: mjx.Data, rows: int | None = None) -> mjx.Data:
    """The exact constraint solve (module docstring); fills ``qacc``, ``qfrc_constraint`` and
    ``efc_force``. Rows that MJX marks inactive have ``J = 0`` and ``aref = 0`` and get no force.
    ``rows``: solve over the ``rows`` rows of smallest ``efc_pos`` (the nearest contacts) of more,
    the others getting no force: the same solve wherever at most ``rows`` rows are active, at
    ``2 ** rows`` candidates instead of ``2 ** n``."""
    jac, efc_d, aref = d._impl.efc_J, d._impl.efc_D, d._impl.efc_aref
    if rows is not None and jac.shape[0] > rows:
        _, near = jax.lax.top_k(-d._impl.efc_pos, rows)  # private, as efc_J
        sub = d.tree_replace(
            {"_impl.efc_J": jac[near], "_impl.efc_D": efc_d[near], "_impl.efc_aref": aref[near]}
        )
        sub = _solve(m, sub)
        return d.tree_replace(
            {
                "qacc": sub.qacc,
                "qfrc_constraint": sub.qfrc_constraint,
                "_impl.efc_force": jnp.zeros_like(aref).at[near].set(sub._impl.efc_force),
            }
        )
    n = jac.shape[0]
    a0 = d.qacc_smooth
    w = _solve_m(d, jac.T)  # M^-1 J': [nv, n]
    a = jac @ w  # J M^-1 J'
    b = aref - jac @ a0
    masks = jnp.asarray(list(itertools.product([0.0, 1.0], repeat=n)), dtype=a.dtype)

    def candidate(mask):
        k = mask[:, None] * mask[None, :] * a + jnp.diag(mask / efc_d + (1.0 - mask))
        f = _spd_solve(k, mask * b)
        jar = a @ f - b  # J a - aref at a = a0 + M^-1 J' f
        cost = 0.5 * jnp.dot(f, a @ f) + 0.5 * jnp.sum(efc_d * jnp.minimum(jar, 0.0) ** 2)
        return cost, f

    costs, forces = jax.vmap(candidate)(masks)
    f = forces[jnp.argmin(costs)]
    qacc = a0 + w @ f
    force = -efc_d * jnp.minimum(jac @ qacc - aref, 0.0)
    return d.tree_replace(
        {"qacc": qacc, "qfrc_constraint": jac.T @ force, "_impl.efc_force": force}
    )


def _fwd_position(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``fwd_position`` with ``_factor_m``."""
    d = mjx.kinematics(m, d)
    d = mjx.com_pos(m, d)
    d = mjx.camlight(m, d)
    d = mjx.tendon(m, d)
    d = mjx.crb(m, d)
    d = mjx.tendon_armature(m, d)
    d = _factor_m(d)
    d = mjx.collision(m, d)
    d = mjx.make_constraint(m, d)
    return mjx.transmission(m, d)


def _fwd_acceleration(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``fwd_acceleration`` with ``_solve_m``."""
    qfrc_applied = d.qfrc_applied + mjx.xfrc_accumulate(m, d)
    qfrc_smooth = d.qfrc_passive - d.qfrc_bias + d.qfrc_actuator + qfrc_applied
    return d.replace(qfrc_smooth=qfrc_smooth, qacc_smooth=_solve_m(d, qfrc_smooth))


def forward(m: mjx.Model, d: mjx.Data, sensors: bool = True, rows: int | None = None) -> mjx.Data:
    """``mjx.forward`` with the exact constraint solve (``sensors=False``: without the sensor
    stages, as MJX's RK4 stages run it; ``rows``: ``_solve``'s)."""
    d = _fwd_position(m, d)
    if sensors:
        d = mjx.sensor_pos(m, d)
    d = mjx.fwd_velocity(m, d)
    if sensors:
        d = mjx.sensor_vel(m, d)
    d = mjx.fwd_actuation(m, d)
    d = _fwd_acceleration(m, d)
    if d._impl.efc_J.size == 0:  # no tendons (check_model), so nothing else to refresh
        d = d.replace(qacc=d.qacc_smooth)
    else:
        d = _solve(m, d, rows)
    return mjx.sensor_acc(m, d) if sensors else d


def _advance(m: mjx.Model, d: mjx.Data, qacc: jax.Array, qvel: jax.Array | None = None) -> mjx.Data:
    """MJX's ``_advance`` for hinge and slide joints and no activations (``check_model``):
    velocities by ``qacc``, then positions by ``qvel`` (the new velocities if None), and time."""
    dt = m.opt.timestep
    d = d.replace(qvel=d.qvel + qacc * dt)
    qvel = d.qvel if qvel is None else qvel
    return d.replace(qpos=d.qpos + dt * qvel, time=d.time + dt, qacc_warmstart=d.qacc)


def _euler(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """MJX's ``euler``: damping integrated implicitly, with the unrolled factorisation."""
    if m.opt.disableflags & mjx.DisableBit.EULERDAMP:
        return _advance(m, d, d.qacc)
    u = _chol_upper(d._impl.M + jnp.diag(m.opt.timestep * m.dof_damping))
    qacc = _cho_solve_upper(u, d.qfrc_smooth + d.qfrc_constraint)
    return _advance(m, d, qacc)


#: MJX's (and MuJoCo's) RK4 tableau
_RK4_A = np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]])
_RK4_B = np.array([1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0])


def _rungekutta4(m: mjx.Model, d: mjx.Data, rows: int | None = None) -> mjx.Data:
    """MJX's ``rungekutta4`` (same tableau and order of operations; its stages skip the
    sensors) calling ``forward``; without ball or free joints its RKMK correction is the
    identity. The three stages run in a ``lax.scan`` without unrolling, which halves the
    compile time."""
    dt = m.opt.timestep
    d0 = d

    def stage(carry, x):
        qvel, qacc, kqvel, d = carry
        a, b, t = x
        kqpos = d0.qpos + dt * (a * kqvel)
        kqvel = d0.qvel + a * d.qacc * dt
        d = forward(m, d.replace(qpos=kqpos, qvel=kqvel, time=t), sensors=False, rows=rows)
        return (qvel + b * kqvel, qacc + b * d.qacc, kqvel, d), None

    times = d.time + jnp.asarray(np.tril(_RK4_A).sum(axis=0), d.qpos.dtype) * dt
    abt = jnp.stack(
        [jnp.asarray(np.diag(_RK4_A), d.qpos.dtype), jnp.asarray(_RK4_B[1:], d.qpos.dtype), times],
        axis=1,
    )
    init = (_RK4_B[0] * d.qvel, _RK4_B[0] * d.qacc, d.qvel, d)
    (qvel, qacc, _, d1), _ = jax.lax.scan(stage, init, abt)
    d = d1.replace(
        qpos=d0.qpos,
        qvel=d0.qvel,
        time=d0.time,
        actuator_length=d0.actuator_length,
    )
    return _advance(m, d, qacc, qvel).replace(qacc=qacc, qacc_warmstart=d1.qacc)


def step(m: mjx.Model, d: mjx.Data, rows: int | None = None) -> mjx.Data:
    """``mjx.step`` (Euler or RK4) with the exact constraint solve; one physics step
    (``rows``: ``_solve``'s)."""
    d = forward(m, d, rows=rows)
    if m.opt.integrator == mjx.IntegratorType.EULER:
        return _euler(m, d)
    if m.opt.integrator == mjx.IntegratorType.RK4:
        return _rungekutta4(m, d, rows)
    raise NotImplementedError(f"integrator {m.opt.integrator} not supported")
