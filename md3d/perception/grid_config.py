"""`GridConfig`: the settings of perception's `grid:` config block (occupancy grid, support plane, completion).

The values are conf/perception.yaml's `grid:` block, the only place they are written: `GridConfig.shipped()`
reads it, `from_any` lays given keys over it, and a run's config (md3d.perception.config) builds it strictly.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from md3d.errors import InputError
from md3d.utils.registry import CONF_DIR

DENSIFY = ("extrude", "column", "poisson", "none")
FITS = ("workspace", "scene")


@dataclass(frozen=True)
class GridConfig:
    """Settings of the `grid:` config block (lengths in voxels unless named otherwise)."""

    shape: tuple[int, int, int]
    bounds: Sequence[Sequence[float]] | None  # [[xmin, ymin, zmin], [xmax, ymax, zmax]], camera metres
    fit: str  # workspace: around the clicks on the support plane | scene: every point's box
    margin: float  # scene fit: fraction of the robust extent added on each side
    workspace_margin: float  # workspace fit: fraction of the clicks' span added on each side ...
    workspace_min_margin: float  # ... and at least this many object radii
    percentile: tuple[float, float]
    densify: str  # extrude | column | poisson | none
    extrude: int  # voxels filled behind each surface voxel along its camera ray
    edge_threshold: float | None  # flying-pixel test: relative depth jump in a 3x3 window
    min_confidence: float
    plane_band: float  # support-plane inlier band, as a fraction of the depth
    plane_samples: int  # pixels (strided) the plane search looks at
    plane_iterations: int  # orientation hypotheses for "up"
    normal_tolerance_deg: float  # surfaces whose normal is this close to "up" can be the support
    num_planes: int  # parallel planes considered (table, floor, shelves)
    min_plane_share: float  # smallest plane kept, relative to the largest parallel one
    local_radius: float  # the support is judged by its inliers this far (x image diagonal) from the click
    background_share: float  # planes across "up" (walls) this large relative to the support are background
    up_hint: tuple[float, float, float]  # tie-breaker between two common orientations
    up_tie_ratio: float  # ... when the runner-up has at least this share of the most common one
    clear_gripper: bool  # remove the clicked gripper's (and arm's) voxels from the obstacles
    round_fit: bool  # a sphere or upright cylinder that fits the object's points gives its box
    half_turn: bool  # otherwise the box's centre is where a half turn hides the visible side behind the surface
    poisson_depth: int
    poisson_density_quantile: float
    seed: int

    def __post_init__(self) -> None:
        shape = tuple(self.shape) if isinstance(self.shape, (list, tuple)) else (self.shape,)
        if len(shape) != 3 or any(isinstance(s, bool) or not isinstance(s, int) or s < 2 for s in shape):
            raise InputError(f"grid.shape: expected three integer sizes >= 2 [D, H, W], got {list(shape)}")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "percentile", tuple(float(p) for p in self.percentile))
        object.__setattr__(self, "up_hint", tuple(float(u) for u in self.up_hint))
        if self.densify not in DENSIFY:
            raise InputError(f"grid.densify: expected extrude, column, poisson or none, got {self.densify!r}")
        if self.fit not in FITS:
            raise InputError(f"grid.fit: expected workspace or scene, got {self.fit!r}")
        if not 0 < self.plane_band < 1:
            raise InputError(f"grid.plane_band: expected a fraction of the depth in (0, 1), got {self.plane_band}")
        if self.extrude < 0:
            raise InputError(f"grid.extrude: expected >= 0 voxels, got {self.extrude}")

    @classmethod
    def shipped(cls, **changes: Any) -> GridConfig:
        """conf/perception.yaml's `grid:` block, with `changes` laid over it."""
        return cls.from_any(changes)

    @classmethod
    def from_any(cls, cfg: GridConfig | Mapping[str, Any] | None) -> GridConfig:
        """A GridConfig as it is; a dict/DictConfig laid over conf/perception.yaml's `grid:` block (unknown
        keys are an InputError); None: that block."""
        from md3d.utils.typed import build_dataclass

        if isinstance(cfg, cls):
            return cfg
        if cfg is not None and not isinstance(cfg, Mapping):
            from omegaconf import DictConfig, OmegaConf

            if not isinstance(cfg, DictConfig):
                raise InputError(f"grid: expected a mapping, got {type(cfg).__name__}")
            cfg = OmegaConf.to_container(cfg, resolve=True)
        return build_dataclass(cls, {**shipped_grid(), **dict(cfg or {})}, "grid")

    def replace(self, **changes: Any) -> GridConfig:
        """A copy with `changes` (validated again)."""
        return dataclasses.replace(self, **changes)


@functools.cache
def _shipped_grid() -> dict[str, Any]:
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(CONF_DIR / "perception.yaml").grid, resolve=True)


def shipped_grid() -> dict[str, Any]:
    """A copy of conf/perception.yaml's `grid:` block."""
    import copy

    return copy.deepcopy(_shipped_grid())
