"""Behaviour selection and mimicry's config (thesis section 9.3, docs/SELECTION.md): the mimic
term's (``nsjax.novelty.mimic``: its weight ``mimic_weight``, the AE it mimics) and the AEs of
``--block`` the archive starts from (``nsjax.novelty.archive``); the AEs are read by
``nsjax.driver.selection``.

JAX-free, so ``nsjax.config`` (whose ``RunConfig.selection`` it is) loads no JAX; its fields are
``train.py``'s flags (``nsjax.config.add_arguments``).
"""

from __future__ import annotations

from dataclasses import dataclass

from nsjax.options import option as _f


@dataclass(frozen=True)
class SelectionConfig:
    """Behaviour selection and mimicry (thesis section 9.3, docs/SELECTION.md): a run that starts
    from the linear AEs an earlier run archived."""

    block: str = _f(
        "",
        "RUN[:POLICY,...]: --novelty ae or both start the archive with the linear AEs of these "
        "policies of the earlier run RUN (none given: every AE of its archive), so the archive's "
        "novelty and alpha apply from policy 0 on and the new policies are pushed away from "
        "them; the AEs are copied into the run (checkpoints/chosen)",
    )
    mimic: str = _f(
        "",
        "RUN:POLICY: --novelty mimic rewards the windows that the AE of policy POLICY of the "
        "earlier run RUN reconstructs well (eq. 15 inverted); the AE is copied into the run",
    )
    mimic_weight: float = _f(
        0.5,
        "--novelty mimic: reward = (1 - w) r_task + w * r_mimic, r_mimic = -f_n(x) of eq. 15 "
        "(x the chosen AE's error of the window, mu and sigma the running statistics of x), in "
        "(-1, 1), positive where the window is reconstructed better than on average",
    )
    source_seed: int = _f(0, "the seed of the --block or --mimic run whose AEs are taken")
    copied: str = _f(
        "",
        "the run directory whose checkpoints/chosen holds the chosen AEs already (a --procs "
        "process: the sweep's); empty: read them from the runs --block and --mimic name",
        cli=False,
    )


def parse_choice(spec: str) -> tuple[str, tuple[int, ...] | None]:
    """``RUN[:POLICY,...]`` (``--block``, ``--mimic``) -> ``(RUN, (POLICY, ...))``, or
    ``(RUN, None)`` without policies; a colon whose tail is not comma-separated integers
    belongs to RUN."""
    run, sep, tail = spec.rpartition(":")
    parts = tail.split(",")
    if sep and run and all(x.strip().isdigit() for x in parts):
        return run, tuple(int(x) for x in parts)
    return spec, None
