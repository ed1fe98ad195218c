"""The inference pipeline (paper overview): image + instruction + clicks -> occupancy -> plan -> edited latent
-> generated video, with every intermediate result written so a user can see and trust what happened.

`md3d.pipeline.cli.main(cfg)` is what `sample.py` runs; `run.run_job` chains the five stages of
`stages` (perceive -> plan -> condition -> generate -> write, each callable alone, reporting progress through
`progress`) into one output folder; `batch.run_batch` runs a jobs file (or one slice of it); `settings` reads
the run's typed settings (`RunInfo`) from the Hydra config once; the app (md3d.app) calls the same stages.
"""

from md3d.pipeline.control import Motion, carry_object, motion_from_plan, motion_from_trajectory
from md3d.pipeline.inputs import SampleInputs, demo_inputs, load_inputs, make_inputs

__all__ = [
    "Motion",
    "SampleInputs",
    "carry_object",
    "demo_inputs",
    "load_inputs",
    "make_inputs",
    "motion_from_plan",
    "motion_from_trajectory",
]
