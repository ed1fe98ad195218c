"""Trajectory-conditioned video diffusion backbones (SVD, CogVideoX) as LightningModules on one shared base.

The names below load on first use, so the typed configs (`md3d.models.config`) import without torch and
Lightning (sample.py validates its config before it takes the output lock).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from md3d.models.base import GenerationResult, VideoBackboneModule
    from md3d.models.loading import load_backbone

__all__ = ["GenerationResult", "VideoBackboneModule", "load_backbone"]


def __getattr__(name: str) -> Any:
    if name in ("GenerationResult", "VideoBackboneModule"):
        from md3d.models import base

        return getattr(base, name)
    if name == "load_backbone":
        from md3d.models.loading import load_backbone

        return load_backbone
    raise AttributeError(name)
