"""Why the carried object does not follow its plan: controlled measurements on held-out episodes.

Each measurement isolates one hypothesis (docs/results.md, "Why the object was lost"):

- resolution: how many latent cells the object and the gripper cover (their painted circles);
- occlusion in the condition: in how many carried frames the gripper, painted last, leaves no object
  cell at all (the condition then does not show the object while it moves);
- painted vector / base frame: the object tracker on the *decoded condition* (what a denoiser copying
  its condition would show), for the paper's edit and for the `object_latent.source=erase` variant,
  and whether an object-coloured blob is still at the start cells once the plan has moved it away;
- generated videos: the same tracker on a model's videos, with the object's visible fraction and its
  start-ghost rate;
- VAE: the reference videos encoded and decoded (a perfect denoiser's output) under the same tracker,
  beside the no-motion level (the first frame repeated); `size=[H,W]` runs the module at another
  resolution (the VAE and the UNet are convolutional), and `vae_only=true` measures only these two;
- loss weighting: the model's denoising loss on the object's and gripper's cells against the rest's,
  and the share of the cells (hence of the plain loss) they are;
- tracker: its error on the reference videos split into carried and free frames (fingers occlude).

    python -m md3d.eval.diagnose ckpt=EXPORT reference=SHARDS out_dir=DIR [generated={name: DIR}]
        [trajectories=[other_object,reference]] [figure=3]   # figure: diagnosis.png of the first 3 scenes
        [size=[128,128]] [vae_only=true]   # the VAE round trip and no-motion level only, at 128x128
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md3d.data.episodes.schema import Episode
from md3d.errors import InputError
from md3d.eval.generate import Tracks, episode_tracks, vae_roundtrip
from md3d.eval.pipeline import Generated, evaluate_episode, load_generated, match_key
from md3d.eval.trackers import ColorTracker


@dataclass
class CellStats:
    """Latent cells of one episode's condition: object (frame 0), gripper (mean over frames), and the
    fraction of carried frames where no object cell survives the gripper painted over it."""

    object_cells: int
    gripper_cells: float
    carried_hidden: float
    object_share: float


def cell_stats(module: Any, ep: Episode, tracks: Tracks) -> CellStats:
    """Count the painted cells of `ep`'s condition with `tracks` at `module`'s latent resolution."""
    from md3d.latent_edit import trajectory_masks

    traj = tracks.condition(ep)
    f = module.spatial_factor
    h, w = traj.size[0] // f, traj.size[1] // f
    obj, grip = trajectory_masks(h, w, traj, f)
    obj, grip = obj.numpy(), grip.numpy()
    closed = np.asarray(tracks.closed, bool)
    shown = (obj & ~grip).reshape(len(obj), -1).any(axis=1)
    hidden = float(np.mean(~shown[closed])) if closed.any() else 0.0
    return CellStats(int(obj[0].sum()), float(grip.reshape(len(grip), -1).sum(1).mean()), hidden,
                     float(obj.mean()))


def start_ghost(frames: np.ndarray, ep: Episode, tracks: Tracks, plan_uv: np.ndarray, radius_px: float) -> float:
    """Fraction of the frames where the plan has moved the object more than 2 radii from its start in
    which an object-coloured blob is still within one radius of the start: the object left behind."""
    rgb = ep.meta.get("object_rgb")
    if rgb is None:
        return float("nan")
    tracker = ColorTracker()
    start = plan_uv[0]
    moved = np.linalg.norm(plan_uv - start, axis=1) > 2 * radius_px
    if not moved.any():
        return float("nan")
    yy, xx = np.mgrid[: frames.shape[1], : frames.shape[2]]
    near = (xx - start[0]) ** 2 + (yy - start[1]) ** 2 <= radius_px**2
    hits = [tracker.colour_mask(frames[t], np.asarray(rgb, np.float32))[near].sum() >= tracker.min_pixels
            for t in np.nonzero(moved)[0]]
    return float(np.mean(hits))


@dataclass
class VideoStats:
    """The object tracker on one video against its plan: error (px), visible fraction, start ghost;
    the robot's error too."""

    robot: float
    object: float
    object_visible: float
    ghost: float


