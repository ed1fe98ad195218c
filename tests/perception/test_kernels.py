"""The segmenter's kernels against plain loops of the rule each implements, on random label maps."""

from __future__ import annotations

import numpy as np
import pytest


def _owner_by_plain_scan(labels, values, pending, clean, foreground, radius, max_dist):  # noqa: ANN001, ANN202
    """nearest_surface_owner's rule, pixel by pixel: per surface its first nearest clean pixel in scan order,
    then the surface of nearest value, ties to the surface met first."""
    h, w = labels.shape
    out = labels.copy()
    for v, u in zip(*np.nonzero(pending), strict=True):
        near: dict[int, tuple[int, int, int]] = {}
        for qv in range(max(v - radius, 0), min(v + radius + 1, h)):
            for qu in range(max(u - radius, 0), min(u + radius + 1, w)):
                lab = int(labels[qv, qu]) if foreground[qv, qu] else -1
                if not clean[qv, qu] or lab == 0:
                    continue
                d2 = (qv - v) ** 2 + (qu - u) ** 2
                if lab not in near and len(near) < 16 or lab in near and d2 < near[lab][0]:
                    near[lab] = (d2, qv, qu)
        best, best_dist = -2, max_dist
        for lab, (_, qv, qu) in near.items():
            dist = float(np.abs(values[qv, qu] - values[v, u]).max())
            if dist < best_dist or (best == -2 and dist <= best_dist):
                best, best_dist = lab, dist
        if best != -2:
            out[v, u] = best
    return out


@pytest.mark.parametrize("seed", range(4))
def test_nearest_surface_owner_follows_the_plain_scan(seed):
    from md3d.perception._kernels import nearest_surface_owner

    rng = np.random.default_rng(seed)
    h, w = 40, 50
    # blocky labels (runs along rows, many surfaces: more than 16 near some pixels) and integer colours (ties)
    labels = np.kron(rng.integers(0, 30, (10, 10)), np.ones((4, 5), dtype=np.int64)).astype(np.int32)
    labels[rng.random((h, w)) < 0.1] = rng.integers(0, 30)
    values = rng.integers(0, 4, (h, w, 3)).astype(np.float32)
    pending = rng.random((h, w)) < 0.3
    clean = ~pending & (rng.random((h, w)) < 0.8)
    foreground = rng.random((h, w)) < 0.7
    for radius, max_dist in ((1, np.inf), (3, 2.0), (9, np.inf)):
        args = (labels, values, pending, clean, foreground, radius, max_dist)
        assert np.array_equal(nearest_surface_owner(*args), _owner_by_plain_scan(*args))
