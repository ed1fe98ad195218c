"""Point-map sources (the `conf/scene/` group): depth files, exact synthetic depth, VGGT, depth models."""

from md3d.perception.sources.depth import DepthSource
from md3d.perception.sources.synthetic import SyntheticSource

__all__ = ["DepthSource", "SyntheticSource", "VGGTSource", "DepthModelSource"]


def __getattr__(name: str):
    # The network-backed sources import torch; load them only when asked for.
    if name == "VGGTSource":
        from md3d.perception.sources.vggt import VGGTSource

        return VGGTSource
    if name == "DepthModelSource":
        from md3d.perception.sources.depth_model import DepthModelSource

        return DepthModelSource
    raise AttributeError(name)
