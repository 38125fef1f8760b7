"""The chunk loop of a run: compile, run the chunks, write metrics, checkpoint, resume, and
write the run directory at the end (thesis Algorithm 3 over the policies of a run).

``run(cfg, env, run_path, ...)`` is what ``train.py`` calls; it returns the summary that it
also writes to ``summary.json``. A run is a fixed ``schedule(cfg)`` of events: the chunks of
``cfg.chunk`` iterations of each policy (one compiled ``jit(vmap(run_chunk))`` call each), the
start of each later policy (``Trainer.start_policy``) and the end of each policy (its actors
kept; with an archive, its AE trained and added: ``Trainer.end_policy``). The events are pure
functions of the state and of keys derived from the config's seed, so a run that continues from
a checkpoint taken between two events computes exactly what the uninterrupted run computes.

A checkpoint (``nsjax.driver.checkpoint``) is taken after the first chunk that ends at least
``checkpoint_every`` iterations after the previous one, and at the end of every policy. It holds
the seeds' ``TrainState`` and the host-side ``record`` of the run so far (trajectories,
metrics, snapshot and policy actors). ``resume=True`` loads the newest checkpoint that is whole,
cuts ``metrics.jsonl`` back to the iterations it covers, and goes on.

A loss that is not finite stops the run (``Diverged``) before anything of that chunk is
checkpointed: the last good checkpoint is kept, the rows of the bad chunk are written so that
``metrics.jsonl`` shows where it went wrong.

Host envs (walker, ur5, ``--backend native``) keep their simulators' state outside JAX: a
resumed run restarts their training episodes at the checkpoint (fresh starts drawn from the
iteration's key), so it trains on, but its numbers differ from an uninterrupted run's. At the
end of a run its last training states are released (``envs.base.release``), so summary.json's
``host_envs.live_at_end`` counts the simulators of states dropped without a release: 0.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from envs.hooks import binds_simulators, release, simulator_counts
from nsjax import config as config_lib
from nsjax import keys as keys_lib
from nsjax.config import RunConfig
from nsjax.driver import checkpoint, provenance, rundir, selection
from nsjax.driver import devices as devices_lib
from nsjax.driver.summary import PolicyInfo, SeedSummary, Summary
from nsjax.keys import seed_keys
from nsjax.novelty.chosen import NONE, Chosen
from nsjax.trainer import best_of_policies, make_train


class Event(NamedTuple):
    """One step of a run's schedule."""

    kind: str  # "start" (a later policy begins), "chunk" (n iterations), "end" (a policy ends)
    policy: int
    n: int  # iterations of a chunk (0 otherwise)


