"""How much work one browser request may ask for: frames, denoising steps, planner iterations and path
points, occupancy cells. A client is not the person who started the app, so a page field or a "more settings"
entry cannot make one run take hours of the server's CPU; the server raises a bound with its own option
(`python -m md3d.app max_planner_iterations=N`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from md3d.errors import InputError
from md3d.pipeline.config import SampleConfig
from md3d.utils.limits import require_positive_integers


@dataclass(frozen=True)
class ClientBudget:
    """The largest values a request may set (each a `python -m md3d.app` option of the same name)."""

    max_frames: int = 64  # frames to generate (CogVideoX makes 49, SVD-XT 25)
    max_steps: int = 100  # denoising steps
    max_planner_iterations: int = 2000  # the trajectory optimisation's iterations (the paper's 200)
    max_points_per_path: int = 512  # points of each planned stage
    max_grid_cells: int = 128**3  # occupancy voxels (the shipped grid has 64^3)

    def __post_init__(self) -> None:
        require_positive_integers(self)

    def check(self, cfg: SampleConfig) -> None:
        """InputError naming the first setting of `cfg` over its bound, and the option that raises it."""
        plan = cfg.plan
        asked = (
            ("frames", cfg.run.num_frames, "max_frames"),
            ("denoising steps", cfg.run.num_inference_steps, "max_steps"),
            ("planner.iterations", plan.iterations, "max_planner_iterations"),
            ("planner.points_per_path", plan.points_per_path, "max_points_per_path"),
            ("grid.shape", math.prod(cfg.perception.grid.shape), "max_grid_cells"),
        )
        for what, value, option in asked:
            bound = getattr(self, option)
            if value is not None and value > bound:
                raise InputError(f"{what}: {value} is more than this app runs for one request ({option}={bound}; "
                                 f"the server raises it with python -m md3d.app {option}=N)")
