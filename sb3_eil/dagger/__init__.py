from sb3_eil.dagger.dagger import DAgger

__all__ = ["DAgger"]
