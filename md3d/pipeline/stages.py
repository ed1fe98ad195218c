"""The sampling pipeline as five stages, each callable alone: perceive -> plan -> condition -> generate -> write.

Each takes an optional `report(stage, done, total)` (md3d.pipeline.progress) and returns a plain result:
`perceive` a SceneEstimate, `plan` a Motion, `condition` a Condition, `generate` the backbone's
GenerationResult, `write` the folder. `md3d.pipeline.run.run_job` chains them for sample.py and the app.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.errors import InputError
from md3d.latent_edit.condition import TrajectoryCondition
from md3d.pipeline.control import Motion, motion_from_plan, motion_from_trajectory
from md3d.pipeline.framing import FrameFit, check_object_in_frame, fit_condition
from md3d.pipeline.inputs import SampleInputs, user_scene_config
from md3d.pipeline.progress import Reporter, quiet, step_reporter
from md3d.pipeline.settings import RunInfo

if TYPE_CHECKING:
    from md3d.models.base import GenerationResult, VideoBackboneModule
    from md3d.perception import SceneEstimate
    from md3d.pipeline.config import SampleConfig
    from md3d.pipeline.timing import StageTimer


@dataclass
class Condition:
    """What the backbone is asked to follow: the input image's window with the frame's aspect ratio
    (md3d.pipeline.framing), the typed trajectory in it (md3d.latent_edit), the prompt and seed; plus the
    painted regions and their preview video."""

    image: np.ndarray  # (H1, W1, 3) uint8, the window of the input image the video shows
    trajectory: TrajectoryCondition  # K, tracks, closed flags, object mask, radii at the window's resolution
    prompt: str
    seed: int
    frames_shape: tuple[int, int, int]  # (T, H, W) of the video to generate
    masks: np.ndarray  # (T, h, w) uint8 painted regions at latent resolution: 0 none, 1 object, 2 gripper
    video: np.ndarray  # (T, H, W, 3) the masks over the first frame (condition.mp4)
    fit: FrameFit | None = None  # where the window lies in the input image

    @property
    def gripper_radius(self) -> float:
        """The gripper sphere's radius (scene units)."""
        return self.trajectory.gripper_radius


def scene_config(cfg: SampleConfig, inputs: SampleInputs) -> Mapping[str, Any]:
    """The point-map source for this job; a user image needs one that does not fall back to the demo scene."""
    scene = cfg.perception.scene
    target = str(scene.get("_target_", ""))
    if target.endswith("SyntheticSource") and inputs.scene_arrays and scene.get("depth") is None:
        return {**scene, **inputs.scene_arrays}  # the demo: rendered once
    if inputs.image_path is not None:
        return user_scene_config(cfg, inputs.image_path)
    return scene


def perceive(cfg: SampleConfig, inputs: SampleInputs, report: Reporter = quiet) -> SceneEstimate:
    """Stage 1: the image's occupancy, object mask and 3D object/target/grasp/gripper (md3d.perception)."""
    from md3d.perception import perceive as perceive_image
    from md3d.pipeline.jit import compile_notice

    report("perceive", 0, 1)
    compile_notice()  # run_job times it on its own line first; here for callers of this stage alone
    scene = perceive_image(inputs.image, scene_config(cfg, inputs), inputs.clicks, cfg.perception.grid,
                           cfg.perception.segmenter)
    report("perceive", 1, 1)
    return scene


def plan(cfg: SampleConfig, scene: SceneEstimate, num_frames: int | None, report: Reporter = quiet) -> Motion:
    """Stage 2: the 3D motion: the three-stage planner (keypoint/affordance control) or a trajectory file."""
    report("plan", 0, 1)
    trajectory = cfg.run.trajectory
    if trajectory:
        motion = motion_from_trajectory(trajectory, scene.points, scene.object_centre, scene.grasp_point,
                                        scene.place_point)
        if num_frames is not None and motion.num_frames != num_frames:
            raise InputError(f"trajectory: {trajectory} has {motion.num_frames} points but {num_frames} frames "
                             f"are asked for; give one point per frame (or leave num_frames unset)")
    else:
        from md3d.planning import plan_pick_and_place

        motion = motion_from_plan(plan_pick_and_place(
            scene.grid,
            start=scene.gripper_start,
            grasp=scene.grasp_point,
            place=scene.place_point,
            num_frames=int(num_frames),
            object_voxels=scene.object_voxels,
            config=cfg.plan,
            object_centre=scene.object_centre,  # differs from the grasp point under affordance control
        ))
    report("plan", 1, 1)
    return motion


