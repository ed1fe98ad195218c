"""One sampling job end to end: perception -> motion (plan or given trajectory) -> generation -> outputs.

Every file goes into a temporary folder beside `out_dir` that is renamed into place only when the job has
finished, so a failed or interrupted job never leaves a folder that looks complete.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.pipeline.control import Motion, motion_from_plan, motion_from_trajectory
from md3d.pipeline.generator import LazyGenerator, checkpoint
from md3d.pipeline.inputs import SampleInputs
from md3d.pipeline.outputs import SAMPLE_KIND
from md3d.pipeline.timing import StageTimer
from md3d.utils.atomic import atomic_dir
from md3d.utils.seed import seed_everything

DONE_MARKER = "done.json"


@dataclass
class JobResult:
    """Where a finished job's files are and what it took."""

    out_dir: Path
    timings: dict[str, float]
    motion: Motion
    num_frames: int


def _get(cfg: Any, key: str, default: Any = None) -> Any:
    value = cfg.get(key, default) if hasattr(cfg, "get") else getattr(cfg, key, default)
    return default if value is None else value


def scene_config(cfg: Any, inputs: SampleInputs) -> Any:
    """The point-map source for this job; a user image needs one that does not fall back to the demo scene."""
    scene = cfg.scene
    target = str(_get(scene, "_target_", ""))
    if target.endswith("SyntheticSource") and inputs.scene_arrays and _get(scene, "depth") is None:
        from omegaconf import OmegaConf

        return {**OmegaConf.to_container(scene, resolve=True), **inputs.scene_arrays}  # demo: rendered once
    if inputs.image_path is not None and target.endswith("SyntheticSource") and _get(scene, "depth") is None:
        raise InputError(
            f"image={inputs.image_path}: say where its 3D comes from: scene=depth scene.depth=FILE "
            "scene.intrinsics=[fx,fy,cx,cy] (an RGB-D frame), or scene=vggt / scene=depth_model"
        )
    return scene


def perceive_scene(cfg: Any, inputs: SampleInputs) -> Any:
    """Stage 1: the image's occupancy, object mask and 3D object/target/grasp/gripper (md3d.perception)."""
    from md3d.perception import perceive

    return perceive(inputs.image, scene_config(cfg, inputs), inputs.clicks, cfg.get("grid"), cfg.get("segmenter"))


def plan_motion(cfg: Any, scene: Any, num_frames: int | None) -> Motion:
    """Stage 2: the 3D motion: the three-stage planner (keypoint/affordance control) or a trajectory file."""
    if cfg.get("trajectory"):
        motion = motion_from_trajectory(cfg.trajectory, scene.points, scene.object_centre, scene.grasp_point,
                                        scene.place_point)
        if num_frames is not None and motion.num_frames != num_frames:
            raise InputError(f"trajectory: {cfg.trajectory} has {motion.num_frames} points but {num_frames} frames "
                             f"are asked for; give one point per frame (or leave num_frames unset)")
        return motion
    from md3d.planning import make_config, plan_pick_and_place

    plan = plan_pick_and_place(
        scene.grid,
        start=scene.gripper_start,
        grasp=scene.grasp_point,
        place=scene.place_point,
        num_frames=int(num_frames),
        object_voxels=scene.object_voxels,
        config=make_config(cfg.get("planner"), cfg.get("velocity")),
        object_centre=scene.object_centre,  # differs from the grasp point under affordance control
    )
    return motion_from_plan(plan)


def num_frames(cfg: Any) -> int | None:
    """Frames to generate: `num_frames`, else the backbone's; None with a trajectory file (its own length)."""
    if cfg.get("num_frames"):
        return int(cfg.num_frames)
    if cfg.get("trajectory"):
        return None
    value = (cfg.get("backbone") or {}).get("num_frames")
    ckpt = checkpoint(cfg)
    if ckpt:  # an export knows its own frame count
        from md3d.models.loading import read_export_meta

        value = read_export_meta(ckpt).get("config", {}).get("num_frames", value)
    if value is None:
        raise InputError("num_frames: not set and the backbone config has no num_frames")
    return int(value)


def gripper_radius(cfg: Any, scene: Any) -> float:
    """The gripper sphere's radius in the scene's units: `gripper_radius` metres (as in the training data);
    for an up-to-scale scene (VGGT) scaled by its median depth over `nominal_depth`, as curation does."""
    radius = float(_get(cfg, "gripper_radius", 0.03))
    if getattr(scene, "metric", True):
        return radius
    depth = scene.points[..., 2][scene.valid]
    return radius * float(np.median(depth)) / float(_get(cfg, "nominal_depth", 0.75))


