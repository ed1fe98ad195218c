"""The run's settings read once from the Hydra config: frame count, fps, weights, warnings (`RunInfo`).

Everything after this boundary (stages, writer) gets typed values, not the raw config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.pipeline.generator import checkpoint, export_sampling


@dataclass(frozen=True)
class RunInfo:
    """What the writer records about a run besides its results."""

    fps: float
    weights: str  # an export folder, a pretrained folder, or "random-initialised"
    estimators: dict[str, str]
    settings_yaml: str = ""
    warnings: tuple[str, ...] = field(default_factory=tuple)


def _get(cfg: Any, key: str, default: Any = None) -> Any:
    value = cfg.get(key, default) if hasattr(cfg, "get") else getattr(cfg, key, default)
    return default if value is None else value


def _name(group: Any) -> str:
    if group is None:
        return "none"
    return str(group.get("name") or group.get("_target_") or "custom")


def weights(cfg: Any) -> str:
    """Where the backbone's weights come from: an export, a pretrained folder, or a random tiny build."""
    ckpt = checkpoint(cfg)
    pretrained = (cfg.get("backbone") or {}).get("pretrained")
    return ckpt or (str(pretrained) if pretrained else "random-initialised")


def backbone_name(cfg: Any) -> str:
    """The backbone that generates: the export's own when `ckpt` (or the demo model) is used."""
    ckpt = checkpoint(cfg)
    return export_sampling(ckpt).backbone if ckpt else _name(cfg.get("backbone"))


def estimators(cfg: Any, motion_source: str) -> dict[str, str]:
    """Which parts produced the episode's labels and video (for meta.json)."""
    import md3d

    planned = motion_source == "planner"
    return {
        "scene": _name(cfg.get("scene")),
        "segmenter": _name(cfg.get("segmenter")),
        "motion": "planner:" + _name(cfg.get("planner")) if planned else "trajectory_file",
        "velocity": _name(cfg.get("velocity")) if planned else "given",
        "backbone": backbone_name(cfg),
        "weights": weights(cfg),
        "md3d": md3d.__version__,
    }


def video_fps(cfg: Any) -> float:
    """Frame rate of the written videos: `fps`, else the export's, else backbone.sampling.fps, else 8."""
    if cfg.get("fps"):
        return float(cfg.fps)
    ckpt = checkpoint(cfg)
    if ckpt:
        return export_sampling(ckpt).fps
    return float(((cfg.get("backbone") or {}).get("sampling") or {}).get("fps") or 8)


def num_frames(cfg: Any) -> int | None:
    """Frames to generate: `num_frames`, else the export's or the backbone's; None with a trajectory file
    (its own length)."""
    if cfg.get("num_frames"):
        return int(cfg.num_frames)
    if cfg.get("trajectory"):
        return None
    ckpt = checkpoint(cfg)
    if ckpt:  # an export knows its own frame count
        return export_sampling(ckpt).num_frames
    value = (cfg.get("backbone") or {}).get("num_frames")
    if value is None:
        raise InputError("num_frames: not set and the backbone config has no num_frames")
    return int(value)


def model_frame(cfg: Any) -> tuple[int, int]:
    """The (height, width) the backbone generates, known before its weights load: the export's, else the
    backbone config's."""
    ckpt = checkpoint(cfg)
    if ckpt:
        meta = export_sampling(ckpt)
        return meta.height, meta.width
    backbone = cfg.get("backbone") or {}
    try:
        return int(backbone["height"]), int(backbone["width"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"backbone: no height/width in its config ({exc})") from exc


def frame_fit(cfg: Any) -> str:
    """How the image is fitted to the model's frame (md3d.pipeline.framing.FRAME_FITS), validated."""
    from md3d.pipeline.framing import FRAME_FITS

    mode = str(_get(cfg, "frame_fit", "crop"))
    if mode not in FRAME_FITS:
        raise InputError(f"frame_fit: expected one of {', '.join(FRAME_FITS)}, got {mode!r}")
    return mode


def gripper_radius(cfg: Any, scene: Any) -> float:
    """The gripper sphere's radius in the scene's units: `gripper_radius` metres (as in the training data);
    for an up-to-scale scene (VGGT) scaled by its median depth over `nominal_depth`, as curation does."""
    radius = float(_get(cfg, "gripper_radius", 0.03))
    if getattr(scene, "metric", True):
        return radius
    depth = scene.points[..., 2][scene.valid]
    return radius * float(np.median(depth)) / float(_get(cfg, "nominal_depth", 0.75))


def untrained_warning(cfg: Any, image_path: str | None) -> str | None:
    """The warning for a run whose backbone has no trained weights (its video is noise), else None."""
    if weights(cfg) != "random-initialised":
        return None
    if image_path is None:
        return (f"no trained demo model at {cfg.get('demo_ckpt')} (scripts/train_demo_models.sh makes one): the "
                "demo backbone is random-initialised, so the video is noise; the plan, overlay and condition "
                "show what it was asked to follow")
    return (f"no trained checkpoint for image={image_path}: the {backbone_name(cfg)} backbone is "
            "random-initialised, so the video is noise; give ckpt=DIR (a folder exported by train.py) or "
            "backbone=svd backbone.pretrained=DIR. The plan, overlay and condition show what it was asked to follow")


SYNTHETIC_SOURCES = ("synthetic",)  # md3d.data.synthetic.world's world (md3d.data.episodes.schema key sources)


def domain_warning(cfg: Any, image_path: str | None) -> str | None:
    """The warning for a photo sampled with an export trained only on md3d's synthetic world (its md3d.json
    `data.sources`), else None; the built-in demo scene is that world, so it gets none."""
    from md3d.models.loading import read_export_meta

    ckpt = checkpoint(cfg)
    if image_path is None or ckpt is None:
        return None
    data = read_export_meta(ckpt).get("data") or {}
    sources = [str(s) for s in data.get("sources") or []]
    if not sources or any(s not in SYNTHETIC_SOURCES for s in sources):
        return None
    h, w = (data.get("image_size") or [None, None])[:2]
    size = f" at {w}x{h}" if h and w else ""
    return (f"ckpt={ckpt} was trained only on md3d's synthetic world ({', '.join(sources)} clips{size}); on a "
            f"real image like {image_path} its video shows that world, not your scene. Train on real clips "
            "(data=bridge) or give backbone.pretrained=DIR for a real video")


def run_warnings(cfg: Any, image_path: str | None) -> list[str]:
    """Every warning a run of `cfg` on `image_path` (None: the demo) gives before it starts."""
    return [w for w in (untrained_warning(cfg, image_path), domain_warning(cfg, image_path)) if w]


def run_info(cfg: Any, image_path: str | None, motion_source: str, settings_yaml: str = "") -> RunInfo:
    """The RunInfo of a job of `cfg`."""
    return RunInfo(fps=video_fps(cfg), weights=weights(cfg), estimators=estimators(cfg, motion_source),
                   settings_yaml=settings_yaml, warnings=tuple(run_warnings(cfg, image_path)))
