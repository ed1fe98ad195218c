"""Overlays drawn onto frames: 2D tracks (trail + marker) and label masks; shared by every CLI."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from md3d.errors import InputError

Color = tuple[int, int, int]

GRIPPER_COLOR: Color = (255, 64, 64)
OBJECT_COLOR: Color = (64, 160, 255)
MASK_COLORS: tuple[Color, ...] = (OBJECT_COLOR, GRIPPER_COLOR, (80, 220, 80), (250, 200, 40))


def default_radius(height: int, width: int) -> int:
    """Marker radius in pixels that stays visible at any frame size."""
    return max(2, round(min(height, width) / 48))


def _disc_offsets(radius: float, ring: bool) -> np.ndarray:
    r = int(np.ceil(radius))
    dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
    d = np.hypot(dx, dy)
    keep = d <= radius + 0.25
    if ring:  # a ring with a centre dot, so the exact position is always marked
        keep &= (d >= max(radius - 1.25, 0.0)) | (d == 0)
    return np.stack([dx[keep], dy[keep]], axis=1)


def _paint(frame: np.ndarray, centres: np.ndarray, offsets: np.ndarray, color: Color) -> None:
    """Set pixels centre+offset (clipped to the frame) to `color`, in place; centres (n, 2) as (u, v)."""
    if len(centres) == 0:
        return
    h, w = frame.shape[:2]
    c = np.rint(centres).astype(np.int64)
    pix = (c[:, None, :] + offsets[None, :, :]).reshape(-1, 2)
    ok = (pix[:, 0] >= 0) & (pix[:, 0] < w) & (pix[:, 1] >= 0) & (pix[:, 1] < h)
    pix = pix[ok]
    frame[pix[:, 1], pix[:, 0]] = color


def _polyline(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sample a polyline (n, 2) at about two samples per pixel; return the samples and, per input point,
    the index of its sample (-1 for non-finite points, which are skipped)."""
    ok = np.all(np.isfinite(points), axis=1)
    finite = points[ok]
    index = np.full(len(points), -1, dtype=np.int64)
    if len(finite) == 0:
        return finite, index
    seg = np.diff(finite, axis=0)
    steps = np.minimum(np.maximum(np.ceil(np.linalg.norm(seg, axis=1) * 2).astype(int), 1), 4096)
    parts = [finite[i] + seg[i] * np.linspace(0, 1, s, endpoint=False)[:, None] for i, s in enumerate(steps)]
    index[ok] = np.concatenate([[0], np.cumsum(steps)])
    return np.concatenate([*parts, finite[-1:]], axis=0), index


def draw_tracks(
    frames: np.ndarray,
    uv_tracks: Sequence[np.ndarray],
    colors: Sequence[Color],
    radius: int | None = None,
    filled: Sequence[np.ndarray | bool] | None = None,
    trail: bool = True,
) -> np.ndarray:
    """Draw each (T, 2) pixel track over frames (T, H, W, 3): the trail so far and a marker at frame t.

    `filled[i]` (bool, or (T,) bools) draws track i's marker as a disc where true and as a ring where false
    (e.g. the gripper closed/open; a ring keeps a centre dot). The marker is centred exactly on the rounded track position, so a pixel
    test at `round(uv[t])` finds the track's colour. Returns new frames; the input is not modified.
    """
    video = np.array(frames, dtype=np.uint8, copy=True)
    if video.ndim == 3:
        video = video[None]
    if video.ndim != 4 or video.shape[-1] != 3:
        raise InputError(f"draw_tracks: frames must be (T, H, W, 3), got {video.shape}")
    t_count, h, w = video.shape[:3]
    if len(colors) < len(uv_tracks):
        raise InputError(f"draw_tracks: {len(uv_tracks)} tracks but only {len(colors)} colours")
    tracks = [np.asarray(tr, dtype=np.float64) for tr in uv_tracks]
    for i, tr in enumerate(tracks):
        if tr.shape != (t_count, 2):
            raise InputError(f"draw_tracks: track {i} must be ({t_count}, 2), got {tr.shape}")
    r = default_radius(h, w) if radius is None else int(radius)
    if filled is None:
        filled = [True] * len(tracks)
    fills = [np.broadcast_to(np.asarray(f, dtype=bool), (t_count,)) for f in filled]
    disc, ring = _disc_offsets(r, ring=False), _disc_offsets(r, ring=True)
    line = _disc_offsets(max(r / 3, 0.5), ring=False)
    lines = [_polyline(tr) for tr in tracks]
    # Trails first, then every marker, so no trail hides a marker.
    for i, (dense, index) in enumerate(lines):
        trail_color = tuple(int(0.7 * c) for c in colors[i])  # darker, so the current marker stands out
        last = np.maximum.accumulate(index)  # latest drawn sample at or before each frame
        for t in range(t_count):
            if trail and last[t] > 0:
                _paint(video[t], dense[: last[t] + 1], line, trail_color)
    for i, (tr, (_, index)) in enumerate(zip(tracks, lines, strict=True)):
        color = tuple(int(c) for c in colors[i])
        for t in np.flatnonzero(index >= 0):
            _paint(video[t], tr[t : t + 1], disc if fills[i][t] else ring, color)
    return video


