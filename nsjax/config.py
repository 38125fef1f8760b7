"""Typed configuration: one frozen dataclass per concern, each field documented.

The defaults are the thesis's (docs/THESIS.md; Stable-Baselines3 PPO defaults as the thesis
used them, Table 10 for iterations and steps per env). The command line of ``train.py`` is
generated from these dataclasses (``add_arguments`` / ``from_arguments``), so a field added here
is a flag there. Values derived from a config come from functions (``batch_size``,
``n_minibatches``, ``snapshot_iterations``), never written back into it. The novelty terms'
dataclasses sit beside their terms (``nsjax/novelty/{lstm,archive,knn}_config.py``; the mimic
term's weight with the choice of the AEs it and ``--block`` start from in
``nsjax/novelty/selection_config.py``), the ``option`` field of them all in ``nsjax.options``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

# the novelty terms' configs live beside their terms (JAX-free modules); RunConfig holds them,
# and nsjax.config.LSTMConfig etc. stay importable (tests, benchmarks, docs)
from nsjax.novelty.archive_config import (
    ALPHA_FITNESS,
    ALPHA_RESETS,
    ARCHIVE_PRECISIONS,
    ARCHIVE_WINDOWS,
    NOVELTY_STATS,
    ArchiveConfig,
)
from nsjax.novelty.knn_config import KNNConfig
from nsjax.novelty.lstm_config import (
    LSTM_KERNELS,
    LSTM_OPTIMIZERS,
    LSTM_SCORE_WINDOWS,
    LSTMConfig,
)
from nsjax.novelty.selection_config import SelectionConfig, parse_choice
from nsjax.options import option as _f

#: how each policy's best actor is chosen (``--best-by``; nsjax.trainer.update_best)
BEST_BY = ("return", "success")
#: the UR5's base orientations (envs.ur5.BASES)
UR5_BASES = ("nsjax", "thesis")


@dataclass(frozen=True)
class PPOConfig:
    """PPO with Stable-Baselines3 semantics (thesis section 3.2, docs/THESIS.md "PPO")."""

    lr: float = _f(3e-4, "Adam learning rate (policy and value)")
    gamma: float = _f(0.99, "discount factor")
    gae_lambda: float = _f(0.95, "GAE lambda")
    clip_eps: float = _f(0.2, "PPO ratio clip range")
    ent_coef: float = _f(0.0, "entropy bonus coefficient")
    vf_coef: float = _f(0.5, "value loss coefficient")
    max_grad_norm: float = _f(0.5, "global gradient-norm clip")
    minibatch_size: int = _f(32, "samples per minibatch")
    n_epochs: int = _f(3, "passes over the rollout per update")
    hidden: tuple[int, ...] = _f((64, 64), "hidden sizes of the policy and value MLPs (tanh)")
    log_std_init: float = _f(0.0, "initial state-independent log standard deviation")
    normalize_observations: bool = _f(
        False,
        "the policy and value see observations normalised by their running mean and variance "
        "over the rollouts (Stable-Baselines3's VecNormalize; kept in the networks' parameters, "
        "so saved with each policy and applied by load_policy); off: the thesis's networks",
    )
    normalize_advantages: bool = _f(True, "normalise advantages per minibatch")
    n_eval_episodes: int = _f(8, "deterministic evaluation episodes after every update")


@dataclass(frozen=True)
class RunConfig:
    """What to train, how long, how many seeds, and where the run directory goes."""

    env: str = _f("maze", "environment name (envs.names())", cli=False)
    novelty: str = _f("lstm", "novelty mode: one of nsjax.novelty.modes.names()", cli=False)
    seeds: int = _f(
        1,
        "seeds trained side by side: vmapped in one program, split over processes by --procs "
        "(on a CPU one per core by default)",
    )
    seed: int = _f(0, "base PRNG seed; seed s of the sweep uses fold_in(key(seed), s)")
    first_seed: int = _f(
        0,
        "this process trains seeds first_seed .. first_seed + seeds - 1 of the sweep (set by "
        "--procs for each process; the keys of a seed do not depend on it)",
        cli=False,
    )
    iterations: int = _f(100, "rollout-train iterations per policy", per_env="default_iterations")
    policies: int = _f(1, "policies trained one after another (ae, both: each against the archive)")
    n_envs: int = _f(8, "parallel training envs per seed")
    n_steps: int = _f(1024, "steps per env per rollout", per_env="default_n_steps")
    episode_length: int = _f(0, "env time limit; 0 means equal to n_steps")
    fitness: bool = _f(True, "open-maze only: reward 0.1 vx (True) or 0 (False)")
    ur5_base: str = _f(
        "nsjax",
        "ur5 only: the arm's base: nsjax (the URDF's base_link at the world's origin) or thesis "
        "(turned by pi about z, the UR base frame the world's, as the thesis loaded ur5e.urdf "
        "with base rpy 0; the neutral pose's EE yaw is then pi, where the observation's Euler "
        "yaw wraps to -pi)",
        choices=UR5_BASES,
        env_option=True,
    )
    ur5_collision_penalty: float = _f(
        0.0,
        "ur5 only: P > 0 puts a table under the arm and turns on self-collision; a step that "
        "leaves the arm touching the table or itself gets the reward -P and ends the episode "
        "(the thesis's code: 500); 0: no table, no self-collision",
        env_option=True,
    )
    env_kwargs: str = _f(
        "",
        "gym:ID and module:attr envs: keyword arguments of gymnasium.make or of the factory, a "
        "JSON object, e.g. '{\"continuous\": true}'",
    )
    behavior: str = _f(
        "",
        "gym:ID and module:attr envs: module:function giving the [2] behaviour that kNN novelty, "
        "trajectories and plots read, of the unwrapped Gymnasium env or of the JAX env's state; "
        "default: the first two observation components",
    )
    success: str = _f(
        "",
        "gym:ID envs: 'terminated' when the env's termination is its goal (MountainCar's "
        "flag); default: info['is_success'] or info['success'] where the env gives one",
        choices=("", "terminated"),
    )
    env_path: tuple[str, ...] = _f(
        (),
        "directories put on sys.path before a module:attr env or --behavior is imported (the "
        "start's working directory and PYTHONPATH)",
        cli=False,
    )
    eval_start_noise: float = _f(
        0.0,
        "maze, open-maze: the evaluation episodes 1.. of every iteration start from the start "
        "moved uniformly in [-S, S]^2 (metres, e.g. 1e-4), episode 0 from the start itself; "
        "alpha's fitness and the archive still see episode 0 alone, the thesis's deterministic "
        "evaluation; the moved episodes feed --best-by and the eval_starts_* metrics "
        "(docs/THESIS.md); 0: every episode from the start, as the thesis",
    )
    best_by: str = _f(
        "return",
        "which evaluated actor each policy keeps as its best: return (the highest mean "
        "evaluation return) or success (the highest fraction of evaluation episodes that reach "
        "the goal, ties broken by the return; envs with a goal); with --eval-start-noise over "
        "all the evaluation episodes",
        choices=BEST_BY,
    )
    backend: str = _f(
        "mjx",
        "maze, swimmer: mjx, or native (the Gymnasium reference on the host adapter); walker, "
        "ur5 and gym:ID envs always run on the host",
        choices=("mjx", "native"),
    )
    host_workers: int = _f(
        -1,
        "host envs (walker, ur5, native): worker processes stepping them; 0: this process; "
        "-1: auto, one worker beside this process (each stepping half) when the CPU affinity "
        "(taskset, --pin) has a second core, else 0. The numbers are the same either way",
    )
    n_snapshots: int = _f(10, "intermediate policies saved at even intervals")
    chunk: int = _f(5, "iterations scanned inside one jit call between progress reports")
    out: str = _f("", "run directory (default runs/<env>-<novelty>-<time>)", cli=False)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    lstm: LSTMConfig = field(default_factory=LSTMConfig)
    archive: ArchiveConfig = field(default_factory=ArchiveConfig)
    knn: KNNConfig = field(default_factory=KNNConfig)
    selection: SelectionConfig = field(default_factory=SelectionConfig)

    @classmethod
    def for_env(cls, env: str, **overrides: Any) -> RunConfig:
        """A config with thesis Table 10's iterations and steps for ``env`` (the env's declared
        ``default_iterations`` and ``default_n_steps``, ``envs.info``), then ``overrides``. An
        unknown env gets none (``make_env`` says it is unknown)."""
        import envs

        options = {k: overrides[k] for k in envs.SPEC_OPTIONS if k in overrides}
        facts = env_info(env, overrides.get("backend", "mjx"), **options)
        declared = {
            "iterations": getattr(facts, "default_iterations", None),
            "n_steps": getattr(facts, "default_n_steps", None),
        }
        base = {k: int(v) for k, v in declared.items() if v is not None}
        return cls(env=env, **{**base, **overrides})


def env_info(env: str, backend: str = "mjx", **options: Any) -> Any:
    """``envs.info(env, backend, **options)``: the env's declared facts, or None for an unknown
    env or backend (``envs.MissingExtra``, a known env whose simulator is not installed, and
    ``envs.spec.SpecError``, a spec that does not build, raise)."""
    import envs
    from envs.spec import SpecError

    try:
        return envs.info(env, backend, **options)
    except (envs.MissingExtra, SpecError):
        raise
    except ValueError:
        return None


def spec_options(cfg: RunConfig) -> dict[str, Any]:
    """The fields of ``cfg`` that a ``gym:`` or ``module:attr`` env's constructor takes."""
    import envs

    return {name: getattr(cfg, name) for name in envs.SPEC_OPTIONS}


