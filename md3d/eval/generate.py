"""Generate videos for held-out reference episodes, in sample.py's job-folder layout, for evaluate.py.

Each reference episode's first frame, object mask and instruction go to `module.generate` with either the
episode's own 3D tracks (`trajectory=reference`: how well a model follows a known trajectory, the paper's
protocol) or tracks re-planned in the same synthetic scene with another planner (`trajectory=replan
planner=linear`: the planner ablation; the scene is rebuilt from the episode's `scene_seed`).

    python -m md3d.eval.generate ckpt=EXPORT reference=SHARDS out_dir=DIR [trajectory=replan planner=linear]
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md3d.data.episodes.schema import Episode
from md3d.errors import DataError, InputError
from md3d.utils.typed import require_one_of

log = logging.getLogger(__name__)

# Mean absolute difference (grey levels) under which a rebuilt scene's first frame is "the same image"
# as the reference's (the reference went through an mp4 round trip).
SAME_SCENE_TOLERANCE = 6.0


@dataclass
class Tracks:
    """The 3D motion a video is generated from (camera frame of the reference's first image)."""

    gripper: np.ndarray
    object: np.ndarray
    closed: np.ndarray
    source: str
    # The picked object's first-frame mask, radius and the instruction, where they are not the reference's
    # (trajectory=other_object picks another object of the same first frame).
    mask: np.ndarray | None = None
    object_radius: float | None = None
    instruction: str | None = None

    def object_of(self, ep: Episode) -> tuple[np.ndarray, float, str]:
        """(object mask, object radius, instruction) to generate `ep` with these tracks."""
        return (ep.mask if self.mask is None else self.mask,
                float(ep.meta["object_radius"]) if self.object_radius is None else float(self.object_radius),
                ep.instruction if self.instruction is None else self.instruction)

    def condition(self, ep: Episode) -> Any:
        """The typed trajectory condition of `ep`'s first frame with these tracks (image resolution)."""
        from md3d.latent_edit import TrajectoryCondition

        mask, radius, _ = self.object_of(ep)
        return TrajectoryCondition(K=ep.K, gripper_xyz=self.gripper, object_xyz=self.object, closed=self.closed,
                                   object_mask=mask, object_radius=radius,
                                   gripper_radius=float(ep.meta["gripper_radius"]))


@dataclass
class GenerateSummary:
    """What a generation run did: episodes written, skipped (already there) and failed (with reasons)."""

    written: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)


def replanned_tracks(ep: Episode, planner_cfg: Any = None, velocity_cfg: Any = None,
                     counterfactual: str = "none") -> Tracks:
    """Tracks of the episode's synthetic scene planned again with `planner_cfg` / `velocity_cfg`;
    `counterfactual="other_object"` plans picking a distractor instead (same scene, same first frame)."""
    from md3d.data.synthetic.world import generate

    seed = ep.meta.get("scene_seed")
    if seed is None:
        raise InputError(f"{ep.key}: trajectory=replan needs a synthetic episode (meta scene_seed)")
    world = {"image_size": tuple(ep.frames.shape[1:3]), "num_frames": ep.num_frames,
             "gripper_radius": float(ep.meta["gripper_radius"]), "planner": planner_cfg, "velocity": velocity_cfg,
             "counterfactual": counterfactual}
    sample = generate(int(seed), world, key=ep.key)
    diff = float(np.abs(sample.episode.frames[0].astype(np.float32) - ep.frames[0].astype(np.float32)).mean())
    if diff > SAME_SCENE_TOLERANCE:
        raise DataError(f"{ep.key}: the rebuilt scene differs from the reference (first frames differ by {diff:.1f} "
                        f"grey levels; the reference planner needed another scene draw)")
    e = sample.episode
    source = f"{'replan' if counterfactual == 'none' else counterfactual}:{(planner_cfg or {}).get('name', 'default')}"
    if counterfactual == "none":
        return Tracks(e.gripper, e.object, e.closed, source)
    return Tracks(e.gripper, e.object, e.closed, source, mask=e.mask, object_radius=float(e.meta["object_radius"]),
                  instruction=e.instruction)


