"""The chosen AEs of ``--block`` and ``--mimic`` (thesis section 9.3): read from an earlier run,
checked against the new one, copied into its run directory and read back from there.

``--block RUN[:POLICY,...]`` takes the linear AEs that the archive of run RUN keeps of those
policies (none given: every AE of its archive); ``--mimic RUN:POLICY`` one of them. The AEs are
those of seed ``--source-seed`` (0) of RUN, whose ``checkpoints/archive`` holds the AE of every
policy but its last, in order (after the AEs RUN itself was started with, when RUN was a
``--block`` run: policy p's AE is then slot B + p). Each chosen policy's final trajectory
(``trajectories.npz``'s ``policy_xy``) comes with its AE, so the evaluation
(``nsjax.analysis.selection``) needs only the new run::

    <run>/chosen.json          what was chosen: for "block" and "mimic", the source run, its
                               seed, the policies and their archive slots
    <run>/checkpoints/chosen   orbax: {"block": {...}, "mimic": {...}}, each {"params":
                               the AEs [K, ...], "xy": [K, T, 2], "len": [K]}

The AEs carry no normalisation of their own: their windows are raw observation channels, and
eq. 15's mu and sigma are the running statistics of the new policy's errors. What must fit is
the env (``--env``, ``--env-kwargs``), the window, the channels (the observation size) and the
widths of the AE; a misfit, a run without saved AEs or a policy out of range is a
``RunDirError`` (one line, exit 2) before anything is written.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from nsjax import config as config_lib
from nsjax.config import RunConfig
from nsjax.driver import rundir
from nsjax.driver.rundir import RunDirError
from nsjax.novelty.archive import SAVED as ARCHIVE
from nsjax.novelty.chosen import NONE, Chosen

CHOSEN = "chosen"  # checkpoints/chosen
CHOSEN_JSON = "chosen.json"
#: the flags and the groups of the copy they fill
GROUPS = {"block": "--block", "mimic": "--mimic"}


class Record(NamedTuple):
    """What a run chose: the AEs for the trainer, the chosen policies' trajectories and what
    they are, by group (``"block"``, ``"mimic"``)."""

    chosen: Chosen
    trees: dict[str, dict[str, Any]]  # group -> {"params" [K, ...], "xy" [K, T, 2], "len" [K]}
    info: dict[str, dict[str, Any]]  # group -> {"run", "seed", "policies", "slots"}


def wanted(cfg: RunConfig) -> bool:
    """Whether ``cfg`` chooses AEs of an earlier run (``--block`` or ``--mimic``)."""
    return bool(cfg.selection.block or cfg.selection.mimic)


def _spec(cfg: RunConfig, group: str) -> str:
    return getattr(cfg.selection, group)


def _input_size(params: Any) -> int:
    return int(np.shape(params["params"]["Dense_0"]["kernel"])[-2])


def _hidden(params: Any) -> tuple[int, ...]:
    """The encoder widths of stacked AE parameters ``[K, ...]`` (the first half of the layers)."""
    layers = params["params"]
    names = sorted(layers, key=lambda n: int(n.rsplit("_", 1)[1]))
    outs = [int(np.shape(layers[n]["kernel"])[-1]) for n in names]
    return tuple(outs[: len(outs) // 2])


def check_fits(cfg: RunConfig, params: Any, obs_size: int, what: str) -> None:
    """``RunDirError`` unless the stacked AEs ``params [K, ...]`` (``what``: where from) take this
    run's windows: ``window x (the --archive-channels, or all obs_size)`` values, through
    ``--archive-hidden``'s widths."""
    w, channels = cfg.archive.window, tuple(cfg.archive.archive_channels)
    n_obs = len(channels) or obs_size
    f = _input_size(params)
    if f != w * n_obs:
        per = f"{f // w} values per state" if f % w == 0 else f"not a multiple of {w} states"
        raise RunDirError(
            f"{what}: its AEs take windows of {f} values ({per}), this run's are {w} states x "
            f"{n_obs} observation channels ({'--archive-channels' if channels else 'all'}): "
            "train with the source run's --env, --window and --archive-channels"
        )
    hidden = _hidden(params)
    if hidden != tuple(cfg.archive.archive_hidden):
        raise RunDirError(
            f"{what}: its AEs have encoder widths {' '.join(map(str, hidden))}, this run's "
            f"--archive-hidden is {' '.join(map(str, cfg.archive.archive_hidden))}: pass "
            f"--archive-hidden {' '.join(map(str, hidden))}"
        )


def blocked_count(run_path: Path) -> int:
    """How many of a run's archive slots ``--block`` filled (0 for a run without)."""
    info = read_info(run_path) or {}
    return len(info.get("block", {}).get("slots", ()))


