"""Click-to-fix prompts on a label map: positive points join their pieces, negative ones split off or drop theirs.

A positive point (u, v, 1) adds the label under it (of a label larger than the mask, the part nearer the
point than the label's most interior pixel, split as below); on a pixel no label holds (no depth, or
standing off the table too little to count as an object) it adds the connected such pixels of about its
colour around it, among those the segmenter lets it add (never table that looks like the table). A
negative point (u, v, 0) drops the label under it, unless a positive prompt (the first click included) lies
in the same label: then that label is split between the prompts by the shortest path over its surface (3D
steps, dearer across folds of the normals), and only the pixels nearer a positive prompt stay. A negative
point on mask pixels no label holds (a filled hole or a colour fill) drops the connected piece of them it
is on. A prompt within a few pixels of the mask's outline (a sliver the mask missed or took along an edge)
moves the outline there instead: the pixels of its surface within that reach are added or removed.
Everything works from the frame's cached label map.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Prompt = tuple[float, float, int]


def label_near(labels: np.ndarray, u: int, v: int, radius: int) -> int:
    """The label at (u, v), else the nearest label within `radius` px, else 0."""
    lab = int(labels[v, u])
    if lab:
        return lab
    h, w = labels.shape
    v0, v1, u0, u1 = max(v - radius, 0), min(v + radius + 1, h), max(u - radius, 0), min(u + radius + 1, w)
    vv, uu = np.nonzero(labels[v0:v1, u0:u1])
    if not len(vv):
        return 0
    i = int(np.argmin((vv + v0 - v) ** 2 + (uu + u0 - u) ** 2))
    return int(labels[vv[i] + v0, uu[i] + u0])


def apply_prompts(mask: np.ndarray, labels: np.ndarray, click: tuple[float, float], points: Sequence[Prompt],
                  points3d: np.ndarray, image: np.ndarray, radius: int, reach: int, max_colour: float,
                  addable: np.ndarray | None = None, edge: int = 0) -> np.ndarray:
    """`mask` (the first click's object) corrected by `points`, in order; `reach` px bounds a colour region's
    size and `addable` (None = everywhere) holds the unlabelled pixels it may take (not the clean table).
    A prompt within `edge` px of the mask's outline moves the outline there (the pixels of the prompt's
    surface within that reach of it), rather than joining, dropping or splitting a whole piece."""
    mask = mask.copy()
    pix = [(int(round(u)), int(round(v)), int(p)) for u, v, p in points]
    first = (int(round(click[0])), int(round(click[1])))
    positives = [first] + [(u, v) for u, v, p in pix if p]
    free = labels == 0 if addable is None else (labels == 0) & addable
    for u, v, p in pix:
        if bool(mask[v, u]) == bool(p):
            continue  # already as the prompt asks
        near = _outline_distance(mask, u, v, edge) if edge else None
        if near is not None:
            mask = _move_outline(mask, labels, free, u, v, p, near + edge)
        elif p:
            lab = int(labels[v, u])
            if lab:
                mask |= _join(mask, labels == lab, points3d, u, v)
            else:
                mask |= colour_region(image, free, u, v, reach, max_colour)
        else:
            mask = _drop(mask, labels, points3d, positives, pix, u, v, radius)
    return mask


def _join(mask: np.ndarray, piece: np.ndarray, points3d: np.ndarray, u: int, v: int) -> np.ndarray:
    """What a positive prompt at (u, v) adds of the `piece` under it: all of it, unless the piece is larger
    than the mask; then the part nearer the prompt than the piece's most interior pixel (split at the fold
    between them, as for a negative prompt): a piece that holds a missed part of the object and a larger
    neighbour it is fused with gives the part, not the neighbour."""
    if int(piece.sum()) <= int(mask.sum()):
        return piece
    from scipy.ndimage import distance_transform_edt

    sl = _box(piece, 1)
    inside = distance_transform_edt(np.pad(piece[sl], 1))[1:-1, 1:-1]
    cv, cu = np.unravel_index(int(np.argmax(inside)), inside.shape)
    centre = (int(cu) + sl[1].start, int(cv) + sl[0].start)
    if (centre[0] - u) ** 2 + (centre[1] - v) ** 2 <= 4:
        return piece
    return piece & split_piece(piece, points3d, [(u, v)], [centre])


def _box(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    """The bounding box of `mask` grown by `pad` px, clipped to the image."""
    vv, uu = np.nonzero(mask)
    h, w = mask.shape
    return (slice(max(int(vv.min()) - pad, 0), min(int(vv.max()) + pad + 1, h)),
            slice(max(int(uu.min()) - pad, 0), min(int(uu.max()) + pad + 1, w)))


def _drop(mask: np.ndarray, labels: np.ndarray, points3d: np.ndarray, positives: list[tuple[int, int]],
          pix: list[tuple[int, int, int]], u: int, v: int, radius: int) -> np.ndarray:
    """`mask` without the piece under the negative prompt (u, v), or the part of it nearer that prompt than
    the positive ones when a positive prompt lies in it too."""
    lab = int(labels[v, u])
    if lab == 0:  # a fill of pixels without a label: drop the piece the point is on
        from scipy.ndimage import label

        parts, _ = label(mask & (labels == 0))
        return mask & (parts != parts[v, u])
    piece = labels == lab
    keep_seeds = [(a, b) for a, b in positives if piece[b, a] or label_near(labels, a, b, radius) == lab]
    if not keep_seeds:
        return mask & ~piece
    negatives = [(a, b) for a, b, q in pix if not q and piece[b, a]]
    return mask & (~piece | split_piece(piece, points3d, keep_seeds, negatives))


def _outline_distance(mask: np.ndarray, u: int, v: int, edge: int) -> int | None:
    """Pixels from (u, v) to the nearest pixel on the other side of the mask's outline, if within `edge`."""
    h, w = mask.shape
    sl = (slice(max(v - edge, 0), min(v + edge + 1, h)), slice(max(u - edge, 0), min(u + edge + 1, w)))
    vv, uu = np.nonzero(mask[sl] != mask[v, u])
    if not len(vv):
        return None
    d = np.hypot(vv + sl[0].start - v, uu + sl[1].start - u)
    return int(np.ceil(d.min())) if d.min() <= edge else None