def episode_tracks(ep: Episode, trajectory: str, planner_cfg: Any = None, velocity_cfg: Any = None) -> Tracks:
    """The tracks to generate `ep` from: its own (`reference`), re-planned (`replan`), or re-planned to pick
    another object of the scene (`other_object`: a motion the first frame does not suggest)."""
    if trajectory == "reference":
        return Tracks(ep.gripper, ep.object, ep.closed, "reference")
    if trajectory == "replan":
        return replanned_tracks(ep, planner_cfg, velocity_cfg)
    if trajectory == "other_object":
        return replanned_tracks(ep, planner_cfg, velocity_cfg, counterfactual="other_object")
    raise InputError(f"trajectory: expected reference, replan or other_object, got {trajectory!r}")


def decode_condition(module: Any, ep: Episode, tracks: Tracks, seed: int = 0) -> np.ndarray:
    """The edited latent the model is conditioned on, decoded by its VAE: uint8 (T, H, W, 3).

    A diagnostic, not a method: what a denoiser that copied its condition would show, so the tracker's
    error on it bounds what the conditioning can convey (painted circles, not a rendered gripper)."""
    import torch

    from md3d.models.base import to_uint8

    gen = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        x, traj = module.prepare_inputs(ep.frames[0], tracks.condition(ep))
        first = module.encode_first_frame(x[None], gen)
        cond = module.condition_latent(first[0], traj)
        if module.backbone_name == "svd":  # SVD's image latent is the unscaled VAE mode
            cond = cond * float(module.vae.config.scaling_factor)
        video = module.decode_latents(cond[None].to(first.dtype), len(tracks.gripper))[0]
    return to_uint8(video)


def vae_roundtrip(module: Any, ep: Episode) -> np.ndarray:
    """The reference video encoded (VAE mode) and decoded by the model's VAE: uint8 (T, H, W, 3), what a
    perfect denoiser in this latent space would output."""
    import torch

    from md3d.models.base import to_uint8

    with torch.no_grad():
        x = torch.stack([module._prepare_image(f) for f in ep.frames])[None]
        lat = module.encode_video(x, None, sample=False)
        return to_uint8(module.decode_latents(lat, ep.num_frames)[0])


# Diagnostic videos written in place of a generated one (mode=...), with what job.json calls them.
GENERATE_MODES = {"model": "model", "condition": "decoded condition", "vae": "VAE round trip",
                  "static": "first frame repeated"}


def diagnostic_video(module: Any, ep: Episode, tracks: Tracks, mode: str, seed: int = 0) -> np.ndarray:
    """The decoded condition (`condition`), the VAE round trip of the reference (`vae`) or the first
    frame repeated (`static`: the no-motion level), uint8 (T, H, W, 3)."""
    if mode == "condition":
        return decode_condition(module, ep, tracks, seed)
    if mode == "vae":
        return vae_roundtrip(module, ep)
    if mode == "static":
        return np.repeat(ep.frames[:1], len(tracks.gripper), axis=0)
    raise InputError(f"mode: expected one of {', '.join(GENERATE_MODES)}, got {mode!r}")


GENERATED_KIND = "generated"  # out_dir marker kind of a generation run (md3d.utils.atomic's out_dir policy)


def write_job(folder: Path, frames: np.ndarray, ep: Episode, tracks: Tracks, info: dict[str, Any],
              fps: float) -> Path:
    """One job folder as sample.py writes it: video.mp4, plan.npz (tracks, K, K_video), job.json."""
    from md3d.geometry import scale_intrinsics
    from md3d.io import write_video
    from md3d.utils.atomic import atomic_dir, write_npz_atomic

    h0, w0 = ep.frames.shape[1:3]
    h, w = frames.shape[1:3]
    with atomic_dir(folder, kind="sample") as tmp:  # laid out like a sample.py job folder
        write_video(tmp / "video.mp4", frames, fps=fps)
        write_npz_atomic(tmp / "plan.npz", gripper_xyz=tracks.gripper, object_xyz=tracks.object,
                         gripper_closed=tracks.closed, K=ep.K,
                         K_video=scale_intrinsics(ep.K, w / w0, h / h0).astype(np.float32))
        (tmp / "job.json").write_text(json.dumps({"key": ep.key, "trajectory": tracks.source, **info}, indent=1))
    return folder


