"""The input image fitted to the backbone's frame without distortion: a crop (or pad) to its aspect ratio.

The backbone generates (height, width) frames; an image of another aspect ratio is first cut to a window
of that aspect (`crop`, the default: the centred window, slid along the long side just enough to keep the
object and the planned tracks in view), or extended to it (`pad`, edge pixels repeated), and only then
resized. K and the object mask follow the window (md3d.latent_edit.TrajectoryCondition.window), so the
tracks still land where the plan put them. `stretch` resizes the whole image (the pixels stop being square).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.latent_edit.condition import TrajectoryCondition
from md3d.utils.typed import require_one_of

FRAME_FITS = ("crop", "pad", "stretch")


@dataclass(frozen=True)
class FrameFit:
    """The window of the input image the video shows: (x0, y0) its top-left corner in input pixels (negative
    when padded), (width, height) its size in input pixels; `frame` the generated (height, width)."""

    mode: str
    x0: int
    y0: int
    width: int
    height: int
    frame: tuple[int, int]

    def as_dict(self) -> dict[str, Any]:
        """The JSON record of plan.json / the report."""
        return {"fit": self.mode, "window_xywh": [self.x0, self.y0, self.width, self.height],
                "frame_hw": list(self.frame)}

    def describe(self) -> str:
        """One line for the report."""
        what = {"crop": "cropped to", "pad": "padded to", "stretch": "stretched to"}[self.mode]
        return (f"{what} the model's {self.frame[1]}x{self.frame[0]}: window {self.width}x{self.height} "
                f"at ({self.x0}, {self.y0}) of the input image")


def _slide(start: int, size: int, total: int, keep: tuple[float, float] | None) -> int:
    """The window's start along one axis: `start` moved the least to contain `keep` (when it fits), in range."""
    if keep is not None:
        lowest, highest = int(np.ceil(keep[1] - size)), int(np.floor(keep[0]))
        if lowest <= highest:
            start = min(max(start, lowest), highest)
    return int(np.clip(start, 0, total - size))


def _extent(points: list[np.ndarray], axis: int, total: int) -> tuple[float, float] | None:
    """The span along `axis` of the pixel positions in `points` that lie in the image (None: none do)."""
    values = np.concatenate([p[:, axis] for p in points if len(p)]) if points else np.zeros(0)
    values = values[np.isfinite(values)]
    values = values[(values >= 0) & (values < total)]
    return (float(values.min()), float(values.max()) + 1.0) if len(values) else None


def fit_window(image_hw: tuple[int, int], frame_hw: tuple[int, int], mode: str = "crop",
               keep: list[np.ndarray] | None = None) -> FrameFit:
    """The window of an (H, W) image with the frame's aspect ratio. `keep`: (N, 2) pixel (u, v) arrays the
    crop should contain, most important first (object mask pixels, then tracks); kept when they fit."""
    require_one_of("frame_fit", mode, FRAME_FITS)
    H, W = (int(v) for v in image_hw)
    h, w = (int(v) for v in frame_hw)
    if mode == "stretch" or H * w == W * h:
        return FrameFit(mode, 0, 0, W, H, (h, w))
    wide = W * h > H * w  # the image is wider than the frame
    if mode == "pad":
        if wide:
            ph = int(round(W * h / w))
            return FrameFit(mode, 0, -((ph - H) // 2), W, ph, (h, w))
        pw = int(round(H * w / h))
        return FrameFit(mode, -((pw - W) // 2), 0, pw, H, (h, w))
    keep = keep or []
    if wide:
        cw = max(1, min(W, int(round(H * w / h))))
        x0 = (W - cw) // 2
        for upto in range(len(keep), 0, -1):  # all of `keep` if it fits, else its most important part
            span = _extent(keep[:upto], 0, W)
            if span is not None and span[1] - span[0] <= cw:
                x0 = _slide(x0, cw, W, span)
                break
        return FrameFit(mode, _slide(x0, cw, W, None), 0, cw, H, (h, w))
    ch = max(1, min(H, int(round(W * h / w))))
    y0 = (H - ch) // 2
    for upto in range(len(keep), 0, -1):
        span = _extent(keep[:upto], 1, H)
        if span is not None and span[1] - span[0] <= ch:
            y0 = _slide(y0, ch, H, span)
            break
    return FrameFit(mode, 0, _slide(y0, ch, H, None), W, ch, (h, w))


def window_image(image: np.ndarray, fit: FrameFit) -> np.ndarray:
    """The window of `image` (H, W, 3); pixels outside the image repeat its edge (pad)."""
    H, W = image.shape[:2]
    top, left = max(0, -fit.y0), max(0, -fit.x0)
    bottom = max(0, fit.y0 + fit.height - H)
    right = max(0, fit.x0 + fit.width - W)
    if top or left or bottom or right:
        image = np.pad(image, ((top, bottom), (left, right), (0, 0)), mode="edge")
    y0, x0 = fit.y0 + top, fit.x0 + left
    return np.ascontiguousarray(image[y0:y0 + fit.height, x0:x0 + fit.width])


def track_pixels(trajectory: TrajectoryCondition) -> list[np.ndarray]:
    """What a crop should keep, most important first: the object mask's pixels, the object track, the gripper track."""
    from md3d.geometry import project

    ys, xs = np.nonzero(trajectory.object_mask > 0)
    mask_uv = np.stack([xs, ys], axis=1).astype(np.float64)
    obj = project(trajectory.object_xyz, trajectory.K)[0]
    grip = project(trajectory.gripper_xyz, trajectory.K)[0]
    return [mask_uv, obj, grip]


def fit_condition(image: np.ndarray, trajectory: TrajectoryCondition, frame_hw: tuple[int, int],
                  mode: str = "crop") -> tuple[np.ndarray, TrajectoryCondition, FrameFit]:
    """The image window and the trajectory condition in it (K and mask follow), and the window chosen."""
    fit = fit_window(image.shape[:2], frame_hw, mode, track_pixels(trajectory))
    if (fit.x0, fit.y0, fit.width, fit.height) == (0, 0, image.shape[1], image.shape[0]):
        return image, trajectory, fit
    return window_image(image, fit), trajectory.window(fit.x0, fit.y0, fit.width, fit.height), fit


def check_object_in_frame(trajectory: TrajectoryCondition, fit: FrameFit) -> None:
    """InputError (before any weights load) when the object mask is empty in the frame the model sees; with
    the mask reaching the latent grid by area, a non-empty mask here is non-empty at every latent size."""
    if not bool((trajectory.object_mask > 0).any()):
        hint = (" (the crop to the model's aspect ratio cut it off: frame_fit=pad keeps the whole image)"
                if fit.mode == "crop" else "")
        raise InputError(f"object mask is empty in the model's {fit.frame[1]}x{fit.frame[0]} frame{hint}; "
                         "look at mask.png and click on the object")
    h, w = fit.frame
    if not bool((trajectory.to_resolution(h, w).object_mask > 0).any()):
        raise InputError(f"object mask is empty at the model's resolution {w}x{h}")
