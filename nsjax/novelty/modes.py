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
  or a sampled trajectory), weight ``KNNConfig.knn_weight``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from nsjax import config as config_lib
from nsjax.config import RunConfig
from nsjax.novelty.archive import ArchiveNovelty
from nsjax.novelty.base import NoveltyTerm
from nsjax.novelty.knn import KNNNovelty
from nsjax.novelty.knn import checks as knn_checks
from nsjax.novelty.lstm import LSTMNovelty


@dataclasses.dataclass(frozen=True)
class Mode:
    """One ``--novelty`` mode."""

    terms: Callable[[RunConfig, int], tuple[NoveltyTerm, ...]]  # (cfg, obs_size) -> terms
    help: str
    #: trains several policies, each against what the earlier ones left (``--policies N``)
    policies: bool = False
    #: the mode's own config checks: ``cfg -> [(ok, one-line fix), ...]``
    checks: Callable[[RunConfig], list[tuple[bool, str]]] = lambda cfg: []


def _archive(cfg: RunConfig, obs_size: int, share: float) -> ArchiveNovelty:
    capacity = config_lib.archive_capacity(cfg)
    return ArchiveNovelty(cfg.archive, obs_size, cfg.n_envs, capacity, share)


def _both(cfg: RunConfig, obs_size: int) -> tuple[NoveltyTerm, ...]:
    w = cfg.archive.both_lstm_weight  # section 8.1: 1/3, the archive 2/3 of alpha
    lstm = dataclasses.replace(cfg.lstm, novelty_weight=w)
    first = cfg.archive.both_lstm_first
    return (_archive(cfg, obs_size, 1.0 - w), LSTMNovelty(lstm, obs_size, first_weight=first))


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
    "none": Mode(lambda cfg, obs_size: (), "PPO on the task reward alone"),
    "lstm": Mode(
        lambda cfg, obs_size: (LSTMNovelty(cfg.lstm, obs_size),),
        "on-policy LSTM-AE novelty (thesis section 7)",
    ),
    "ae": Mode(
        lambda cfg, obs_size: (_archive(cfg, obs_size, 1.0),),
        "between-policy archive of linear AEs (thesis section 6)",
        policies=True,
        checks=_window_fits,
    ),
    "both": Mode(
        _both,
        "the archive and the LSTM-AE together (thesis section 8)",
        policies=True,
        checks=lambda cfg: [*_window_fits(cfg), *_lstm_weight_unused(cfg)],
    ),
    "knn": Mode(
        lambda cfg, obs_size: (KNNNovelty(cfg.knn, cfg.n_envs, config_lib.episode_length(cfg)),),
        "kNN novelty of the final (x, y) or a sampled trajectory (Lehman and Stanley)",
        checks=knn_checks,
    ),
}


def names() -> tuple[str, ...]:
    """The modes ``--novelty`` takes."""
    return tuple(MODES)


def terms(cfg: RunConfig, obs_size: int) -> tuple[NoveltyTerm, ...]:
    """The novelty terms of ``cfg.novelty``, weighted as the module docstring lists."""
    return MODES[cfg.novelty].terms(cfg, obs_size)


def checks(cfg: RunConfig) -> list[tuple[bool, str]]:
    """``[(ok, one-line fix), ...]``: the mode exists, ``--policies`` fits it, its own checks."""
    mode = MODES.get(cfg.novelty)
    if mode is None:
        return [(False, f"--novelty must be one of {', '.join(MODES)}")]
    several = " or ".join(n for n, m in MODES.items() if m.policies)
    return [
        (
            cfg.policies <= 1 or mode.policies,
            f"--policies {cfg.policies} needs --novelty {several} (the archive of earlier "
            "policies); other modes train one policy",
        ),
        *mode.checks(cfg),
    ]


def validate(cfg: RunConfig) -> None:
    """Raise ``ValueError`` with a one-line fix for an impossible config: the mode's checks
    (``checks``), then the ones of any run (``nsjax.config.checks``)."""
    for ok, msg in [*checks(cfg), *config_lib.checks(cfg)]:
        if not ok:
            raise ValueError(msg)