def generate_for_references(module: Any, references: Iterable[Episode], out_dir: str | os.PathLike,
                            trajectory: str = "reference", planner_cfg: Any = None, velocity_cfg: Any = None,
                            seed: int = 0, num_inference_steps: int | None = None,
                            guidance_scale: float | None = None, info: dict[str, Any] | None = None,
                            progress: bool = True, mode: str = "model") -> GenerateSummary:
    """Generate one video per reference episode into `out_dir/<key>/`; finished folders are skipped.

    `mode` other than "model" writes a diagnostic video instead (`diagnostic_video`)."""
    from tqdm.auto import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = GenerateSummary()
    require_one_of("mode", mode, GENERATE_MODES)
    if mode == "vae" and trajectory != "reference":
        raise InputError("mode=vae re-encodes the reference video, so it needs trajectory=reference")
    for ep in tqdm(list(references), desc="generate", disable=not progress):
        folder = out / ep.key
        if (folder / "video.mp4").is_file():
            summary.skipped.append(ep.key)
            continue
        try:
            tracks = episode_tracks(ep, trajectory, planner_cfg, velocity_cfg)
            if mode != "model":
                write_job(folder, diagnostic_video(module, ep, tracks, mode, seed), ep, tracks,
                          {"seed": seed, "mode": GENERATE_MODES[mode], **(info or {})}, float(ep.meta.get("fps", 5.0)))
                summary.written.append(ep.key)
                continue
            instruction = tracks.object_of(ep)[2]
            res = module.generate(ep.frames[0], tracks.condition(ep), prompt=instruction, seed=seed,
                                  num_inference_steps=num_inference_steps, guidance_scale=guidance_scale,
                                  progress=lambda done, total: None)
        except (InputError, DataError) as exc:
            summary.failed[ep.key] = str(exc)
            log.warning("generate: %s skipped: %s", ep.key, exc)
            continue
        write_job(folder, res.frames, ep, tracks, {"seed": seed, **(info or {})}, float(ep.meta.get("fps", 5.0)))
        summary.written.append(ep.key)
    return summary


def run(cfg: Any) -> Path:
    """The CLI job: load the exported model, generate for every reference episode, write summary.json."""
    from omegaconf import OmegaConf

    from md3d.eval.pipeline import load_references
    from md3d.models import load_backbone
    from md3d.utils.atomic import prepare_out_dir, read_marker, write_marker, write_text_atomic

    out = prepare_out_dir(cfg.out_dir, GENERATED_KIND, resume=True)  # continued: finished videos are kept
    if cfg.get("threads"):
        import torch

        torch.set_num_threads(int(cfg.threads))
    module = load_backbone(OmegaConf.to_container(cfg.backbone, resolve=True) if cfg.get("backbone") else None,
                           ckpt_dir=cfg.ckpt)
    refs = load_references(cfg.reference, cfg.get("max_episodes"), split=cfg.get("split"))
    out.mkdir(parents=True, exist_ok=True)
    if read_marker(out) is None:
        write_marker(out, GENERATED_KIND)
    plain = (lambda c: None if c is None else OmegaConf.to_container(c, resolve=True))  # noqa: E731
    summary = generate_for_references(
        module, refs.values(), cfg.out_dir, cfg.trajectory, plain(cfg.get("planner")), plain(cfg.get("velocity")),
        int(cfg.seed), cfg.get("num_inference_steps"), cfg.get("guidance_scale"),
        info={"ckpt": str(cfg.ckpt)}, progress=bool(cfg.get("progress", True)), mode=str(cfg.get("mode", "model")))
    write_text_atomic(Path(cfg.out_dir) / "summary.json", json.dumps(
        {"written": summary.written, "skipped": summary.skipped, "failed": summary.failed,
         "trajectory": cfg.trajectory, "ckpt": str(cfg.ckpt)}, indent=1) + "\n")
    print(f"generated {len(summary.written)}, skipped {len(summary.skipped)}, failed {len(summary.failed)}")
    print(cfg.out_dir)
    return Path(cfg.out_dir)


def _main() -> None:
    import hydra
    from omegaconf import DictConfig

    from md3d.models.config import register_schemas
    from md3d.utils.cli import reports_errors, run_hydra

    register_schemas()  # the backbone, planner and velocity groups compose against their schemas

    @hydra.main(version_base="1.3", config_path="../../conf", config_name="eval_generate")
    @reports_errors
    def main(cfg: DictConfig) -> None:
        run(cfg)

    run_hydra(main)


if __name__ == "__main__":
    _main()
