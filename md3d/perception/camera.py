"""Reading depth maps and camera intrinsics from the files a lab's RGB-D camera produces."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from md3d.errors import InputError
from md3d.geometry import as_intrinsics

IntrinsicsSpec = str | os.PathLike | Sequence[float] | np.ndarray | Mapping[str, float]


def load_intrinsics(spec: IntrinsicsSpec, image_size: tuple[int, int] | None = None) -> np.ndarray:
    """Intrinsics (3, 3) from [fx, fy, cx, cy], a 3x3 array, a .npy file or a JSON file.

    JSON may be Open3D's camera layout (`width`, `height`, column-major `intrinsic_matrix`) or a flat
    `{fx, fy, cx, cy}` object. `image_size` (H, W) is checked against the file's width/height if it has them.
    """
    if spec is None:
        raise InputError("intrinsics: missing; give [fx,fy,cx,cy], a 3x3 .npy file or a camera JSON file")
    if isinstance(spec, (str, os.PathLike)):
        path = Path(spec)
        if not path.is_file():
            raise InputError(f"intrinsics: no such file {path}")
        if path.suffix == ".npy":
            return as_intrinsics(np.load(path, allow_pickle=False))
        if path.suffix == ".json":
            try:
                data = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise InputError(f"intrinsics: {path} is not valid JSON ({exc.msg})") from exc
            return _intrinsics_from_mapping(data, str(path), image_size)
        raise InputError(f"intrinsics: {path} must be a .json or .npy file")
    if isinstance(spec, Mapping):
        return _intrinsics_from_mapping(spec, "intrinsics", image_size)
    try:
        return as_intrinsics(np.asarray(spec, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"intrinsics: expected numbers [fx,fy,cx,cy] or a 3x3 matrix, got {spec!r}") from exc


def _intrinsics_from_mapping(
    data: object, where: str, image_size: tuple[int, int] | None
) -> np.ndarray:
    if not isinstance(data, Mapping):
        raise InputError(f"intrinsics: {where} must hold a JSON object")
    if "intrinsic_matrix" in data:  # Open3D PinholeCameraIntrinsic JSON: column-major 3x3
        flat = np.asarray(data["intrinsic_matrix"], dtype=np.float64)
        if flat.size != 9:
            raise InputError(f"intrinsics: {where} intrinsic_matrix must have 9 numbers, got {flat.size}")
        K = as_intrinsics(flat.reshape(3, 3).T)
    elif all(k in data for k in ("fx", "fy", "cx", "cy")):
        K = as_intrinsics([data["fx"], data["fy"], data["cx"], data["cy"]])
    else:
        raise InputError(f"intrinsics: {where} needs 'intrinsic_matrix' (Open3D) or fx, fy, cx, cy")
    if image_size is not None and "width" in data and "height" in data:
        h, w = image_size
        if (int(data["height"]), int(data["width"])) != (h, w):
            raise InputError(
                f"intrinsics: {where} is for {data['width']}x{data['height']} images, the image is {w}x{h}"
            )
    return K


def load_depth(spec: str | os.PathLike | np.ndarray, depth_scale: float = 1000.0) -> np.ndarray:
    """Depth in metres (H, W) float32 from a 16-bit PNG (value / depth_scale), a .npy file (metres) or an array.

    Zero, negative and non-finite values mean "no depth" and are returned as 0.
    """
    if isinstance(spec, np.ndarray):
        depth = spec.astype(np.float32)
    else:
        if spec is None:
            raise InputError("depth: missing; give a 16-bit PNG (with depth_scale) or a .npy file in metres")
        path = Path(spec)
        if not path.is_file():
            raise InputError(f"depth: no such file {path}")
        if path.suffix == ".npy":
            depth = np.load(path, allow_pickle=False).astype(np.float32)
        else:
            depth = _read_depth_png(path) / np.float32(_positive(depth_scale, "depth_scale"))
    depth = np.squeeze(depth)
    if depth.ndim != 2:
        raise InputError(f"depth: expected a single-channel (H, W) map, got shape {depth.shape}")
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    if not depth.any():
        raise InputError("depth: every pixel is zero, negative or NaN; no point to reconstruct")
    return depth


def _read_depth_png(path: Path) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            arr = np.asarray(im)
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"depth: cannot read {path} ({exc})") from exc
    if arr.ndim != 2 or arr.dtype not in (np.uint16, np.int32, np.uint8):
        raise InputError(f"depth: {path} must be a single-channel 16-bit PNG, got {arr.dtype} {arr.shape}")
    return arr.astype(np.float32)


def _positive(value: float, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a positive number, got {value!r}") from exc
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{name}: expected a positive number, got {value}")
    return value
