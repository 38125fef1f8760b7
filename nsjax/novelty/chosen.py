"""The archived autoencoders a run starts from: behaviour selection and mimicry (thesis
section 9.3).

The thesis ends on two uses of the archive it had no time to build: *selection*, a run whose
archive starts with chosen AEs of an earlier run, so that it is pushed away from the behaviours
they learned from its first policy on (``--block``: ``ArchiveNovelty``'s ``blocked``), and
*mimicry*, one AE's score inverted, so that a policy is rewarded for behaving like the one it
learned from (``--mimic``: ``nsjax.novelty.mimic``). ``Chosen`` carries their parameters to the
terms (``nsjax.novelty.modes.terms``); ``nsjax.driver.selection`` reads them from the earlier
run and keeps their copy in the new run's directory.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


class Chosen(NamedTuple):
    """The chosen linear AEs (``nsjax.networks.LinearAutoencoder`` parameters, NumPy)."""

    #: ``--block``: the AEs the archive starts with, stacked ``[B, ...]``; None: none
    blocked: Any = None
    #: ``--mimic``: the one AE whose reconstruction is rewarded (unstacked); None: none
    mimic: Any = None

    @property
    def n_blocked(self) -> int:
        """B, the blocked AEs (0 without ``--block``)."""
        if self.blocked is None:
            return 0
        return int(np.shape(self.blocked["params"]["Dense_0"]["kernel"])[0])


NONE = Chosen()

__all__ = ["NONE", "Chosen"]
