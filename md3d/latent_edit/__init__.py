"""Trajectory-to-latent conditioning (paper: 3D-to-2D trajectory representation), shared by training and sampling.

Spheres around the object and the gripper are projected to circles at latent resolution, pooled latent
vectors are painted into those circles on top of the first-frame latent, and the result is aligned in time
with the backbone's latent layout (identity for SVD, 49 -> 13 pooling for CogVideoX).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from md3d.latent_edit.condition import TrajectoryCondition
from md3d.latent_edit.settings import GripperLatentConfig, ObjectLatentConfig

if TYPE_CHECKING:  # for type checkers and the API reference
    from md3d.latent_edit.edit import (
        LatentVectors,
        build_edited_latent,
        build_pooled_edited_latent,
        condition_masks,
        gripper_vectors,
        latent_vectors,
        source_fill,
        trajectory_masks,
    )
    from md3d.latent_edit.pooling import pool_object_vector, pool_region_vector, resize_mask
    from md3d.latent_edit.projection import circle_masks, project_spheres
    from md3d.latent_edit.temporal import cogvideox_temporal_pool, pad_latent_frames, unpad_latent_frames

# The torch code is imported on first use, so the settings (and the typed configs built on them) import fast.
_LAZY = {
    "edit": ("LatentVectors", "build_edited_latent", "build_pooled_edited_latent", "condition_masks",
             "gripper_vectors", "latent_vectors", "source_fill", "trajectory_masks"),
    "pooling": ("pool_object_vector", "pool_region_vector", "resize_mask"),
    "projection": ("circle_masks", "project_spheres"),
    "temporal": ("cogvideox_temporal_pool", "pad_latent_frames", "unpad_latent_frames"),
}
_MODULE_OF = {name: module for module, names in _LAZY.items() for name in names}

__all__ = [
    "GripperLatentConfig",
    "LatentVectors",
    "ObjectLatentConfig",
    "TrajectoryCondition",
    "build_edited_latent",
    "build_pooled_edited_latent",
    "circle_masks",
    "cogvideox_temporal_pool",
    "condition_masks",
    "gripper_vectors",
    "latent_vectors",
    "pad_latent_frames",
    "pool_object_vector",
    "pool_region_vector",
    "project_spheres",
    "resize_mask",
    "source_fill",
    "trajectory_masks",
    "unpad_latent_frames",
]


def __getattr__(name: str) -> Any:
    if name in _MODULE_OF:
        return getattr(importlib.import_module(f"md3d.latent_edit.{_MODULE_OF[name]}"), name)
    raise AttributeError(name)