def make_env(cfg: RunConfig, workers: int | None = None) -> Any:
    """The env of ``cfg``: ``envs.make`` with its episode length, backend and options (the one
    "config -> env" function; ``workers``: host-env worker processes, default
    ``cfg.host_workers``). Raises ``ValueError`` for an unknown env."""
    import envs  # loads no simulator until make builds the env

    if cfg.env not in envs.names() and not envs.spec.is_spec(cfg.env):
        raise ValueError(f"unknown env {cfg.env!r}; choose one of: {', '.join(envs.names())}")
    facts = envs.info(cfg.env, cfg.backend, **spec_options(cfg))
    overrides: dict[str, Any] = {name: getattr(cfg, name) for name in facts.config_options}
    if envs.is_host(cfg.env, cfg.backend, **spec_options(cfg)):
        n = cfg.host_workers if workers is None else workers
        overrides["workers"] = "auto" if n == -1 else n
    if cfg.backend != "mjx":
        overrides["backend"] = cfg.backend
    return envs.make(cfg.env, episode_length=episode_length(cfg), **overrides)


def batch_size(cfg: RunConfig) -> int:
    """Samples per seed per update: ``n_envs * n_steps``."""
    return cfg.n_envs * cfg.n_steps


def n_minibatches(cfg: RunConfig) -> int:
    """Minibatches per epoch (the last partial minibatch is dropped, as a fixed shape needs)."""
    return batch_size(cfg) // cfg.ppo.minibatch_size


