"""What one sampling job starts from: the image, the instruction and the clicks, validated up front."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.errors import InputError
from md3d.perception.config import CLICK_KEYS
from md3d.utils.limits import Limits

if TYPE_CHECKING:
    from md3d.perception.objects import Clicks
    from md3d.pipeline.config import SampleConfig

# The clicks a job takes (md3d.perception Clicks), `gripper_height` (the table-click gripper mode) included.
INPUT_KEYS = CLICK_KEYS


@dataclass
class SampleInputs:
    """A validated job: RGB image, instruction, clicks (md3d.perception Clicks) and its seed."""

    image: np.ndarray  # (H, W, 3) uint8
    prompt: str
    clicks: Clicks
    seed: int = 0
    image_path: str | None = None  # None for the built-in demo scene
    scene_arrays: dict[str, Any] | None = None  # the demo's exact depth and K for scene=synthetic
    notes: tuple[str, ...] = ()  # what was found from the instruction (md3d.perception.grounding)

    def click_dict(self) -> dict[str, list[float] | None]:
        """The clicks as a JSON-friendly dict (as given to perception)."""
        return self.clicks.as_dict()


def make_inputs(
    image: np.ndarray, prompt: Any, clicks: dict[str, Any], seed: Any = 0, image_path: str | None = None
) -> SampleInputs:
    """Validate a job before any work: an RGB image, a non-empty prompt, clicks inside the image, a seed."""
    from md3d.perception.objects import Clicks

    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[-1] != 3:
        raise InputError(f"image: expected uint8 RGB (H, W, 3), got {img.dtype} {img.shape}")
    if prompt is None or not str(prompt).strip():
        raise InputError('prompt: empty instruction; give one, e.g. prompt="put the carrot on the plate"')
    given = {k: v for k, v in clicks.items() if k in INPUT_KEYS and v is not None}
    try:
        seed = int(seed)
    except (TypeError, ValueError) as exc:
        raise InputError(f"seed: expected an integer, got {seed!r}") from exc
    return SampleInputs(img, str(prompt).strip(), Clicks.from_any(given, img.shape), seed, image_path)


def load_inputs(image_path: str | os.PathLike, prompt: Any, clicks: dict[str, Any], seed: Any = 0,
                limits: Limits | None = None) -> SampleInputs:
    """Read the image (InputError if missing, unreadable or over `limits`) and validate the job."""
    from md3d.io import read_image

    path = Path(image_path)
    return make_inputs(read_image(path, limits), prompt, clicks, seed, image_path=str(path))


def _optional_int(value: Any, key: str, low: int) -> int | None:
    """`value` as an integer >= low, or None when unset; InputError otherwise (0 is not 'unset')."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise InputError(f"{key}: expected an integer >= {low} (or null for the default), got {value!r}")
    return int(value)


def check_sample_settings(cfg: SampleConfig) -> Limits:
    """Validate the run's sizes once, before any work (num_frames, num_inference_steps, guidance_scale, fps,
    grid size, against `limits`); return the md3d.utils.limits.Limits in force."""
    from md3d.utils.limits import check_grid_shape

    limits = cfg.perception.limits
    check_grid_shape(cfg.perception.grid.shape, limits)
    frames = _optional_int(cfg.run.num_frames, "num_frames", 2)
    if frames is not None:
        limits.check("max_frames", frames, f"num_frames={frames}")
    check_model_limits(cfg, limits, frames_given=frames is not None)
    _optional_int(cfg.run.num_inference_steps, "num_inference_steps", 1)
    if cfg.run.trajectory:
        from md3d.pipeline.control import read_trajectory_file

        rows = len(read_trajectory_file(cfg.run.trajectory)["points"])
        limits.check("max_frames", rows, f"trajectory: {Path(str(cfg.run.trajectory)).name} has {rows} frames")
    for key, value in (("guidance_scale", cfg.run.guidance_scale), ("fps", cfg.output.fps)):
        if value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0 \
                or (key == "fps" and value == 0):
            raise InputError(f"{key}: expected a {'positive' if key == 'fps' else 'non-negative'} number "
                             f"(or null for the default), got {value!r}")
    return limits


def check_model_limits(cfg: SampleConfig, limits: Limits, frames_given: bool) -> None:
    """The limits against what the model would be asked for when no `num_frames` is given: an export's
    md3d.json (frames and frame size; it came with the export, not from the user) or the backbone config."""
    from md3d.pipeline.generator import checkpoint, export_sampling

    ckpt = checkpoint(cfg)
    if ckpt is not None and Path(ckpt).is_dir():
        export = export_sampling(ckpt)
        where = f"ckpt: {Path(ckpt).name}/md3d.json"
        if not frames_given and not cfg.run.trajectory:
            limits.check("max_frames", export.num_frames, f"{where} asks for {export.num_frames} frames")
        limits.check("max_image_pixels", export.height * export.width,
                     f"{where} asks for {export.width}x{export.height} frames")
        return
    if not frames_given and not cfg.run.trajectory:
        limits.check("max_frames", cfg.backbone.num_frames, f"backbone.num_frames={cfg.backbone.num_frames}")