def _move_outline(mask: np.ndarray, labels: np.ndarray, free: np.ndarray, u: int, v: int, positive: int,
                  r: int) -> np.ndarray:
    """`mask` with the pixels within `r` px of (u, v) on the prompt's surface (its label, or the free
    unlabelled pixels) added (positive) or removed."""
    h, w = mask.shape
    sl = (slice(max(v - r, 0), min(v + r + 1, h)), slice(max(u - r, 0), min(u + r + 1, w)))
    vv, uu = np.mgrid[sl]
    disc = (vv - v) ** 2 + (uu - u) ** 2 <= r * r
    lab = labels[v, u]
    surface = (labels[sl] == lab) if lab else free[sl]
    out = mask.copy()
    if positive:
        out[sl] |= disc & surface
    else:
        out[sl] &= ~(disc & surface)
    return out


def colour_region(image: np.ndarray, free: np.ndarray, u: int, v: int, reach: int, max_colour: float) -> np.ndarray:
    """The pixels of `free` connected to (u, v) within `reach` px whose colour is within `max_colour`
    (0..255, largest channel) of the median colour around (u, v)."""
    from scipy.ndimage import label

    h, w = free.shape
    sl = (slice(max(v - reach, 0), min(v + reach + 1, h)), slice(max(u - reach, 0), min(u + reach + 1, w)))
    img = np.asarray(image[sl], dtype=np.float32)
    vc, uc = v - sl[0].start, u - sl[1].start
    ref = np.median(img[max(vc - 1, 0):vc + 2, max(uc - 1, 0):uc + 2].reshape(-1, 3), axis=0)
    near = free[sl] & (np.abs(img - ref).max(axis=2) <= max_colour)
    near[vc, uc] = True
    parts, _ = label(near)
    out = np.zeros_like(free)
    out[sl] = parts == parts[vc, uc]
    return out


def split_piece(piece: np.ndarray, points3d: np.ndarray, keep: Sequence[tuple[int, int]],
                drop: Sequence[tuple[int, int]], fold_cost: float = 20.0) -> np.ndarray:
    """The pixels of `piece` whose shortest surface path leads to a `keep` seed rather than a `drop` one.

    Steps between 4-neighbours cost their 3D length times 1 + `fold_cost` x (1 - cos) of the angle between
    the two pixels' normals, so the cut runs along a fold (where two objects meet) if there is one."""
    from scipy.ndimage import uniform_filter

    from md3d.perception._kernels import nearest_seed

    vv, uu = np.nonzero(piece)
    sl = (slice(vv.min(), vv.max() + 1), slice(uu.min(), uu.max() + 1))
    m = piece[sl]
    p = np.asarray(points3d[sl], dtype=np.float64)
    du, dv = np.gradient(p, axis=1), np.gradient(p, axis=0)
    n = np.cross(du, dv)
    n = np.stack([uniform_filter(n[..., i], 5) for i in range(3)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True) + 1e-12
    weights = []  # of the steps to the right and down, on the whole box (Dijkstra reads those inside the piece)
    for a, b in (((slice(None), slice(None, -1)), (slice(None), slice(1, None))),
                 ((slice(None, -1), slice(None)), (slice(1, None), slice(None)))):
        step = np.linalg.norm(p[a] - p[b], axis=-1)
        cos = np.einsum("ij,ij->i", n[a].reshape(-1, 3), n[b].reshape(-1, 3)).reshape(step.shape)
        weights.append(step * (1.0 + fold_cost * (1.0 - np.clip(cos, -1.0, 1.0))) + 1e-9)
    seeds = [(u - sl[1].start, v - sl[0].start) for u, v in (*keep, *drop)]
    ids = []
    for u, v in seeds:
        if not (0 <= v < m.shape[0] and 0 <= u < m.shape[1] and m[v, u]):  # a seed beside the piece: its nearest pixel
            mv, mu = np.nonzero(m)
            k = int(np.argmin((mv - v) ** 2 + (mu - u) ** 2))
            v, u = int(mv[k]), int(mu[k])
        ids.append(v * m.shape[1] + u)
    sources = nearest_seed(m, weights[0], weights[1], np.array(ids, dtype=np.int64))[m]
    kept = np.isin(sources, ids[: len(keep)]) | (sources < 0)  # pixels no seed reaches stay as they were
    out = np.zeros_like(piece)
    out[sl][m] = kept
    return out