def episode_length(cfg: RunConfig) -> int:
    """The env time limit: ``cfg.episode_length`` or, when 0, ``n_steps`` (thesis Table 10:
    the episode is the rollout); a ``gym:`` or ``module:attr`` env's own limit."""
    if cfg.episode_length:
        return cfg.episode_length
    import envs

    if envs.spec.is_spec(cfg.env) and cfg.env not in envs.names():
        return int(envs.info(cfg.env, cfg.backend, **spec_options(cfg)).episode_length)
    return cfg.n_steps


def total_iterations(cfg: RunConfig) -> int:
    """Iterations of the whole run: ``policies * iterations``."""
    return cfg.policies * cfg.iterations


def archive_capacity(cfg: RunConfig, blocked: int = 0) -> int:
    """Slots of the linear-AE archive: one per policy but the last, after the ``blocked`` AEs
    of ``--block`` (at least 1)."""
    return max(cfg.policies - 1 + blocked, 1)


def archive_windows(cfg: RunConfig) -> int:
    """Windows a linear AE trains on: ``archive_batches * archive_batch_size``."""
    return cfg.archive.archive_batches * cfg.archive.archive_batch_size


def archive_actors(cfg: RunConfig) -> int:
    """Actors that collect the AE's windows: the policy's last ``archive_actors`` iterations."""
    return min(cfg.archive.archive_actors, cfg.iterations)


