"""Trajectory-conditioned video diffusion backbones (SVD, CogVideoX) as LightningModules on one shared base."""

from md3d.models.base import GenerationResult, VideoBackboneModule
from md3d.models.loading import load_backbone

__all__ = ["GenerationResult", "VideoBackboneModule", "load_backbone"]
