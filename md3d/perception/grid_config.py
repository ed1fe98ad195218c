"""`GridConfig`: the settings of perception's `grid:` config block (occupancy grid, support plane, completion)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

from md3d.errors import InputError


@dataclass
class GridConfig:
    """Settings of the `grid:` config block (lengths in voxels unless named otherwise)."""

    shape: tuple[int, int, int] = (64, 64, 64)
    bounds: Sequence[Sequence[float]] | None = None  # [[xmin, ymin, zmin], [xmax, ymax, zmax]], camera metres
    fit: str = "workspace"  # workspace: around the clicks on the support plane | scene: every point's box
    margin: float = 0.1  # scene fit: fraction of the robust extent added on each side
    workspace_margin: float = 0.15  # workspace fit: fraction of the clicks' span added on each side ...
    workspace_min_margin: float = 1.0  # ... and at least this many object radii
    percentile: tuple[float, float] = (1.0, 99.0)
    densify: str = "extrude"  # extrude | column | poisson | none
    extrude: int = 4  # voxels filled behind each surface voxel along its camera ray
    edge_threshold: float | None = 0.03  # flying-pixel test: relative depth jump in a 3x3 window
    min_confidence: float = 0.0
    plane_band: float = 0.01  # support-plane inlier band, as a fraction of the depth
    plane_samples: int = 20000  # pixels (strided) the plane search looks at
    plane_iterations: int = 300  # orientation hypotheses for "up"
    normal_tolerance_deg: float = 20.0  # surfaces whose normal is this close to "up" can be the support
    num_planes: int = 4  # parallel planes considered (table, floor, shelves)
    min_plane_share: float = 0.05  # smallest plane kept, relative to the largest parallel one
    local_radius: float = 0.2  # the support is judged by its inliers this far (x image diagonal) from the click
    background_share: float = 0.5  # planes across "up" (walls) this large relative to the support are background
    up_hint: tuple[float, float, float] = (0.0, -1.0, 0.0)  # tie-breaker between two common orientations
    up_tie_ratio: float = 0.6  # ... when the runner-up has at least this share of the most common one
    clear_gripper: bool = True  # remove the clicked gripper's (and arm's) voxels from the obstacles
    round_fit: bool = True  # a sphere or upright cylinder that fits the object's points gives its box
    poisson_depth: int = 8
    poisson_density_quantile: float = 0.05
    seed: int = 0

    @classmethod
    def from_any(cls, cfg: GridConfig | Mapping[str, Any] | None) -> GridConfig:
        """Build from a dict/DictConfig (unknown keys are an InputError), a GridConfig, or None (defaults)."""
        if cfg is None:
            return cls()
        if isinstance(cfg, cls):
            return cfg
        if not isinstance(cfg, Mapping):
            from omegaconf import DictConfig, OmegaConf

            if not isinstance(cfg, DictConfig):
                raise InputError(f"grid: expected a mapping, got {type(cfg).__name__}")
            cfg = OmegaConf.to_container(cfg, resolve=True)
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(cfg) - names)
        if unknown:
            raise InputError(f"grid: unknown keys {unknown}; known: {sorted(names)}")
        out = cls(**dict(cfg))
        out.shape = tuple(int(s) for s in out.shape)  # type: ignore[assignment]
        if len(out.shape) != 3 or min(out.shape) < 2:
            raise InputError(f"grid.shape: expected three sizes >= 2, got {out.shape}")
        if out.densify not in ("extrude", "column", "poisson", "none"):
            raise InputError(f"grid.densify: expected extrude, column, poisson or none, got {out.densify!r}")
        if out.fit not in ("workspace", "scene"):
            raise InputError(f"grid.fit: expected workspace or scene, got {out.fit!r}")
        if not 0 < out.plane_band < 1:
            raise InputError(f"grid.plane_band: expected a fraction of the depth in (0, 1), got {out.plane_band}")
        if out.extrude < 0:
            raise InputError(f"grid.extrude: expected >= 0 voxels, got {out.extrude}")
        return out
