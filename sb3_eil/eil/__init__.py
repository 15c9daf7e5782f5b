from sb3_eil.eil.eil import EIL

__all__ = ["EIL"]