def project_object(ep: Episode, tracks: Tracks) -> np.ndarray:
    """The plan's object track in the reference's pixels (T, 2)."""
    from md3d.geometry import project

    return project(np.asarray(tracks.object, np.float64), ep.K)[0]


def video_stats(frames: np.ndarray, ep: Episode, tracks: Tracks) -> VideoStats:
    """Track robot and object in `frames` and compare with the plan `tracks` (the reference's camera)."""
    gen = Generated(ep.key, frames, tracks.gripper, tracks.object, ep.K)
    res = evaluate_episode(frames, ep, ColorTracker(), against="plan", gen=gen)
    plan_uv = project_object(ep, tracks)
    radius_px = float(tracks.object_of(ep)[1] * ep.K[0, 0] / max(float(np.asarray(tracks.object)[0, 2]), 1e-6)) / 2
    return VideoStats(res.traj_error["robot"], res.traj_error["object"], res.visible["object"],
                      start_ghost(frames, ep, tracks, plan_uv, max(radius_px, 1.5)))


def colour_match(frame: np.ndarray, ep: Episode) -> float:
    """Fraction of the first-frame object mask's pixels in `frame` that pass the colour tracker's object
    colour test (1 on the reference frame itself): how recognisable the object's colour still is."""
    rgb = ep.meta.get("object_rgb")
    mask = np.asarray(ep.mask, bool)
    if rgb is None or not mask.any():
        return float("nan")
    if frame.shape[:2] != mask.shape:
        from md3d.io.video import resize_video

        frame = resize_video(frame[None], mask.shape)[0]
    return float(ColorTracker().colour_mask(frame, np.asarray(rgb, np.float32))[mask].mean())


def tracker_floor(ep: Episode) -> dict[str, float]:
    """The colour tracker's object error on the reference video, in carried and in free frames."""
    from md3d.eval.metrics import trajectory_errors
    from md3d.eval.pipeline import queries_for, reference_tracks

    target = reference_tracks(ep)
    tracked = ColorTracker().track(ep.frames, queries_for(ep, target))
    err = trajectory_errors(tracked["object"].uv, target["object"])
    closed = np.asarray(ep.closed, bool)
    return {"carried": float(err[closed].mean()) if closed.any() else float("nan"),
            "free": float(err[~closed].mean()) if (~closed).any() else float("nan")}


def episode_batch(module: Any, ep: Episode) -> dict[str, Any]:
    """One episode as a training batch of size 1 (the DataModule's format) at the module's resolution."""
    import torch

    frames = torch.stack([module._prepare_image(f) for f in ep.frames])[None]
    cond = Tracks(ep.gripper, ep.object, ep.closed, "reference").condition(ep).to_resolution(
        module.config.height, module.config.width)
    return {"frames": frames, "K": torch.as_tensor(cond.K)[None], "gripper": torch.as_tensor(cond.gripper_xyz)[None],
            "object": torch.as_tensor(cond.object_xyz)[None], "closed": torch.as_tensor(cond.closed)[None],
            "mask": torch.as_tensor(cond.object_mask)[None], "object_radius": torch.tensor([cond.object_radius]),
            "gripper_radius": torch.tensor([cond.gripper_radius]), "fps": torch.tensor([float(ep.meta.get("fps", 5.0))]),
            "instruction": [ep.instruction], "key": [ep.key]}


