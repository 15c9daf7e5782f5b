"""The algorithm table: each algorithm's name on a command line and in a zoo config.

``sb3-eil`` (:mod:`sb3_eil.cli`) and the rl_zoo3 hook (:mod:`sb3_eil.zoo`) share it, so neither
face imports the other. The hook adds it to rl_zoo3's ``ALGOS``. The keys are in rl-zoo's style
(lower case, ``_`` between words). They name the shipped configs ``sb3_eil/zoo_configs/<key>.yml``.
"""

from __future__ import annotations

from sb3_eil.bc import BC
from sb3_eil.common.intervention_algorithm import InterventionAlgorithm
from sb3_eil.dagger import DAgger
from sb3_eil.eil import EIL
from sb3_eil.hg_dagger import HGDAgger

#: ``--algo`` key -> algorithm class.
ALGOS: dict[str, type[InterventionAlgorithm]] = {"eil": EIL, "hg_dagger": HGDAgger, "dagger": DAgger, "bc": BC}
