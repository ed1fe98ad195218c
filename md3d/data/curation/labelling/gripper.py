"""Stage 2: the 3D gripper track: finger detections lifted through the point map, midpoint, gaps filled.

Detectors follow one protocol (episode -> per-frame finger detections): ultralytics YOLO fine-tuned on
gripper fingers (as the paper), loaded from a local weights file, and a colour detector for synthetic
episodes, whose gripper has its own colour.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from md3d.data.curation.filters import GRIPPER_JUMP, LOST_GRIPPER, Rejected
from md3d.errors import CheckpointError, DataError

if TYPE_CHECKING:
    from md3d.data.curation.bridge import BridgeEpisode
    from md3d.data.curation.labelling.pointmaps import ClipGeometry


@dataclass
class Detection:
    """A finger box (x0, y0, x1, y1) in pixels with its score; `pixels` (N, 2) as (v, u) where a mask is known."""

    box: tuple[float, float, float, float]
    score: float = 1.0
    pixels: np.ndarray | None = None

    @property
    def centre(self) -> np.ndarray:
        """Box centre (u, v)."""
        x0, y0, x1, y1 = self.box
        return np.array([(x0 + x1) / 2.0, (y0 + y1) / 2.0])


class FingerDetector(Protocol):
    """Finds the gripper's fingers in every frame of an episode."""

    name: str

    def __call__(self, episode: BridgeEpisode) -> list[list[Detection]]:
        """Per frame, the finger detections (best first)."""
        ...


