"""Host-callback adapter: a Gymnasium env as an nsjax env (thesis section 4: the BipedalWalker
and the UR5 arm live in their own simulators, Box2D and PyBullet).

``HostEnv(spec)`` follows the contract of ``envs.base``: ``reset(key)`` and ``step(state,
action)`` are jit- and vmap-able JAX functions; the simulator runs on the host. Every call
crosses to the host through ONE ordered host callback per batched call:
``jax.custom_batching.custom_vmap`` hides the callback from ``vmap`` (whose own rule for an
unordered io_callback would loop over the lanes one by one, and refuses an ordered one), so any
number of ``vmap`` axes (seeds x envs) reach the host as one ``[M, ...]`` batch of lanes.
An ordered callback is never dropped, duplicated or reordered, as a stateful step needs
(``jax.pure_callback`` may be). The callback is ``jax.experimental.io_callback``'s own lowering
(``mlir.emit_python_callback`` with its ordered effect) without the ``device_put`` of every
argument that ``io_callback`` adds on each call (``_host_call``: 30 us against 450 us per call
on a loaded core; where this JAX lacks those internals, plain ``io_callback``).

How a JAX state names its host env (``HostHandle``, the state's ``pipeline_state``):

* ``reset(key)`` touches no host env: it draws the host seed from the key's data
  (``host_seed``) and returns the observation of a scratch env reset with that seed; the state
  holds ``env = -1`` (not bound yet), ``t = 0``.
* ``step`` binds a state with ``env = -1`` to a free host env (one is created when none is
  free) and resets that env with the state's seed first, so a reset state can be used as
  often as wanted (the rollout's auto-reset replaces every finished env by one reset state).
  Gymnasium envs are deterministic given the seed; the bound env's reset observation is
  checked against the state's.
* every host env remembers which episode (seed) and step ``t`` it is at; a state that does
  not match (stepped twice, or an old copy) is refused with a clear error, never stepped.
* an episode that ends (terminated, truncated by the env, or reaching the time limit set by
  ``envs.make``) frees its host env. Distinct lanes are distinct envs, so seeds never share
  an env.
* a state dropped in mid-episode is released by whoever drops it: ``release(state)`` (the
  env contract's, ``envs.base``) frees the envs a batched state binds, through one ordered
  io_callback after every step before it. The rollout releases its evaluation lanes (some
  restarted and are mid-episode when the scan ends), ``collect_windows`` every collection lane
  at the end of its pass, the trainer the old training states at ``start_policy`` and
  ``restart_envs``, the runner the last training states at the end of a run (whose
  ``simulator_counts()["live_at_end"]`` is then 0). A freed env is reset with the next
  binding's seed and reused (so an env's episode must depend on its seed alone, not on what
  the env ran before: a test holds the walker and the UR5 to it), and the pool never holds
  more envs than lanes were ever bound at once: (training + evaluation lanes) x seeds in a
  run (``HostPool.n_envs``; ``n_live`` counts the bound ones).
* releasing a state that is unbound, or whose episode already ended (its env perhaps bound
  again since), does nothing; stepping a released state is refused like any stale copy.
* ``park(state)`` marks a lane parked (``env = PARKED``): its steps touch no host env (same
  observation, reward 0, ``done`` 1). The rollout continues a finished evaluation episode from
  its parked start, so evaluation lanes are not stepped after their (first, counted) episode.
* ``repeat_first(state)`` (envs with ``deterministic_reset``, the UR5): evaluation lanes 1..
  become copies (``env = SHADOW``) that take, at every step, the results of the lane before
  them in the call's batch, i.e. of lane 0: the E identical deterministic episodes are
  stepped once.

Host envs may run in ``workers`` processes (forked from multiprocessing's fork server; each owns
a share of the envs; a batched step is split between them), so that both cores of a small CPU
step envs; ``workers="auto"`` (train.py's default) is one worker beside this process, which
steps a share too, where the CPU affinity holds a free core (``auto_workers``). A host env
that raises, or a worker that dies, ends the call with ``HostEnvError``
naming the env and the cause (JAX raises it as an ``XlaRuntimeError`` carrying that message;
``host_error`` reads it back, and ``train.py`` prints it on one line, exit code 5, the run's
last checkpoint kept for ``--resume``), never a hang.

Actions arrive in ``[-1, 1]^A`` and are mapped linearly to the env's Box bounds.
"""

from __future__ import annotations

import atexit
import dataclasses
import logging
import math
import multiprocessing as mp
import os
import signal
import tempfile
import traceback
from collections.abc import Callable
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

from envs.base import NSEnv, State

__all__ = [
    "GymSpec",
    "HostEnv",
    "HostEnvError",
    "HostHandle",
    "HostPool",
    "host_error",
    "auto_workers",
    "host_seed",
]

#: tests set this to N: each host env worker SIGKILLs itself when its N-th batch of steps
#: arrives (a real kill at a known point, as ``nsjax.driver.runner.KILL_AFTER_EVENT``)
KILL_WORKER_AT = "NSJAX_FAULT_KILL_WORKER_AT"


#: ``HostHandle.env`` of a parked lane (``HostEnv.park``): stepping it touches no host env
PARKED = -2
#: ``HostHandle.env`` of a lane that repeats the lane before it (``HostEnv.repeat_first``)
SHADOW = -3