def snapshot_iterations(cfg: RunConfig) -> list[int]:
    """Iterations (0-based) after which an intermediate policy is saved, evenly spaced, last
    iteration included: for 100 iterations and 10 snapshots, 9, 19, ..., 99."""
    k = min(cfg.n_snapshots, cfg.iterations)
    return [math.ceil((i + 1) * cfg.iterations / k) - 1 for i in range(k)]


def _start_noise_checks(
    cfg: RunConfig, facts: Any, flag: str, scale: float, example: str
) -> tuple[tuple[bool, str], ...]:
    """``validate``'s checks of a start-moving option (``nsjax.starts``): a distance of 0 or
    more, and an env whose start it can move (one that declares ``start_noise``)."""
    return (
        (
            math.isfinite(scale) and scale >= 0,
            f"{flag} must be 0 (off) or a positive distance in metres, e.g. {example}, got {scale}",
        ),
        (
            scale == 0 or bool(getattr(facts, "start_noise", False)),
            f"{flag} moves the start of an env whose start is a planar ball (the MJX mazes, "
            f"start_noise), not --env {cfg.env} --backend {cfg.backend}; drop it",
        ),
    )


def _env_option_checks(cfg: RunConfig, facts: Any) -> list[tuple[bool, str]]:
    """An env's own option (a field marked ``env_option``) set away from its default must be
    one the env takes (its ``config_options``)."""
    takes = getattr(facts, "config_options", ())
    out = []
    for f in dataclasses.fields(RunConfig):
        if f.metadata.get("env_option") and getattr(cfg, f.name) != f.default:
            out.append(
                (
                    f.name in takes,
                    f"{_flag(f.name)} is an option of an env that takes it "
                    f"({f.metadata['help'].split(':')[0]}), not --env {cfg.env}; drop it",
                )
            )
    return out


def checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """``[(ok, one-line fix), ...]``: the checks of a run config that hold whatever its novelty
    mode (``nsjax.novelty.modes.validate`` adds the mode's own and raises)."""
    facts = env_info(cfg.env, cfg.backend, **spec_options(cfg))  # None: an unknown env
    return [
        *_env_checks(cfg, facts),
        *_size_checks(cfg),
        *_evaluation_checks(cfg, facts),
        *_ppo_checks(cfg),
        *_term_checks(cfg),
        *_selection_checks(cfg),
        (
            cfg.lstm.lstm_kernel in LSTM_KERNELS,
            f"--lstm-kernel must be one of {', '.join(LSTM_KERNELS)}, not {cfg.lstm.lstm_kernel}",
        ),
    ]


def _env_checks(cfg: RunConfig, facts: Any) -> list[tuple[bool, str]]:
    """The env's options: those of a spec env, the Open Maze's fitness, an env's own options."""
    import envs

    return [
        (
            envs.spec.is_spec(cfg.env) or not (cfg.env_kwargs or cfg.behavior or cfg.success),
            "--env-kwargs, --behavior and --success are for gym:ID and module:attr envs, not "
            f"--env {cfg.env}; drop them",
        ),
        (
            cfg.fitness or "fitness" in getattr(facts, "config_options", ()),
            f"--no-fitness applies to an env that takes it (the Open Maze), not --env {cfg.env}; "
            "drop it",
        ),
        *_env_option_checks(cfg, facts),
        (
            cfg.ur5_collision_penalty >= 0,
            f"--ur5-collision-penalty must be 0 (off) or more, got {cfg.ur5_collision_penalty}",
        ),
    ]


