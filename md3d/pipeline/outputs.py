"""The files of one sampling run: videos, overlay and condition videos, plan.npz/json, plots, report.html."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.geometry import project, scale_intrinsics
from md3d.pipeline.control import Motion
from md3d.utils.atomic import write_npz_atomic, write_text_atomic
from md3d.viz.overlay import GRIPPER_COLOR, OBJECT_COLOR, draw_tracks, overlay_masks

if TYPE_CHECKING:
    from md3d.pipeline.config import SampleConfig
    from md3d.pipeline.output_keys import HasOutput

STAGE_NAMES = ("approach", "manipulate", "return")


def default_out_dir(cfg: HasOutput) -> str:
    """`out_dir`, else outputs/sample/<date>_<time> for a run and outputs/batch/<jobs file name> for a batch
    (the same folder every time, so rerunning a batch resumes it)."""
    import datetime

    if cfg.output.out_dir:
        return str(cfg.output.out_dir)
    if cfg.batch.batch:
        return str(Path("outputs") / "batch" / Path(str(cfg.batch.batch)).stem)
    return str(Path("outputs") / "sample" / f"{datetime.datetime.now():%Y-%m-%d_%H-%M-%S}")


SAMPLE_KIND = "sample"  # out_dir marker kinds (md3d.utils.atomic): one run / batch job folder, a batch folder
BATCH_KIND = "batch"


def checked_out_dir(cfg: SampleConfig) -> str:
    """`default_out_dir(cfg)` after the shared out_dir policy's boundary check (md3d.utils.atomic.prepare_out_dir):
    a run refuses someone else's folder, a file, or its own earlier output without `overwrite=true`; a batch
    folder is continued (resumed)."""
    from md3d.utils.atomic import prepare_out_dir

    out = default_out_dir(cfg)
    batch = bool(cfg.batch.batch)
    prepare_out_dir(out, BATCH_KIND if batch else SAMPLE_KIND, overwrite=cfg.output.overwrite, resume=batch)
    return out


def video_intrinsics(K: np.ndarray, image_shape: tuple[int, ...], frames_shape: tuple[int, ...]) -> np.ndarray:
    """K for the generated frames' resolution, from K at the input image's resolution."""
    (h, w), (fh, fw) = image_shape[:2], frames_shape[1:3]
    return scale_intrinsics(K, fw / w, fh / h)


def track_pixels(motion: Motion, K_video: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame pixel positions (T, 2) of the gripper and object centres in the generated frames."""
    return {"gripper": project(motion.gripper_xyz, K_video)[0], "object": project(motion.object_xyz, K_video)[0]}


def overlay_video(frames: np.ndarray, motion: Motion, K_video: np.ndarray) -> np.ndarray:
    """Generated frames with the object track (blue) and gripper track (red; disc closed, ring open)."""
    uv = track_pixels(motion, K_video)
    return draw_tracks(frames, [uv["object"], uv["gripper"]], [OBJECT_COLOR, GRIPPER_COLOR],
                       filled=[True, motion.gripper_closed])


def condition_video(first_frame: np.ndarray, masks: np.ndarray) -> np.ndarray:
    """What the model was told: the projected object (blue) and gripper (red) masks over the first frame."""
    return overlay_masks(first_frame, masks)


def plan_arrays(motion: Motion, K: np.ndarray, K_video: np.ndarray) -> dict[str, np.ndarray]:
    """The arrays of plan.npz besides the planner's own: K at image and video resolution, pixel tracks."""
    uv = track_pixels(motion, K_video)
    return {"K": np.asarray(K, np.float32), "K_video": np.asarray(K_video, np.float32),
            "gripper_uv": uv["gripper"].astype(np.float32), "object_uv": uv["object"].astype(np.float32)}


def write_plan_npz(path: Path, motion: Motion, extra: Mapping[str, np.ndarray]) -> None:
    """plan.npz in md3d.planning's Plan.save layout (Plan.load reads it) plus `extra` arrays (K, pixels).

    A planned motion is saved through the planner's own Plan.save; a given trajectory gets the same keys
    (no A* / optimised paths, speeds from the trajectory itself)."""
    if motion.plan is not None:
        motion.plan.save(path)
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    else:
        v = speeds(motion.gripper_xyz).astype(np.float32)
        arrays = {"gripper_xyz": motion.gripper_xyz, "object_xyz": motion.object_xyz,
                  "gripper_closed": motion.gripper_closed, "stage": motion.stage, "speeds_before": v, "speeds_after": v,
                  "adjustments": np.asarray("[]"), "timings": np.asarray("{}")}
    arrays.update(extra)
    write_npz_atomic(path, **arrays)


def plan_summary(motion: Motion, K: np.ndarray, K_video: np.ndarray, timings: Mapping[str, float],
                 radii: Mapping[str, float]) -> dict[str, Any]:
    """plan.json: 3D tracks, closed flags, stages, K, pixel tracks, planner notes and timings."""
    uv = track_pixels(motion, K_video)
    plan = motion.plan
    return {
        "source": motion.source,
        "num_frames": motion.num_frames,
        "gripper_xyz": np.round(motion.gripper_xyz.astype(float), 6).tolist(),
        "object_xyz": np.round(motion.object_xyz.astype(float), 6).tolist(),
        "gripper_closed": motion.gripper_closed.astype(int).tolist(),
        "stage": motion.stage.astype(int).tolist(),
        "stage_names": list(STAGE_NAMES),
        "grasp_frame": motion.grasp_frame,
        "release_frame": motion.release_frame,
        "K": np.asarray(K, float).tolist(),
        "K_video": np.asarray(K_video, float).tolist(),
        "gripper_uv": np.round(uv["gripper"], 3).tolist(),
        "object_uv": np.round(uv["object"], 3).tolist(),
        **{k: float(v) for k, v in radii.items()},
        "adjustments": list(getattr(plan, "adjustments", []) or []),
        "planner_timings": {k: float(v) for k, v in (getattr(plan, "timings", None) or {}).items()},
        "timings": {k: float(v) for k, v in timings.items()},
        **({"trajectory_file": motion.meta["file"]} if "file" in motion.meta else {}),
    }


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write a JSON object atomically, one top-level key per line (arrays stay on their line)."""
    lines = [f" {json.dumps(str(k))}: {json.dumps(v)}" for k, v in data.items()]
    write_text_atomic(path, "{\n" + ",\n".join(lines) + "\n}\n")


def speeds(xyz: np.ndarray) -> np.ndarray:
    """Per-frame speed (distance between consecutive frames; the first frame repeats the second)."""
    d = np.linalg.norm(np.diff(np.asarray(xyz, dtype=np.float64), axis=0), axis=1)
    return np.concatenate([d[:1], d]) if len(d) else np.zeros(len(xyz))