def region_losses(module: Any, ep: Episode, draws: int = 8) -> dict[str, float]:
    """The model's denoising loss on the latent cells of the object and gripper ("parts") and on the
    rest, with the same noise levels and noise for both (`draws` draws); also the parts' cell share."""
    import torch

    batch = episode_batch(module, ep)
    with torch.no_grad():
        gen = torch.Generator().manual_seed(0)
        latents = module.encode_video(batch["frames"], gen)
        cond = module.condition_from_batch(module.encode_first_frame(batch["frames"][:, 0], gen), batch)
        context = module.encode_context(batch["frames"][:, 0], batch["instruction"], batch["fps"])
        parts = (module.region_weights_for(batch, latents.shape) > 0).float()
        out = {"parts": 0.0, "rest": 0.0, "share": float(parts.mean())}
        for k in range(draws):
            for name, region in (("parts", parts), ("rest", 1.0 - parts)):
                w = region / region.mean().clamp_min(1e-8)
                out[name] += module.diffusion_loss(latents, cond, context, torch.Generator().manual_seed(k), w).item() / draws
    return out


@contextlib.contextmanager
def object_source(module: Any, source: str) -> Iterator[Any]:
    """`module` with `object_latent.source` set to `source` (the condition only; weights unchanged),
    restored on exit."""
    from md3d.latent_edit import ObjectLatentConfig

    original = module.config
    module.config = dataclasses.replace(original, object_latent=ObjectLatentConfig(source))
    try:
        yield module
    finally:
        module.config = original


def decoded_conditions(module: Any, ep: Episode, tracks: Tracks, seed: int = 0) -> dict[str, np.ndarray]:
    """The decoded condition of `ep` with `tracks` for each `object_latent.source` (keep, erase)."""
    from md3d.eval.generate import decode_condition

    out = {}
    for source in ("keep", "erase"):
        with object_source(module, source):
            out[source] = decode_condition(module, ep, tracks, seed)
    return out


def generated_for(gens: Mapping[str, Generated], ep: Episode) -> Generated | None:
    """The generated video of `gens` that answers reference `ep` (by `match_key`), or None."""
    return next((g for k, g in gens.items() if match_key(k, {ep.key: ep}) == ep.key), None)


