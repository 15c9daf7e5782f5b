"""HG-DAgger (Kelly et al. 2019): the same gate as EIL, learning from the expert's steps only."""

from __future__ import annotations

import numpy as np

from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.common.labeling import INTERVENTION


class HGDAgger(InterventionAlgorithm):
    """HG-DAgger: the expert takes over as in EIL, but only its steps are kept.

    They are INTERVENTION rows, fitted with ``l_C``. The learner's own steps are dropped, so
    nothing teaches it to stay good (the paper's Corollary 2 and Appendix B). Options: see
    :class:`~sb3_eil.common.intervention_algorithm.InterventionAlgorithm`.
    """

    def label_steps(self, intervened: np.ndarray, failed: bool) -> np.ndarray:
        return np.where(intervened, INTERVENTION, 0).astype(np.uint8)
