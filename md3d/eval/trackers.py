"""Point trackers for trajectory error: the Tracker protocol, a colour tracker and a CoTracker adapter."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from md3d.errors import CheckpointError, InputError


@dataclass(frozen=True)
class TrackQuery:
    """What to track: a name ("robot", "object"), its pixel (u, v) in frame 0 and, if known, its colour."""

    name: str
    uv: tuple[float, float]
    rgb: tuple[int, int, int] | None = None


@dataclass
class Track:
    """A 2D track: uv (T, 2) float pixels and visible (T,) bool (False where the tracker lost it)."""

    uv: np.ndarray
    visible: np.ndarray


@runtime_checkable
class Tracker(Protocol):
    """Tracks query points through a video: frames uint8 (T, H, W, 3) -> one Track per query name."""

    def track(self, frames: np.ndarray, queries: Sequence[TrackQuery]) -> dict[str, Track]:
        """Return a Track per query, keyed by the query's name."""
        ...


def _check_frames(frames: np.ndarray) -> np.ndarray:
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.dtype != np.uint8:
        raise InputError(f"tracker: expected uint8 (T, H, W, 3) frames, got {arr.dtype} {arr.shape}")
    return arr


class ColorTracker:
    """Tracks a uniquely coloured part (synthetic episodes' `gripper_rgb`, `object_rgb`) frame by frame.

    Each frame, pixels of the query colour are split into connected blobs (blobs closer than
    `merge_radius` pixels count as one) and the blob whose centroid is nearest the previous position
    wins. The blob's point is its centroid, or for parts listed as "bottom" in `points` (by default the
    robot: its fingertips point down at the table) the centroid of its lowest `band` pixel rows, which
    stays on the fingers when the wrist leaves the frame. Colour match: in `space="chroma"` (default) the pixel's chromaticity rgb / (r + g + b) lies
    within `tolerance` of the target's and its brightness within `brightness` times the target's, which is
    what Lambertian shading (a scale on the albedo) leaves unchanged; `space="rgb"` uses the plain RGB
    distance. With `anchor` the frame-0 offset between the query point and the blob centroid is kept, so
    the track follows the queried point (e.g. the finger midpoint) rather than the blob's centroid; like
    any point tracker it then trusts frame 0 (the conditioning image of a generated video). A frame with
    no blob keeps the previous position and is marked not visible; so does one where every blob is farther
    than `max_jump` pixels or more than `max_area_ratio` times the part's frame-0 area (a same-coloured
    region, e.g. a white object's blob merging with a grey table).
    """

    def __init__(self, space: str = "chroma", tolerance: float | None = None,
                 brightness: tuple[float, float] = (0.3, 1.2), min_pixels: int = 2,
                 max_jump: float | None = None, anchor: bool = True, merge_radius: int = 2,
                 points: dict[str, str] | None = None, band: int = 3, max_area_ratio: float = 4.0) -> None:
        if space not in ("chroma", "rgb"):
            raise InputError(f"color tracker: space must be chroma or rgb, got {space!r}")
        tolerance = (0.1 if space == "chroma" else 40.0) if tolerance is None else float(tolerance)
        if tolerance <= 0 or min_pixels < 1:
            raise InputError("color tracker: tolerance must be > 0 and min_pixels >= 1")
        self.space = space
        self.tolerance = tolerance
        self.brightness = (float(brightness[0]), float(brightness[1]))
        self.min_pixels = int(min_pixels)
        self.max_jump = None if max_jump is None else float(max_jump)
        self.anchor = bool(anchor)
        self.merge_radius = int(merge_radius)
        self.points = {"robot": "bottom"} if points is None else dict(points)
        bad = {k: v for k, v in self.points.items() if v not in ("centroid", "bottom")}
        if bad:
            raise InputError(f"color tracker: points must be centroid or bottom, got {bad}")
        self.band = int(band)
        self.max_area_ratio = float(max_area_ratio)

    def colour_mask(self, frame: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        """(H, W) bool: the pixels of `frame` that match colour `rgb` under this tracker's test."""
        f = frame.astype(np.float32)
        if self.space == "rgb":
            return np.linalg.norm(f - rgb, axis=-1) <= self.tolerance
        total = f.sum(axis=-1)
        ref_total = max(float(rgb.sum()), 1.0)
        chroma = f / np.maximum(total, 1.0)[..., None]
        close = np.linalg.norm(chroma - rgb / ref_total, axis=-1) <= self.tolerance
        lo, hi = self.brightness
        return close & (total >= lo * ref_total) & (total <= hi * ref_total)

    def _blob_points(self, mask: np.ndarray, mode: str) -> tuple[np.ndarray, np.ndarray]:
        """Per blob: a point (u, v), its centroid or (mode "bottom") the centroid of its lowest `band` rows,
        and its pixel count."""
        from scipy import ndimage

        # Fragments of one part split by an occluder (fingers over a carried object) are joined by labelling
        # a dilated mask; points are taken over the original pixels only.
        grown = ndimage.binary_dilation(mask, iterations=self.merge_radius) if self.merge_radius else mask
        labels, n = ndimage.label(grown, structure=np.ones((3, 3), bool))
        labels = np.where(mask, labels, 0)
        if n == 0:
            return np.zeros((0, 2)), np.zeros(0)
        idx = np.arange(1, n + 1)
        sizes = ndimage.sum_labels(mask, labels, idx)
        keep = idx[sizes >= self.min_pixels]
        if keep.size == 0:
            return np.zeros((0, 2)), np.zeros(0)
        if mode == "bottom":
            cy_cx = []
            for lab in keep:
                ys, xs = np.nonzero(labels == lab)
                low = ys >= ys.max() - self.band + 1
                cy_cx.append((ys[low].mean(), xs[low].mean()))
        else:
            cy_cx = ndimage.center_of_mass(mask, labels, keep)
        return np.asarray(cy_cx, dtype=np.float64).reshape(-1, 2)[:, ::-1], sizes[keep - 1]  # (u, v), pixels

    def track(self, frames: np.ndarray, queries: Sequence[TrackQuery]) -> dict[str, Track]:
        """Track each coloured query through `frames`."""
        frames = _check_frames(frames)
        out: dict[str, Track] = {}
        for q in queries:
            if q.rgb is None:
                raise InputError(
                    f"color tracker: query {q.name!r} has no colour (synthetic episodes carry "
                    f"meta gripper_rgb/object_rgb; use tracker=cotracker for real videos)"
                )
            rgb = np.asarray(q.rgb, dtype=np.float32)
            uv = np.zeros((len(frames), 2))
            visible = np.zeros(len(frames), dtype=bool)
            prev = np.asarray(q.uv, dtype=np.float64)
            offset: np.ndarray | None = None
            area0: float | None = None
            for t, frame in enumerate(frames):
                cents, sizes = self._blob_points(self.colour_mask(frame, rgb), self.points.get(q.name, "centroid"))
                expected = prev if offset is None else prev - offset
                if offset is not None and len(cents):
                    # A blob much larger than the part was in frame 0 is a same-coloured region, not the part.
                    ok = (sizes <= self.max_area_ratio * area0) & (
                        np.linalg.norm(cents - expected, axis=1) <= (self.max_jump or np.inf))
                    cents, sizes = cents[ok], sizes[ok]
                if len(cents):
                    best = int(np.argmin(np.linalg.norm(cents - expected, axis=1)))
                    if offset is None:
                        offset = np.asarray(q.uv, dtype=np.float64) - cents[best] if self.anchor else np.zeros(2)
                        area0 = float(sizes[best])
                    prev = cents[best] + offset
                    visible[t] = True
                uv[t] = prev
            out[q.name] = Track(uv=uv, visible=visible)
        return out


class CoTrackerTracker:
    """CoTracker (offline) from a local checkpoint: a TorchScript file, or a torch.hub-style repo folder.

    `checkpoint` is either a TorchScript export (loaded with torch.jit.load) or a state dict (.pth) that is
    loaded into `torch.hub.load(repo_dir, entry, source="local", pretrained=False)`. The model is called
    as CoTracker's predictor: video (1, T, 3, H, W) float in [0, 255], queries (1, N, 3) as (t, u, v).
    """

    def __init__(self, checkpoint: str | os.PathLike, repo_dir: str | os.PathLike | None = None,
                 entry: str = "cotracker3_offline", device: str = "cpu") -> None:
        self.checkpoint = Path(checkpoint)
        self.repo_dir = None if repo_dir is None else Path(repo_dir)
        self.entry = entry
        self.device = device
        self._model: Any = None

    def _load(self) -> Any:
        import torch

        if not self.checkpoint.is_file():
            raise CheckpointError(
                f"cotracker: no checkpoint at {self.checkpoint} (tracker.checkpoint=PATH to a TorchScript "
                f"export or a .pth with tracker.repo_dir=DIR of the co-tracker repository)"
            )
        try:
            return torch.jit.load(str(self.checkpoint), map_location=self.device).eval()
        except RuntimeError:
            pass
        if self.repo_dir is None or not (self.repo_dir / "hubconf.py").is_file():
            raise CheckpointError(
                f"cotracker: {self.checkpoint} is not TorchScript; a state dict needs tracker.repo_dir=DIR "
                f"of a local co-tracker checkout (with hubconf.py), got {self.repo_dir}"
            )
        model = torch.hub.load(str(self.repo_dir), self.entry, source="local", pretrained=False)
        state = torch.load(self.checkpoint, map_location="cpu", weights_only=True)
        model.load_state_dict(state.get("model", state) if isinstance(state, dict) else state)
        return model.to(self.device).eval()

    def track(self, frames: np.ndarray, queries: Sequence[TrackQuery]) -> dict[str, Track]:
        """Track each query's frame-0 point through `frames` with CoTracker."""
        import torch

        frames = _check_frames(frames)
        if self._model is None:
            self._model = self._load()
        video = torch.from_numpy(frames).permute(0, 3, 1, 2)[None].float().to(self.device)
        q = torch.tensor([[0.0, *qq.uv] for qq in queries], dtype=torch.float32)[None].to(self.device)
        with torch.no_grad():
            tracks, vis = self._model(video, queries=q)[:2]
        tracks = tracks[0].cpu().numpy().astype(np.float64)
        vis = vis[0].cpu().numpy()
        vis = vis > 0.5 if vis.dtype != bool else vis
        return {qq.name: Track(uv=tracks[:, i], visible=vis[:, i]) for i, qq in enumerate(queries)}
