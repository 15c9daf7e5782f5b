from sb3_eil.hg_dagger.hg_dagger import HGDAgger

__all__ = ["HGDAgger"]
