"""``summary.json``'s schema: typed, with to/from JSON and the merge of a ``--procs`` sweep.

Written last by ``nsjax.driver.runner`` (a finished run), merged by ``nsjax.driver.sweep``
(``Summary.merge``: seeds renumbered and concatenated, per-seed lists of every policy joined,
times the slowest process's, steps summed), read by eval.py and the tests. The JSON is the one
of the earlier untyped dict, key for key.

A policy's entry (``PolicyInfo``) holds what the novelty terms report at its end
(``NoveltyTerm.policy_entries``): per-seed lists (``per_seed``, e.g. ``ae_loss_first``) and
times in seconds (``seconds``, e.g. ``archive_seconds``); in JSON they sit beside ``policy`` and
``last_iteration``, a list being per-seed and a number a time.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any


@dataclass
class SeedSummary:
    """One seed's results (``seed``: its index in the sweep)."""

    seed: int
    final_eval_return: float
    final_eval_success: float
    best_eval_return: float
    best_iteration: int
    best_eval_success: float
    first_success_iteration: int | None
    first_eval_success_iteration: int | None
    policy_eval_return: list[float] = field(default_factory=list)
    policy_best_eval_return: list[float] = field(default_factory=list)
    policy_best_iteration: list[int] = field(default_factory=list)
    #: each policy's fastest and last goal-reaching evaluated iteration (-1: never;
    #: ``checkpoints/models``)
    policy_fastest_goal_iteration: list[int] = field(default_factory=list)
    policy_last_goal_iteration: list[int] = field(default_factory=list)


@dataclass
class PolicyInfo:
    """The end of one policy: its last iteration, the terms' per-seed lists and times."""

    policy: int
    last_iteration: int
    seconds: dict[str, float] = field(default_factory=dict)
    per_seed: dict[str, list] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "policy": self.policy,
            "last_iteration": self.last_iteration,
            **self.seconds,
            **self.per_seed,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> PolicyInfo:
        rest = {k: v for k, v in d.items() if k not in ("policy", "last_iteration")}
        return cls(
            policy=int(d["policy"]),
            last_iteration=int(d["last_iteration"]),
            seconds={k: float(v) for k, v in rest.items() if not isinstance(v, list)},
            per_seed={k: list(v) for k, v in rest.items() if isinstance(v, list)},
        )


#: the fields a summary.json leaves out when they are None (older runs have none of them)
OPTIONAL = ("procs", "host_envs", "archive_precision", "saved", "provenance", "chosen")


@dataclass
class Summary:
    """A finished run (``summary.json``)."""

    env: str
    novelty: str
    seeds: list[SeedSummary]
    iterations: int
    policies: int
    policy_info: list[PolicyInfo]
    env_steps: int
    steps_per_second: float
    run_seconds: float
    compile_seconds: float
    has_success: bool
    device: str
    devices: int
    procs: int | None = None  # a merged --procs run: how many processes trained it
    #: host envs (walker, ur5): ``{"created": n, "live_at_end": n}`` simulators of the pool
    host_envs: dict[str, int] | None = None
    #: archive runs (ae, both): the scoring precision ``--archive-precision`` resolved to
    archive_precision: str | None = None
    #: the per-seed trees under ``checkpoints/`` (leading axis the seeds: the driver's and each
    #: novelty term's ``saved``), which a ``--procs`` merge concatenates
    saved: list[str] | None = None
    #: the code's commit and dirty flag, the libraries' versions, the machine
    #: (``nsjax.driver.provenance.record``)
    provenance: dict[str, Any] | None = None
    #: ``--block`` and ``--mimic``: the AEs the run started from, by group (``"block"``,
    #: ``"mimic"``: source run, seed, policies, archive slots; ``nsjax.driver.selection``)
    chosen: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "seeds":
                v = [dataclasses.asdict(s) for s in v]
            elif f.name == "policy_info":
                v = [p.to_json() for p in v]
            elif f.name in OPTIONAL and v is None:
                continue
            out[f.name] = v
        return out

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Summary:
        """Raises ``KeyError``/``TypeError`` for a summary that does not fit the schema."""
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw["seeds"] = [SeedSummary(**s) for s in d["seeds"]]
        kw["policy_info"] = [PolicyInfo.from_json(p) for p in d["policy_info"]]
        return cls(**kw)

    @classmethod
    def merge(cls, parts: list[Summary], firsts: list[int]) -> Summary:
        """The summary of a sweep whose process i trained seeds ``firsts[i] ..`` into
        ``parts[i]`` (in order): seeds renumbered and concatenated, each policy's per-seed
        lists joined, its times and the run's the slowest process's, steps summed."""
        seeds = [
            dataclasses.replace(s, seed=s.seed + first)
            for part, first in zip(parts, firsts, strict=True)
            for s in part.seeds
        ]
        info = []
        for q, entry in enumerate(parts[0].policy_info):
            entries = [part.policy_info[q] for part in parts]
            info.append(
                dataclasses.replace(
                    entry,
                    seconds={k: max(e.seconds[k] for e in entries) for k in entry.seconds},
                    per_seed={
                        k: [x for e in entries for x in e.per_seed[k]] for k in entry.per_seed
                    },
                )
            )
        env_steps = sum(part.env_steps for part in parts)
        run_s = max(part.run_seconds for part in parts)
        return dataclasses.replace(
            parts[0],
            seeds=seeds,
            policy_info=info,
            env_steps=env_steps,
            run_seconds=run_s,
            compile_seconds=max(part.compile_seconds for part in parts),
            steps_per_second=env_steps / run_s,
            procs=len(parts),
            host_envs=None
            if parts[0].host_envs is None
            else {k: sum(part.host_envs[k] for part in parts) for k in parts[0].host_envs},
        )
