"""Stage 4 geometry: the object's 3D centre and radius from its mask (its stage-5 track is
`md3d.tracks.relatively_static_track`, shared with sampling's full-trajectory control)."""

from __future__ import annotations

import numpy as np


def object_from_mask(points: np.ndarray, valid: np.ndarray, mask: np.ndarray, percentile: float = 5.0) -> tuple[np.ndarray, float] | None:
    """Centre (3,) and radius of the object's robust 3D box (percentiles of its masked points).

    The radius is the largest side of that box, as the paper (and docs/architecture.md, Trajectory condition) define it.
    None when the mask holds no valid point.
    """
    sel = np.asarray(mask, bool) & np.asarray(valid, bool)
    pts = points[sel].astype(np.float64)
    if len(pts) == 0:
        return None
    lo = np.percentile(pts, percentile, axis=0)
    hi = np.percentile(pts, 100.0 - percentile, axis=0)
    return (lo + hi) / 2.0, float((hi - lo).max())
