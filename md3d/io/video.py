"""MP4 video I/O (H.264 through PyAV): uint8 (T, H, W, 3) RGB in and out, atomic writes."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from md3d.errors import DataError, InputError
from md3d.utils.atomic import atomic_path


def _check_frames(frames: np.ndarray) -> np.ndarray:
    arr = np.asarray(frames)
    if arr.ndim != 4 or arr.shape[-1] != 3 or arr.shape[0] < 1:
        raise InputError(f"video frames: expected (T, H, W, 3), got shape {arr.shape}")
    if arr.dtype != np.uint8:
        raise InputError(f"video frames: expected uint8, got {arr.dtype}")
    return arr


def encode_video(frames: np.ndarray, fps: float = 8.0, crf: int = 18) -> bytes:
    """Encode RGB uint8 frames (T, H, W, 3) as H.264 MP4 bytes (even sizes are padded by edge copy)."""
    import av

    arr = _check_frames(frames)
    t, h, w, _ = arr.shape
    ph, pw = h + h % 2, w + w % 2
    if (ph, pw) != (h, w):
        arr = np.pad(arr, ((0, 0), (0, ph - h), (0, pw - w), (0, 0)), mode="edge")
    buf = io.BytesIO()
    with av.open(buf, mode="w", format="mp4") as container:
        from fractions import Fraction

        stream = container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height = pw, ph
        stream.pix_fmt = "yuv444p" if min(ph, pw) < 64 else "yuv420p"
        stream.options = {"crf": str(crf), "preset": "veryfast"}
        for frame in arr:
            for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)
    data = buf.getvalue()
    if (ph, pw) != (h, w):
        # Remember the true size so decode can crop the padding back off.
        data += b"MD3DSIZE" + np.array([h, w], dtype="<i4").tobytes()
    return data


def decode_video(data: bytes) -> np.ndarray:
    """Decode MP4 bytes to RGB uint8 frames (T, H, W, 3); raises DataError on corrupt input."""
    import av

    size = None
    if len(data) > 16 and data[-16:-8] == b"MD3DSIZE":
        size = tuple(np.frombuffer(data[-8:], dtype="<i4"))
        data = data[:-16]
    try:
        with av.open(io.BytesIO(data), mode="r", format="mp4") as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except (av.error.FFmpegError, ValueError, IndexError) as exc:
        raise DataError(f"video: cannot decode ({type(exc).__name__}: {exc})") from exc
    if not frames:
        raise DataError("video: no frames decoded")
    arr = np.stack(frames)
    if size is not None:
        arr = arr[:, : size[0], : size[1]]
    return arr


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: float = 8.0) -> Path:
    """Write frames to an MP4 file atomically and return its path."""
    data = encode_video(frames, fps=fps)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def read_video(path: str | os.PathLike) -> np.ndarray:
    """Read an MP4 file to RGB uint8 frames (T, H, W, 3)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"video: no such file {p}")
    return decode_video(p.read_bytes())


def resize_video(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize uint8 (T, H, W, 3) frames to (H', W') with antialiased bilinear filtering."""
    import torch
    import torch.nn.functional as F

    if frames.shape[1:3] == tuple(size):
        return frames
    x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float()
    y = F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False, antialias=True)
    return y.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()