class HostEnvError(RuntimeError):
    """A host env raised, a worker died, or a state did not match its host env."""


class _HostErrorsOnce(logging.Filter):
    """Drop JAX's log record of a ``HostEnvError`` raised in a host callback: JAX logs every
    callback failure with its traceback, then raises it as a runtime error that carries the
    same message, so a host env failure would be printed twice (``train.py`` prints one line)."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        return not isinstance(exc, HostEnvError)


logging.getLogger("jax._src.callback").addFilter(_HostErrorsOnce())


def host_error(e: BaseException) -> str | None:
    """``"HostEnvError: <first line of its message>"`` when ``e`` is a ``HostEnvError`` or the
    runtime error JAX raises for one raised in a host callback (which carries its message);
    else ``None``."""
    text = f"HostEnvError: {e}" if isinstance(e, HostEnvError) else str(e)
    at = text.find("HostEnvError: ")
    if at < 0:
        return None
    return text[at:].splitlines()[0].strip()


@dataclasses.dataclass(frozen=True)
class GymSpec:
    """How to build one host env and read what nsjax needs from it (picklable for workers).

    ``make``: a Gymnasium id (built with ``gymnasium.make(make, disable_env_checker=True,
    **kwargs)``, its ``TimeLimit`` removed: ``envs.make`` owns the time limit) or a top-level
    constructor ``make(**kwargs)``.
    ``behavior(env) -> [2]``: the planar behaviour of the env's current state (top-level
    function of the unwrapped env; ``None``: the first two observation components).
    ``success(info) -> bool``: whether a step's info says the goal was reached (``None``: the
    env has no goal); ``success_on_terminated``: the goal is the env's termination instead (a
    MountainCar's flag). A Dict observation of Boxes is flattened (Gymnasium's
    ``FlattenObservation``).
    """

    make: str | Callable[..., Any]
    behavior: Callable[[Any], Any] | None
    kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    success: Callable[[dict], bool] | None = None
    success_on_terminated: bool = False

    def build(self):
        import gymnasium as gym

        if isinstance(self.make, str):
            # without Gymnasium's PassiveEnvChecker, a wrapper less on every step: it changes
            # no number, and the env was made once with it (``envs.spec``'s probe) and has its
            # contract checked at the run's start (``envs.check``)
            env = gym.make(self.make, **{"disable_env_checker": True, **self.kwargs})
            while isinstance(env, gym.wrappers.TimeLimit):  # gym.make puts it outermost
                env = env.env
        else:
            env = self.make(**self.kwargs)
        if isinstance(env.observation_space, gym.spaces.Dict):
            env = gym.wrappers.FlattenObservation(env)
        return env

    def xy(self, env, obs) -> np.ndarray:
        """The behaviour ``[2]`` of ``env`` (its wrapper chain) after observation ``obs``."""
        if self.behavior is not None:
            return np.asarray(self.behavior(env.unwrapped), np.float32)
        return _first_two(np.asarray(obs, np.float32).reshape(1, -1))[0]


def _first_two(obs: np.ndarray) -> np.ndarray:
    """The default behaviour of observations ``[n, obs_dim]``: their first two components,
    zero-padded where ``obs_dim < 2`` -> ``[n, 2]`` float32."""
    out = np.zeros((obs.shape[0], 2), np.float32)
    k = min(2, obs.shape[1])
    out[:, :k] = obs[:, :k]
    return out


def host_seed(key_data: np.ndarray) -> int:
    """The host env seed of a JAX key's data (``uint32 [k]``): the words as one integer."""
    seed = 0
    for word in np.asarray(key_data, np.uint32).reshape(-1):
        seed = (seed << 32) | int(word)
    return seed


def _key_data(key: jax.Array) -> jax.Array:
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


# ------------------------------------------------------------------ host side (NumPy only) --


