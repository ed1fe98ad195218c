"""Evaluation pipeline: load generated videos, match them to reference episodes, compute every metric."""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md3d.data.episodes.schema import Episode
from md3d.errors import DataError, InputError
from md3d.eval import metrics
from md3d.eval.trackers import Tracker, TrackQuery
from md3d.geometry import project, scale_intrinsics
from md3d.io.video import resize_video

log = logging.getLogger(__name__)

# What the tracked parts are called in results, and the meta key of each one's colour (synthetic data).
PARTS = {"robot": "gripper_rgb", "object": "object_rgb"}


@dataclass
class Generated:
    """One generated video; `tracks` are the 3D tracks it was conditioned on (camera frame), if known."""

    key: str
    frames: np.ndarray
    gripper: np.ndarray | None = None
    object: np.ndarray | None = None
    K: np.ndarray | None = None


@dataclass
class EpisodeResult:
    """Metrics of one generated video against its reference, with the per-frame curves behind them."""

    key: str
    psnr: float
    ssim: float
    traj_error: dict[str, float]
    per_frame: dict[str, np.ndarray] = field(default_factory=dict)
    visible: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


@dataclass
class MethodResult:
    """All episode results of one method/config, plus set-level metrics (FVD)."""

    method: str
    source: str
    episodes: list[EpisodeResult]
    fvd: float | None = None
    fvd_note: str = ""
    missing: list[str] = field(default_factory=list)
    incomplete: dict[str, str] = field(default_factory=dict)  # key -> why the video was not scored

    def summary(self) -> dict[str, Any]:
        """One table row: the mean of each metric over the matched episodes."""
        row: dict[str, Any] = {"method": self.method, "episodes": len(self.episodes)}
        if self.episodes:
            row["psnr"] = float(np.mean([e.psnr for e in self.episodes]))
            row["ssim"] = float(np.mean([e.ssim for e in self.episodes]))
        row["fvd"] = self.fvd
        for part in PARTS:
            vals = [e.traj_error[part] for e in self.episodes if part in e.traj_error]
            row[f"traj_error_{part}"] = float(np.mean(vals)) if vals else None
        row["missing"] = len(self.missing)
        row["incomplete"] = len(self.incomplete)
        row["source"] = self.source
        return row


def load_references(path: str | os.PathLike, max_episodes: int | None = None,
                    allow_partial: bool = False, split: Any = None) -> dict[str, Episode]:
    """Reference episodes from shards (a folder, which must be a complete shard set unless `allow_partial`,
    or a pattern), keyed by episode key. `split`: None for every episode, a split name (`val`: the
    manifest's split of a folder, the `val-*.tar` shards of a pattern) or a list of episode keys."""
    from md3d.data.episodes.shards import read_episodes, resolve_shards

    keys = None
    if split is not None and not isinstance(split, str):
        keys = [str(k) for k in split]
        if not keys:
            raise InputError("split: an empty list of episode keys")
        split = None
    shards = resolve_shards(str(path), split, allow_partial=allow_partial)
    if split is not None and not Path(str(path)).is_dir():
        shards = [s for s in shards if Path(s).name.startswith(f"{split}-")]
    if not shards:
        raise DataError(f"reference: no episode shards (*.tar) in {path}" + (f" for split={split}" if split else ""))
    refs: dict[str, Episode] = {}
    for ep in read_episodes(shards, allow_partial=allow_partial):
        if keys is not None and ep.key not in keys:
            continue
        refs[ep.key] = ep
        if max_episodes is not None and len(refs) >= max_episodes:
            break
    if keys is not None and max_episodes is None and len(refs) < len(keys):
        unknown = [k for k in keys if k not in refs]
        raise DataError(f"split: {len(unknown)} key(s) not in {path}, e.g. {unknown[0]}")
    if not refs:
        raise DataError(f"reference: no episodes found in {path}" + (f" for split={split}" if split else ""))
    return refs


def _plan_from_dir(folder: Path) -> dict[str, np.ndarray]:
    """3D tracks and K of the plan a sample.py job folder was generated from (plan.npz + plan.json)."""
    out: dict[str, np.ndarray] = {}
    npz = folder / "plan.npz"
    if npz.is_file():
        with np.load(npz, allow_pickle=False) as z:
            # sample.py stores K at the planning image's resolution and K_video at the video's.
            for ours, theirs in (("gripper", "gripper_xyz"), ("object", "object_xyz"), ("K", "K_video"), ("K", "K")):
                if theirs in z.files and ours not in out:
                    out[ours] = np.asarray(z[theirs], dtype=np.float64)
    meta = folder / "plan.json"
    if "K" not in out and meta.is_file():
        k = json.loads(meta.read_text()).get("K")
        if k is not None:
            out["K"] = np.asarray(k, dtype=np.float64)
    return out


