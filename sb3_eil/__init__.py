"""sb3-eil: learning from expert interventions (EIL, HG-DAgger, DAgger, BC) for Stable-Baselines3."""

import sb3_eil.envs  # noqa: F401  (registers the sb3_eil/... env ids and their experts)
from sb3_eil.bc import BC
from sb3_eil.dagger import DAgger
from sb3_eil.eil import EIL
from sb3_eil.hg_dagger import HGDAgger

__version__ = "0.1.0"

__all__ = ["BC", "EIL", "DAgger", "HGDAgger", "__version__"]