class _Envs:
    """Host envs of one process: ``run(index, seeds, actions)`` steps a batch of them (resetting
    with a seed first where one is given), creating envs on demand."""

    def __init__(self, spec: GymSpec):
        self.spec = spec
        self.envs: list[Any] = []

    def _get(self, i: int):
        while len(self.envs) <= i:
            env = self.spec.build()
            self.envs.append(env)
        return self.envs[i]

    def reset(self, i: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
        env = self._get(i)
        obs, _ = env.reset(seed=seed)
        return np.asarray(obs, np.float32).reshape(-1), self.spec.xy(env, obs)

    def run(self, index: list[int], seeds: dict[int, int], actions: np.ndarray) -> tuple:
        """One step of the envs ``index [n]`` with ``actions [n, act_dim]``; ``seeds``: job ->
        seed of a reset before its step. Returns ``(obs [n, obs_dim] float32 (flattened),
        reward [n] float32, terminated [n] bool, truncated [n] bool, success [n] bool, xy [n, 2]
        float32 or None (no ``behavior``: the observations' first two components,
        ``_first_two``), {job: reset observation [obs_dim]})``."""
        spec, n = self.spec, len(index)
        if n and max(index) >= len(self.envs):
            self._get(max(index))
        envs = [self.envs[i] for i in index]
        reset_obs: dict[int, np.ndarray] = {}
        if seeds:
            steps = []
            for p, (env, action) in enumerate(zip(envs, actions, strict=True)):
                if p in seeds:
                    first, _ = env.reset(seed=seeds[p])
                    reset_obs[p] = np.asarray(first, np.float32).reshape(-1)
                steps.append(env.step(action))
        else:
            steps = [env.step(action) for env, action in zip(envs, actions, strict=True)]
        obs, reward, term, trunc, infos = zip(*steps, strict=True)
        term, trunc = _flags(term), _flags(trunc)
        if spec.success_on_terminated:
            success = term.copy()
        elif spec.success is not None:
            success = np.array([bool(spec.success(info)) for info in infos], bool)
        else:
            success = np.zeros(n, bool)
        xy = None
        if spec.behavior is not None:
            xy = np.array([spec.xy(e, o) for e, o in zip(envs, obs, strict=True)], np.float32)
        return (
            np.array(obs, np.float32).reshape(n, -1),
            _rewards(reward),
            term,
            trunc,
            success,
            xy,
            reset_obs,
        )

    def close(self):
        for env in self.envs:
            env.close()
        self.envs = []


def _flags(flags: tuple) -> np.ndarray:
    """A step's ``terminated`` (or ``truncated``) flags of n envs as ``[n]`` bool, each
    ``bool(flag)``."""
    out = np.array(flags, bool)
    return out if out.shape == (len(flags),) else np.array([bool(f) for f in flags], bool)


def _rewards(rewards: tuple) -> np.ndarray:
    """A step's rewards of n envs as ``[n]`` float32, each ``float(reward)`` rounded once."""
    out = np.array(rewards, np.float64)
    if out.shape != (len(rewards),):  # (an env's reward as a 1-element array)
        out = np.array([float(r) for r in rewards], np.float64)
    return out.astype(np.float32)


def _worker_main(conn, spec: GymSpec) -> None:
    """A worker process: answer ``("run", (index, seeds, actions))`` / ``("close",)`` messages
    until closed."""
    envs = _Envs(spec)
    kill_at, n_batches = int(os.environ.get(KILL_WORKER_AT) or 0), 0
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            break
        if msg[0] == "close":
            break
        n_batches += 1
        if n_batches == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        try:
            result = ("ok", envs.run(*msg[1]))
        except BaseException as e:  # report, keep serving: the parent decides to stop
            result = ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}")
        try:
            conn.send(result)
        except (BrokenPipeError, OSError):
            break
    envs.close()


