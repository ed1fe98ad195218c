"""Input-size guards: sizes that cannot fit in memory are refused up front, naming the limit and its flag."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

from md3d.errors import InputError


def require_positive_integers(bounds: Any, prefix: str = "") -> None:
    """InputError naming the first field of the dataclass `bounds` that is not a positive integer."""
    for f in fields(bounds):
        value = getattr(bounds, f.name)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InputError(f"{prefix}{f.name}: expected a positive integer, got {value!r}")


@dataclass(frozen=True)
class Limits:
    """Upper bounds on input sizes (config `limits.*`, valued in conf/perception.yaml); each refusal names the
    key that raises it."""

    max_grid_cells: int  # occupancy voxels (grid.shape product)
    max_image_pixels: int  # input image width x height
    max_frames: int  # frames to generate / in a trajectory file

    def __post_init__(self) -> None:
        require_positive_integers(self, "limits.")

    @classmethod
    def from_config(cls, cfg: Any) -> Limits:
        """The `limits` mapping of a config, typed (a missing or unknown key is an InputError)."""
        from md3d.utils.typed import build_dataclass

        return build_dataclass(cls, (cfg.get("limits") if hasattr(cfg, "get") else None) or {}, "limits")

    def check(self, name: str, value: int, what: str) -> None:
        """InputError unless `value` <= the limit `name`."""
        limit = int(getattr(self, name))
        if int(value) > limit:
            raise InputError(f"{what}: {int(value):,} exceeds limits.{name}={limit:,} (it would not fit in "
                             f"memory; raise it with limits.{name}=N if this machine has the memory)")


def check_grid_shape(shape: Sequence[int], limits: Limits) -> None:
    """`grid.shape` (three integers, md3d.perception.GridConfig) within limits.max_grid_cells."""
    dims = [int(d) for d in shape]
    cells = dims[0] * dims[1] * dims[2]
    limits.check("max_grid_cells", cells, f"grid.shape={dims} ({cells:,} voxels)")