def _size_checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """The run's sizes: seeds, iterations, envs, steps, chunk, host workers, the backend."""
    return [
        (cfg.seeds >= 1, f"--seeds must be at least 1, got {cfg.seeds}"),
        (cfg.iterations >= 1, f"--iterations must be at least 1, got {cfg.iterations}"),
        (cfg.n_envs >= 1, f"--n-envs must be at least 1, got {cfg.n_envs}"),
        (cfg.n_steps >= 2, f"--n-steps must be at least 2, got {cfg.n_steps}"),
        (cfg.episode_length >= 0, "--episode-length must be 0 (= n_steps) or positive"),
        (cfg.chunk >= 1, f"--chunk must be at least 1, got {cfg.chunk}"),
        (
            cfg.host_workers >= -1,
            f"--host-workers must be 0 or more, or -1 (auto), got {cfg.host_workers}",
        ),
        (cfg.backend in ("mjx", "native"), f"--backend must be mjx or native, not {cfg.backend}"),
        (cfg.n_snapshots >= 1, f"--n-snapshots must be at least 1, got {cfg.n_snapshots}"),
    ]


def _evaluation_checks(cfg: RunConfig, facts: Any) -> list[tuple[bool, str]]:
    """The evaluation's options: moved starts and the kept policy's rule."""
    return [
        *_start_noise_checks(cfg, facts, "--eval-start-noise", cfg.eval_start_noise, "1e-4"),
        *_start_noise_checks(
            cfg, facts, "--archive-start-noise", cfg.archive.archive_start_noise, "0.25"
        ),
        (
            cfg.best_by in BEST_BY,
            f"--best-by must be one of {', '.join(BEST_BY)}, not {cfg.best_by}",
        ),
        (
            cfg.best_by != "success" or bool(getattr(facts, "has_success", False)),
            f"--best-by success needs an env with a goal (has_success); --env {cfg.env} has "
            "none: use --best-by return",
        ),
    ]


def _ppo_checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """PPO's batch and epochs, the evaluation episodes."""
    return [
        (cfg.ppo.minibatch_size >= 1, "--minibatch-size must be at least 1"),
        (
            cfg.n_envs * cfg.n_steps >= cfg.ppo.minibatch_size,
            f"--n-envs x --n-steps ({cfg.n_envs * cfg.n_steps}) must be at least "
            f"--minibatch-size ({cfg.ppo.minibatch_size})",
        ),
        (cfg.ppo.n_epochs >= 1, "--n-epochs must be at least 1"),
        (cfg.ppo.n_eval_episodes >= 1, "--n-eval-episodes must be at least 1"),
    ]


