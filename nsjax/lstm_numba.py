"""A numba kernel for the LSTM-AE's backward recurrence (thesis section 7, the cell of eq. 18).

``lstm_recurrence_numba`` is ``nsjax.lstm_cell.lstm_recurrence`` (same arguments, same result,
same hand-written gradient, the same arithmetic step for step) with the reverse loop of the
backward pass run by numba instead of an XLA ``while`` loop. Why only that loop:

* XLA's CPU loop pays microseconds of kernel dispatch for each of the recurrence's 1,024
  tiny steps (hidden 8 and 16); the backward loop's 10 small kernels a step cost about 3.6 us
  a step (hidden 8), the forward loop's fused ones about 0.2 us (docs/BENCHMARKS.md, issue 21).
* A numba loop pays nanoseconds per step for multiply-adds, but its ``exp``/``tanh`` are
  scalar library calls: a numba forward (80 of them a step at hidden 16) measured 2.3x slower
  than XLA's forward; with a vectorisable rational ``tanh`` (Eigen's) it tied with XLA's
  (0.3-0.4 ms CPU a 1,024-step layer both) and made the update 2-3% faster, so the forward
  stays XLA's, with XLA's own transcendental functions. The backward loop needs none (the
  gates are recomputed for all T steps at once, vectorised, as in ``_lstm_bwd``).

The kernel is called from the jitted program through XLA's typed FFI (``jax.ffi.ffi_call``):
``_ffi_handler`` is a ``numba.cfunc`` that reads XLA's C call frame (``xla/ffi/api/c_api.h``
in ``jax.ffi.include_dir()``), so a train step stays one program with no Python in it; a
``jax.pure_callback`` measured 0.2-0.8 ms a call here (copies and the GIL), more than the
loop it replaces. Under ``vmap`` (envs, seeds) the call gets the batch in leading axes
(``vmap_method="broadcast_all"``) and loops over it inside numba.

numba installs from wheels (no compiler on the user's machine) and is optional: ``available()``
says whether the kernel registered, and ``nsjax.networks.resolve_lstm_kernel`` picks it for
``--lstm-kernel auto`` on a CPU backend, else the pure-JAX path. float32 only (another dtype
takes the pure-JAX path). Deterministic: serial loops, no fast-math.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from nsjax.lstm_cell import _lstm_forward, lstm_backward_coefficients

#: the FFI target's name, registered for the CPU platform by ``available()``
TARGET = "nsjax_lstm_backward_f32"
#: the XLA FFI API version this handler speaks (``XLA_FFI_API_MAJOR`` / ``MINOR`` of the
#: c_api.h it was written against, jaxlib 0.10.2)
_FFI_API = (0, 3)


@functools.cache
def _as_ptr():
    """The numba intrinsic ``as_ptr(int64) -> void*`` (for ``numba.carray``)."""
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic

    @intrinsic
    def as_ptr(typingctx, addr):
        """An int64 address as a ``void*`` (for ``numba.carray``)."""

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], cgutils.voidptr_t)

        return types.voidptr(types.int64), codegen

    return as_ptr


@functools.cache
def _backward_loop():
    """The numba backward loop (numba imported here)."""
    import numba

    @numba.njit(cache=True, nogil=True)
    def backward(dys, dc_from_dy, dz_coef, carry_f, keep, w_t, dz):
        """The reverse loop of ``nsjax.lstm_cell._lstm_bwd`` over a batch: ``dys``,
        ``dc_from_dy``, ``carry_f [B, T, h]``, ``dz_coef [B, T, 4h]``, ``keep [B, T]``,
        ``w_t [B, 4h, h]`` -> ``dz [B, T, 4h]`` (written in place)."""
        n_b, t_len, h = dys.shape
        dy_next = np.zeros(h, np.float32)
        dc_next = np.zeros(h, np.float32)
        dc = np.zeros(h, np.float32)
        dy = np.zeros(h, np.float32)
        for b in range(n_b):
            dy_next[:] = 0.0
            dc_next[:] = 0.0
            for t in range(t_len - 1, -1, -1):
                for j in range(h):
                    dy[j] = dys[b, t, j] + dy_next[j]
                    dc[j] = dc_next[j] + dy[j] * dc_from_dy[b, t, j]
                    dz[b, t, j] = dc[j] * dz_coef[b, t, j]
                    dz[b, t, h + j] = dc[j] * dz_coef[b, t, h + j]
                    dz[b, t, 2 * h + j] = dc[j] * dz_coef[b, t, 2 * h + j]
                    dz[b, t, 3 * h + j] = dy[j] * dz_coef[b, t, 3 * h + j]
                    dc_next[j] = dc[j] * carry_f[b, t, j]
                    dy_next[j] = 0.0
                for q in range(4 * h):  # dy_next = (dz_t @ w_t) * keep_t, contiguous in w_t
                    d = dz[b, t, q]
                    for m in range(h):
                        dy_next[m] += d * w_t[b, q, m]
                k = keep[b, t]
                for m in range(h):
                    dy_next[m] *= k

    return backward


@functools.cache
def _compiled():
    """The numba backward loop and the FFI handler around it (numba imported here)."""
    import numba
    from numba import types

    as_ptr = _as_ptr()
    backward = _backward_loop()

    @numba.njit(inline="always")
    def buffer(addr, n_b, t_len, width):
        """The ``float32 [n_b, t_len, width]`` data of the ``XLA_FFI_Buffer`` at ``addr``."""
        words = numba.carray(as_ptr(addr), (6,), np.int64)  # data at byte 24
        return numba.carray(as_ptr(words[3]), (n_b, t_len, width), np.float32)

    @numba.cfunc(types.voidptr(types.voidptr), cache=True, nogil=True)
    def handler(frame):
        """``XLA_FFI_Error* (XLA_FFI_CallFrame*)``: the metadata query, else the loop."""
        f64 = numba.carray(frame, (15,), np.int64)
        ext = f64[1]  # extension_start
        if ext != 0:
            if numba.carray(as_ptr(ext), (4,), np.int32)[2] == 1:  # XLA_FFI_Extension_Metadata
                meta = numba.carray(as_ptr(ext), (4,), np.int64)[3]
                m64 = numba.carray(as_ptr(meta), (4,), np.int64)
                m64[1] = 24  # api_version.struct_size (XLA_FFI_Api_Version_STRUCT_SIZE)
                m64[2] = 0  # api_version.extension_start
                m32 = numba.carray(as_ptr(meta), (9,), np.int32)
                m32[6] = 0  # major (XLA_FFI_API_MAJOR)
                m32[7] = 3  # minor (XLA_FFI_API_MINOR)
                m32[8] = 0  # traits
                return as_ptr(0)
        if numba.carray(frame, (10,), np.int32)[8] != 3:  # stage: XLA_FFI_ExecutionStage_EXECUTE
            return as_ptr(0)
        args = numba.carray(as_ptr(f64[9]), (6,), np.int64)  # args.args: XLA_FFI_Buffer*
        rets = numba.carray(as_ptr(f64[14]), (1,), np.int64)
        first = numba.carray(as_ptr(args[0]), (6,), np.int64)  # dys [..., T, h]
        rank = first[4]
        dims = numba.carray(as_ptr(first[5]), (rank,), np.int64)
        n_b = 1
        for i in range(rank - 2):
            n_b *= dims[i]
        t_len, h = dims[rank - 2], dims[rank - 1]
        keep_data = numba.carray(as_ptr(args[4]), (6,), np.int64)[3]
        keep = numba.carray(as_ptr(keep_data), (n_b, t_len), np.float32)
        backward(
            buffer(args[0], n_b, t_len, h),
            buffer(args[1], n_b, t_len, h),
            buffer(args[2], n_b, t_len, 4 * h),
            buffer(args[3], n_b, t_len, h),
            keep,
            buffer(args[5], n_b, 4 * h, h),
            buffer(rets[0], n_b, t_len, 4 * h),
        )
        return as_ptr(0)

    return backward, handler


def numba_installed() -> bool:
    """Whether numba can be imported (without importing it)."""
    return importlib.util.find_spec("numba") is not None


def _jaxlib_ffi_api() -> tuple[int, int] | None:
    """``(XLA_FFI_API_MAJOR, XLA_FFI_API_MINOR)`` of the installed jaxlib's FFI header, or
    None if it cannot be read."""
    try:
        text = (Path(jax.ffi.include_dir()) / "xla" / "ffi" / "api" / "c_api.h").read_text()
        major = re.search(r"#define XLA_FFI_API_MAJOR (\d+)", text)
        minor = re.search(r"#define XLA_FFI_API_MINOR (\d+)", text)
        return int(major.group(1)), int(minor.group(1))
    except (OSError, AttributeError, ValueError):
        return None


@functools.cache
def available() -> bool:
    """Whether the kernel is ready: numba imports, the installed jaxlib speaks the FFI API
    this handler was written against (the same major version, a minor one at least as new:
    minor versions only add to the structs' ends), and the FFI targets registered (once)."""
    if not numba_installed():
        return False
    api = _jaxlib_ffi_api()
    if api is None or api[0] != _FFI_API[0] or api[1] < _FFI_API[1]:
        return False
    try:
        _, handler = _compiled()
        capsule_new = ctypes.pythonapi.PyCapsule_New
        capsule_new.restype = ctypes.py_object
        capsule_new.argtypes = (ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p)
        capsule = capsule_new(handler.address, b"xla._CUSTOM_CALL_TARGET", None)
        jax.ffi.register_ffi_target(TARGET, capsule, platform="cpu")
    except Exception:  # an incompatible numba or jaxlib: the pure-JAX path instead
        return False
    return True


def backward_loop(dys, dc_from_dy, dz_coef, carry_f, keep, w_t) -> jax.Array:
    """The reverse loop by the numba kernel: ``dys``, ``dc_from_dy``, ``carry_f [T, h]``,
    ``dz_coef [T, 4h]``, ``keep [T]``, ``w_t [4h, h]`` (float32) -> ``dz [T, 4h]``."""
    if not available():
        raise RuntimeError("the numba LSTM kernel is not available (pip install numba)")
    out = jax.ShapeDtypeStruct(dz_coef.shape, jnp.float32)
    call = jax.ffi.ffi_call(TARGET, out, vmap_method="broadcast_all")
    return call(dys, dc_from_dy, dz_coef, carry_f, keep, w_t)


def _forward(x_proj, w_h, keep):
    return _lstm_forward(x_proj, w_h, keep)


@jax.custom_vjp
def lstm_recurrence_numba(x_proj: jax.Array, w_h: jax.Array, keep: jax.Array) -> jax.Array:
    """``nsjax.lstm_cell.lstm_recurrence`` with the backward loop in numba: ``x_proj [T, 4h]``
    (gates i, f, g, o), ``w_h [h, 4h]``, ``keep [T]`` (0 where an episode starts) ->
    ``ys [T, h]``. CPU only; float32 (``nsjax.networks`` sends other dtypes to the pure-JAX
    path)."""
    return _forward(x_proj, w_h, keep)[0]


def _fwd(x_proj, w_h, keep):
    ys, cs = _forward(x_proj, w_h, keep)
    return ys, (x_proj, ys, cs, w_h, keep)


def _bwd(res, dys):
    x_proj, ys, cs, w_h, keep = res
    y_prev, dc_from_dy, dz_coef, carry_f = lstm_backward_coefficients(x_proj, ys, cs, w_h, keep)
    dz = backward_loop(dys, dc_from_dy, dz_coef, carry_f, keep, w_h.T)
    return dz, y_prev.T @ dz, jnp.zeros_like(keep)


lstm_recurrence_numba.defvjp(_fwd, _bwd)