def _from_source(cfg: RunConfig, group: str, obs_size: int) -> tuple[dict, dict]:
    """The tree and info of ``group`` read from the run its flag names."""
    flag, spec = GROUPS[group], _spec(cfg, group)
    run_s, policies = config_lib.parse_choice(spec)
    path = Path(run_s)
    where = f"{flag} {spec}"
    src = _source_run(cfg, path, where)
    seed = cfg.selection.source_seed
    archive = rundir.load_params(path, ARCHIVE)
    count = int(np.asarray(archive["count"])[seed])
    inherited = blocked_count(path)  # slots its own --block filled, before its policies' AEs
    slots = _slots(policies, count, inherited, where, path, src.config.policies)
    params = jax.tree.map(lambda x: np.asarray(x)[seed][np.asarray(slots, int)], archive["params"])
    check_fits(cfg, params, obs_size, f"{where} (seed {seed})")
    xy, length = _trajectories(path, src.trajectories, seed, slots, inherited)
    return {"params": params, "xy": xy, "len": length}, _info(path, seed, slots, inherited)


def _info(path: Path, seed: int, slots: list[int], inherited: int) -> dict[str, Any]:
    """What was chosen: the source run, its seed, the policies (None: a slot the source's own
    ``--block`` filled) and the archive slots."""
    return {
        "run": str(path.resolve()),
        "seed": seed,
        "policies": [s - inherited if s >= inherited else None for s in slots],
        "slots": slots,
    }


def _source_run(cfg: RunConfig, path: Path, where: str, window: bool = True) -> Any:
    """The run a flag names, loaded, checked to be a finished archive run of this run's env,
    window (unless not ``window``: only its trajectories are read) and with its
    ``--source-seed``; ``RunDirError`` with the fix if not."""
    if not (path / rundir.SUMMARY).is_file():
        raise RunDirError(
            f"{where}: {path} is not a finished train.py run (no {rundir.SUMMARY}); name the "
            "--out of a finished --novelty ae or both run"
        )
    src = rundir.load(path)
    scfg = src.config
    if not (path / rundir.CHECKPOINTS / ARCHIVE).is_dir():
        raise RunDirError(
            f"{where}: {path} saved no linear AEs (a --novelty {scfg.novelty} run of "
            f"{scfg.policies} polic{'y' if scfg.policies == 1 else 'ies'}; an archive keeps the "
            "AE of every policy but the last): "
            "name a --novelty ae or both run of 2 or more policies"
        )
    if (scfg.env, scfg.env_kwargs) != (cfg.env, cfg.env_kwargs):
        kw = lambda c: f" --env-kwargs '{c.env_kwargs}'" if c.env_kwargs else ""
        raise RunDirError(
            f"{where}: {path} trained --env {scfg.env}{kw(scfg)}, this run is --env "
            f"{cfg.env}{kw(cfg)}: its AEs learned another env's windows; train this run on "
            "its env"
        )
    if window and scfg.archive.window != cfg.archive.window:
        raise RunDirError(
            f"{where}: {path}'s AEs take windows of {scfg.archive.window} states, this run's "
            f"--window is {cfg.archive.window}: pass --window {scfg.archive.window}"
        )
    seed = cfg.selection.source_seed
    if seed >= scfg.seeds:
        raise RunDirError(
            f"--source-seed {seed}: {path} trained seeds 0..{scfg.seeds - 1}; choose one of them"
        )
    return src


def _slots(
    policies: list[int] | None, count: int, inherited: int, where: str, path: Path, n_pol: int
) -> list[int]:
    """The archive slots of the chosen policies (None: every AE of the archive; a policy's AE
    after the ``inherited`` slots the source's own ``--block`` filled)."""
    own = count - inherited
    if policies is None:  # every AE of its archive
        slots = list(range(count))
    else:
        bad = [p for p in policies if not 0 <= p < own]
        if bad:
            have = f"policies 0..{own - 1}" if own > 0 else "no policy"
            raise RunDirError(
                f"{where}: policy {bad[0]} is out of range: {path} archived the AEs of {have} "
                f"(the last of its {n_pol} policies has none)"
            )
        slots = [inherited + p for p in policies]
    return slots


def _trajectories(path: Path, tr: Any, seed: int, slots: list[int], inherited: int) -> tuple:
    """The chosen policies' evaluation trajectories ``(xy [K, T, 2], lengths [K])``: a policy's
    of the source's seed (its final one; under ``--archive-from best`` its best iteration's,
    the actor its AE learned from), an inherited slot's the source's own ``--block`` copied."""
    if rundir.read_config(path).archive.archive_from == "best":
        its = rundir.read_summary(path)["seeds"][seed]["policy_best_iteration"]
        tr = {
            "policy_xy": tr["eval_xy"][:, its],
            "policy_len": tr["eval_len"][:, its],
        }
    xy = np.zeros((len(slots),) + tr["policy_xy"].shape[2:], np.float32)
    length = np.zeros((len(slots),), np.int32)
    if inherited:  # the trajectories its own --block copied
        parent = read(path).trees["block"]
    for k, slot in enumerate(slots):
        if slot < inherited:
            t = int(parent["len"][slot])
            n = min(t, xy.shape[1])
            xy[k, :n] = parent["xy"][slot][:n]
            xy[k, n:] = parent["xy"][slot][n - 1]
            length[k] = n
        else:
            xy[k] = tr["policy_xy"][seed, slot - inherited]
            length[k] = tr["policy_len"][seed, slot - inherited]
    return xy, length