def generate_video(generator: Any, cfg: Any, inputs: SampleInputs, scene: Any, motion: Motion,
                   radius: float) -> Any:
    """Stage 3+4: edited latent from the motion, then the backbone's sampling loop (module.generate)."""
    return generator.generate(
        image=inputs.image,
        K=scene.K,
        gripper_xyz=motion.gripper_xyz,
        object_xyz=motion.object_xyz,
        closed=motion.closed,
        object_mask=scene.object_mask,
        object_radius=float(scene.object_radius),
        gripper_radius=radius,
        prompt=inputs.prompt,
        seed=inputs.seed,
        num_inference_steps=cfg.get("num_inference_steps"),
        guidance_scale=cfg.get("guidance_scale"),
    )


@contextlib.contextmanager
def timed_editing(generator: Any, sink: dict[str, float]) -> Iterator[None]:
    """Time the backbone's latent editing (`condition_from_tracks`: projection, pooling, painting, temporal
    alignment) inside generate() by wrapping that one method on this instance for the duration."""
    original = getattr(generator, "condition_from_tracks", None)
    if original is None:
        yield
        return

    def timed(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            sink["edit"] = sink.get("edit", 0.0) + time.perf_counter() - start

    generator.condition_from_tracks = timed
    try:
        yield
    finally:
        del generator.condition_from_tracks


def split_generation_time(wall: float, model_timings: dict[str, float] | None, edit: float) -> dict[str, float]:
    """Split generate()'s wall time into 'editing' and 'generation' (the rest), keeping the model's own
    breakdown as 'generation/<part>' rows (its 'encode' includes the editing, which is taken out of it)."""
    parts = {k: float(v) for k, v in (model_timings or {}).items() if k != "total"}
    editing = parts.pop("edit", edit)
    if "encode" in parts:
        parts["encode"] = max(parts["encode"] - editing, 0.0)
    out = {"editing": editing, "generation": max(wall - editing, 0.0)}
    out.update({f"generation/{k}": v for k, v in parts.items()})
    return out


def run_job(cfg: Any, inputs: SampleInputs, generators: LazyGenerator, out_dir: str | Path,
            settings_yaml: str = "", timer: StageTimer | None = None) -> JobResult:
    """Run one job into `out_dir` (atomically) and return its timings; raises md3d errors on bad input.

    The backbone is loaded (once, by `generators`) only after perception and planning have succeeded, so
    bad clicks or an unreachable target fail in seconds."""
    from md3d.perception import save_scene
    from md3d.pipeline.writer import write_outputs

    timer = timer or StageTimer()
    out_dir = Path(out_dir)
    seed_everything(inputs.seed)
    with atomic_dir(out_dir, kind=SAMPLE_KIND) as tmp:
        with timer.stage("perception"):
            scene = perceive_scene(cfg, inputs)
        with timer.stage("outputs"), timer.stage("outputs/scene files"):
            save_scene(scene, tmp, inputs.image)
        with timer.stage("planning"):
            motion = plan_motion(cfg, scene, num_frames(cfg))
        radius = gripper_radius(cfg, scene)
        generator = generators.get(timer)
        edit: dict[str, float] = {}
        start = time.perf_counter()
        with timed_editing(generator, edit):
            result = generate_video(generator, cfg, inputs, scene, motion, radius)
        wall = time.perf_counter() - start
        for name, sec in split_generation_time(wall, getattr(result, "timings", None), edit.get("edit", 0.0)).items():
            timer.add(name, sec)
        with timer.stage("outputs"):
            write_outputs(tmp, cfg, inputs, scene, motion, result, radius, timer, settings_yaml)
    return JobResult(out_dir, dict(timer.seconds), motion, motion.num_frames)


def is_done(folder: Path) -> bool:
    """True when `folder` holds a finished job (its done marker is written last, inside the atomic folder)."""
    return (Path(folder) / DONE_MARKER).is_file()


def first_frame_mask(mask: np.ndarray, frames_shape: tuple[int, ...]) -> np.ndarray:
    """The object mask resized (nearest) to the generated frames' resolution."""
    h, w = frames_shape[1:3]
    m = np.asarray(mask, dtype=bool)
    rows = np.minimum((np.arange(h) * m.shape[0]) // h, m.shape[0] - 1)
    cols = np.minimum((np.arange(w) * m.shape[1]) // w, m.shape[1] - 1)
    return m[rows][:, cols]
