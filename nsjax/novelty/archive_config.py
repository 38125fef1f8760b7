"""The linear-AE archive term's config (thesis section 6; the term: ``nsjax.novelty.archive``).

JAX-free, so ``nsjax.config`` (whose ``RunConfig.archive`` it is) loads no JAX; its fields are
``train.py``'s flags (``nsjax.config.add_arguments``).
"""

from __future__ import annotations

from dataclasses import dataclass

from nsjax.options import option as _f

#: the archive's alpha reset rule, alpha's fitness, and eq. 15's statistics (docs/THESIS.md
#: "Linear AE novelty": the thesis's text and code side by side)
ALPHA_RESETS = ("early", "code")
ALPHA_FITNESS = ("task", "mixed")
NOVELTY_STATS = ("pooled", "per-env")
#: the archive's scoring precisions (``--archive-precision``; nsjax.novelty.archive
#: ``resolve_precision`` turns auto into one of the other two)
ARCHIVE_PRECISIONS = ("auto", "float32", "bfloat16")
#: the thesis's code's difference in the archive's AE windows (docs/THESIS.md "The thesis's
#: code as options", issue 36)
ARCHIVE_WINDOWS = ("episode", "stream")
#: which of a policy's actors collect its AE's windows (``ArchiveConfig.archive_from``)
ARCHIVE_FROM = ("last", "best")


@dataclass(frozen=True)
class ArchiveConfig:
    """Between-policy novelty: the linear-AE archive and the dynamic alpha (thesis section 6)."""

    window: int = _f(32, "states per window, the linear AE's input is window x obs_dim")
    archive_hidden: tuple[int, ...] = _f(
        (512, 256, 128, 64, 32), "linear AE encoder widths; the decoder mirrors them (ReLU)"
    )
    archive_lr: float = _f(3e-3, "linear AE Adam learning rate")
    archive_batches: int = _f(150, "linear AE minibatches after each policy (one pass)")
    archive_batch_size: int = _f(256, "windows per linear AE minibatch")
    archive_actors: int = _f(10, "collect the AE's windows with the policy's last this many actors")
    archive_from: str = _f(
        "last",
        "which actors collect a policy's AE windows: last (its last --archive-actors actors, "
        "the thesis) or best (its best-evaluated actor, the one train.py keeps, as many times): "
        "the AE then learns the behaviour of the policy's best iteration, also when the final "
        "actor fell back from it (docs/SELECTION.md)",
        choices=ARCHIVE_FROM,
    )
    alpha_init: float = _f(0.5, "initial (and reset) novelty weight alpha")
    alpha_step: float = _f(0.05, "alpha's step c per iteration")
    alpha_min: float = _f(0.1, "alpha resets to alpha_init when a step would reach this")
    alpha_max: float = _f(0.9, "alpha resets to alpha_init when a step would reach this")
    alpha_history: int = _f(5, "fitness is compared with the mean of this many previous values")
    alpha_reset: str = _f(
        "early",
        "when alpha resets to alpha_init: early (a step that would reach alpha_min or alpha_max "
        "resets instead; range 0.15-0.85) or code (eq. 17 as printed and the thesis's code: an "
        "alpha at a limit resets on the next update; with the code's float drift 0.1 is passed, "
        "so the range is 0.05-0.9)",
        choices=ALPHA_RESETS,
    )
    alpha_fitness: str = _f(
        "task",
        "the fitness alpha compares: task (the evaluation episodes' task return) or mixed (their "
        "return of (1 - alpha) r + alpha r_nov, the archive scoring their windows, as the "
        "thesis's code's Monitor-wrapped training envs saw it)",
        choices=ALPHA_FITNESS,
    )
    novelty_stats: str = _f(
        "pooled",
        "mu and sigma of eq. 15: pooled (over the training envs' windows) or per-env (each env's "
        "own, the evaluation episodes' windows included, as the thesis's env wrapper kept them)",
        choices=NOVELTY_STATS,
    )
    archive_sampled: bool = _f(
        True,
        "collect the AE's windows with sampled actions, as section 6.3 says (--no-archive-sampled: "
        "the mean action, as the thesis's code collects them)",
    )
    archive_start_noise: float = _f(
        0.0,
        "maze, open-maze: the AE's collection episodes start from the start moved uniformly in "
        "[-S, S]^2 (metres; e.g. 0.25, a quarter cell as Gymnasium's PointMaze resets), so "
        "mean-action windows (--no-archive-sampled) still spread around each path "
        "(docs/notes/archive-maze.md); "
        "0: every collection episode from the start, as the thesis",
    )
    archive_windows: str = _f(
        "episode",
        "how the AE's training windows are cut from the collected states: episode (each "
        "episode from its first step, a partial window at its end dropped) or stream (each "
        "collection lane's states one stream across episode resets, the lanes one after "
        "another, cut every window states: a window may span two episodes, as the thesis's "
        "preprocess_states)",
        choices=ARCHIVE_WINDOWS,
    )
    archive_shuffle: bool = _f(
        True,
        "train the AE on shuffled windows (--no-archive-shuffle: in collection order, actor "
        "after actor, as the thesis's code)",
    )
    archive_channels: tuple[int, ...] = _f(
        (),
        "the observation channels the archive's windows keep (indices; none given: all). "
        "E.g. 0 1 on the mazes: the position (x, y) alone, without the velocities (at the "
        "maze's dead end the velocity channels carry 95-99 percent of the archive's error)",
    )
    archive_precision: str = _f(
        "auto",
        "the archive's scoring matmuls: float32, bfloat16 (bfloat16 operands, float32 "
        "accumulation, bias, ReLU and error; 2-4x faster on a CPU with AMX or AVX512-BF16; "
        "metric ae_precision_error_sigma), or auto: bfloat16 where the hardware multiplies it "
        "natively (such a CPU, a GPU or a TPU), else float32; a run's summary.json records the "
        "one used. bfloat16 left Tables 12 and 13 unchanged (docs/notes/archive-maze.md)",
        choices=ARCHIVE_PRECISIONS,
    )
    both_lstm_first: float = _f(
        0.5,
        "--novelty both: the LSTM-AE's weight while the archive is empty (policy 0); 0.5 is the "
        "thesis's code (r/2 + r_lstm/2, section 7's mix), 1/3 section 8.1's text read literally",
    )
    both_lstm_weight: float = _f(
        1.0 / 3.0,
        "--novelty both: the LSTM-AE's weight from policy 1 on; the archive's is (1 - this) "
        "alpha, so the reward is (1 - w) [(1 - alpha) r + alpha r_ae] + w r_lstm (section "
        "8.1: w = 1/3)",
    )