def _job_key(folder: Path) -> str:
    """The reference key a job folder answers: job.json/plan.json `key` if present, else the folder name."""
    for name in ("job.json", "plan.json"):
        f = folder / name
        if f.is_file():
            try:
                data = json.loads(f.read_text())
            except json.JSONDecodeError:
                continue
            for k in ("reference_key", "key", "id"):
                if isinstance(data.get(k), str) and data[k]:
                    return data[k]
    return folder.name


def _visible(paths: Iterable[Path], root: Path) -> list[Path]:
    """Sorted paths without a hidden component below `root` (md3d's temps of unfinished or killed writes)."""
    return sorted(p for p in paths if not any(part.startswith(".") for part in p.relative_to(root).parts))


def load_generated(path: str | os.PathLike, fmt: str = "auto") -> dict[str, Generated]:
    """Generated videos from `<key>.mp4` files, `<key>/video.mp4` job folders, or episode shards.

    fmt: "videos", "shards" or "auto" (videos when any are found, else shards).
    """
    from md3d.io import read_video

    root = Path(path)
    if not root.is_dir():
        raise InputError(f"generated: no such folder {root}")
    if fmt not in ("auto", "videos", "shards"):
        raise InputError(f"generated_format: expected auto, videos or shards, got {fmt!r}")
    out: dict[str, Generated] = {}
    if fmt in ("auto", "videos"):
        for f in _visible(root.glob("*.mp4"), root):
            out[f.stem] = Generated(key=f.stem, frames=read_video(f))
        # `sample.py batch=... out_dir=DIR` writes DIR/jobs/<id>/video.mp4; single runs DIR/<id>/video.mp4.
        for f in _visible(root.glob("*/video.mp4"), root) + _visible(root.glob("jobs/*/video.mp4"), root):
            key = _job_key(f.parent)
            plan = _plan_from_dir(f.parent)
            out[key] = Generated(key=key, frames=read_video(f), gripper=plan.get("gripper"),
                                 object=plan.get("object"), K=plan.get("K"))
    if not out and fmt in ("auto", "shards"):
        tars = [str(p) for p in _visible(root.rglob("*.tar"), root)]
        if not tars:
            raise InputError(f"generated: {root} holds no <key>.mp4, <key>/video.mp4 or *.tar shards")
        from md3d.data.episodes.shards import read_episodes

        for ep in read_episodes(tars):
            key = str(ep.meta.get("reference_key") or ep.key)
            out[key] = Generated(key=key, frames=ep.frames, gripper=ep.gripper, object=ep.object, K=ep.K)
    if not out:
        raise InputError(f"generated: no videos found in {root}")
    return out


def reference_tracks(ep: Episode) -> dict[str, np.ndarray]:
    """2D reference tracks (T, 2) of the robot (gripper) and the object: their 3D tracks projected with K."""
    return {"robot": project(ep.gripper, ep.K)[0], "object": project(ep.object, ep.K)[0]}


def plan_tracks(gen: Generated, size: tuple[int, int]) -> dict[str, np.ndarray] | None:
    """2D tracks of the plan a video was conditioned on, at the reference resolution (None if unknown)."""
    if gen.gripper is None or gen.object is None or gen.K is None:
        return None
    h, w = gen.frames.shape[1:3]
    K = scale_intrinsics(gen.K, size[1] / w, size[0] / h)
    return {"robot": project(gen.gripper, K)[0], "object": project(gen.object, K)[0]}


def queries_for(ep: Episode, tracks: Mapping[str, np.ndarray]) -> list[TrackQuery]:
    """Tracker queries: each part's frame-0 reference pixel and, for synthetic episodes, its colour."""
    out = []
    for part, meta_key in PARTS.items():
        rgb = ep.meta.get(meta_key)
        out.append(TrackQuery(part, tuple(float(x) for x in tracks[part][0]),
                              None if rgb is None else tuple(int(c) for c in rgb)))
    return out