def schedule(cfg: RunConfig) -> list[Event]:
    """The events of a run, in order: per policy its start (policies 1..), its chunks, its end."""
    sizes = [cfg.chunk] * (cfg.iterations // cfg.chunk)
    if cfg.iterations % cfg.chunk:
        sizes.append(cfg.iterations % cfg.chunk)
    out = []
    for p in range(cfg.policies):
        if p > 0:
            out.append(Event("start", p, 0))
        out.extend(Event("chunk", p, n) for n in sizes)
        out.append(Event("end", p, 0))
    return out


class Diverged(RuntimeError):
    """A loss became NaN or infinite; the message says where and what was kept."""


@dataclasses.dataclass
class Progress:
    """What the loop reports after each chunk (for a progress bar or a log line)."""

    iteration: int  # iterations done, over the whole run
    total: int
    policy: int
    status: dict[str, str]


def _is_key(x: Any) -> bool:
    """A typed PRNG key array (``jax.random.key``), which NumPy cannot hold."""
    return isinstance(x, jax.Array) and jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _flat(tree: Any) -> dict[str, np.ndarray]:
    """The leaves of ``tree`` as NumPy arrays by index; a typed key as its ``key_data``."""
    return {
        f"{i:04d}": np.asarray(jax.random.key_data(x) if _is_key(x) else x)
        for i, x in enumerate(jax.tree.leaves(tree))
    }


def _unflat(flat: dict[str, np.ndarray], like: Any) -> Any:
    """``_flat``'s inverse on the structure of ``like`` (typed keys rewrapped with its impl)."""
    leaves, treedef = jax.tree.flatten(like)
    out = []
    for i, x in enumerate(leaves):
        a = flat[f"{i:04d}"]
        out.append(jax.random.wrap_key_data(a, impl=jax.random.key_impl(x)) if _is_key(x) else a)
    return jax.tree.unflatten(treedef, out)


def _spec(tree: Any) -> dict[str, Any]:
    def one(x):
        x = jax.random.key_data(x) if _is_key(x) else x
        return jax.ShapeDtypeStruct(np.shape(x), x.dtype)

    return {f"{i:04d}": one(x) for i, x in enumerate(jax.tree.leaves(tree))}


#: tests set this to an event index: the process SIGKILLs itself after that event (nothing
#: flushed, nothing cleaned up: a real kill at a known point)
KILL_AFTER_EVENT = "NSJAX_FAULT_KILL_AFTER_EVENT"


def _fault_injection(k: int) -> None:
    if os.environ.get(KILL_AFTER_EVENT) == str(k):
        os.kill(os.getpid(), signal.SIGKILL)


def _assign(dst: Any, index: Any, src: Any) -> None:
    """``dst[index] = src`` leaf by leaf (NumPy trees of the same structure)."""
    for d, a in zip(jax.tree.leaves(dst), jax.tree.leaves(src), strict=True):
        d[index] = a


@dataclasses.dataclass
class RunRecord:
    """The host-side record of a run so far, in fixed-shape NumPy arrays (checkpointed as is)."""

    traj: dict[str, np.ndarray]  # eval_xy [S, total, L, 2], eval_len [S, total], rollout_final_xy
    metrics: dict[str, np.ndarray]  # name -> [S, total]
    snapshots: Any  # the intermediate actors, leaves [S, n_snapshots, ...]
    recent: Any  # the running policy's last n_actors actors, leaves [S, n_actors, ...]
    policies: Any  # each finished policy's last evaluated actor, leaves [S, n_policies, ...]
    bests: Any  # each policy's BestPolicy, leaves [n_policies, S, ...]
    # each policy's fastest and last goal-reaching evaluated actor (the models the thesis's
    # code saved beside the final and best ones), leaves [S, n_policies, 2, ...]; their
    # iterations are traj["goal_iteration"] [S, n_policies, 2] (-1: never)
    goal: Any
    meta: dict  # events_done, iteration, run_seconds, policy_info, checkpoint bookkeeping

    def arrays(self, state: Any) -> dict[str, dict[str, np.ndarray]]:
        """What a checkpoint holds: the (fetched) train ``state`` and this record."""
        return {
            "state": _flat(state),
            "record": dict(self.traj),
            "metrics": self.metrics,
            "snapshots": _flat(self.snapshots),
            "recent": _flat(self.recent),
            "policies": _flat(self.policies),
            "bests": _flat(self.bests),
            "goal": _flat(self.goal),
        }

    def spec(self, state: Any) -> dict[str, Any]:
        """``arrays``'s shapes and dtypes (what ``checkpoint.load`` reads into)."""
        flat = self.arrays(state)
        return {k: v if k in ("record", "metrics") else _spec(v) for k, v in flat.items()}

    def restored(self, got: dict[str, Any], meta: dict) -> RunRecord:
        """This record with a checkpoint's arrays ``got`` and ``meta``."""
        return RunRecord(
            traj=got["record"],
            metrics=got["metrics"],
            snapshots=_unflat(got["snapshots"], self.snapshots),
            recent=_unflat(got["recent"], self.recent),
            policies=_unflat(got["policies"], self.policies),
            bests=_unflat(got["bests"], self.bests),
            goal=_unflat(got["goal"], self.goal),
            meta=meta,
        )


def _keep_goal_models(rec: RunRecord, p: int, iteration: int, info: Any, j: int) -> None:
    """Record iteration ``iteration`` (row ``j`` of a chunk's ``info``) of policy ``p`` as its
    fastest goal-reaching model (a shorter goal-reaching evaluation episode than any before,
    the goal ending it) and its last one, for each seed whose evaluation reached the goal."""
    success = info.metrics["eval_success"][:, j]
    its, lengths = rec.traj["goal_iteration"], rec.traj["eval_len"]
    for s in np.flatnonzero(success > 0):
        actor = jax.tree.map(lambda a, s=s: a[s, j], info.actor)
        fastest = its[s, p, 0]
        if fastest < 0 or info.eval_len[s, j] < lengths[s, fastest]:
            _assign(rec.goal, (s, p, 0), actor)
            its[s, p, 0] = iteration
        _assign(rec.goal, (s, p, 1), actor)
        its[s, p, 1] = iteration


def _is_loss(name: str) -> bool:
    return name.endswith("_loss") or name in ("loss", "entropy", "approx_kl")


class Compiled(NamedTuple):
    """A run's compiled functions (``_compile``) and the initial state they were lowered at."""

    state: Any  # the seeds' initial TrainState, placed
    chunks: dict[int, Any]  # n -> jit(vmap(run_chunk)) of n iterations
    info_shape: Any  # the StepInfo [S, n, ...] shapes of a chunk
    start: Any  # jit(vmap(start_policy)), several policies only
    end: Any  # jit(vmap(end_policy)), when a novelty term has end-of-policy work
    restart: Any  # jit(vmap(restart_envs)), a resumed host-env run only
    actor_spec: Any  # NumPy zeros of the seeds' actor parameters [S, ...]
    seconds: float  # the time it took


def _compile(cfg, trainer, events, place, init_keys, run_keys, restarts: bool) -> Compiled:
    """Compile every function of the run's ``events`` once, ahead of time."""
    vmap = jax.vmap
    t0 = time.perf_counter()
    init_fn = jax.jit(place.wrap(vmap(trainer.init)))
    state = init_fn(init_keys)
    chunk_fns, info_shape = {}, None
    for n in sorted({e.n for e in events if e.kind == "chunk"}):
        f = jax.jit(place.wrap(lambda s, k, n=n: vmap(trainer.run_chunk, (0, 0, None))(s, k, n)))
        lowered = f.lower(state, run_keys)
        info_shape = info_shape or lowered.out_info[1]
        chunk_fns[n] = lowered.compile()
    n_actors = config_lib.archive_actors(cfg)
    actor_spec = jax.tree.map(
        lambda x: np.zeros((cfg.seeds,) + x.shape[1:], x.dtype), place.fetch(state.params.actor)
    )
    start_fn = end_fn = restart_fn = None
    if cfg.policies > 1:  # the between-policy functions
        actors = place.put(jax.tree.map(lambda x: np.repeat(x[:, None], n_actors, 1), actor_spec))
        start_fn = jax.jit(place.wrap(vmap(trainer.start_policy))).lower(state, init_keys)
        start_fn = start_fn.compile()
        if trainer.ends_policy:
            end_fn = jax.jit(place.wrap(vmap(trainer.end_policy)))
            end_fn = end_fn.lower(state, actors, run_keys).compile()
    if restarts:
        restart_fn = jax.jit(place.wrap(vmap(trainer.restart_envs)))
    return Compiled(
        state=state,
        chunks=chunk_fns,
        info_shape=info_shape,
        start=start_fn,
        end=end_fn,
        restart=restart_fn,
        actor_spec=actor_spec,
        seconds=time.perf_counter() - t0,
    )


def _stack(actor_spec: Any, k: int) -> Any:
    """Zeros for ``k`` actors per seed: leaves ``[S, k, ...]``."""
    return jax.tree.map(lambda x: np.zeros((x.shape[0], k) + x.shape[1:], x.dtype), actor_spec)


def _new_record(cfg, info_shape, actor_spec, best_spec, n_snapshots: int) -> RunRecord:
    """The empty record of a run (fixed shapes: checkpointed as is)."""
    seeds, total, n_pol = cfg.seeds, config_lib.total_iterations(cfg), cfg.policies
    ep_len = info_shape.eval_xy.shape[2]
    return RunRecord(
        traj={
            "eval_xy": np.zeros((seeds, total, ep_len, 2), np.float32),
            "eval_len": np.zeros((seeds, total), np.int32),
            "rollout_final_xy": np.zeros(
                (seeds, total) + info_shape.rollout_final_xy.shape[2:], np.float32
            ),
            "goal_iteration": np.full((seeds, n_pol, 2), -1, np.int32),
        },
        metrics={k: np.full((seeds, total), np.nan) for k in info_shape.metrics},
        snapshots=_stack(actor_spec, n_snapshots),
        recent=_stack(actor_spec, config_lib.archive_actors(cfg)),
        policies=_stack(actor_spec, n_pol),
        bests=jax.tree.map(lambda x: np.zeros((n_pol,) + x.shape, x.dtype), best_spec),
        goal=jax.tree.map(lambda x: np.zeros((seeds, n_pol, 2) + x.shape[1:], x.dtype), actor_spec),
        meta={
            "events_done": 0,
            "iteration": 0,
            "run_seconds": 0.0,
            "policy_info": [],
            "last_checkpoint_iteration": 0,
            "n_snapshots_done": 0,
        },
    )


@dataclasses.dataclass
class _Hooks:
    """The callbacks of ``run`` (see its docstring)."""

    kick: Any
    report: Any
    phase: Any


@dataclasses.dataclass
class _Loop:
    """A run's chunk loop on the host: the placed state, the record so far, and one method per
    kind of event (``start``, ``chunk``, ``end``)."""

    cfg: RunConfig
    env: Any
    run_path: Path
    trainer: Any
    place: Any
    fns: Compiled
    rec: RunRecord
    state: Any
    events: list[Event]
    snap_iters: list[int]
    init_keys_h: Any  # [S] on the host: folded with each later policy (its start)
    run_keys_h: Any  # [S] on the host: folded with each later policy, each end, each restart
    run_keys: Any  # [S], placed as the seeds are: policy 0's
    hooks: _Hooks
    writer: Any
    writer_proc: bool
    checkpoint_every: int
    keep_checkpoints: int
    policy_keys: dict[int, Any] = dataclasses.field(default_factory=dict)

    @property
    def meta(self) -> dict:
        return self.rec.meta  # updated in place as the run goes on

    def fold(self, keys_h: Any, i: int) -> Any:
        """``[S]`` keys folded with ``i``, placed as the seeds are."""
        return self.place.put(jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys_h, i))

    def save_checkpoint(self) -> None:
        self.meta["last_checkpoint_iteration"] = self.meta["iteration"]
        flat = self.rec.arrays(self.place.fetch(self.state))  # every process takes part
        if self.writer_proc:
            checkpoint.save(
                self.run_path, self.meta["events_done"], flat, self.meta, self.keep_checkpoints
            )

    def run_events(self) -> None:
        for k, ev in enumerate(self.events):
            if k < self.meta["events_done"]:
                continue
            if ev.policy not in self.policy_keys:  # policy p's run keys, folded and placed once
                p = ev.policy
                self.policy_keys[p] = self.run_keys if p == 0 else self.fold(self.run_keys_h, p)
            getattr(self, ev.kind)(k, ev, time.perf_counter())
            self.meta["events_done"] = k + 1
            _fault_injection(k)

    def start(self, k: int, ev: Event, t: float) -> None:
        """The next policy: fresh PPO and envs, the archive kept."""
        del k
        self.state = self.fns.start(self.state, self.fold(self.init_keys_h, ev.policy))
        self.rec.recent = _stack(self.fns.actor_spec, config_lib.archive_actors(self.cfg))
        self.meta["run_seconds"] += time.perf_counter() - t

    def chunk(self, k: int, ev: Event, t: float) -> None:
        """``ev.n`` iterations in one compiled call: rows, checks, the record, progress."""
        cfg, it = self.cfg, self.meta["iteration"]
        state_next, info = self.fns.chunks[ev.n](self.state, self.policy_keys[ev.policy])
        info = self.place.fetch(info)
        self.hooks.kick()
        dt = time.perf_counter() - t
        sps = ev.n * cfg.seeds * cfg.n_envs * cfg.n_steps / dt
        rows = _rows(info, it, ev, cfg.seeds, sps)
        if self.writer_proc:
            rundir.append_metrics(self.run_path, rows)
        self.check_finite(info, it)
        self.state = state_next
        self.meta["run_seconds"] += dt
        self.write_scalars(rows, it, ev.n)
        self.record(info, it, ev)
        self.meta["iteration"] = it = it + ev.n
        self.meta["events_done"] = k + 1
        self.hooks.report(self.progress(info, ev.policy, sps))
        due = (
            self.checkpoint_every > 0
            and it - self.meta["last_checkpoint_iteration"] >= self.checkpoint_every
        )
        if due and self.events[k + 1].kind == "chunk":  # else the policy's end checkpoints next
            self.save_checkpoint()
            self.hooks.kick()

    def check_finite(self, info: Any, it: int) -> None:
        """Raise ``Diverged`` (one line, what was kept) for a loss that is not finite."""
        bad = [
            (name, s, j)
            for name, v in info.metrics.items()
            if _is_loss(name)
            for s, j in zip(*np.nonzero(~np.isfinite(v)), strict=True)
        ]
        if not bad:
            return
        name, s, j = bad[0]
        kept = checkpoint.steps(self.run_path)
        where = (
            f"the last good checkpoint (iteration {self.meta['last_checkpoint_iteration']}) "
            f"is kept in {checkpoint.root(self.run_path)}"
            if kept
            else "no checkpoint was taken before it"
        )
        raise Diverged(
            f"{name} of seed {self.cfg.first_seed + int(s)} is {info.metrics[name][s, j]} at "
            f"iteration {it + int(j)}: training diverged and stopped; {where}. Train "
            "again with a smaller --lr or --max-grad-norm"
        )

    def write_scalars(self, rows: list[dict], it: int, n: int) -> None:
        """The chunk's rows to TensorBoard (the writing process only)."""
        if self.writer is None:
            return
        seeds = self.cfg.seeds
        for j in range(n):
            for row in rows[j * seeds : (j + 1) * seeds]:
                tag = f"seed{self.cfg.first_seed + row['seed']}"
                for name, v in row.items():
                    if name not in ("iteration", "seed") and np.isfinite(v):
                        self.writer.add_scalar(f"{tag}/{name}", v, it + j)

    def record(self, info: Any, it: int, ev: Event) -> None:
        """The chunk's snapshots, trajectories, metrics, goal models and recent actors."""
        rec, n = self.rec, ev.n
        for j in range(n):
            if it + j in self.snap_iters:
                q = self.snap_iters.index(it + j)
                actor_j = jax.tree.map(lambda a, j=j: a[:, j], info.actor)
                _assign(rec.snapshots, (slice(None), q), actor_j)
        sl = slice(it, it + n)
        rec.traj["eval_xy"][:, sl] = info.eval_xy
        rec.traj["eval_len"][:, sl] = info.eval_len
        rec.traj["rollout_final_xy"][:, sl] = info.rollout_final_xy
        for name, v in info.metrics.items():
            rec.metrics[name][:, sl] = v
        if self.env.has_success:
            for j in range(n):
                _keep_goal_models(rec, ev.policy, it + j, info, j)
        n_actors = config_lib.archive_actors(self.cfg)
        rec.recent = jax.tree.map(
            lambda r, a: np.concatenate([r, a], axis=1)[:, -n_actors:], rec.recent, info.actor
        )

    def progress(self, info: Any, p: int, sps: float) -> Progress:
        """The progress line's entries after a chunk."""
        m, n_pol = info.metrics, self.cfg.policies
        status = {"eval": f"{np.mean(m['eval_return'][:, -1]):.1f}", "sps": f"{sps:,.0f}"}
        if n_pol > 1:
            status["policy"] = f"{p + 1}/{n_pol}"
        last = {name: v[:, -1] for name, v in m.items()}
        for term in self.trainer.terms:
            status.update(term.status(last))
        if self.env.has_success:
            status["succ"] = f"{np.mean(m['success_rate'][:, -1]):.2f}"
        total = config_lib.total_iterations(self.cfg)
        return Progress(iteration=self.meta["iteration"], total=total, policy=p, status=status)

    def end(self, k: int, ev: Event, t: float) -> None:
        """The end of a policy: its actors kept; the terms' end-of-policy work (an archive's AE)."""
        rec, p, cfg = self.rec, ev.policy, self.cfg
        _assign(rec.policies, (slice(None), p), jax.tree.map(lambda a: a[:, -1], rec.recent))
        best_p = self.place.fetch(self.state.best)  # the best of this policy (reset at its start)
        best_p = best_p.replace(iteration=best_p.iteration + p * cfg.iterations)
        _assign(rec.bests, p, best_p)
        entry: dict = {"policy": p, "last_iteration": self.meta["iteration"] - 1}
        if p < cfg.policies - 1 and self.trainer.ends_policy:
            entry.update(self.end_terms(p, t, best_p.actor))
        self.meta["policy_info"].append(entry)
        self.meta["events_done"] = k + 1
        self.save_checkpoint()
        self.hooks.kick()

    def end_terms(self, p: int, t: float, best_actor: Any) -> dict:
        """The terms' end of policy ``p`` (phase.json says it runs) with its last actors, or
        its best one (``best_actor``, leaves ``[S, ...]``) under ``--archive-from best``; their
        summary entries."""
        ends = self.meta.setdefault("policy_ends", [])  # earlier ends' times (progress only)
        n_pol = self.cfg.policies
        info = {
            "active": True,
            "policy": p,
            "policies": n_pol,
            "started": time.time(),
            "ends": ends,
        }
        if self.writer_proc:
            rundir.write_phase(self.run_path, info)
        self.hooks.phase(info)
        key = self.fold(self.run_keys_h, keys_lib.end_policy_fold(p))
        actors = self.rec.recent  # leaves [S, n_actors, ...]
        if self.cfg.archive.archive_from == "best":
            n_actors = config_lib.archive_actors(self.cfg)
            actors = jax.tree.map(lambda x: np.repeat(x[:, None], n_actors, 1), best_actor)
        self.state, end_m = self.fns.end(self.state, self.place.put(actors), key)
        end_m = self.place.fetch(end_m)
        self.hooks.kick()
        end_s = time.perf_counter() - t
        ends.append({"policy": p, "seconds": end_s})
        if self.writer_proc:
            rundir.write_phase(self.run_path, {**info, "active": False, "ends": ends})
        self.hooks.phase(None)
        self.meta["run_seconds"] += end_s
        entry: dict = {}
        for term in self.trainer.terms:
            entry.update(term.policy_entries(end_m, end_s))
        return entry