def _term_checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """The novelty terms' options (LSTM-AE, archive, alpha, both) and choices."""
    return [
        (cfg.lstm.ae_train_steps >= 0, "--ae-train-steps must be 0 or more"),
        (cfg.policies >= 1, f"--policies must be at least 1, got {cfg.policies}"),
        (cfg.archive.window >= 1, "--window must be at least 1"),
        (cfg.archive.archive_batches >= 1, "--archive-batches must be at least 1"),
        (cfg.archive.archive_batch_size >= 1, "--archive-batch-size must be at least 1"),
        (cfg.archive.archive_actors >= 1, "--archive-actors must be at least 1"),
        (
            0 < cfg.archive.alpha_min < cfg.archive.alpha_init < cfg.archive.alpha_max < 1,
            "alpha must satisfy 0 < --alpha-min < --alpha-init < --alpha-max < 1",
        ),
        (cfg.archive.alpha_history >= 1, "--alpha-history must be at least 1"),
        (
            all(c >= 0 for c in cfg.archive.archive_channels)
            and len(set(cfg.archive.archive_channels)) == len(cfg.archive.archive_channels),
            "--archive-channels must be distinct observation indices, 0 or more, got "
            f"{' '.join(map(str, cfg.archive.archive_channels))}",
        ),
        (
            cfg.archive.archive_precision in ARCHIVE_PRECISIONS,
            "--archive-precision must be float32, bfloat16 or auto, not "
            f"{cfg.archive.archive_precision!r}",
        ),
        (
            cfg.archive.alpha_reset in ALPHA_RESETS,
            f"--alpha-reset must be one of {', '.join(ALPHA_RESETS)}, "
            f"not {cfg.archive.alpha_reset}",
        ),
        (
            cfg.archive.alpha_fitness in ALPHA_FITNESS,
            f"--alpha-fitness must be one of {', '.join(ALPHA_FITNESS)}, "
            f"not {cfg.archive.alpha_fitness}",
        ),
        (
            cfg.archive.novelty_stats in NOVELTY_STATS,
            f"--novelty-stats must be one of {', '.join(NOVELTY_STATS)}, "
            f"not {cfg.archive.novelty_stats}",
        ),
        (0 <= cfg.archive.both_lstm_first <= 1, "--both-lstm-first must be in [0, 1]"),
        (0 <= cfg.archive.both_lstm_weight <= 1, "--both-lstm-weight must be in [0, 1]"),
        *(
            (
                value in allowed,
                f"--{flag} must be one of {', '.join(allowed)}, not {value}",
            )
            for flag, value, allowed in (
                ("lstm-score-window", cfg.lstm.lstm_score_window, LSTM_SCORE_WINDOWS),
                ("lstm-optimizer", cfg.lstm.lstm_optimizer, LSTM_OPTIMIZERS),
                ("archive-windows", cfg.archive.archive_windows, ARCHIVE_WINDOWS),
            )
        ),
    ]


def _selection_checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """The form of ``--block`` and ``--mimic`` (what they name is checked when it is read:
    ``nsjax.driver.selection``)."""
    sel = cfg.selection
    block_run, block_policies = parse_choice(sel.block)
    mimic_run, mimic_policies = parse_choice(sel.mimic)
    return [
        (
            not sel.block
            or (bool(block_run) and len(set(block_policies or ())) == len(block_policies or ())),
            f"--block {sel.block}: give RUN or RUN:POLICY,... with distinct policy indices, "
            "e.g. runs/maze-ae:0,2",
        ),
        (
            not sel.mimic
            or (bool(mimic_run) and mimic_policies is not None and len(mimic_policies) == 1),
            f"--mimic {sel.mimic}: give one policy of one run, RUN:POLICY, e.g. runs/maze-ae:0",
        ),
        (
            math.isfinite(sel.mimic_weight) and 0 <= sel.mimic_weight <= 1,
            f"--mimic-weight must be in [0, 1], got {sel.mimic_weight}",
        ),
        (sel.source_seed >= 0, f"--source-seed must be 0 or more, got {sel.source_seed}"),
    ]


# --- command line generated from the dataclasses -------------------------------------------


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _add_fields(parser: argparse.ArgumentParser, cls: type, defaults: Any) -> None:
    group = parser.add_argument_group(cls.__name__, (cls.__doc__ or "").strip())
    for f in dataclasses.fields(cls):
        if not f.metadata.get("cli", True) or "help" not in f.metadata:
            continue
        default = getattr(defaults, f.name)
        kind = type(default)
        if kind is bool:
            group.add_argument(
                _flag(f.name),
                dest=f.name,
                action=argparse.BooleanOptionalAction,
                default=None,
                help=f"{f.metadata['help']} (default {default})",
            )
        elif kind is tuple:
            group.add_argument(
                _flag(f.name),
                dest=f.name,
                type=int,
                nargs="+",
                default=None,
                help=f"{f.metadata['help']} (default {' '.join(map(str, default)) or 'none'})",
            )
        elif "per_env" in f.metadata:  # the env's own default: HelpFormatter fills it in
            action = group.add_argument(
                _flag(f.name), dest=f.name, type=kind, default=None, help=f.metadata["help"]
            )
            action.per_env = (f.metadata["per_env"], default)
        else:
            group.add_argument(
                _flag(f.name),
                dest=f.name,
                type=kind,
                default=None,
                choices=f.metadata.get("choices"),
                help=f"{f.metadata['help']} (default {default})",
            )