def evaluate_episode(frames: np.ndarray, ref: Episode, tracker: Tracker, against: str = "reference",
                     gen: Generated | None = None, psnr_cap_db: float = metrics.PSNR_CAP_DB) -> EpisodeResult:
    """PSNR, SSIM and TrajError (robot, object) of generated `frames` against reference episode `ref`.

    against: "reference" compares tracks with the reference episode's projected 3D tracks (the paper);
    "plan" with the projected plan the video was conditioned on (needs plan.npz or generated shards).
    """
    notes = []
    size = ref.frames.shape[1:3]
    if frames.shape[1:3] != size:
        notes.append(f"resized {frames.shape[2]}x{frames.shape[1]} -> {size[1]}x{size[0]}")
        frames = resize_video(frames, size)
    t = min(len(frames), ref.num_frames)
    if len(frames) != ref.num_frames:
        notes.append(f"frames {len(frames)} vs reference {ref.num_frames}: first {t} compared")
    frames, ref_frames = frames[:t], ref.frames[:t]
    if against == "reference":
        target = reference_tracks(ref)
    elif against == "plan":
        target = plan_tracks(gen, size) if gen is not None else None
        if target is None:
            raise InputError(f"{ref.key}: against=plan needs the plan (plan.npz or generated shards)")
    else:
        raise InputError(f"against: expected reference or plan, got {against!r}")
    target = {k: v[:t] for k, v in target.items()}
    tracked = tracker.track(frames, queries_for(ref, target))
    per_frame = {
        "psnr": metrics.psnr_per_frame(frames, ref_frames, psnr_cap_db),
        "ssim": metrics.ssim_per_frame(frames, ref_frames),
    }
    traj = {}
    visible = {}
    for part in PARTS:
        err = metrics.trajectory_errors(tracked[part].uv, target[part])
        per_frame[f"traj_error_{part}"] = err
        traj[part] = float(err.mean())
        visible[part] = float(np.mean(tracked[part].visible))
    return EpisodeResult(key=ref.key, psnr=float(per_frame["psnr"].mean()), ssim=float(per_frame["ssim"].mean()),
                         traj_error=traj, per_frame=per_frame, visible=visible, notes=notes)


def match_key(key: str, references: Mapping[str, Any]) -> str:
    """The reference key a generated key answers: itself, or itself without a `<source>-` prefix
    (sample.py names a generated episode `md3d_sample-<job id>`; the job id is the reference key)."""
    if key in references:
        return key
    rest = key.split("-", 1)[-1]
    return rest if rest in references else key


def evaluate_method(method: str, generated: Mapping[str, Generated], references: Mapping[str, Episode],
                    tracker: Tracker, fvd_features: metrics.I3DFeatures | None = None, against: str = "reference",
                    source: str = "", psnr_cap_db: float = metrics.PSNR_CAP_DB,
                    progress: bool = True, min_frames: int = 2) -> MethodResult:
    """Evaluate one method's generated videos against the reference episodes with the same keys; a video
    with fewer than `min_frames` frames is not scored but listed as incomplete (a 1-frame video would
    otherwise score TrajError 0: frame 0 is where the tracker is told the parts are)."""
    from tqdm.auto import tqdm

    generated = {match_key(k, references): g for k, g in generated.items()}
    keys = [k for k in generated if k in references]
    missing = sorted(k for k in references if k not in generated)
    if not keys:
        raise InputError(
            f"{method}: no generated video matches a reference key (generated e.g. {sorted(generated)[:3]}, "
            f"reference e.g. {sorted(references)[:3]})"
        )
    incomplete = {k: f"{len(generated[k].frames)} frame(s), fewer than min_frames={min_frames}"
                  for k in keys if len(generated[k].frames) < min_frames}
    keys = [k for k in keys if k not in incomplete]
    if not keys:
        first = next(iter(incomplete.items()))
        raise InputError(f"{method}: no complete generated video to score ({len(incomplete)} incomplete, e.g. "
                         f"{first[0]}: {first[1]})")
    results = []
    for key in tqdm(keys, desc=f"eval {method}", disable=not progress):
        gen = generated[key]
        results.append(evaluate_episode(gen.frames, references[key], tracker, against, gen, psnr_cap_db))
    res = MethodResult(method=method, source=source, episodes=results, missing=missing, incomplete=incomplete)
    if fvd_features is None:
        res.fvd_note = "FVD skipped: no I3D network given (fvd.i3d=PATH)"
    elif len(keys) < 2:
        res.fvd_note = "FVD skipped: needs at least 2 videos"
    else:
        size = next(iter(references.values())).frames.shape[1:3]
        res.fvd = metrics.fvd([resize_video(generated[k].frames, size) for k in keys],
                              [references[k].frames for k in keys], fvd_features)
    return res


def reference_as_generated(references: Mapping[str, Episode]) -> dict[str, Generated]:
    """The reference videos posing as generated ones: the tracker's floor (its error on perfect videos)."""
    return {k: Generated(k, ep.frames, ep.gripper, ep.object, ep.K) for k, ep in references.items()}


def method_sources(generated: str | Mapping[str, str] | Iterable[str]) -> dict[str, str]:
    """Normalise the `generated` config entry (a folder, a list of folders, or {method: folder})."""
    if isinstance(generated, (str, os.PathLike)):
        return {Path(generated).name or str(generated): str(generated)}
    if isinstance(generated, Mapping):
        return {str(k): str(v) for k, v in generated.items()}
    out = {}
    for g in generated:
        out[Path(g).name] = str(g)
    return out
