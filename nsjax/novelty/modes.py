"""The novelty modes (``--novelty``): which terms each trains with and their weights in the one
reward mix (thesis sections 6.2, 7.1 and 8.1; section 1.1 for kNN novelty).

This is the only module that knows a mode's name. A new novelty term is one file in
``nsjax/novelty/`` (a ``NoveltyTerm``) plus its ``Mode`` here; the trainer and the driver only
call the terms' methods.

* ``none``: PPO on the task reward;
* ``lstm``: the on-policy LSTM-AE, weight ``LSTMConfig.novelty_weight`` (1/2);
* ``ae``: the between-policy archive of linear AEs, weight alpha (several policies);
* ``both``: the archive with weight 2 alpha / 3 and the LSTM-AE with 1/3 (section 8.1; in
  general ``(1 - w) alpha`` and ``w``, ``w = ArchiveConfig.both_lstm_weight``); while the
  archive is empty (policy 0) the LSTM-AE's weight is ``ArchiveConfig.both_lstm_first`` (the
  thesis's code: ``r/2 + r_lstm/2``), carried in the LSTM term's state;
* ``knn``: Lehman and Stanley's kNN novelty of a hand-designed behaviour (the final (x, y),
  or a sampled trajectory), weight ``KNNConfig.knn_weight``;
* ``mimic``: one archived AE of an earlier run, its score inverted (``--mimic RUN:POLICY``,
  thesis section 9.3), weight ``SelectionConfig.mimic_weight``; one policy.

``--block RUN[:POLICY,...]`` (section 9.3's selection) starts the archive of ``ae`` and ``both``
with chosen AEs of an earlier run (``Mode.blocks``): their novelty and alpha then apply from
policy 0 on, and ``both``'s LSTM-AE has its later weight from policy 0 on too. The chosen AEs
come in a ``nsjax.novelty.chosen.Chosen``, read by ``nsjax.driver.selection``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from nsjax import config as config_lib
from nsjax.config import RunConfig
from nsjax.novelty.archive import ArchiveNovelty
from nsjax.novelty.base import NoveltyTerm
from nsjax.novelty.chosen import NONE, Chosen
from nsjax.novelty.knn import KNNNovelty
from nsjax.novelty.knn import checks as knn_checks
from nsjax.novelty.lstm import LSTMNovelty
from nsjax.novelty.mimic import MimicNovelty


@dataclasses.dataclass(frozen=True)
class Mode:
    """One ``--novelty`` mode."""

    #: (cfg, obs_size, chosen) -> terms (``chosen``: the AEs of --block and --mimic)
    terms: Callable[[RunConfig, int, Chosen], tuple[NoveltyTerm, ...]]
    help: str
    #: trains several policies, each against what the earlier ones left (``--policies N``)
    policies: bool = False
    #: its archive can start with an earlier run's AEs (``--block``)
    blocks: bool = False
    #: rewards behaving like an earlier run's policy (``--mimic``, which it needs)
    mimics: bool = False
    #: the mode's own config checks: ``cfg -> [(ok, one-line fix), ...]``
    checks: Callable[[RunConfig], list[tuple[bool, str]]] = lambda cfg: []


def _archive(cfg: RunConfig, obs_size: int, share: float, chosen: Chosen) -> ArchiveNovelty:
    capacity = config_lib.archive_capacity(cfg, chosen.n_blocked)
    return ArchiveNovelty(cfg.archive, obs_size, cfg.n_envs, capacity, share, chosen.blocked)


def _both(cfg: RunConfig, obs_size: int, chosen: Chosen) -> tuple[NoveltyTerm, ...]:
    w = cfg.archive.both_lstm_weight  # section 8.1: 1/3, the archive 2/3 of alpha
    lstm = dataclasses.replace(cfg.lstm, novelty_weight=w)
    # policy 0's LSTM weight stands in for an empty archive: with blocked AEs it has none
    first = w if chosen.n_blocked else cfg.archive.both_lstm_first
    return (
        _archive(cfg, obs_size, 1.0 - w, chosen),
        LSTMNovelty(lstm, obs_size, first_weight=first),
    )


def _mimic(cfg: RunConfig, obs_size: int, chosen: Chosen) -> tuple[NoveltyTerm, ...]:
    if chosen.mimic is None:
        raise ValueError("--novelty mimic needs the AE of --mimic RUN:POLICY (none was read)")
    return (MimicNovelty(cfg, obs_size, chosen.mimic),)


def _window_fits(cfg: RunConfig) -> list[tuple[bool, str]]:
    length = config_lib.episode_length(cfg)
    return [
        (
            cfg.archive.window <= length,
            f"--window ({cfg.archive.window}) must be at most the episode length ({length})",
        )
    ]


def _lstm_weight_unused(cfg: RunConfig) -> list[tuple[bool, str]]:
    """``both`` weighs the LSTM-AE by ``--both-lstm-weight``: a ``--novelty-weight`` would be
    ignored without a word."""
    default = dataclasses.fields(type(cfg.lstm))
    default = next(f.default for f in default if f.name == "novelty_weight")
    return [
        (
            cfg.lstm.novelty_weight == default,
            "--novelty-weight is the lstm mode's; under --novelty both the LSTM-AE's weight is "
            "--both-lstm-weight (and the archive's (1 - it) alpha): use that",
        )
    ]


MODES: dict[str, Mode] = {
    "none": Mode(lambda cfg, obs_size, chosen: (), "PPO on the task reward alone"),
    "lstm": Mode(
        lambda cfg, obs_size, chosen: (LSTMNovelty(cfg.lstm, obs_size),),
        "on-policy LSTM-AE novelty (thesis section 7)",
    ),
    "ae": Mode(
        lambda cfg, obs_size, chosen: (_archive(cfg, obs_size, 1.0, chosen),),
        "between-policy archive of linear AEs (thesis section 6)",
        policies=True,
        blocks=True,
        checks=_window_fits,
    ),
    "both": Mode(
        _both,
        "the archive and the LSTM-AE together (thesis section 8)",
        policies=True,
        blocks=True,
        checks=lambda cfg: [*_window_fits(cfg), *_lstm_weight_unused(cfg)],
    ),
    "knn": Mode(
        lambda cfg, obs_size, chosen: (
            KNNNovelty(cfg.knn, cfg.n_envs, config_lib.episode_length(cfg)),
        ),
        "kNN novelty of the final (x, y) or a sampled trajectory (Lehman and Stanley)",
        checks=knn_checks,
    ),
    "mimic": Mode(
        _mimic,
        "behave like one archived policy of an earlier run: its AE's score inverted (--mimic "
        "RUN:POLICY; thesis section 9.3)",
        mimics=True,
        checks=_window_fits,
    ),
}


def names() -> tuple[str, ...]:
    """The modes ``--novelty`` takes."""
    return tuple(MODES)


def terms(cfg: RunConfig, obs_size: int, chosen: Chosen = NONE) -> tuple[NoveltyTerm, ...]:
    """The novelty terms of ``cfg.novelty``, weighted as the module docstring lists;
    ``chosen``: the AEs of ``--block`` and ``--mimic`` (``nsjax.driver.selection.read``)."""
    return MODES[cfg.novelty].terms(cfg, obs_size, chosen)


def checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """``[(ok, one-line fix), ...]``: the mode exists, ``--policies`` fits it, its own checks."""
    mode = MODES.get(cfg.novelty)
    if mode is None:
        return [(False, f"--novelty must be one of {', '.join(MODES)}")]
    several = " or ".join(n for n, m in MODES.items() if m.policies)
    blocking = " or ".join(n for n, m in MODES.items() if m.blocks)
    mimicking = " or ".join(n for n, m in MODES.items() if m.mimics)
    return [
        (
            cfg.policies <= 1 or mode.policies,
            f"--policies {cfg.policies} needs --novelty {several} (the archive of earlier "
            "policies); other modes train one policy",
        ),
        (
            not cfg.selection.block or mode.blocks,
            f"--block starts the archive of --novelty {blocking}; --novelty {cfg.novelty} has "
            "no archive: drop --block or train one of those",
        ),
        (
            not cfg.selection.mimic or mode.mimics,
            f"--mimic is the AE of --novelty {mimicking}, not of --novelty {cfg.novelty}: pass "
            f"--novelty {mimicking} or drop --mimic",
        ),
        (
            bool(cfg.selection.mimic) or not mode.mimics,
            f"--novelty {cfg.novelty} needs --mimic RUN:POLICY, the archived policy to behave "
            "like (docs/SELECTION.md)",
        ),
        *mode.checks(cfg),
    ]


def validate(cfg: RunConfig) -> None:
    """Raise ``ValueError`` with a one-line fix for an impossible config: the mode's checks
    (``checks``), then the ones of any run (``nsjax.config.checks``)."""
    for ok, msg in [*checks(cfg), *config_lib.checks(cfg)]:
        if not ok:
            raise ValueError(msg)