def _context():
    """Workers fork from multiprocessing's fork server (a fresh process that has imported this
    module once, with no JAX runtime started): safe where forking this multithreaded process is
    not, and without the seconds of import a spawned worker pays."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([__name__])
    return ctx


class _Worker:
    def __init__(self, spec: GymSpec, index: int, poll_s: float):
        ctx = _context()
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(
            target=_worker_main, args=(child, spec), daemon=True, name=f"nsjax-host-{index}"
        )
        self.proc.start()
        child.close()
        self.index, self.poll_s = index, poll_s

    def send(self, jobs) -> None:
        try:
            self.conn.send(("run", jobs))
        except (BrokenPipeError, OSError) as e:
            raise HostEnvError(self._dead(f"could not send to it ({e})")) from e

    def recv(self) -> list[tuple]:
        while not self.conn.poll(self.poll_s):
            if not self.proc.is_alive():
                raise HostEnvError(self._dead("it exited while stepping"))
        try:
            status, payload = self.conn.recv()
        except (EOFError, OSError) as e:
            raise HostEnvError(self._dead("its pipe closed")) from e
        if status == "error":
            raise HostEnvError(f"a host env in worker {self.index} raised: {payload}")
        return payload

    def _dead(self, how: str) -> str:
        code = self.proc.exitcode
        return (
            f"host env worker {self.index} (pid {self.proc.pid}) died: {how}, exit code {code}; "
            "the run cannot go on (rerun, or use workers=0 to step the envs in this process; "
            "from a script of your own, put its run under `if __name__ == '__main__':`, since "
            "multiprocessing's forkserver re-imports the main module in each worker)"
        )

    def close(self) -> None:
        try:
            self.conn.send(("close",))
        except (BrokenPipeError, OSError):
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
        self.conn.close()


def auto_workers() -> int:
    """``workers="auto"``: 1 (one worker process beside this one, each stepping half of the
    envs) when this process's CPU affinity (``os.sched_getaffinity``: ``taskset``, ``--pin``)
    holds more than one core, else 0. A sweep's processes are pinned to one core each, so
    they step their envs in process."""
    return 1 if len(os.sched_getaffinity(0)) > 1 else 0


#: ``HostPool.own_t`` of an env bound to no episode (free, or being stepped in the current
#: call): no state's step ``t`` (an int32) equals it
_UNBOUND = -(2**40)


class HostPool:
    """The host envs behind one ``HostEnv``: binds lanes to envs and steps them.

    ``workers = 0`` steps the envs in this process; ``workers = n`` in n processes (spawned on
    the first step), new envs going to the worker with the fewest; ``"auto"``:
    ``auto_workers()`` workers and this process too (it steps its share while the worker
    steps the rest), i.e. both cores of a 2-core machine, or in process on one core. Which
    process steps an env changes no number: an episode depends on its seed alone.

    The table of envs is NumPy arrays over the env handles (the bound episode's key and step;
    the worker and the index there that hold the env), so that a step's bookkeeping is a few
    array operations over the batch, not a loop over its lanes (issue 34: a cheap env's step
    costs a few microseconds).
    """

    def __init__(self, spec: GymSpec, workers: int | str = 0, poll_s: float = 0.5):
        share = workers == "auto"
        if share:
            workers = auto_workers()
        if not isinstance(workers, int) or workers < 0:
            raise ValueError(f"workers must be 0 or more, or 'auto', got {workers!r}")
        self.spec, self.n_workers, self.poll_s = spec, workers, poll_s
        self.scratch = _Envs(spec)  # resets for reset(key) and the spaces
        # this process's envs (worker index n_workers in ``where_w``), when it steps any
        self.local = _Envs(spec) if workers == 0 or share else None
        self.workers: list[_Worker] = []
        self.per_worker = [0] * (workers + (self.local is not None))
        # env handle -> the worker that holds it (n_workers: this process) and its index there
        self.where_w = np.zeros(0, np.int64)
        self.where_j = np.zeros(0, np.int64)
        # env handle -> the bound episode's reset key data (its name) and step (_UNBOUND: free,
        # or being stepped); the free envs (the others are bound or being stepped)
        self.own_key: np.ndarray | None = None  # [n_envs, k] uint32, once a step gave k
        self.own_t = np.zeros(0, np.int64)
        self.free: list[int] = []
        # free envs of this process that ``reset`` left at a seed, not stepped since: handle ->
        # (seed, reset observation), seed -> handle, handle -> behaviour
        self.fresh: dict[int, tuple[int, np.ndarray]] = {}
        self.fresh_seed: dict[int, int] = {}
        self.fresh_xy: dict[int, np.ndarray] = {}
        self.time_limit: int | None = None
        self.lanes_stepped = 0  # host env steps taken (parked lanes not counted)
        self.closed = False
        atexit.register(self.close)

    # spaces of a scratch env
    def spaces(self):
        env = self.scratch._get(0)
        return env.observation_space, env.action_space

    def reset(self, key_data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``key_data [M, k]`` -> observations ``[M, obs_dim]`` and behaviours ``[M, 2]`` of
        envs reset with the seeds of the keys (no env is bound). The reset is done on a free
        env of this process where one is idle (``fresh``: the lane that binds that seed takes
        it without a second reset), else on a scratch env."""
        obs, xy = [], []
        for k in key_data:
            seed = host_seed(k)
            h = self.fresh_seed.get(seed)
            if h is None:
                h = self._idle()
                if h is None:
                    o, x = self.scratch.reset(0, seed)
                else:
                    o, x = self.local.reset(int(self.where_j[h]), seed)
                    self.fresh[h], self.fresh_seed[seed], self.fresh_xy[h] = (seed, o), h, x
            else:  # that seed's reset is waiting on a free env
                o, x = self.fresh[h][1], self.fresh_xy[h]
            obs.append(o)
            xy.append(x)
        return np.stack(obs), np.stack(xy).astype(np.float32)

    def _idle(self) -> int | None:
        """A free env of this process that no ``reset`` holds (``None``: there is none)."""
        if self.local is None:
            return None
        for h in reversed(self.free):
            if self.where_w[h] == self.n_workers and h not in self.fresh:
                return h
        return None

    def _bind(self, seed: int) -> tuple[int, np.ndarray | None]:
        """An env for a lane starting episode ``seed``: ``(handle, reset observation)`` of the
        free env a ``reset`` left at that seed (no reset needed), else ``(handle, None)`` of
        another free env, or of a new one, to be reset with the seed."""
        h = self.fresh_seed.pop(seed, None)
        if h is not None:
            self.free.remove(h)
            self.fresh_xy.pop(h)
            return h, self.fresh.pop(h)[1]
        for at in range(len(self.free) - 1, -1, -1):  # a free env no reset holds, else any
            if self.free[at] not in self.fresh:
                return self.free.pop(at), None
        if self.free:
            h = self.free.pop()
            del self.fresh_seed[self.fresh.pop(h)[0]]
            self.fresh_xy.pop(h)
            return h, None
        h = len(self.own_t)
        w = int(np.argmin(self.per_worker))
        self.where_w = np.append(self.where_w, w)
        self.where_j = np.append(self.where_j, self.per_worker[w])
        self.per_worker[w] += 1
        self.own_t = np.append(self.own_t, _UNBOUND)
        self.own_key = np.concatenate(
            [self.own_key, np.zeros((1, self.own_key.shape[1]), np.uint32)]
        )
        return h, None

    def _start_workers(self) -> None:
        if self.closed:
            raise HostEnvError("this host env pool is closed")
        if self.n_workers and not self.workers:
            self.workers = [_Worker(self.spec, i, self.poll_s) for i in range(self.n_workers)]

    def _run_local(self, jobs: tuple) -> tuple:
        try:
            return self.local.run(*jobs)
        except Exception as e:
            raise HostEnvError(
                f"a host env raised: {type(e).__name__}: {e}\n{traceback.format_exc()}"
            ) from e

    def _owned(self, key_data, handles, ts) -> np.ndarray:
        """Whether each lane's ``(key, t)`` is the episode and step its env ``handles [n]``
        (any int) is bound at -> ``[n]`` bool (False for a handle that names no env)."""
        ok = (handles >= 0) & (handles < len(self.own_t))
        if not ok.any():
            return ok
        h = np.where(ok, handles, 0)
        return ok & (self.own_t[h] == ts) & (self.own_key[h] == key_data).all(axis=1)

    def step(self, key_data, env, t, obs, action):
        """One step of M lanes: ``key_data [M, k]`` (the episode's reset key), ``env [M]``
        (bound handle or -1), ``t [M]`` (steps taken in the episode), ``obs [M, obs_dim]`` (the
        state's observation, checked on binding), ``action [M, act_dim]`` (already in the env's
        bounds). Returns ``(obs, reward, done, xy, success, env, t)`` arrays of M lanes."""
        self._start_workers()
        key_data = np.asarray(key_data, np.uint32)
        if self.own_key is None:
            self.own_key = np.zeros((len(self.own_t), key_data.shape[1]), np.uint32)
        ts, action = np.asarray(t, np.int64), np.asarray(action)
        out = self._step_bound(key_data, np.asarray(env, np.int32), ts, action)
        if out is not None:
            return out
        handles = np.array(env, np.int64)  # updated where a lane binds an env
        live, resets, checks = self._bind_lanes(key_data, handles, ts)
        results = self._step_jobs(handles, live, resets, action)
        return self._collect(handles, ts, obs, live, results, resets, checks)

    def _step_bound(self, key_data, env, ts, action) -> tuple | None:
        """``step`` in its common case, in a few array operations: every lane's state is that of
        the env of this process it is bound to (none to bind, park or copy, no worker); else
        ``None`` (``step``'s general path then steps, or names the lane that is wrong).
        ``env [M]`` int32."""
        own_t, m = self.own_t, len(env)
        if self.n_workers or not m:
            return None
        at = env.view(np.uint32)  # a negative handle (unbound, parked, a copy): out of range
        try:
            if (
                own_t.take(at).tobytes() != ts.tobytes()
                or self.own_key.take(at, axis=0).tobytes() != key_data.tobytes()
            ):
                return None
        except IndexError:  # a lane to bind, park or copy, or a handle that names no env
            return None
        handles = env.tolist()
        if len(set(handles)) < m:  # two lanes of one env: the general path names the second
            return None
        own_t.put(at, _UNBOUND)  # busy until stepped
        self.lanes_stepped += m
        obs, reward, term, trunc, success, xy, _ = self._run_local(
            (self.where_j.take(at).tolist(), {}, action)
        )
        done = term | trunc
        ended, t_next = done, ts + 1
        if self.time_limit is not None:
            ended = done | (t_next >= self.time_limit)
        own_t.put(at, t_next)
        if np.count_nonzero(ended):  # freed in lane order, as the general path frees them
            own_t[env[ended]] = _UNBOUND
            self.free.extend(env[ended].tolist())
        xy = _first_two(obs) if xy is None else xy
        f32 = np.float32
        return obs, reward, done.astype(f32), xy, success.astype(f32), env, t_next.astype(np.int32)

    def _bind_lanes(self, key_data, handles, ts) -> tuple:
        """``step``'s first part: the lanes checked, each lane to step bound to its env
        (``handles`` updated in place, its env marked busy) -> ``(live, resets, checks)``: the
        lanes stepped on a host env (in lane order), lane -> seed of the reset before its step,
        lane -> (seed, reset obs) of an env bound reset."""
        m = len(handles)
        parked, shadow = handles == PARKED, handles == SHADOW
        if m and shadow[0]:
            raise HostEnvError("lane 0 repeats a lane (repeat_first) but none is before it")
        unbound = (handles < 0) & ~parked & ~shadow
        bound = handles >= 0
        bad_t = unbound & (ts != 0)
        stale = bound & ~self._owned(key_data, handles, ts)
        at = np.flatnonzero(bound)
        _, first = np.unique(handles[at], return_index=True)
        again = np.ones(len(at), bool)  # a lane whose env an earlier lane of the call steps
        again[first] = False
        stale[at[again]] = True
        if bad_t.any() or stale.any():
            i = int(np.argmax(bad_t | stale))
            if bad_t[i]:
                raise HostEnvError(f"lane {i}: an unbound host env state must have t = 0")
            raise HostEnvError(
                f"lane {i}: the state of host env {handles[i]} (episode seed "
                f"{host_seed(key_data[i])}, step {ts[i]})"
                " does not match the env: a host env state can be stepped once, and not"
                " after its episode ended (reset it; the rollout does)"
            )
        resets: dict[int, int] = {}  # lane -> seed of the reset before its step
        checks: dict[int, tuple] = {}  # lane -> (seed, reset obs) of an env bound reset
        for i in np.flatnonzero(unbound).tolist():
            seed = host_seed(key_data[i])
            h, reset_obs = self._bind(seed)
            handles[i] = h
            self.own_key[h] = key_data[i]
            if reset_obs is None:
                resets[i] = seed
            else:  # reset already (a ``reset`` of this seed on this env)
                checks[i] = (seed, reset_obs)
        live = np.flatnonzero(bound | unbound)
        self.own_t[handles[live]] = _UNBOUND  # busy until stepped
        self.lanes_stepped += len(live)
        return live, resets, checks

    def _step_jobs(self, handles, live, resets, action) -> list[tuple]:
        """The live lanes stepped, each process its envs' share (the workers' while this
        process steps its own) -> ``[(lanes, result of _Envs.run)]``."""
        h = handles[live]
        w_of, j_of = self.where_w[h], self.where_j[h]
        jobs = {}
        for w in np.unique(w_of).tolist():
            lanes, index = live[w_of == w], j_of[w_of == w]
            seeds = {p: resets[i] for p, i in enumerate(lanes.tolist()) if i in resets}
            jobs[w] = (lanes, (index.tolist(), seeds, action[lanes]))
        remote = [(w, job) for w, job in jobs.items() if w < self.n_workers]
        for w, (_, job) in remote:  # the workers step while this process steps its share
            self.workers[w].send(job)
        results = []
        try:
            if self.n_workers in jobs:
                lanes, job = jobs[self.n_workers]
                results.append((lanes, self._run_local(job)))
        finally:  # (on a local error, the workers' answers are still read: none is left over)
            for w, (lanes, _) in remote:
                results.append((lanes, self.workers[w].recv()))
        return results

    def _collect(self, handles, ts, obs, live, results, resets, checks) -> tuple:
        """``step``'s outputs from the lanes' results; a reset checked against the first with
        its seed; an env whose episode ended goes back to the free list."""
        m, obs = len(handles), np.asarray(obs)
        out_obs = np.array(obs, np.float32)  # a parked lane keeps its observation
        reward, done = np.zeros(m, np.float32), np.zeros(m, np.float32)
        xy, success = np.zeros((m, 2), np.float32), np.zeros(m, np.float32)
        done[handles == PARKED] = 1.0
        first_obs = {i: c[1] for i, c in checks.items()}  # lane -> its reset's observation
        for lanes, (r_obs, r_reward, term, trunc, r_success, r_xy, reset_obs) in results:
            out_obs[lanes], reward[lanes] = r_obs, r_reward
            done[lanes], success[lanes] = term | trunc, r_success
            xy[lanes] = _first_two(r_obs) if r_xy is None else r_xy
            for p, o in reset_obs.items():
                first_obs[int(lanes[p])] = o
        for i in sorted(first_obs):
            if not np.array_equal(first_obs[i], obs[i]):
                seed = checks[i][0] if i in checks else resets[i]
                raise HostEnvError(
                    f"host env reset(seed={seed}) gave another observation than the first "
                    "reset with that seed: the adapter needs envs whose reset depends on the "
                    "seed alone"
                )
        shadow = np.flatnonzero(handles == SHADOW)
        if len(shadow):  # a copy repeats the lane before it (its source): the last non-copy
            source = np.maximum.accumulate(np.where(handles == SHADOW, 0, np.arange(m)))[shadow]
            out_obs[shadow], reward[shadow] = out_obs[source], reward[source]
            done[shadow], xy[shadow], success[shadow] = done[source], xy[source], success[source]
        h, t_next = handles[live], ts[live] + 1
        ended = done[live] > 0
        if self.time_limit is not None:
            ended |= t_next >= self.time_limit
        self.own_t[h] = np.where(ended, _UNBOUND, t_next)
        self.free.extend(h[ended].tolist())
        t_out = (ts + 1).astype(np.int32)
        return out_obs, reward, done, xy, success, handles.astype(np.int32), t_out

    def release(self, key_data, env, t) -> tuple[np.ndarray]:
        """Free the host envs of M dropped states: ``key_data [M, k]``, ``env [M]``, ``t [M]``
        as in ``step``. A lane whose env is still at that episode and step is freed (its env
        goes back to the free list, to be reset and reused by a later binding); an unbound
        lane, or one whose episode already ended (its env freed, maybe bound again since), is
        left alone. Returns ``released [M]`` int32 (1 where an env was freed)."""
        out = np.zeros(len(env), np.int32)
        if self.own_key is None:  # never stepped: nothing is bound
            return (out,)
        key_data = np.asarray(key_data, np.uint32)
        handles, ts = np.asarray(env, np.int64), np.asarray(t, np.int64)
        for i in np.flatnonzero(self._owned(key_data, handles, ts)).tolist():
            h = int(handles[i])
            if self.own_t[h] != _UNBOUND:  # (not freed by an earlier lane of this call)
                self.own_t[h] = _UNBOUND
                self.free.append(h)
                out[i] = 1
        return (out,)

    def n_envs(self) -> int:
        """Host envs created so far (bound or free): the most that were ever bound at once."""
        return len(self.own_t)

    def n_live(self) -> int:
        """Host envs bound to a state now."""
        return len(self.own_t) - len(self.free)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for w in self.workers:
            w.close()
        self.workers = []
        for e in (self.local, self.scratch):
            if e is not None:
                e.close()