def _rows(info: Any, it: int, ev: Event, seeds: int, sps: float) -> list[dict]:
    """metrics.jsonl's rows of a chunk: one per iteration and seed."""
    rows = []
    for j in range(ev.n):
        for s in range(seeds):
            row = {"iteration": it + j, "seed": s, "policy": ev.policy, "steps_per_second": sps}
            row.update({name: float(v[s, j]) for name, v in info.metrics.items()})
            rows.append(row)
    return rows


def run(
    cfg: RunConfig,
    env: Any,
    run_path: Path,
    *,
    resume: bool = False,
    checkpoint_every: int = 10,
    keep_checkpoints: int = 3,
    devices: int = 0,
    kick=lambda: None,
    report=lambda progress: None,
    phase=lambda info: None,
    warn=lambda line: print(line, file=sys.stderr),
    trainer=None,
    chosen: Chosen = NONE,
) -> dict:
    """Train ``cfg.seeds`` seeds of ``cfg`` on ``env`` into ``run_path`` (made by
    ``rundir.create``, or a run to continue with ``resume=True``) and return the summary.

    ``checkpoint_every``: iterations between checkpoints (0: only at the end of each policy);
    ``keep_checkpoints``: how many are kept; ``devices``: devices the seed axis is sharded over
    (0: all that split the seeds evenly; ``nsjax.driver.devices``); ``kick()`` is called whenever
    work completes (a watchdog's), ``report(Progress)`` after every chunk, ``phase(info)`` when
    the work between two policies (an archive's AE collection and training) starts (``info``:
    what ``rundir.write_phase`` writes to phase.json) and ``phase(None)`` when it ends,
    ``warn(line)`` for a damaged checkpoint skipped. ``chosen``: the earlier run's AEs of
    ``--block`` and ``--mimic`` (``nsjax.driver.selection``; their copy in ``run_path`` is
    named in summary.json). ``trainer`` replaces ``make_train(cfg, env, chosen)`` (tests).
    """
    provenance.loaded()  # the commit of the code this process runs, read before it trains
    hooks = _Hooks(kick=kick, report=report, phase=phase)
    loop = _prepare(
        cfg,
        env,
        run_path,
        resume,
        devices,
        trainer,
        chosen,
        warn,
        hooks,
        checkpoint_every,
        keep_checkpoints,
    )
    if resume and loop.fns.restart is not None:  # the simulators' state is not in the checkpoint
        fold = keys_lib.restart_envs_fold(loop.rec.meta["iteration"])
        loop.state = loop.fns.restart(loop.state, loop.fold(loop.run_keys_h, fold))
    loop.run_events()
    if loop.writer is not None:
        loop.writer.close()
    if binds_simulators(env):  # over: the last training episodes' simulators back to the pool
        jax.jit(lambda env_state: release(env, env_state))(loop.state.env_state)
        jax.effects_barrier()  # (the release is an ordered host callback: done before counting)
    final_state = loop.place.fetch(loop.state)
    if not loop.writer_proc:
        return {}
    return _write_results(
        cfg, env, loop.trainer, run_path, loop.rec, final_state, loop.snap_iters, loop.fns.seconds
    )


