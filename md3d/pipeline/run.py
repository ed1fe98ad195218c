"""One sampling job end to end: the five stages of md3d.pipeline.stages chained into one output folder.

Every file goes into a temporary folder beside `out_dir` that is renamed into place only when the job has
finished, so a failed or interrupted job never leaves a folder that looks complete. With `keep_failed`, a
job that fails after perception keeps what it made (mask.png, overlay.png, the plan) in `<out_dir>.failed`,
a marked md3d folder of its own kind, so the user can see why.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from md3d.pipeline import stages
from md3d.pipeline.control import Motion
from md3d.pipeline.folders import DONE_MARKER, first_frame_mask, is_done
from md3d.pipeline.generator import LazyGenerator
from md3d.pipeline.inputs import SampleInputs
from md3d.pipeline.outputs import SAMPLE_KIND
from md3d.pipeline.progress import Reporter, quiet
from md3d.pipeline.settings import RunInfo, gripper_radius, model_frame, num_frames, run_info
from md3d.pipeline.timing import StageTimer
from md3d.utils.atomic import atomic_dir, describe_existing
from md3d.utils.seed import seed_everything

if TYPE_CHECKING:
    from md3d.perception import SceneEstimate
    from md3d.pipeline.config import SampleConfig
    from md3d.pipeline.stages import Condition

__all__ = ["DONE_MARKER", "FAILED_KIND", "JobResult", "failed_dir", "first_frame_mask", "is_done", "run_job"]

FAILED_KIND = "sample-failed"  # the marker kind of `<out_dir>.failed`

StageHook = Callable[[str, Any], None]


@dataclass
class JobResult:
    """Where a finished job's files are, what it took, and what each stage produced."""

    out_dir: Path
    timings: dict[str, float]
    motion: Motion
    num_frames: int
    info: RunInfo | None = None
    scene: SceneEstimate | None = None
    condition: Condition | None = None


def _noop(stage: str, value: Any) -> None:
    return None


def failed_dir(out_dir: str | Path) -> Path:
    """Where a failed job's perception and planning outputs are kept: `<out_dir>.failed`."""
    out = Path(out_dir)
    return out.with_name(out.name + ".failed")


def _keep_failed(tmp: Path, out_dir: Path) -> Path | None:
    """Move the failed job's temporary folder to `<out_dir>.failed` (replacing only an earlier failed md3d
    run there); None when nothing worth keeping was made or that place holds something else."""
    from md3d.utils.atomic import write_marker

    if not (tmp / "mask.png").is_file():
        return None
    target = failed_dir(out_dir)
    if describe_existing(target, FAILED_KIND) is not None:
        return None
    write_marker(tmp, FAILED_KIND)
    if target.exists():
        shutil.rmtree(target)
    os.replace(tmp, target)
    return target


@contextlib.contextmanager
def _failed_outputs(tmp: Path, out_dir: Path, keep: bool) -> Iterator[None]:
    """On an error inside: keep `tmp` as `<out_dir>.failed` (when `keep`), say where on stderr, re-raise."""
    try:
        yield
    except Exception:  # an interrupt (Ctrl-C) is not a failure to look into
        kept = _keep_failed(tmp, out_dir) if keep else None
        if kept is not None:
            print(f"md3d: the failed run's perception and planning outputs are in {kept}", file=sys.stderr,
                  flush=True)
        raise


COMPILING = "compiling kernels"


@contextlib.contextmanager
def _stage(timer: StageTimer, name: str) -> Iterator[None]:
    """Time stage `name` without the numba compilation inside it, which goes to its own row (and a line)."""
    from md3d.pipeline.jit import compile_clock

    with compile_clock() as compiled, timer.stage(name):
        yield
    if compiled[0] > 0.01:
        timer.add(name, -compiled[0])
        timer.add(COMPILING, compiled[0])
        if compiled[0] > 0.5:
            print(f"md3d: numba compiled kernels for {compiled[0]:.1f} s during {name} (its own row in the table; "
                  "`make install` compiles them ahead)", file=sys.stderr, flush=True)


def run_job(cfg: SampleConfig, inputs: SampleInputs, generators: LazyGenerator, out_dir: str | Path,
            settings_yaml: str = "", timer: StageTimer | None = None, report: Reporter = quiet,
            on_stage: StageHook = _noop, keep_failed: bool = False) -> JobResult:
    """Run one job into `out_dir` (atomically) and return its timings; raises md3d errors on bad input.

    `report(stage, done, total)` follows the stages and denoising steps; `on_stage(name, value)` receives
    each stage's result as it finishes (the app shows them). The trajectory condition is built and checked
    right after planning, and the backbone is loaded (once, by `generators`) only after that, so bad clicks,
    an unreachable target or an object outside the model's frame fail in seconds. Each stage's time is
    measured around that stage alone; numba's first-use compilation is its own row."""
    from md3d.pipeline.jit import compile_notice
    from md3d.pipeline.writer import write_plots

    timer = timer or StageTimer()
    out_dir = Path(out_dir)
    seed_everything(inputs.seed)
    frame_hw, fit_mode = model_frame(cfg), cfg.run.frame_fit
    with atomic_dir(out_dir, kind=SAMPLE_KIND) as tmp, _failed_outputs(tmp, out_dir, keep_failed):
        with timer.stage(COMPILING):
            compiled = compile_notice()
        if not compiled:
            timer.seconds.pop(COMPILING, None)
        with _stage(timer, "perception"):
            scene = stages.perceive(cfg, inputs, report)
        with timer.stage("outputs"), timer.stage("outputs/scene files"):
            stages.write_scene(tmp, inputs, scene)
        on_stage("perceive", scene)
        with _stage(timer, "planning"):
            motion = stages.plan(cfg, scene, num_frames(cfg), report)
        info = run_info(cfg, inputs.image_path, motion.source, settings_yaml)
        radius = gripper_radius(cfg, scene)
        with timer.stage("outputs"), timer.stage("outputs/plots"):  # plan_3d.png, velocity.png: kept on failure
            write_plots(tmp, scene, motion)
        on_stage("plan", motion)
        with timer.stage("editing"):  # the window and its check; the model's own editing is added below
            framed = stages.frame(inputs, scene, motion, radius, frame_hw, fit_mode)
        module = generators.get(timer)
        with timer.stage("editing"):  # the preview of the painted regions
            cond = stages.condition(module, inputs, scene, motion, radius, report, framed=framed)
        on_stage("condition", cond)
        start = time.perf_counter()
        result = stages.generate(module, cond, cfg.run.num_inference_steps, cfg.run.guidance_scale, report)
        wall = time.perf_counter() - start
        for name, sec in stages.split_generation_time(wall, getattr(result, "timings", None)).items():
            timer.add(name, sec)
        on_stage("generate", result)
        with timer.stage("outputs"):
            stages.write(tmp, info, inputs, scene, motion, cond, result, timer, report)
    on_stage("write", out_dir)
    return JobResult(out_dir, dict(timer.seconds), motion, motion.num_frames, info, scene, cond)
