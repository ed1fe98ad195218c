"""What follows from the run's typed config (md3d.pipeline.config.SampleConfig): frame count, fps, weights,
the gripper's radius in scene units, warnings (`RunInfo`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.pipeline.generator import checkpoint, export_sampling

if TYPE_CHECKING:
    from md3d.perception import SceneEstimate
    from md3d.pipeline.config import SampleConfig


@dataclass(frozen=True)
class RunInfo:
    """What the writer records about a run besides its results."""

    fps: float
    weights: str  # an export folder, a pretrained folder, or "random-initialised"
    estimators: dict[str, str]
    settings_yaml: str = ""
    warnings: tuple[str, ...] = field(default_factory=tuple)


def _name(group: Mapping[str, Any]) -> str:
    return str(group.get("name") or group.get("_target_") or "custom")


def weights(cfg: SampleConfig) -> str:
    """Where the backbone's weights come from: an export, a pretrained folder, or a random tiny build."""
    ckpt = checkpoint(cfg)
    pretrained = cfg.backbone.pretrained
    return ckpt or (str(pretrained) if pretrained else "random-initialised")


def backbone_name(cfg: SampleConfig) -> str:
    """The backbone that generates: the export's own when `ckpt` (or the demo model) is used."""
    ckpt = checkpoint(cfg)
    return export_sampling(ckpt).backbone if ckpt else cfg.backbone.name


def estimators(cfg: SampleConfig, motion_source: str) -> dict[str, str]:
    """Which parts produced the episode's labels and video (for meta.json)."""
    import md3d

    planned = motion_source == "planner"
    return {
        "scene": _name(cfg.perception.scene),
        "segmenter": _name(cfg.perception.segmenter),
        "motion": "planner:" + _name(cfg.planner) if planned else "trajectory_file",
        "velocity": _name(cfg.velocity) if planned else "given",
        "backbone": backbone_name(cfg),
        "weights": weights(cfg),
        "md3d": md3d.__version__,
    }


def video_fps(cfg: SampleConfig) -> float:
    """Frame rate of the written videos: `fps`, else the export's, else backbone.sampling.fps, else 8."""
    if cfg.output.fps:
        return float(cfg.output.fps)
    ckpt = checkpoint(cfg)
    if ckpt:
        return export_sampling(ckpt).fps
    return float(cfg.backbone.sampling.fps or 8)


def num_frames(cfg: SampleConfig) -> int | None:
    """Frames to generate: `num_frames`, else the export's or the backbone's; None with a trajectory file
    (its own length)."""
    if cfg.run.num_frames:
        return int(cfg.run.num_frames)
    if cfg.run.trajectory:
        return None
    ckpt = checkpoint(cfg)
    if ckpt:  # an export knows its own frame count
        return export_sampling(ckpt).num_frames
    return int(cfg.backbone.num_frames)


def model_frame(cfg: SampleConfig) -> tuple[int, int]:
    """The (height, width) the backbone generates, known before its weights load: the export's, else the
    backbone config's."""
    ckpt = checkpoint(cfg)
    if ckpt:
        meta = export_sampling(ckpt)
        return meta.height, meta.width
    return int(cfg.backbone.height), int(cfg.backbone.width)


def gripper_radius(cfg: SampleConfig, scene: SceneEstimate) -> float:
    """The gripper sphere's radius in the scene's units: `gripper_radius` metres (as in the training data);
    for an up-to-scale scene (VGGT) scaled by its median depth over `nominal_depth`, as curation does."""
    radius = float(cfg.run.gripper_radius)
    if getattr(scene, "metric", True):
        return radius
    depth = scene.points[..., 2][scene.valid]
    return radius * float(np.median(depth)) / float(cfg.run.nominal_depth)


def untrained_warning(cfg: SampleConfig, image_path: str | None) -> str | None:
    """The warning for a run whose backbone has no trained weights (its video is noise), else None."""
    if weights(cfg) != "random-initialised":
        return None
    if image_path is None:
        return (f"no trained demo model at {cfg.run.demo_ckpt} (scripts/train_demo_models.sh makes one): the "
                "demo backbone is random-initialised, so the video is noise; the plan, overlay and condition "
                "show what it was asked to follow")
    return (f"no trained checkpoint for image={image_path}: the {backbone_name(cfg)} backbone is "
            "random-initialised, so the video is noise; give ckpt=DIR (a folder exported by train.py) or "
            "backbone=svd backbone.pretrained=DIR. The plan, overlay and condition show what it was asked to follow")


SYNTHETIC_SOURCES = ("synthetic",)  # md3d.data.synthetic.world's world (md3d.data.episodes.schema key sources)


def domain_warning(cfg: SampleConfig, image_path: str | None) -> str | None:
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


def run_warnings(cfg: SampleConfig, image_path: str | None) -> list[str]:
    """Every warning a run of `cfg` on `image_path` (None: the demo) gives before it starts."""
    return [w for w in (untrained_warning(cfg, image_path), domain_warning(cfg, image_path)) if w]


def run_info(cfg: SampleConfig, image_path: str | None, motion_source: str, settings_yaml: str = "") -> RunInfo:
    """The RunInfo of a job of `cfg`."""
    return RunInfo(fps=video_fps(cfg), weights=weights(cfg), estimators=estimators(cfg, motion_source),
                   settings_yaml=settings_yaml, warnings=tuple(run_warnings(cfg, image_path)))
