"""The short name of :mod:`sb3_eil.common.sb3_adapter`; ``SB3Base`` is :class:`SB3Adapter`."""

from sb3_eil.common.sb3_adapter import SB3Adapter

SB3Base = SB3Adapter

__all__ = ["SB3Adapter", "SB3Base"]