def _mean(rows: list[dict], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
    return float(np.mean(vals)) if vals else float("nan")


@contextlib.contextmanager
def at_resolution(module: Any, size: tuple[int, int] | None) -> Iterator[Any]:
    """`module` encoding, denoising and decoding at `size` (H, W) instead of its trained resolution (its
    networks are convolutional; only the config sets the frame size), restored on exit; None: unchanged."""
    original = module.config
    if size is not None:
        module.config = dataclasses.replace(original, height=int(size[0]), width=int(size[1]))
    try:
        yield module
    finally:
        module.config = original


def vae_levels(module: Any, references: Mapping[str, Episode]) -> dict[str, dict[str, float]]:
    """The reference videos themselves (`reference`: the tracker floor), through the VAE (`vae_roundtrip`)
    and the first frame repeated (`no_motion`), each scored against the reference tracks, with the share
    of the object's pixels that keep its colour (`colour_match` of frame 0; `colour_match_reference` on
    the original frame)."""
    rows: dict[str, list[dict]] = {"reference": [], "vae_roundtrip": [], "no_motion": []}
    for ep in references.values():
        tracks = episode_tracks(ep, "reference")
        videos = {"reference": ep.frames, "vae_roundtrip": vae_roundtrip(module, ep),
                  "no_motion": np.repeat(ep.frames[:1], ep.num_frames, axis=0)}
        for name, video in videos.items():
            rows[name].append({**dataclasses.asdict(video_stats(video, ep, tracks)),
                               "colour_match": colour_match(video[0], ep),
                               "colour_match_reference": colour_match(ep.frames[0], ep)})
    return {name: {k: _mean(r, k) for k in r[0]} if r else {} for name, r in rows.items()}


def diagnose(module: Any, references: Mapping[str, Episode], trajectories: tuple[str, ...] = ("other_object",),
             generated: Mapping[str, Mapping[str, Generated]] | None = None, seed: int = 0,
             vae_only: bool = False) -> dict[str, Any]:
    """Every measurement of the module docstring, per trajectory kind; per-episode rows and means.
    `generated` videos (name -> key -> video) were made with the first kind's tracks and are scored there.
    `vae_only`: the VAE round trip and the no-motion level alone (`vae_levels`)."""
    out: dict[str, Any] = {"resolution": [module.config.height, module.config.width], **vae_levels(module, references)}
    if vae_only:
        return out
    out["trajectories"] = {}
    floors = [tracker_floor(ep) for ep in references.values()]
    out["tracker_floor"] = {k: _mean(floors, k) for k in ("carried", "free")}
    losses = [region_losses(module, ep) for ep in references.values()]
    out["region_loss"] = {k: _mean(losses, k) for k in ("parts", "rest", "share")}
    for kind in trajectories:
        rows = []
        for ep in references.values():
            try:
                tracks = episode_tracks(ep, kind)
            except Exception as exc:  # noqa: BLE001 - a scene that cannot be rebuilt is reported, not fatal
                rows.append({"key": ep.key, "skipped": str(exc)})
                continue
            row: dict[str, Any] = {"key": ep.key, **dataclasses.asdict(cell_stats(module, ep, tracks))}
            for source, video in decoded_conditions(module, ep, tracks, seed).items():
                stats = video_stats(video, ep, tracks)
                row.update({f"condition_{source}_{k}": v for k, v in dataclasses.asdict(stats).items()})
            for name, gens in (generated or {}).items() if kind == trajectories[0] else ():
                gen = generated_for(gens, ep)
                if gen is None:
                    continue
                stats = video_stats(gen.frames, ep, tracks)
                row.update({f"{name}_{k}": v for k, v in dataclasses.asdict(stats).items()})
            rows.append(row)
        keys = sorted({k for r in rows for k, v in r.items() if isinstance(v, (int, float))})
        out["trajectories"][kind] = {"episodes": rows, "mean": {k: _mean(rows, k) for k in keys}}
    return out


def run(cfg: Any) -> Path:
    """The CLI job: load the export and the references, measure, write diagnosis.json."""
    from md3d.eval.pipeline import load_references
    from md3d.models import load_backbone
    from md3d.utils.atomic import write_text_atomic

    module = load_backbone(None, ckpt_dir=cfg.ckpt)
    size = None if cfg.get("size") is None else list(cfg.size)
    if size is not None and (len(size) != 2 or not all(
            isinstance(v, int) and v > 0 and v % module.spatial_factor == 0 for v in size)):
        raise InputError(f"size: expected [H, W], positive multiples of {module.spatial_factor}, got {size}")
    refs = load_references(cfg.reference, cfg.get("max_episodes"))
    gens = {name: load_generated(path) for name, path in (cfg.get("generated") or {}).items()}
    vae_only = bool(cfg.get("vae_only", False))
    out = Path(cfg.out_dir)
    with at_resolution(module, size):
        result = diagnose(module, refs, tuple(cfg.get("trajectories") or ("other_object",)), gens,
                          int(cfg.get("seed", 0)), vae_only)
        out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(out / "diagnosis.json", json.dumps(result, indent=1) + "\n")
        print(f"resolution {result['resolution']}")
        print(f"reference videos (tracker floor): {result['reference']}")
        print(f"reference videos through the VAE, against their tracks: {result['vae_roundtrip']}")
        print(f"first frame repeated (no motion), against the same tracks: {result['no_motion']}")
        if vae_only:
            return out / "diagnosis.json"
        if int(cfg.get("figure") or 0) > 0:
            kind = tuple(cfg.get("trajectories") or ("other_object",))[0]
            keys = [r["key"] for r in result["trajectories"][kind]["episodes"] if "skipped" not in r][: int(cfg.figure)]
            print(diagnostic_figure(module, refs, out / "diagnosis.png", keys, kind, gens, int(cfg.get("seed", 0))))
    for kind, res in result["trajectories"].items():
        print(f"[{kind}]")
        for k, v in res["mean"].items():
            print(f"  {k:40s} {v:8.3f}")
    print(f"tracker floor on reference videos (object px): {result['tracker_floor']}")
    print(f"denoising loss on the object/gripper cells vs the rest: {result['region_loss']}")
    return out / "diagnosis.json"


@dataclass
class DiagnoseOptions:
    """Options of `python -m md3d.eval.diagnose` (`key=value`)."""

    ckpt: str = field(default="???", metadata={"help": "a train.py export"})
    reference: str = field(default="???", metadata={"help": "held-out episode shards"})
    out_dir: str = field(default="???", metadata={"help": "where diagnosis.json (and .png) go"})
    generated: dict[str, str] = field(default_factory=dict, metadata={"help": "{name: folder} of generated videos"})
    trajectories: list[str] = field(default_factory=lambda: ["other_object"],
                                    metadata={"help": "trajectory kinds: other_object, reference"})
    max_episodes: int | None = field(default=None, metadata={"help": "episodes at most"})
    seed: int = field(default=0, metadata={"help": "seed of the noise draws"})
    figure: int = field(default=0, metadata={"help": "scenes in diagnosis.png (0: no figure)"})
    size: list[int] | None = field(default=None, metadata={"help": "[H, W] to measure at (default: the export's)"})
    vae_only: bool = field(default=False, metadata={"help": "only the VAE round trip and the no-motion level"})


def _main(argv: list[str] | None = None) -> None:
    from omegaconf import OmegaConf

    from md3d.utils.cli import parse_overrides, reports_errors

    args = parse_overrides(argv, DiagnoseOptions(), "python -m md3d.eval.diagnose", __doc__.splitlines()[0])
    reports_errors(run)(OmegaConf.structured(args))


def diagnostic_figure(module: Any, references: Mapping[str, Episode], path: str | Path, keys: list[str],
                      trajectory: str = "other_object",
                      generated: Mapping[str, Mapping[str, Generated]] | None = None, seed: int = 0,
                      scale: int = 2) -> Path:
    """PNG: per episode, rows of every other frame — the plan over the first frame (gripper white, object
    yellow), the decoded condition (paper, then erase variant) and each generated video, with the
    colour tracker's object point (red) and the plan's (yellow) drawn on each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from md3d.eval.pipeline import queries_for
    from md3d.geometry import project
    from md3d.viz.overlay import draw_tracks

    white, yellow, red = (255, 255, 255), (255, 230, 0), (255, 40, 40)
    rows: list[tuple[str, np.ndarray]] = []
    for key in keys:
        ep = references[key]
        tracks = episode_tracks(ep, trajectory)
        plan = {"robot": project(np.asarray(tracks.gripper), ep.K)[0], "object": project_object(ep, tracks)}
        videos = [("plan", np.repeat(ep.frames[:1], ep.num_frames, axis=0))]
        videos += [(f"condition ({s})", v) for s, v in decoded_conditions(module, ep, tracks, seed).items()]
        for name, gens in (generated or {}).items():
            gen = generated_for(gens, ep)
            if gen is not None:
                videos.append((name, gen.frames[: ep.num_frames]))
        for name, frames in videos:
            if name == "plan":
                drawn = draw_tracks(frames, [plan["robot"], plan["object"]], [white, yellow], radius=1)
            else:
                obj = ColorTracker().track(frames, [q for q in queries_for(ep, plan) if q.name == "object"])["object"]
                drawn = draw_tracks(frames, [plan["object"], obj.uv], [yellow, red], radius=1,
                                    filled=[True, obj.visible])
            strip = np.concatenate(list(drawn[::2]), axis=1)
            rows.append((f"{key[-6:]}: {name}", np.kron(strip, np.ones((scale, scale, 1), np.uint8))))
    fig, axes = plt.subplots(len(rows), 1, figsize=(rows[0][1].shape[1] / 80, 1.05 * len(rows) * rows[0][1].shape[0] / 80))
    for ax, (label, img) in zip(np.atleast_1d(axes), rows, strict=True):
        ax.imshow(img)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_ylabel(label, rotation=0, ha="right", va="center", fontsize=7)
    fig.subplots_adjust(left=0.22, right=0.99, top=0.99, bottom=0.01, hspace=0.08)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


if __name__ == "__main__":
    _main()