def _prepare(
    cfg: RunConfig,
    env: Any,
    run_path: Path,
    resume: bool,
    devices: int,
    trainer: Any,
    chosen: Chosen,
    warn,
    hooks: _Hooks,
    checkpoint_every: int,
    keep_checkpoints: int,
) -> _Loop:
    """The run's loop before its first event: the seeds placed, everything compiled once
    (nothing recompiles between chunks or policies), the record (restored from the newest whole
    checkpoint with ``resume``), the TensorBoard writer on the process that writes files."""
    writer_proc = devices_lib.writes_files()
    host = binds_simulators(env)  # a host env: its simulators step on this process's CPU
    place = devices_lib.choose(cfg.seeds, devices, host_env=host)
    trainer = trainer or make_train(cfg, env, chosen)
    events = schedule(cfg)
    init_keys_h, run_keys_h = seed_keys(cfg.seed, cfg.seeds, cfg.first_seed)
    init_keys, run_keys = place.put((init_keys_h, run_keys_h))
    fns = _compile(cfg, trainer, events, place, init_keys, run_keys, host and resume)
    hooks.kick()
    # the host-side record of the run so far (fixed shapes: checkpointed as is)
    snap_iters = [
        p * cfg.iterations + i
        for p in range(cfg.policies)
        for i in config_lib.snapshot_iterations(cfg)
    ]
    state = fns.state
    rec = _new_record(cfg, fns.info_shape, fns.actor_spec, place.fetch(state.best), len(snap_iters))
    if resume:
        _, got, got_meta = checkpoint.latest(run_path, rec.spec(place.fetch(state)), warn=warn)
        state = place.put(_unflat(got["state"], place.fetch(state)))
        rec = rec.restored(got, got_meta)
        if writer_proc:
            rundir.truncate_metrics(run_path, rec.meta["iteration"])
    return _Loop(
        cfg=cfg,
        env=env,
        run_path=run_path,
        trainer=trainer,
        place=place,
        fns=fns,
        rec=rec,
        state=state,
        events=events,
        snap_iters=snap_iters,
        init_keys_h=init_keys_h,
        run_keys_h=run_keys_h,
        run_keys=run_keys,
        hooks=hooks,
        writer=_writer(run_path, rec, resume) if writer_proc else None,
        writer_proc=writer_proc,
        checkpoint_every=checkpoint_every,
        keep_checkpoints=keep_checkpoints,
    )


