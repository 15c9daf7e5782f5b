"""sb3-eil: learning from expert interventions (EIL, HG-DAgger, DAgger, BC) for Stable-Baselines3.

``import sb3_eil`` registers the ``sb3_eil/...`` env ids by string entry points, importing no
task module. The algorithms, and torch with them, are imported on first access (PEP 562).
"""

from typing import TYPE_CHECKING

from sb3_eil import envs  # noqa: F401  (registers the sb3_eil/... env ids)
from sb3_eil.lazy import lazy_attributes

if TYPE_CHECKING:
    from sb3_eil.bc import BC
    from sb3_eil.dagger import DAgger
    from sb3_eil.eil import EIL
    from sb3_eil.hg_dagger import HGDAgger

__version__ = "0.2.0"

__all__ = ["BC", "EIL", "DAgger", "HGDAgger", "__version__"]

__getattr__, __dir__ = lazy_attributes(
    __name__, {"BC": "sb3_eil.bc", "DAgger": "sb3_eil.dagger", "EIL": "sb3_eil.eil", "HGDAgger": "sb3_eil.hg_dagger"}
)
