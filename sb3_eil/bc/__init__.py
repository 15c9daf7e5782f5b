from sb3_eil.bc.bc import BC

__all__ = ["BC"]