def per_env_defaults(fact: str, default: Any) -> str:
    """The help's default of a field each env declares (``fact``, e.g. ``default_iterations``:
    thesis Table 10): every registered env's value, read off ``envs.info``, then ``default`` for
    an env that declares none (a ``gym:ID`` or ``module:attr`` env may declare its own)."""
    import envs

    parts = []
    for name in envs.names():
        try:
            value = getattr(envs.info(name), fact, None)
        except envs.MissingExtra:  # its simulator's extra is not installed
            parts.append(f"{name} ? (not installed)")
            continue
        parts.append(f"{name} {default if value is None else value}")
    return (
        f"(default per env, thesis Table 10: {', '.join(parts)}; an env that declares no "
        f"{fact}: {default})"
    )


class HelpFormatter(argparse.HelpFormatter):
    """argparse's help, with the per-env defaults of ``--iterations`` and ``--n-steps`` read off
    each env's declared facts (``per_env_defaults``) when the help is printed: the facts import
    every env's module, which parsing a command line does not."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = super()._get_help_string(action)
        per_env = getattr(action, "per_env", None)
        if per_env is None or text is None:
            return text
        return f"{text} {per_env_defaults(*per_env)}".replace("%", "%%")


def sections() -> dict[str, type]:
    """``RunConfig``'s nested configs by field name (``ppo``, ``lstm``, ``archive``, ``knn``): a
    config dataclass added as a field here is a group of flags and a part of config.json."""
    return {
        f.name: f.default_factory
        for f in dataclasses.fields(RunConfig)
        if dataclasses.is_dataclass(f.default_factory)
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one flag per config field (except env, novelty and out, which the CLI owns)."""
    _add_fields(parser, RunConfig, RunConfig())
    for cls in sections().values():
        _add_fields(parser, cls, cls())


def _pick(ns: argparse.Namespace, cls: type) -> dict[str, Any]:
    out = {}
    for f in dataclasses.fields(cls):
        v = getattr(ns, f.name, None)
        if v is not None and f.metadata.get("cli", True):
            out[f.name] = tuple(v) if isinstance(v, list) else v
    return out


def from_arguments(
    ns: argparse.Namespace, env: str, novelty: str, out: str = "", **extra: Any
) -> RunConfig:
    """Build the run config: Table 10 defaults for ``env``, then the flags that were given
    (``extra``: fields without a flag, such as ``env_path``)."""
    run = _pick(ns, RunConfig)  # the sections have no flags of their own: never picked
    nested = {name: cls(**_pick(ns, cls)) for name, cls in sections().items()}
    return RunConfig.for_env(env, novelty=novelty, out=out, **nested, **run, **extra)


def to_dict(cfg: RunConfig) -> dict[str, Any]:
    """The config as plain JSON-able data."""
    return dataclasses.asdict(cfg)


def from_dict(d: dict[str, Any]) -> RunConfig:
    """Inverse of ``to_dict`` (unknown keys are an error, so a stale file is caught; a section
    missing from an older file takes its defaults)."""
    d = dict(d)
    nested = {}
    for name, cls in sections().items():
        part = dict(d.pop(name, {}))
        for f in dataclasses.fields(cls):  # JSON lists back to the tuples they were
            if f.name in part and isinstance(f.default, tuple):
                part[f.name] = tuple(part[f.name])
        nested[name] = cls(**part)
    for f in dataclasses.fields(RunConfig):
        if f.name in d and isinstance(f.default, tuple):
            d[f.name] = tuple(d[f.name])
    return RunConfig(**nested, **d)
