"""Real RGB-D frames with instance labels for judging perception, and the interactive click protocol.

A frame folder holds `color.png` (RGB), `depth.npy` (float metres, 0 = no reading), `K.json` ({fx, fy, cx,
cy}), `labels.png` (0 = background, 1..N objects) and optionally `gt.json` (`objects: {id: {centre: [x, y,
z]}}`, camera metres). The protocol is that of click-based interactive segmentation (RITM, SimpleClick,
SAM): the first click at the object's most interior pixel, each next one at the most interior pixel of the
largest error region, positive where the mask misses the object and negative where it takes what is not.
Beside the strict protocol, the void-band variant (PASCAL VOC's 5 px void border) ignores a thin band around
each true outline, in the IoU and in where the next click goes: labels projected from annotated poses sit a
few pixels off the image edges, and that sliver along the whole outline is no error a click can fix.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from md3d.errors import InputError

FRAME_FILES = ("color.png", "depth.npy", "K.json", "labels.png")
SOURCES = {"ycbv": "YCB-Video", "ocid": "OCID"}


@dataclass(frozen=True)
class RealObject:
    """One labelled object of a frame: its label, first click and (if annotated) its centre."""

    label: int
    click: tuple[int, int]
    pixels: int
    centre: np.ndarray | None = None


@dataclass
class RealFrame:
    """A real frame: RGB, depth (metres), K, instance labels and its objects."""

    name: str
    source: str
    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    labels: np.ndarray
    objects: list[RealObject] = field(default_factory=list)


def interior_pixel(mask: np.ndarray) -> tuple[int, int]:
    """(u, v) of the mask pixel farthest from its outline (the image border counts as outline)."""
    from scipy.ndimage import distance_transform_edt

    d = distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
    v, u = np.unravel_index(int(np.argmax(d)), d.shape)
    return int(u), int(v)


def is_frame_dir(path: Path) -> bool:
    """Whether `path` holds every file of a frame."""
    return all((path / f).is_file() for f in FRAME_FILES)


def load_frame(path: str | Path, min_pixels: int = 100) -> RealFrame:
    """The frame in folder `path`; objects with fewer than `min_pixels` labelled pixels are left out."""
    from md3d.io import read_image
    from md3d.perception.camera import load_intrinsics

    path = Path(path)
    if not is_frame_dir(path):
        raise InputError(f"{path}: a frame folder needs {', '.join(FRAME_FILES)}")
    rgb = read_image(path / "color.png")
    depth = np.load(path / "depth.npy", allow_pickle=False).astype(np.float32)
    from PIL import Image

    labels = np.asarray(Image.open(path / "labels.png")).astype(np.int32)
    if labels.ndim != 2 or depth.shape != labels.shape or rgb.shape[:2] != labels.shape:
        raise InputError(f"{path}: color, depth and labels differ in size")
    K = load_intrinsics(path / "K.json", image_size=labels.shape)
    centres = {}
    if (path / "gt.json").is_file():
        gt = json.loads((path / "gt.json").read_text())
        centres = {int(k): np.asarray(o["centre"], dtype=np.float64) for k, o in gt.get("objects", {}).items()}
    objects = []
    for lab in np.unique(labels):
        mask = labels == lab
        if lab == 0 or mask.sum() < min_pixels:
            continue
        objects.append(RealObject(int(lab), interior_pixel(mask), int(mask.sum()), centres.get(int(lab))))
    source = next((s for prefix, s in SOURCES.items() if path.name.startswith(prefix)), path.name.split("_")[0])
    return RealFrame(path.name, source, rgb, depth, K, labels, objects)


def load_frames(root: str | Path) -> list[RealFrame]:
    """Every frame under `root` (the folder itself if it is one), sorted by name."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder")
    dirs = [root] if is_frame_dir(root) else sorted(p for p in root.iterdir() if is_frame_dir(p))
    if not dirs:
        raise InputError(f"{root}: no frame folders ({', '.join(FRAME_FILES)}) in it")
    return [load_frame(d) for d in dirs]


