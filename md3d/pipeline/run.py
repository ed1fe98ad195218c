"""One sampling job end to end: the five stages of md3d.pipeline.stages chained into one output folder.

Every file goes into a temporary folder beside `out_dir` that is renamed into place only when the job has
finished, so a failed or interrupted job never leaves a folder that looks complete.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from md3d.pipeline import stages
from md3d.pipeline.control import Motion
from md3d.pipeline.folders import DONE_MARKER, first_frame_mask, is_done
from md3d.pipeline.generator import LazyGenerator
from md3d.pipeline.inputs import SampleInputs
from md3d.pipeline.outputs import SAMPLE_KIND
from md3d.pipeline.progress import Reporter, quiet
from md3d.pipeline.settings import RunInfo, gripper_radius, num_frames, run_info
from md3d.pipeline.timing import StageTimer
from md3d.utils.atomic import atomic_dir
from md3d.utils.seed import seed_everything

__all__ = ["DONE_MARKER", "JobResult", "first_frame_mask", "is_done", "run_job"]

StageHook = Callable[[str, Any], None]


@dataclass
class JobResult:
    """Where a finished job's files are, what it took, and what each stage produced."""

    out_dir: Path
    timings: dict[str, float]
    motion: Motion
    num_frames: int
    info: RunInfo | None = None
    scene: Any = None
    condition: Any = None


def _noop(stage: str, value: Any) -> None:
    return None


def run_job(cfg: Any, inputs: SampleInputs, generators: LazyGenerator, out_dir: str | Path,
            settings_yaml: str = "", timer: StageTimer | None = None, report: Reporter = quiet,
            on_stage: StageHook = _noop) -> JobResult:
    """Run one job into `out_dir` (atomically) and return its timings; raises md3d errors on bad input.

    `report(stage, done, total)` follows the stages and denoising steps; `on_stage(name, value)` receives
    each stage's result as it finishes (the app shows them). The backbone is loaded (once, by `generators`)
    only after perception and planning have succeeded, so bad clicks or an unreachable target fail in seconds."""
    timer = timer or StageTimer()
    out_dir = Path(out_dir)
    seed_everything(inputs.seed)
    with atomic_dir(out_dir, kind=SAMPLE_KIND) as tmp:
        with timer.stage("perception"):
            scene = stages.perceive(cfg, inputs, report)
        with timer.stage("outputs"), timer.stage("outputs/scene files"):
            stages.write_scene(tmp, inputs, scene)
        on_stage("perceive", scene)
        with timer.stage("planning"):
            motion = stages.plan(cfg, scene, num_frames(cfg), report)
        on_stage("plan", motion)
        info = run_info(cfg, inputs.image_path, motion.source, settings_yaml)
        radius = gripper_radius(cfg, scene)
        module = generators.get(timer)
        with timer.stage("editing"):  # the preview of the painted regions; the model's own editing is added below
            cond = stages.condition(module, inputs, scene, motion, radius, report)
        on_stage("condition", cond)
        start = time.perf_counter()
        result = stages.generate(module, cond, cfg.get("num_inference_steps"), cfg.get("guidance_scale"), report)
        wall = time.perf_counter() - start
        for name, sec in stages.split_generation_time(wall, getattr(result, "timings", None)).items():
            timer.add(name, sec)
        on_stage("generate", result)
        with timer.stage("outputs"):
            stages.write(tmp, info, inputs, scene, motion, cond, result, timer, report)
    on_stage("write", out_dir)
    return JobResult(out_dir, dict(timer.seconds), motion, motion.num_frames, info, scene, cond)