def demo_inputs(prompt: Any = None, seed: Any = 0, clicks: dict[str, Any] | None = None) -> SampleInputs:
    """The built-in demo: the synthetic world's fixed demo scene with its own clicks and instruction; a given
    prompt or click replaces the scene's own (the demo's clicks are used only when none and no prompt is
    given; missing ones are then found from the instruction, md3d.perception.grounding). Its exact depth and
    K go to scene=synthetic."""
    from md3d.data.synthetic.world import demo_scene

    demo = demo_scene()
    given = {k: v for k, v in (clicks or {}).items() if v is not None}
    demo_clicks = given if (given or prompt is not None) else dict(demo.clicks)
    inputs = make_inputs(demo.rgb, demo.instruction if prompt is None else prompt, demo_clicks, seed)
    inputs.scene_arrays = demo_arrays(demo)
    return inputs


def demo_arrays(demo: Any = None) -> dict[str, np.ndarray]:
    """The demo scene's exact depth and K (scene=synthetic's arrays)."""
    if demo is None:
        from md3d.data.synthetic.world import demo_scene

        demo = demo_scene()
    return {"depth": np.asarray(demo.depth, dtype=np.float32), "K": np.asarray(demo.K)}


def user_scene_config(cfg: SampleConfig, image_path: str) -> Mapping[str, Any]:
    """The point-map source of a user image: one that does not fall back to the demo scene."""
    scene = cfg.perception.scene
    if str(scene.get("_target_", "")).endswith("SyntheticSource") and scene.get("depth") is None:
        raise InputError(
            f"image={image_path}: say where its 3D comes from: scene=depth scene.depth=FILE "
            "scene.intrinsics=[fx,fy,cx,cy] (an RGB-D frame), or scene=vggt / scene=depth_model"
        )
    return scene


def qwen_box_finder(model_dir: str | None) -> Any:
    """The curation's Qwen-VL grounding stage from a local folder, as perception's box finder (None without
    a folder: perception then names `grounding_model=DIR`)."""
    if not model_dir:
        return None
    from md3d.data.curation.labelling.grounding import QwenGrounder

    return QwenGrounder(model_dir, device="cpu", max_distance=2.0)


def grounded_clicks(cfg: SampleConfig, image: np.ndarray, prompt: str | None, clicks: dict[str, Any],
                    scene: Mapping[str, Any]) -> tuple[dict[str, Any], tuple[str, ...]]:
    """`clicks` with object / target found from the instruction when missing (grounding: words | qwen |
    none) and the notes saying what was found; printed to stderr as `md3d: grounding: ...` lines."""
    import sys

    from md3d.perception.grounding import ground_clicks, missing_parts, require_clicks

    given = {k: v for k, v in clicks.items() if v is not None}
    grounding = cfg.run.grounding
    if not missing_parts(given):
        return clicks, ()
    require_clicks(given, grounding)
    if prompt is None or not str(prompt).strip():
        raise InputError('prompt: empty instruction; give one, e.g. prompt="put the carrot on the plate"')
    finder = qwen_box_finder(cfg.run.grounding_model) if grounding == "qwen" else None
    found, notes = ground_clicks(image, scene, str(prompt), given, grounding, cfg.perception.grid,
                                 cfg.perception.segmenter, finder)
    for note in notes:
        print(f"md3d: grounding={grounding}: {note}", file=sys.stderr, flush=True)
    return found, tuple(notes)


def inputs_from_config(cfg: SampleConfig) -> SampleInputs:
    """The job described by the config (its sizes checked first): `image=...` with its prompt and clicks, or
    the demo scene; an object or target without a click is found from the instruction."""
    from md3d.io import read_image

    limits = check_sample_settings(cfg)
    clicks = cfg.perception.clicks()
    seed = cfg.run.seed
    prompt = cfg.run.prompt
    given = {k: v for k, v in clicks.items() if v is not None}
    if cfg.perception.image is None:
        if not given and prompt is None:
            return demo_inputs(None, seed, None)  # the built-in demo, its own clicks and instruction
        from md3d.data.synthetic.world import demo_scene

        demo = demo_scene()
        scene = {"_target_": "md3d.perception.sources.SyntheticSource", **demo_arrays(demo)}
        prompt = demo.instruction if prompt is None else prompt
        found, notes = grounded_clicks(cfg, demo.rgb, prompt, clicks, scene)
        inputs = demo_inputs(prompt, seed, found)
        inputs.notes = notes
        return inputs
    path = Path(str(cfg.perception.image))
    image = read_image(path, limits)
    from md3d.perception.grounding import missing_parts

    if missing_parts(given):
        clicks, notes = grounded_clicks(cfg, image, prompt, clicks, user_scene_config(cfg, str(path)))
    else:
        notes = ()
    inputs = make_inputs(image, prompt, clicks, seed, image_path=str(path))
    inputs.notes = notes
    return inputs
