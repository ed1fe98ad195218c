"""Occupancy-aware 3D trajectory planning: occupancy grid, SDF, A*, Eq. 1-5 optimisation, time reallocation."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from md3d.errors import PlanningError
from md3d.planning.config import PlannerConfig, make_config

if TYPE_CHECKING:  # for type checkers and the API reference
    from md3d.planning.grid import OccupancyGrid
    from md3d.planning.planner import Plan, plan_pick_and_place
    from md3d.planning.sdf import compute_sdf

# The numba kernels are imported on first use, so the settings (and the typed run configuration) import fast.
_MODULE_OF = {"OccupancyGrid": "grid", "Plan": "planner", "plan_pick_and_place": "planner", "compute_sdf": "sdf"}

__all__ = [
    "OccupancyGrid",
    "Plan",
    "PlannerConfig",
    "PlanningError",
    "compute_sdf",
    "make_config",
    "plan_pick_and_place",
]


def __getattr__(name: str) -> Any:
    if name in _MODULE_OF:
        return getattr(importlib.import_module(f"md3d.planning.{_MODULE_OF[name]}"), name)
    raise AttributeError(name)
