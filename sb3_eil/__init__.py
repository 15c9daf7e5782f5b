"""sb3-eil: learning from expert interventions (EIL, HG-DAgger, DAgger, BC) for Stable-Baselines3."""

import sb3_eil.envs  # noqa: F401  (registers the sb3_eil/... env ids)

__version__ = "0.1.0"

__all__ = ["__version__"]