# ---------------------------------------------------------------------- JAX side ------------


@flax.struct.dataclass
class HostHandle:
    """A host env state's name for its host env (``State.pipeline_state``)."""

    key: jax.Array  # [k] uint32 data of the reset key (the episode's host seed)
    env: jax.Array  # [] int32 bound host env, -1 before the first step
    t: jax.Array  # [] int32 steps taken in this episode
    xy: jax.Array  # [2] float32 behaviour after the last step (or the reset)


def _make_host_call():
    """The primitive behind ``_host_call``, or ``None`` where this JAX lacks the internals it
    needs (then ``io_callback`` is used). It is ``io_callback(..., ordered=True)`` lowered the
    same way (``emit_python_callback`` threading io_callback's ordered-effect token, the same op
    sharding), except that the callback gets the NumPy arrays the runtime hands over: no
    ``device_put`` of the arguments into JAX arrays and back on every call."""
    try:
        from jax._src import callback as jax_callback
        from jax.extend.core import Primitive
        from jax.interpreters import mlir

        effect = jax_callback._OrderedIOEffect
        op_sharding = jax_callback._callback_op_sharding
        token_set, emit = mlir.TokenSet, mlir.emit_python_callback
    except (ImportError, AttributeError):
        return None

    prim = Primitive("nsjax_host_call")
    prim.multiple_results = True

    def abstract(*avals, fn, shapes):
        return [jax.core.ShapedArray(s.shape, s.dtype) for s in shapes], {effect}

    def impl(*args, fn, shapes):  # outside jit: call the host function directly
        outs = fn(*(np.asarray(a) for a in args))
        return [jnp.asarray(np.asarray(o, s.dtype)) for o, s in zip(outs, shapes, strict=True)]

    def lower(ctx, *args, fn, shapes):
        token = ctx.tokens_in.get(effect)
        sharding = op_sharding(ctx.module_context.axis_context, None, ctx.avals_out)
        result, token, _ = emit(
            ctx,
            fn,
            token,
            list(args),
            ctx.avals_in,
            ctx.avals_out,
            has_side_effect=True,
            returns_token=True,
            sharding=sharding,
        )
        ctx.set_tokens_out(ctx.tokens_in.update_tokens(token_set({effect: token})))
        return result

    prim.def_effectful_abstract_eval(abstract)
    prim.def_impl(impl)
    mlir.register_lowering(prim, lower)
    return prim


