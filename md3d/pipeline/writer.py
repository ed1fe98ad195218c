"""Write every file of a finished job into its (temporary) output folder, the done marker last."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.io import write_image, write_video
from md3d.pipeline.control import Motion
from md3d.pipeline.episode_io import episode_meta
from md3d.pipeline.folders import DONE_MARKER
from md3d.pipeline.inputs import SampleInputs
from md3d.pipeline.outputs import (
    STAGE_NAMES,
    overlay_video,
    plan_arrays,
    plan_summary,
    video_intrinsics,
    write_json,
    write_plan_npz,
)
from md3d.pipeline.settings import RunInfo
from md3d.pipeline.timing import StageTimer, ordered
from md3d.utils.atomic import write_text_atomic
from md3d.viz.report import scene_payload, write_report

if TYPE_CHECKING:
    from md3d.models.base import GenerationResult
    from md3d.perception import SceneEstimate
    from md3d.pipeline.framing import FrameFit

OUTPUT_FILES = ("video.mp4", "overlay.mp4", "condition.mp4", "plan.npz", "plan.json", "occupancy.npz",
                "scene.ply", "plan_3d.png", "velocity.png", "report.html")


def write_plots(folder: Path, scene: SceneEstimate, motion: Motion) -> None:
    """plan_3d.png (occupancy with the A* and optimised paths) and velocity.png (speed per frame)."""
    from md3d.viz.planning import plot_motion_3d, plot_speeds
    from md3d.viz.table import scene_table_frame

    plot_motion_3d(folder / "plan_3d.png", scene.grid, motion.gripper_xyz, motion.object_xyz, plan=motion.plan,
                   object_voxels=scene.object_voxels, frame=scene_table_frame(scene))
    plot_speeds(folder / "velocity.png", motion.gripper_xyz, plan=motion.plan)


def report_scene(scene: SceneEstimate, motion: Motion) -> dict[str, Any]:
    """The 3D payload of report.html: occupancy, per-frame tracks, the planner's paths, the key points."""
    paths: dict[str, np.ndarray] = {"gripper": motion.gripper_xyz, "object": motion.object_xyz}
    plan = motion.plan
    if plan is not None:
        for kind, arrays in (("initial", plan.initial_paths), ("optimized", plan.optimized_paths)):
            for name, pts in zip(STAGE_NAMES, arrays, strict=False):
                paths[f"{kind} {name}"] = np.asarray(pts)
    from md3d.viz.table import scene_table_frame

    points = {"start": scene.gripper_start, "grasp": scene.grasp_point, "place": scene.place_point}
    table = scene_table_frame(scene)  # up: the table normal, on the camera's side
    payload = scene_payload(scene.grid.occupied, scene.grid.origin, scene.grid.voxel_size, paths, points,
                            object_voxels=scene.object_voxels, up=table.up)
    payload["table_origin"] = [float(v) for v in table.origin]
    return payload


def write_plan_files(folder: Path, info: RunInfo, inputs: SampleInputs, scene: SceneEstimate, motion: Motion,
                     K_video: np.ndarray, frames_shape: tuple[int, ...], gripper_radius: float,
                     timings: dict[str, float], fit: FrameFit | None = None) -> None:
    """plan.npz, plan.json and meta.json (the episode schema's meta of this generated clip); `fit` is the
    md3d.pipeline.framing.FrameFit of the window the video shows (recorded as `frame` / `frame_window`)."""
    fps = info.fps
    radii = {"object_radius": float(scene.object_radius), "gripper_radius": float(gripper_radius)}
    arrays = plan_arrays(motion, scene.K, K_video)
    if fit is not None:
        arrays["frame_window"] = np.asarray([fit.x0, fit.y0, fit.width, fit.height], np.int64)
    write_plan_npz(folder / "plan.npz", motion, arrays)
    summary = plan_summary(motion, scene.K, K_video, timings, radii)
    summary.update(prompt=inputs.prompt, seed=inputs.seed, image=inputs.image_path or "demo",
                   clicks=inputs.click_dict(), fps=fps,
                   warnings=list(info.warnings))
    if fit is not None:
        summary["frame"] = fit.as_dict()
    write_json(folder / "plan.json", summary)
    h, w = frames_shape[1:3]
    write_json(folder / "meta.json", episode_meta(
        inputs.prompt, fps, motion.grasp_frame, motion.release_frame, scene.object_radius, gripper_radius,
        (w, h), info.estimators, seed=inputs.seed, image=inputs.image_path or "demo",
        metric=bool(getattr(scene, "metric", True)), warnings=list(info.warnings),
    ))