def _first_frame_image(image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The input image at the generated frames' resolution (what frame 0 is conditioned on)."""
    from PIL import Image

    h, w = shape
    if image.shape[:2] == (h, w):
        return image
    return np.asarray(Image.fromarray(image).resize((w, h), Image.BILINEAR))


def trajectory_condition(scene: SceneEstimate, motion: Motion, gripper_radius: float) -> TrajectoryCondition:
    """The typed condition of the motion in the perceived scene (K and object mask at the image's resolution)."""
    return TrajectoryCondition(K=scene.K, gripper_xyz=motion.gripper_xyz, object_xyz=motion.object_xyz,
                               closed=motion.gripper_closed, object_mask=np.asarray(scene.object_mask, dtype=bool),
                               object_radius=float(scene.object_radius), gripper_radius=float(gripper_radius))


@dataclass(frozen=True)
class Framed:
    """The trajectory condition fitted to the model's frame (checked), before any weights are loaded."""

    image: np.ndarray  # the window of the input image
    trajectory: TrajectoryCondition  # at the window's resolution
    fit: FrameFit


def frame(inputs: SampleInputs, scene: SceneEstimate, motion: Motion, gripper_radius: float, frame_hw: tuple[int, int],
          frame_fit: str = "crop") -> Framed:
    """The typed condition of the plan in the window of the image the model's (height, width) frame shows;
    InputError when the object is not in it (right after planning: nothing is loaded yet)."""
    image, trajectory, fit = fit_condition(inputs.image, trajectory_condition(scene, motion, gripper_radius),
                                           frame_hw, frame_fit)
    check_object_in_frame(trajectory, fit)
    return Framed(image, trajectory, fit)


def condition(module: VideoBackboneModule, inputs: SampleInputs, scene: SceneEstimate, motion: Motion, gripper_radius: float,
              report: Reporter = quiet, framed: Framed | None = None, frame_fit: str = "crop") -> Condition:
    """Stage 3: what `module` will be told: the tracks projected as the spheres it paints into its latent
    (md3d.latent_edit.condition_masks at the module's size), shown over the first frame. `framed` is the
    condition `frame` fitted before loading (refitted if the module's frame turned out different)."""
    from md3d.latent_edit import condition_masks
    from md3d.pipeline.outputs import condition_video

    report("condition", 0, 1)
    h, w = int(module.config.height), int(module.config.width)
    f = int(module.spatial_factor)
    if framed is None or framed.fit.frame != (h, w):
        framed = frame(inputs, scene, motion, gripper_radius, (h, w), framed.fit.mode if framed else frame_fit)
    masks = condition_masks(h // f, w // f, framed.trajectory.to_resolution(h, w), f)
    cond = Condition(
        image=framed.image, trajectory=framed.trajectory, prompt=inputs.prompt, seed=inputs.seed,
        frames_shape=(motion.num_frames, h, w), masks=masks,
        video=condition_video(_first_frame_image(framed.image, (h, w)), masks), fit=framed.fit,
    )
    report("condition", 1, 1)
    return cond


def generate(module: VideoBackboneModule, cond: Condition, num_inference_steps: int | None = None,
             guidance_scale: float | None = None, report: Reporter = quiet) -> GenerationResult:
    """Stage 4: the backbone's sampling loop on the condition (the pipeline's one call into the model);
    each denoising step is reported as ("generate", steps_done, total)."""
    steps = int(num_inference_steps or module.config.sampling.num_inference_steps)
    report("generate", 0, steps)
    result = module.generate(cond.image, cond.trajectory, prompt=cond.prompt, seed=cond.seed,
                             num_inference_steps=steps, guidance_scale=guidance_scale,
                             progress=step_reporter(report))
    report("generate", steps, steps)
    return result


def write_scene(folder: str | Path, inputs: SampleInputs, scene: SceneEstimate) -> None:
    """The perception files (occupancy.npz, scene.ply, mask.png, scene.json, overlay.png, occupancy.png)."""
    from md3d.perception import save_scene

    save_scene(scene, Path(folder), inputs.image)


def write(folder: str | Path, info: RunInfo, inputs: SampleInputs, scene: SceneEstimate, motion: Motion,
          cond: Condition, result: GenerationResult, timer: StageTimer, report: Reporter = quiet) -> Path:
    """Stage 5: every output file of the job into `folder` (videos, plan, plots, report; the scene files too
    unless `write_scene` wrote them already, as run_job does right after perception)."""
    from md3d.pipeline.writer import write_outputs

    report("write", 0, 1)
    folder = Path(folder)
    if not (folder / "scene.json").is_file():
        with timer.stage("outputs/scene files"):
            write_scene(folder, inputs, scene)
    write_outputs(folder, info, inputs, scene, motion, cond, result, timer)
    report("write", 1, 1)
    return folder


def split_generation_time(wall: float, model_timings: dict[str, float] | None) -> dict[str, float]:
    """Split generate()'s wall time into 'editing' (the model's 'edit' timing: building the condition latent)
    and 'generation' (the rest), keeping the model's own breakdown as 'generation/<part>' rows."""
    parts = {k: float(v) for k, v in (model_timings or {}).items() if k != "total"}
    editing = parts.pop("edit", 0.0)
    out = {"editing": editing, "generation": max(wall - editing, 0.0)}
    out.update({f"generation/{k}": v for k, v in parts.items()})
    return out
