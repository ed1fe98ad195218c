"""A sampling job's folder: its done marker and the first-frame mask at the video's resolution."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DONE_MARKER = "done.json"


def is_done(folder: str | Path) -> bool:
    """True when `folder` holds a finished job (its done marker is written last, inside the atomic folder)."""
    return (Path(folder) / DONE_MARKER).is_file()


def first_frame_mask(mask: np.ndarray, frames_shape: tuple[int, ...]) -> np.ndarray:
    """The object mask resized (nearest) to the generated frames' resolution."""
    h, w = frames_shape[1:3]
    m = np.asarray(mask, dtype=bool)
    rows = np.minimum((np.arange(h) * m.shape[0]) // h, m.shape[0] - 1)
    cols = np.minimum((np.arange(w) * m.shape[1]) // w, m.shape[1] - 1)
    return m[rows][:, cols]