def _writer(run_path: Path, rec: RunRecord, resume: bool) -> Any:
    """The run's TensorBoard writer (a resumed run's later steps purged)."""
    from tensorboardX import SummaryWriter

    purge = rec.meta["iteration"] if resume else None
    return SummaryWriter(str(run_path / "tb"), purge_step=purge)


def _write_results(
    cfg: RunConfig,
    env: Any,
    trainer: Any,
    run_path: Path,
    rec: RunRecord,
    final_state: Any,
    snap_iters: list[int],
    compile_s: float,
) -> dict:
    """Write trajectories, parameters and ``summary.json`` of a finished run; return the summary."""
    total = config_lib.total_iterations(cfg)
    steps_per_iter = cfg.seeds * cfg.n_envs * cfg.n_steps
    policy_info = rec.meta["policy_info"]
    pol_idx = np.asarray([e["last_iteration"] for e in policy_info], dtype=np.int64)
    _write_trajectories(run_path, rec, np.asarray(snap_iters, dtype=np.int64), pol_idx)
    # the best-evaluated actor of the run: of one policy, or the best of all the policies' bests
    pick = best_of_policies(rec.bests)  # [S]
    best = jax.tree.map(lambda x: x[pick, np.arange(cfg.seeds)], rec.bests)
    saved = _save_trees(cfg, trainer, run_path, rec, final_state, best)
    run_s = rec.meta["run_seconds"]
    summary = Summary(
        env=cfg.env,
        novelty=cfg.novelty,
        seeds=_seed_summaries(cfg, rec, best, pol_idx),
        iterations=cfg.iterations,
        policies=cfg.policies,
        policy_info=[PolicyInfo.from_json(e) for e in policy_info],
        env_steps=total * steps_per_iter,
        steps_per_second=total * steps_per_iter / run_s,
        run_seconds=run_s,
        compile_seconds=compile_s,
        has_success=bool(env.has_success),
        device=str(jax.devices()[0]),
        devices=jax.device_count(),
        # a host env's simulators created by this process (the most ever bound at once) and
        # those still bound once the run released its last training states: 0 unless a state
        # was dropped without its simulator being released
        host_envs=simulator_counts(env),
        # the archive's scoring precision (auto resolved), as its term chose it
        archive_precision=next(
            (t.precision for t in trainer.terms if hasattr(t, "precision")), None
        ),
        saved=saved,
        provenance=provenance.record(),
        chosen=selection.read_info(run_path),
    ).to_json()
    rundir.write_summary(run_path, summary)
    return summary


