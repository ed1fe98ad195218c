"""A sampling job's folder: its done marker and the first-frame mask at the video's resolution."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DONE_MARKER = "done.json"


def is_done(folder: str | Path) -> bool:
    """True when `folder` holds a finished job (its done marker is written last, inside the atomic folder)."""
    return (Path(folder) / DONE_MARKER).is_file()


def first_frame_mask(mask: np.ndarray, frames_shape: tuple[int, ...],
                     window: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """The object mask of the input image in the generated frames: cut to the frame's `window` (x0, y0,
    width, height; md3d.pipeline.framing) and resized by area (any covered pixel counts)."""
    from md3d.latent_edit.pooling import resize_mask_covered, window_mask

    m = np.asarray(mask, dtype=bool)
    if window is not None:
        m = window_mask(m, *(int(v) for v in window))
    return resize_mask_covered(m, *frames_shape[1:3]) > 0