def void_band(truth: np.ndarray, width: int) -> np.ndarray | None:
    """Pixels within `width` px of the outline of `truth`, on either side (None for `width` 0): the void
    border of PASCAL VOC, ignored by the void-band variant of the protocol."""
    if width <= 0:
        return None
    from scipy.ndimage import binary_dilation, binary_erosion

    outline = truth & ~binary_erosion(truth, border_value=1)
    return binary_dilation(outline, np.ones((3, 3), bool), iterations=width)


def upscaled(frame: RealFrame, size: tuple[int, int]) -> RealFrame:
    """The frame resized to `size` (H, W), for timing at another resolution: scaled by the smallest whole
    factor that covers it (nearest neighbour: no depth is invented between surfaces), then centre-cropped;
    K follows, and the objects whose click the crop cuts off are left out."""
    h, w = frame.labels.shape
    k = int(np.ceil(max(size[0] / h, size[1] / w)))
    v0, u0 = (k * h - size[0]) // 2, (k * w - size[1]) // 2
    crop = (slice(v0, v0 + size[0]), slice(u0, u0 + size[1]))
    K = frame.K.astype(np.float64).copy()
    K[:2, :2] *= k
    K[:2, 2] = k * K[:2, 2] + (k - 1) / 2 - np.array([u0, v0])  # pixel centres of the k x k blocks
    big = [np.repeat(np.repeat(a, k, 0), k, 1)[crop] for a in (frame.rgb, frame.depth, frame.labels)]
    objects = []
    for o in frame.objects:
        u, v = k * o.click[0] - u0, k * o.click[1] - v0
        if 0 <= u < size[1] and 0 <= v < size[0]:
            objects.append(replace(o, click=(u, v), pixels=int((big[2] == o.label).sum())))
    return replace(frame, rgb=big[0], depth=big[1], labels=big[2], K=K, objects=objects)


def iou(mask: np.ndarray, truth: np.ndarray, void: np.ndarray | None = None) -> float:
    """Intersection over union of two masks, the pixels of `void` left out of both."""
    if void is not None:
        mask, truth = mask & ~void, truth & ~void
    return float((mask & truth).sum() / max(int((mask | truth).sum()), 1))


def merged_into(mask: np.ndarray, labels: np.ndarray, own: int, share: float = 0.5) -> list[int]:
    """The other objects of `labels` of which `mask` takes more than `share`."""
    ids, inside = np.unique(labels[mask], return_counts=True)
    total = np.bincount(labels.reshape(-1), minlength=int(labels.max()) + 1)
    return [int(i) for i, n in zip(ids, inside, strict=True) if i not in (0, own) and n > share * total[i]]


def next_click(mask: np.ndarray, truth: np.ndarray, void: np.ndarray | None = None) -> tuple[int, int, int] | None:
    """The protocol's next click (u, v, 1 = on the object / 0 = not on it): the most interior pixel of the
    largest connected error region (missed object or wrongly included, outside `void`), or None when there
    is no error."""
    from scipy.ndimage import label

    best: tuple[int, np.ndarray, int] | None = None
    keep = np.ones_like(truth) if void is None else ~void
    for wrong, positive in ((truth & ~mask & keep, 1), (mask & ~truth & keep, 0)):
        parts, n = label(wrong)
        if not n:
            continue
        sizes = np.bincount(parts.reshape(-1))[1:]
        k = int(np.argmax(sizes))
        if best is None or sizes[k] > best[0]:
            best = (int(sizes[k]), parts == k + 1, positive)
    if best is None:
        return None
    u, v = interior_pixel(best[1])
    return u, v, best[2]


def clicks_to_reach(ious: list[float], goal: float, max_clicks: int) -> int:
    """Number of clicks after which the IoU first reaches `goal` (`max_clicks` when it never does)."""
    for k, value in enumerate(ious[:max_clicks], start=1):
        if value >= goal:
            return k
    return max_clicks