def report_facts(info: RunInfo, inputs: SampleInputs, scene: SceneEstimate, motion: Motion, frames_shape: tuple[int, ...],
                 gripper_radius: float, fit: FrameFit | None = None) -> dict[str, Any]:
    """The facts listed beside the 3D view of report.html."""
    t, h, w = frames_shape[:3]
    return {
        "prompt": inputs.prompt,
        "image": inputs.image_path or "built-in demo scene",
        "motion": "planned (A* + optimisation + retiming)" if motion.source == "planner"
        else f"given trajectory ({motion.meta.get('file')})",
        "frames": f"{t} at {w}x{h}, {info.fps:g} fps",
        "frame": fit.describe() if fit is not None else "the whole image",
        "grasp / release frame": f"{motion.grasp_frame} / {motion.release_frame}",
        "object radius": f"{scene.object_radius:.4f}",
        "gripper radius": f"{gripper_radius:.4f}",
        "seed": inputs.seed,
        "weights": info.weights,
        "adjustments": "; ".join(getattr(motion.plan, "adjustments", []) or []) or "none",
    }


def write_outputs(folder: Path, info: RunInfo, inputs: SampleInputs, scene: SceneEstimate, motion: Motion, cond: Any,
                  result: GenerationResult, timer: StageTimer) -> None:
    """Videos, plan files, plots, config.yaml and report.html into `folder` (each timed as an 'outputs/...'
    row of `timer`); done.json last. `cond` is the job's md3d.pipeline.stages.Condition."""
    folder = Path(folder)
    frames = np.asarray(result.frames, dtype=np.uint8)
    K_video = video_intrinsics(cond.trajectory.K, cond.trajectory.size, frames.shape)  # K of the fitted window
    with timer.stage("outputs/videos"):
        overlay = overlay_video(frames, motion, K_video)
        for name, video in (("video", frames), ("overlay", overlay), ("condition", cond.video)):
            write_video(folder / f"{name}.mp4", video, fps=info.fps)
    with timer.stage("outputs/plan files"):
        if inputs.image_path is None:  # the demo scene: keep its image so the run can be repeated by hand
            write_image(folder / "image.png", inputs.image)
        write_plan_files(folder, info, inputs, scene, motion, K_video, frames.shape, cond.gripper_radius,
                         timer.seconds, cond.fit)
        write_text_atomic(folder / "config.yaml", info.settings_yaml)
    if not (folder / "plan_3d.png").is_file():  # run_job writes them right after planning
        with timer.stage("outputs/plots"):
            write_plots(folder, scene, motion)
    with timer.stage("outputs/report"):
        write_report(
            folder / "report.html",
            title=f"md3d sample: {inputs.prompt}",
            videos={"video": frames, "overlay (planned tracks)": overlay,
                    "condition (what the model was told)": cond.video},
            scene=report_scene(scene, motion),
            timings=ordered(timer.seconds),
            settings=info.settings_yaml,
            info=report_facts(info, inputs, scene, motion, frames.shape, cond.gripper_radius, cond.fit),
            images={name: folder / name for name in ("plan_3d.png", "velocity.png", "overlay.png", "occupancy.png")
                    if (folder / name).is_file()},
            warnings=list(info.warnings),
        )
    write_json(folder / DONE_MARKER, {"finished": _dt.datetime.now(_dt.timezone.utc).isoformat(),
                                      "seed": inputs.seed, "motion": motion.source, "files": list(OUTPUT_FILES)})
