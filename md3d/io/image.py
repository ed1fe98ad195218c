"""Image I/O at the uint8 RGB boundary, with clear errors and atomic writes."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.utils.atomic import atomic_path


def read_image(path: str | os.PathLike, limits: Any = None) -> np.ndarray:
    """Read an image file as uint8 (H, W, 3) RGB; raises InputError if missing, unreadable, or (with
    `limits`, an md3d.utils.limits.Limits) larger than limits.max_image_pixels, checked before decoding."""
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        raise InputError(f"image: no such file {p}")
    try:
        with Image.open(p) as im:
            if limits is not None:
                w, h = im.size
                limits.check("max_image_pixels", w * h, f"image: {p.name} is {w}x{h} pixels")
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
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
