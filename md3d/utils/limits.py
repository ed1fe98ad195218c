"""Input-size guards: sizes that cannot fit in memory are refused up front, naming the limit and its flag."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from md3d.errors import InputError


@dataclass(frozen=True)
class Limits:
    """Upper bounds on input sizes (config `limits.*`); each refusal names the key that raises it."""

    max_grid_cells: int = 256**3  # occupancy voxels (grid.shape product); 64^3 is the paper's grid
    max_image_pixels: int = 4096 * 4096  # input image width x height
    max_frames: int = 1024  # frames to generate / in a trajectory file

    @classmethod
    def from_config(cls, cfg: Any) -> Limits:
        """The `limits` mapping of a config (absent keys keep their defaults); InputError on a bad entry."""
        given = dict((cfg.get("limits") if hasattr(cfg, "get") else None) or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(given) - names)
        if unknown:
            raise InputError(f"limits: unknown keys {unknown} (known: {sorted(names)})")
        for key, value in given.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"limits.{key}: expected a positive integer, got {value!r}")
        return cls(**given)

    def check(self, name: str, value: int, what: str) -> None:
        """InputError unless `value` <= the limit `name`."""
        limit = int(getattr(self, name))
        if int(value) > limit:
            raise InputError(f"{what}: {int(value):,} exceeds limits.{name}={limit:,} (it would not fit in "
                             f"memory; raise it with limits.{name}=N if this machine has the memory)")


def check_grid_shape(cfg: Any, limits: Limits) -> None:
    """`grid.shape`: three positive integers whose product is within limits.max_grid_cells."""
    grid = cfg.get("grid") if hasattr(cfg, "get") else None
    shape = None if grid is None else grid.get("shape")
    if shape is None:
        return
    dims = list(shape) if not isinstance(shape, (int, str)) else [shape]
    if len(dims) != 3 or any(isinstance(d, bool) or not isinstance(d, int) or d < 1 for d in dims):
        raise InputError(f"grid.shape: expected three positive integers [D, H, W], got {list(dims)}")
    cells = dims[0] * dims[1] * dims[2]
    limits.check("max_grid_cells", cells, f"grid.shape={list(dims)} ({cells:,} voxels)")