def _write_trajectories(run_path: Path, rec: RunRecord, snap_idx: Any, pol_idx: Any) -> None:
    """trajectories.npz: every iteration's evaluation, and those of the snapshots and policies
    (``snap_idx [K]``, ``pol_idx [P]``: their iterations)."""
    eval_xy, eval_len = rec.traj["eval_xy"], rec.traj["eval_len"]
    rundir.write_trajectories(
        run_path,
        eval_xy=eval_xy,
        eval_len=eval_len,
        rollout_final_xy=rec.traj["rollout_final_xy"],
        snapshot_iterations=snap_idx,
        snapshot_xy=eval_xy[:, snap_idx],
        snapshot_len=eval_len[:, snap_idx],
        policy_iterations=pol_idx,
        policy_xy=eval_xy[:, pol_idx],
        policy_len=eval_len[:, pol_idx],
    )


def _save_trees(cfg, trainer, run_path: Path, rec: RunRecord, final_state, best) -> list[str]:
    """The per-seed trees under checkpoints/ (leading axis the seeds): the driver's, then what
    each novelty term keeps (the archive, the kNN archive, ...), named by the term; returns
    their names (summary.json's ``saved``, which a ``--procs`` merge concatenates)."""
    bests = rec.bests
    rundir.save_params(run_path, "snapshots", rec.snapshots)
    final = final_state.params
    rundir.save_params(run_path, "final", {"actor": final.actor, "critic": final.critic})
    rundir.save_params(run_path, "best", best.actor)
    # each policy's best, fastest and last goal-reaching actor: [S, P, ...] each
    rundir.save_params(
        run_path,
        "models",
        {
            "best": jax.tree.map(lambda x: np.swapaxes(x, 0, 1), bests.actor),
            "fastest": jax.tree.map(lambda x: x[:, :, 0], rec.goal),
            "last": jax.tree.map(lambda x: x[:, :, 1], rec.goal),
        },
    )
    if cfg.policies > 1:
        rundir.save_params(run_path, "policies", rec.policies)
    saved = ["snapshots", "final", "best", "models"] + (["policies"] if cfg.policies > 1 else [])
    for term in trainer.terms:
        for name, tree in term.saved(final_state.novelty[term.name]).items():
            rundir.save_params(run_path, name, tree)
            saved.append(name)
    return saved