_HOST_CALL = _make_host_call()


def _host_call(fn: Callable, shapes: tuple, *args: jax.Array) -> tuple[jax.Array, ...]:
    """``io_callback(fn, shapes, *args, ordered=True)``, without its per-call ``device_put``
    (``_make_host_call``); ``fn`` gets NumPy arrays and returns one array per shape."""
    if _HOST_CALL is None:
        return io_callback(fn, shapes, *args, ordered=True)
    return tuple(_HOST_CALL.bind(*args, fn=fn, shapes=tuple(shapes)))


def _batched_callback(fn: Callable, lane_in: tuple[int, ...], lane_out: tuple) -> Callable:
    """A JAX function of per-lane arrays (``lane_in[i]`` = trailing dims of arg i) that, under
    any number of ``vmap`` axes, calls ``fn`` ONCE with all lanes flattened to ``[M, ...]``
    through an ordered io_callback. ``lane_out``: per-lane ``ShapeDtypeStruct`` of each output."""

    def host(*args):
        lead = args[0].shape[: args[0].ndim - lane_in[0]]
        m = math.prod(lead)
        flat = [  # copies: the runtime's buffers are not the host function's to keep
            np.array(a).reshape((m,) + a.shape[a.ndim - n :])
            for a, n in zip(args, lane_in, strict=True)
        ]
        outs = fn(*flat)
        return tuple(
            np.asarray(o, s.dtype).reshape(lead + s.shape)
            for o, s in zip(outs, lane_out, strict=True)
        )

    @jax.custom_batching.custom_vmap
    def call(*args):
        lead = args[0].shape[: args[0].ndim - lane_in[0]]
        shapes = tuple(jax.ShapeDtypeStruct(lead + s.shape, s.dtype) for s in lane_out)
        return _host_call(host, shapes, *args)

    @call.def_vmap
    def _rule(axis_size, in_batched, *args):
        args = [
            a if b else jnp.broadcast_to(a, (axis_size,) + a.shape)
            for a, b in zip(args, in_batched, strict=True)
        ]
        return call(*args), tuple(True for _ in lane_out)

    return call