def overlay_masks(
    image: np.ndarray,
    masks: np.ndarray,
    colors: Sequence[Color] = MASK_COLORS,
    alpha: float = 0.55,
) -> np.ndarray:
    """Blend label masks (T, h, w) (0 = none, k = label k, or bool) over one image (H, W, 3) -> (T, H, W, 3).

    Masks at a lower resolution (e.g. the latent grid) are upsampled by nearest neighbour; label k takes
    `colors[k - 1]`. Uint8 masks that hold only 0 and 255 count as one label.
    """
    img = np.asarray(image, dtype=np.uint8)
    m = np.asarray(masks)
    if m.ndim == 2:
        m = m[None]
    if img.ndim != 3 or img.shape[-1] != 3 or m.ndim != 3:
        raise InputError(f"overlay_masks: need image (H, W, 3) and masks (T, h, w), got {img.shape}, {m.shape}")
    labels = m.astype(np.int64)
    if m.dtype == bool or (m.dtype == np.uint8 and set(np.unique(m).tolist()) <= {0, 255}):
        labels = (m > 0).astype(np.int64)
    h, w = img.shape[:2]
    rows = np.minimum((np.arange(h) * labels.shape[1]) // h, labels.shape[1] - 1)
    cols = np.minimum((np.arange(w) * labels.shape[2]) // w, labels.shape[2] - 1)
    up = labels[:, rows][:, :, cols]
    palette = np.array([(0, 0, 0), *colors], dtype=np.float32)
    idx = np.clip(up, 0, len(palette) - 1)
    tint = palette[idx]
    base = np.broadcast_to(img.astype(np.float32), tint.shape)
    a = np.where(up[..., None] > 0, alpha, 0.0).astype(np.float32)
    return np.clip(base * (1 - a) + tint * a + 0.5, 0, 255).astype(np.uint8)


def line_width(height: int, width: int) -> int:
    """Stroke width in pixels of marks and outlines: 1 at 240 px, growing with the image (3 at 720p)."""
    return max(1, round(min(height, width) / 240))


def _cross(half: int, width: int) -> np.ndarray:
    """Offsets of a '+' with arms `half` pixels long and `width` pixels thick."""
    t = np.arange(width) - (width - 1) // 2
    arm = np.arange(-half, half + 1)
    return np.unique(np.concatenate([np.stack(np.meshgrid(arm, t), -1).reshape(-1, 2),
                                     np.stack(np.meshgrid(t, arm), -1).reshape(-1, 2)]), axis=0)


def draw_points(image: np.ndarray, points: dict[str, Sequence[float]], colors: dict[str, Color]) -> np.ndarray:
    """Mark named click points (u, v) on a copy of an image with crosses (dark-edged, sized with the image so
    they show at 1280x720 as at 64x64); unknown names are drawn white."""
    img = np.array(image, dtype=np.uint8, copy=True)
    h, w = img.shape[:2]
    half, lw = max(default_radius(h, w) + 2, round(min(h, w) / 30)), line_width(h, w)
    edge, cross = _cross(half + 1, lw + 2), _cross(half, lw)
    for name, uv in points.items():
        if uv is None:
            continue
        centre = np.asarray([uv], dtype=np.float64)
        if lw > 1:
            _paint(img, centre, edge, (0, 0, 0))
        _paint(img, centre, cross, colors.get(name, (255, 255, 255)))
    return img


def outline_mask(image: np.ndarray, mask: np.ndarray, color: Color) -> np.ndarray:
    """A copy of `image` with the boundary of the (H, W) `mask` drawn in `color`, `line_width` pixels wide."""
    from scipy.ndimage import binary_dilation

    img = np.array(image, dtype=np.uint8, copy=True)
    m = np.asarray(mask, dtype=bool)
    ring = binary_dilation(m, iterations=line_width(*img.shape[:2])) & ~m
    img[ring] = color
    return img