def _seed_summaries(cfg: RunConfig, rec: RunRecord, best: Any, pol_idx: Any) -> list:
    """summary.json's ``seeds``: each seed's final and best evaluation, its first successes,
    and each policy's returns, best iteration and goal-reaching iterations."""
    metrics, bests, goal_its = rec.metrics, rec.bests, rec.traj["goal_iteration"]
    ev, ev_succ, tr_succ = (metrics[k] for k in ("eval_return", "eval_success", "success_rate"))
    seeds = []
    for s in range(cfg.seeds):
        first_tr = np.flatnonzero(tr_succ[s] > 0)
        first_ev = np.flatnonzero(ev_succ[s] > 0)
        best_it = int(best.iteration[s])
        seeds.append(
            SeedSummary(
                seed=s,
                final_eval_return=float(ev[s, -1]),
                final_eval_success=float(ev_succ[s, -1]),
                best_eval_return=float(best.eval_return[s]),
                best_iteration=best_it,
                best_eval_success=float(ev_succ[s, best_it]),
                first_success_iteration=int(first_tr[0]) if first_tr.size else None,
                first_eval_success_iteration=int(first_ev[0]) if first_ev.size else None,
                policy_eval_return=[float(ev[s, i]) for i in pol_idx],
                policy_best_eval_return=[
                    float(bests.eval_return[q, s]) for q in range(cfg.policies)
                ],
                policy_best_iteration=[int(bests.iteration[q, s]) for q in range(cfg.policies)],
                # -1: the policy's evaluation never reached the goal (checkpoints/models)
                policy_fastest_goal_iteration=[int(i) for i in goal_its[s, :, 0]],
                policy_last_goal_iteration=[int(i) for i in goal_its[s, :, 1]],
            )
        )
    return seeds