class HostEnv(NSEnv):
    """A Gymnasium env (``GymSpec``) as an nsjax env; see the module docstring.

    Observation ``[obs_dim]`` float32 (the env's, cast), action ``[act_dim]`` in ``[-1, 1]``.
    ``workers``: processes stepping the host envs (0: this process; ``"auto"``: ``HostPool``).
    Metrics: ``{'success'}``
    when ``has_success``.
    """

    #: every lane binds one of the pool's simulators
    binds_simulators = True

    def __init__(self, spec: GymSpec, workers: int | str = 0):
        self.spec = spec
        self.pool = HostPool(spec, workers)
        obs_space, act_space = self.pool.spaces()
        self._obs_size = int(np.prod(obs_space.shape))
        self._act_size = int(np.prod(act_space.shape))
        self._low = np.asarray(act_space.low, np.float32).reshape(-1)
        self._high = np.asarray(act_space.high, np.float32).reshape(-1)
        self._unit = bool(np.all(self._low == -1.0) and np.all(self._high == 1.0))
        k = np.asarray(jax.random.key_data(jax.random.key(0))).shape[-1]
        f32, i32 = jnp.float32, jnp.int32
        obs = jax.ShapeDtypeStruct((self._obs_size,), f32)
        scalar = lambda d: jax.ShapeDtypeStruct((), d)
        two = jax.ShapeDtypeStruct((2,), f32)
        self._reset_call = _batched_callback(self.pool.reset, (1,), (obs, two))
        self._step_call = _batched_callback(
            self._host_step,
            (1, 0, 0, 1, 1),
            (obs, scalar(f32), scalar(f32), two, scalar(f32), scalar(i32), scalar(i32)),
        )
        self._release_call = _batched_callback(self.pool.release, (1, 0, 0), (scalar(i32),))
        self._key_words = k

    def _host_step(self, key, env, t, obs, action):
        if not self._unit:
            action = self._low + (action + 1.0) * 0.5 * (self._high - self._low)
        return self.pool.step(key, env, t, obs, action)

    def set_time_limit(self, steps: int) -> None:
        """Free a host env once its episode reaches ``steps`` (``envs.make`` calls this with
        the EpisodeWrapper's limit, which truncates the episode on the JAX side)."""
        self.pool.time_limit = int(steps)

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._act_size

    @property
    def backend(self) -> str:
        return "host"

    def _metrics(self, success: jax.Array) -> dict[str, jax.Array]:
        return {"success": success} if self.has_success else {}

    def reset(self, rng: jax.Array) -> State:
        key = _key_data(rng).astype(jnp.uint32)
        obs, xy = self._reset_call(key)
        zero = jnp.zeros((), jnp.float32)
        handle = HostHandle(key=key, env=jnp.int32(-1), t=jnp.int32(0), xy=xy)
        return State(
            pipeline_state=handle,
            obs=obs,
            reward=zero,
            done=zero,
            metrics=self._metrics(zero),
        )

    def step(self, state: State, action: jax.Array) -> State:
        h = state.pipeline_state
        obs, reward, done, xy, success, env, t = self._step_call(
            h.key, h.env, h.t, state.obs, action.astype(jnp.float32)
        )
        xy = jnp.where(h.env == PARKED, h.xy, xy)  # (a copy's xy is its source's)
        return state.replace(
            pipeline_state=HostHandle(key=h.key, env=env, t=t, xy=xy),
            obs=obs,
            reward=reward,
            done=done,
            metrics=self._metrics(success),
        )

    def behavior(self, state: State) -> jax.Array:
        return state.pipeline_state.xy

    def park(self, state: State) -> State:
        """``state`` (any batch shape) as a parked lane: a step of it touches no host env and
        gives the same observation and behaviour, reward 0 and ``done`` 1 (so an auto-reset to
        it stays parked). The rollout continues a finished evaluation lane from it."""
        h = state.pipeline_state
        return state.replace(pipeline_state=h.replace(env=jnp.full_like(h.env, PARKED)))

    def repeat_first(self, state: State) -> State:
        """The evaluation start ``state [E]`` of an env with ``deterministic_reset`` (every
        reset the same start, a deterministic simulator): lanes 1.. become copies, each step
        giving them the results of the lane before it (in the flattened batch of a call:
        lane 0, whose episode they repeat), so one host env steps the E identical episodes.
        Other envs: ``state`` as is."""
        if not self.deterministic_reset:
            return state
        h = state.pipeline_state
        env = jnp.where(jnp.arange(h.env.shape[0]) > 0, SHADOW, h.env)
        return state.replace(pipeline_state=h.replace(env=env))

    def release(self, state: State) -> None:
        """Free the host envs bound by ``state`` (any batch shape: ``[...]`` lanes), which the
        caller drops: one ordered host callback, after every step before it. Lanes that are
        unbound or whose episode ended are left alone (``HostPool.release``)."""
        h = state.pipeline_state
        self._release_call(h.key, h.env, h.t)

    def simulator_counts(self) -> dict[str, int]:
        """The pool's simulators: created by this process (the most ever bound at once) and
        still bound."""
        return {"created": self.pool.n_envs(), "live_at_end": self.pool.n_live()}

    def close(self) -> None:
        """Stop the workers and close the host envs."""
        self.pool.close()

    def episode_frames(self, act: Callable[[np.ndarray], Any], seed: int, length: int):
        """RGB frames ``[H, W, 3]`` of one episode of ``act(obs [obs_dim]) -> action
        [act_dim]`` (in ``[-1, 1]``) from the reset of ``seed``, at most ``length`` steps, drawn
        by the env's own ``render_mode="rgb_array"``; None where the env cannot render."""
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame's renderers need no screen
        os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
        os.environ.setdefault("XDG_RUNTIME_DIR", tempfile.gettempdir())  # (SDL asks for one)
        spec = dataclasses.replace(
            self.spec, kwargs={**self.spec.kwargs, "render_mode": "rgb_array"}
        )
        try:
            env = spec.build()
            obs, _ = env.reset(seed=seed)
            frames = [env.render()]
        except Exception:  # no render_mode, no pygame, no OpenGL: no frames
            return None
        try:
            if frames[0] is None:
                return None
            for _ in range(length):
                a = np.clip(np.asarray(act(np.asarray(obs, np.float32)), np.float32), -1.0, 1.0)
                if not self._unit:
                    a = self._low + (a + 1.0) * 0.5 * (self._high - self._low)
                obs, _, term, trunc, _ = env.step(a)
                frames.append(env.render())
                if term or trunc:
                    break
            return frames
        finally:
            env.close()