class ColorFingerDetector:
    """Fingers of a gripper of known colour (synthetic episodes: `meta['gripper_rgb']`).

    Pixels whose colour points the same way as the gripper's in RGB space (shading scales colours, so
    the direction survives it) form the gripper mask. The palm is its band of fullest rows (rows with at least
    `palm_frac` of the fullest row's pixels); the fingers hang below it in a camera looking down at the table, so
    the mask below the palm is split into its two largest connected parts (or into left and right halves
    where they touch). With nothing visible below the palm, its lowest rows stand in for the fingers.
    """

    name = "color"

    def __init__(self, rgb: tuple[int, int, int] | None = None, min_cos: float = 0.995,
                 min_brightness: float = 0.25, palm_frac: float = 0.7, min_pixels: int = 2) -> None:
        self.rgb = None if rgb is None else tuple(int(c) for c in rgb)
        self.min_cos = float(min_cos)
        self.min_brightness = float(min_brightness)
        self.palm_frac = float(palm_frac)
        self.min_pixels = int(min_pixels)

    def gripper_mask(self, frame: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        """(H, W) bool: pixels of the gripper's colour up to shading."""
        f = frame.astype(np.float64)
        norm = np.linalg.norm(f, axis=-1)
        ref = rgb / np.linalg.norm(rgb)
        cos = (f @ ref) / np.maximum(norm, 1e-6)
        return (cos >= self.min_cos) & (norm >= self.min_brightness * np.linalg.norm(rgb))

    def detect_frame(self, frame: np.ndarray, rgb: np.ndarray) -> list[Detection]:
        """Finger detections in one frame (0 to 2)."""
        from scipy import ndimage

        mask = self.gripper_mask(frame, rgb)
        if mask.sum() < 2 * self.min_pixels:
            return []
        width = mask.sum(1)
        palm = np.flatnonzero(width >= self.palm_frac * width.max())
        low = mask.copy()
        low[: palm[-1] + 1] = False
        if low.sum() < 2 * self.min_pixels:  # fingers hidden: the palm's lowest rows
            low = mask.copy()
            low[: max(palm[0], palm[-1] - 1)] = False
        labels, n = ndimage.label(low)
        sizes = ndimage.sum(low, labels, index=np.arange(1, n + 1)) if n else np.array([])
        order = np.argsort(sizes)[::-1]
        parts = [np.argwhere(labels == i + 1) for i in order[:2] if sizes[i] >= self.min_pixels]
        if len(parts) == 1:  # fingers touch (closed on a thin object): split at the median column
            pix = parts[0]
            mid = np.median(pix[:, 1])
            parts = [p for p in (pix[pix[:, 1] <= mid], pix[pix[:, 1] > mid]) if len(p) >= self.min_pixels]
        dets = []
        for pix in parts:
            (v0, u0), (v1, u1) = pix.min(0), pix.max(0)
            dets.append(Detection((float(u0), float(v0), float(u1), float(v1)), float(len(pix)), pix))
        return dets

    def __call__(self, episode: BridgeEpisode) -> list[list[Detection]]:
        """Per-frame detections; the colour comes from the config or the episode's `gripper_rgb`."""
        rgb = self.rgb or episode.meta.get("gripper_rgb")
        if rgb is None:
            raise DataError(f"{episode.id}: gripper=color needs gripper.rgb or meta['gripper_rgb']")
        rgb = np.asarray(rgb, dtype=np.float64)
        return [self.detect_frame(f, rgb) for f in episode.frames]


class YoloFingerDetector:
    """The paper's finger detector: ultralytics YOLO fine-tuned on gripper fingers, from a local weights file.

    ultralytics is optional (it needs torchvision); it is imported only when this detector runs.
    """

    name = "yolo"

    def __init__(self, weights: str | os.PathLike, conf: float = 0.25, imgsz: int = 640, device: str = "cpu",
                 finger_classes: list[int] | None = None, batch: int = 16) -> None:
        self.weights = Path(weights)
        self.conf = float(conf)
        self.imgsz = int(imgsz)
        self.device = device
        self.finger_classes = None if finger_classes is None else {int(c) for c in finger_classes}
        self.batch = int(batch)
        self._model = None

    def load(self):  # noqa: ANN201 - ultralytics.YOLO
        """Load the YOLO model once; CheckpointError if the weights or ultralytics are missing."""
        if self._model is None:
            if not self.weights.is_file():
                raise CheckpointError(f"gripper=yolo: no weights file {self.weights} (set gripper.weights)")
            try:
                from ultralytics import YOLO
            except ImportError as exc:
                raise CheckpointError(
                    f"gripper=yolo needs the ultralytics package (pip install ultralytics; it requires "
                    f"torchvision) ({exc})"
                ) from exc
            self._model = YOLO(str(self.weights))
        return self._model

    def __call__(self, episode: BridgeEpisode) -> list[list[Detection]]:
        """Per-frame finger boxes, best first."""
        model = self.load()
        frames = list(episode.frames)
        out: list[list[Detection]] = []
        for i in range(0, len(frames), self.batch):
            results = model.predict(frames[i:i + self.batch], conf=self.conf, imgsz=self.imgsz,
                                    device=self.device, verbose=False)
            for r in results:
                xyxy = r.boxes.xyxy.cpu().numpy()
                score = r.boxes.conf.cpu().numpy()
                cls = r.boxes.cls.cpu().numpy().astype(int)
                keep = [j for j in np.argsort(-score) if self.finger_classes is None or cls[j] in self.finger_classes]
                out.append([Detection(tuple(float(x) for x in xyxy[j]), float(score[j])) for j in keep])
        return out


def lift(det: Detection, points: np.ndarray, valid: np.ndarray, window: int = 2) -> np.ndarray | None:
    """3D point of a detection: the median of the valid points in a window around its box centre.

    Where the detection has a pixel mask, only its pixels count (so a thin finger is not mixed with the
    background behind it). None when the window holds no valid point.
    """
    h, w = valid.shape
    u, v = np.rint(det.centre).astype(int)
    u0, u1 = max(0, u - window), min(w, u + window + 1)
    v0, v1 = max(0, v - window), min(h, v + window + 1)
    sel = np.zeros_like(valid)
    sel[v0:v1, u0:u1] = True
    if det.pixels is not None and len(det.pixels):
        own = np.zeros_like(valid)
        own[det.pixels[:, 0], det.pixels[:, 1]] = True
        sel = (sel & own) if (sel & own & valid).any() else own
    sel &= valid
    if not sel.any():
        return None
    return np.median(points[sel].astype(np.float64), axis=0)


@dataclass
class GripperTrack:
    """(T, 3) gripper positions, (T,) which frames were measured (others were filled)."""

    xyz: np.ndarray
    measured: np.ndarray

    @property
    def num_filled(self) -> int:
        """Frames whose position was interpolated."""
        return int((~self.measured).sum())


def fill_gaps(xyz: np.ndarray, measured: np.ndarray, max_gap: int) -> np.ndarray:
    """Linearly interpolate runs of missing frames up to `max_gap` long (edges: nearest); Rejected otherwise."""
    T = len(xyz)
    idx = np.flatnonzero(measured)
    if idx.size == 0:
        raise Rejected(LOST_GRIPPER, "no frame with both fingers")
    missing = ~measured
    run, longest = 0, 0
    for m in missing:
        run = run + 1 if m else 0
        longest = max(longest, run)
    if longest > max_gap:
        raise Rejected(LOST_GRIPPER, f"gripper missing for {longest} consecutive frames (max {max_gap})")
    t = np.arange(T)
    return np.stack([np.interp(t, idx, xyz[idx, k]) for k in range(3)], axis=1)


def track_gripper(
    detections: list[list[Detection]],
    geometry: ClipGeometry,
    window: int = 2,
    max_gap: int = 3,
    max_missing_frac: float = 0.3,
    max_jump: float = 0.25,
) -> GripperTrack:
    """Lift the two best finger detections per frame, take their midpoint, fill gaps, reject jumps.

    `max_jump` is the largest allowed frame-to-frame move relative to the scene's median depth.
    """
    T = len(geometry.points)
    if len(detections) != T:
        raise DataError(f"gripper: {len(detections)} detection lists for {T} frames")
    xyz = np.zeros((T, 3))
    measured = np.zeros(T, dtype=bool)
    for t, dets in enumerate(detections):
        valid = geometry.valid(t)
        lifted = [p for p in (lift(d, geometry.points[t], valid, window) for d in dets[:2]) if p is not None]
        if len(lifted) == 2:
            xyz[t] = (lifted[0] + lifted[1]) / 2.0
            measured[t] = True
    if (~measured).mean() > max_missing_frac:
        raise Rejected(LOST_GRIPPER, f"both fingers found in only {measured.sum()} of {T} frames")
    filled = fill_gaps(xyz, measured, max_gap)
    steps = np.linalg.norm(np.diff(filled, axis=0), axis=1)
    limit = max_jump * geometry.median_depth
    if steps.size and steps.max() > limit:
        t = int(steps.argmax())
        raise Rejected(GRIPPER_JUMP, f"gripper moves {steps.max():.3g} between frames {t} and {t + 1} (max {limit:.3g})")
    return GripperTrack(filled.astype(np.float32), measured)
