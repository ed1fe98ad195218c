"""Image I/O at the uint8 RGB boundary, with clear errors and atomic writes."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.utils.atomic import atomic_path

_SIXTEEN_BIT = ("I;16", "I;16B", "I;16L", "I;16N")


def _rgb(im: Any, p: Path) -> np.ndarray:
    """A decoded image as uint8 RGB: 8-bit modes converted by Pillow, 16-bit greyscale scaled by 255/65535,
    float greyscale in [0, 1] by 255; InputError for other integer or float ranges (no silent clipping)."""
    if im.mode in _SIXTEEN_BIT or im.mode in ("I", "F"):
        arr = np.asarray(im)
        if im.mode == "F":
            if not np.all(np.isfinite(arr)) or arr.min() < 0 or arr.max() > 1:
                raise InputError(f"image: {p.name} is a float image with values outside [0, 1] "
                                 f"({np.nanmin(arr):g}..{np.nanmax(arr):g}); save it as 8-bit RGB")
            grey = np.round(arr * 255.0)
        else:
            if arr.min() < 0 or arr.max() > 65535:
                raise InputError(f"image: {p.name} holds 32-bit values ({arr.min()}..{arr.max()}); save it as "
                                 "8-bit RGB")
            grey = np.round(arr.astype(np.float64) * (255.0 / 65535.0))
        return np.repeat(grey.astype(np.uint8)[..., None], 3, axis=-1)
    return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


def read_image(path: str | os.PathLike, limits: Any = None) -> np.ndarray:
    """Read an image file as uint8 (H, W, 3) RGB, turned upright by its EXIF orientation (JPEGs from
    phones) and 16-bit / float greyscale scaled, not clipped; raises InputError if missing, unreadable, of
    an unscalable range, or (with `limits`, an md3d.utils.limits.Limits) larger than
    limits.max_image_pixels, checked before decoding."""
    from PIL import Image, ImageOps, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        raise InputError(f"image: no such file {p}")
    try:
        with Image.open(p) as im:
            if limits is not None:
                w, h = im.size
                limits.check("max_image_pixels", w * h, f"image: {p.name} is {w}x{h} pixels")
            return _rgb(ImageOps.exif_transpose(im), p)
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError) as exc:
        raise InputError(f"image: cannot read {p} ({exc})") from exc


def write_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write a uint8 (H, W), (H, W, 3) or (H, W, 4) array as an image file atomically."""
    from PIL import Image

    arr = np.asarray(image)
    if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
        raise InputError(f"image: expected uint8 (H, W[, C]), got {arr.dtype} {arr.shape}")
    with atomic_path(path) as tmp:
        Image.fromarray(arr).save(tmp, format=Path(path).suffix.lstrip(".").upper().replace("JPG", "JPEG"))
    return Path(path)
