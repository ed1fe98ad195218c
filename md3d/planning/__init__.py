"""Occupancy-aware 3D trajectory planning: occupancy grid, SDF, A*, Eq. 1-5 optimisation, time reallocation."""

from md3d.errors import PlanningError
from md3d.planning.grid import OccupancyGrid
from md3d.planning.planner import Plan, PlannerConfig, make_config, plan_pick_and_place
from md3d.planning.sdf import compute_sdf

__all__ = [
    "OccupancyGrid",
    "Plan",
    "PlannerConfig",
    "PlanningError",
    "compute_sdf",
    "make_config",
    "plan_pick_and_place",
]