class AgainstError(RunDirError):
    """``--against`` names a source that does not fit: the source's fault, not the run's."""


def against(cfg: RunConfig, spec: str, seed: int = 0) -> tuple[dict, dict]:
    """The trajectories of the policies ``spec`` (``RUN[:POLICY,...]``, as ``--block``) names
    in seed ``seed`` of an earlier archive run, for the evaluation of a run that chose nothing
    (``eval.py --against``: an unblocked or fitness-only run measured against the same chosen
    policies): ``({"xy" [K, T, 2], "len" [K]}, info)``. ``RunDirError`` when the source does not
    fit (another env, no archive, a policy or seed out of range): an ``AgainstError``."""
    run_s, policies = config_lib.parse_choice(spec)
    path, where = Path(run_s), f"--against {spec}"
    sel = dataclasses.replace(cfg.selection, source_seed=seed)
    try:
        src = _source_run(dataclasses.replace(cfg, selection=sel), path, where, window=False)
        count = int(np.asarray(rundir.load_params(path, ARCHIVE)["count"])[seed])
        inherited = blocked_count(path)
        slots = _slots(policies, count, inherited, where, path, src.config.policies)
        xy, length = _trajectories(path, src.trajectories, seed, slots, inherited)
    except RunDirError as e:
        raise AgainstError(str(e)) from None
    return {"xy": xy, "len": length}, _info(path, seed, slots, inherited)


def choose(cfg: RunConfig, obs_size: int) -> Record | None:
    """The AEs ``cfg`` chooses, checked against this run (``obs_size``: its env's), read from
    ``cfg.selection.copied`` where set (a ``--procs`` process: the sweep's copy), else from
    the runs ``--block`` and ``--mimic`` name; None when it chooses none. ``RunDirError``: one
    line, nothing written."""
    if not wanted(cfg):
        return None
    if cfg.selection.copied:
        record = read(Path(cfg.selection.copied))
        for group, tree in record.trees.items():
            check_fits(cfg, tree["params"], obs_size, f"{GROUPS[group]} (copied)")
        return record
    trees, info = {}, {}
    for group in GROUPS:
        if _spec(cfg, group):
            trees[group], info[group] = _from_source(cfg, group, obs_size)
    return _record(trees, info)


def _record(trees: dict, info: dict) -> Record:
    blocked = trees["block"]["params"] if "block" in trees else None
    mimic = None
    if "mimic" in trees:
        mimic = jax.tree.map(lambda x: np.asarray(x)[0], trees["mimic"]["params"])
    return Record(chosen=Chosen(blocked=blocked, mimic=mimic), trees=trees, info=info)


def write(run_path: Path, record: Record) -> None:
    """The copy in the new run: ``checkpoints/chosen`` and ``chosen.json``."""
    rundir.save_params(run_path, CHOSEN, record.trees)
    (Path(run_path) / CHOSEN_JSON).write_text(json.dumps(record.info, indent=2) + "\n")


def read_info(run_path: Path) -> dict[str, Any] | None:
    """``chosen.json`` of a run (None for a run that chose nothing)."""
    p = Path(run_path) / CHOSEN_JSON
    if not p.is_file():
        return None
    got = rundir._read_json(p)
    if not isinstance(got, dict):
        raise rundir._damaged(p, f"a JSON {type(got).__name__}, not an object")
    return got


def read(run_path: Path) -> Record:
    """A run's copy of its chosen AEs; ``RunDirError`` when it is missing or damaged."""
    run_path = Path(run_path)
    info = read_info(run_path)
    if info is None or not (run_path / rundir.CHECKPOINTS / CHOSEN).is_dir():
        raise RunDirError(
            f"{run_path} chose AEs of an earlier run (--block, --mimic) but its copy of them "
            f"({CHOSEN_JSON}, checkpoints/{CHOSEN}) is missing: restore it, or train the run "
            "again"
        )
    trees = rundir.load_params(run_path, CHOSEN)
    return _record({g: trees[g] for g in GROUPS if g in trees}, info)


def chosen_of(cfg: RunConfig, run_path: Path) -> Chosen:
    """The ``Chosen`` a run resumes with: its own copy (``NONE`` when it chose nothing)."""
    return read(run_path).chosen if wanted(cfg) else NONE


__all__ = [
    "CHOSEN",
    "AgainstError",
    "against",
    "CHOSEN_JSON",
    "Record",
    "blocked_count",
    "check_fits",
    "choose",
    "chosen_of",
    "read",
    "read_info",
    "wanted",
    "write",
]
