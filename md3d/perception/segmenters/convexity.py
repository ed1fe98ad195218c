"""Weight-free segmentation that separates touching objects: depth jumps and concave folds of the surface.

On the organised point map, foreground is every point a few mm (relative to depth) above the support plane;
boundaries are pixels at a relative depth jump or at a concave fold, where surface normals a few pixels
apart turn towards each other by more than `fold_deg` (the valley between two objects in contact, or
between an object and one it stands on; convex edges of one object are no boundary). Objects are the
connected components of foreground minus boundaries; boundary pixels then join the nearest component they
are continuous with (through measured surface before flying pixels), and a pixel at a depth edge goes to the
surface (the table too) whose depth it is nearest. A component holding several tops is one object per top
(split_by_tops); pieces of one top cut apart by an object resting on it (merge_occluded_tops) and side faces
cut off from their top (merge_topless) are joined again. The whole label map is computed once per frame and
cached, so further clicks on the same frame only look it up; the clicked mask then takes the pixels without
depth next to it that share its colour (colour_fill).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.objects import footprint_share
from md3d.perception.plane import Plane
from md3d.perception.pointmap import PointMap
from md3d.perception.segmenters.prompts import apply_prompts

PROMPT_REACH = 40.0  # px (at 640 px width): the largest colour region a positive prompt off every label adds
PROMPT_EDGE = 4.0  # px (at 640 px width): a prompt this close to the mask's outline moves the outline locally


@dataclass(frozen=True)
class ConvexitySettings:
    """Every setting of `segmenter=convexity` (conf/segmenter/convexity.yaml, where each is documented and
    valued; no value is written here). The fields are the label map's cache key (`params`)."""

    min_height: float
    max_jump: float
    fold_deg: float
    normal_step: float
    smooth: float
    fold_step: float
    concavity: float
    colour_edge: float | None
    min_component: float
    click_radius: float
    fill_holes: bool
    container_merge: bool
    noise_sigmas: float
    wall_band: float
    grazing_deg: float
    noise_baseline: float
    close_gaps: float
    close_flying: bool
    split_tops: bool
    top_neck: float
    top_share: float
    mixed_radius: float
    hole_radius: float
    hole_colour: float

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.type == "float | None":
                continue
            cast = bool if f.type == "bool" else float
            if cast is float and (isinstance(value, bool) or not isinstance(value, (int, float))):
                raise InputError(f"segmenter.{f.name}: expected a number, got {value!r}")
            if cast is bool and not isinstance(value, bool):
                raise InputError(f"segmenter.{f.name}: expected true or false, got {value!r}")
            object.__setattr__(self, f.name, cast(value))

    @classmethod
    def shipped(cls, **changes: Any) -> ConvexitySettings:
        """conf/segmenter/convexity.yaml's settings with `changes` laid over them."""
        from md3d.utils.registry import preset, settable_keys
        from md3d.utils.typed import build_dataclass

        shipped = preset("segmenter", "convexity")
        values = {k: shipped[k] for k in settable_keys("segmenter", "convexity")}
        return build_dataclass(cls, {**values, **changes}, "segmenter")


class ConvexitySegmenter:
    """`segmenter=convexity` (the default): the clicked component of the depth-jump + concave-fold label map.

    Heights and jumps are fractions of each pixel's depth and pixel distances are at 640 px image width, so
    the segmenter behaves the same at any scene scale (metric or up to scale) and resolution.
    """

    def __init__(self, settings: ConvexitySettings | None = None, **changes: Any) -> None:
        """`settings` (default: conf/segmenter/convexity.yaml's) with `changes` laid over them; Hydra's
        `_target_` instantiation passes every key of the YAML as a change."""
        from md3d.utils.typed import build_dataclass

        base = settings if settings is not None else ConvexitySettings.shipped()
        self.settings = build_dataclass(ConvexitySettings, {**dataclasses.asdict(base), **changes},
                                        "segmenter") if changes else base

    def params(self) -> tuple:
        """The settings as the label map's cache key: every field of ConvexitySettings, so a setting added
        there is part of the key too."""
        return dataclasses.astuple(self.settings)

    def label_map(self, image: np.ndarray, pointmap: PointMap, valid: np.ndarray, plane: Plane,
                  walls: list[Plane] | None = None) -> np.ndarray:
        """Object labels (H, W) int32 of the whole frame (0 = table, walls, background or no depth), cached by
        content: the point map, the support plane and the `walls` (background planes)."""
        return self._label_map(image, pointmap, valid, plane, list(walls or []), self._key(pointmap, valid))[0]

    @staticmethod
    def _key(pointmap: PointMap, valid: np.ndarray) -> str:
        from md3d.perception.surface import array_key

        return array_key(pointmap.points, pointmap.confidence, valid)

    def _label_map(self, image: np.ndarray, pointmap: PointMap, valid: np.ndarray, plane: Plane,
                   walls: list[Plane], key: str) -> tuple[np.ndarray, list]:
        """The label map and its labels' boxes (scipy's find_objects), cached together."""
        from scipy.ndimage import find_objects

        from md3d.perception.surface import array_key, cached

        def compute() -> tuple[np.ndarray, list]:
            labels = self._labels(image, pointmap, valid, plane, walls, key)
            return labels, find_objects(labels)

        img_key = array_key(image) if self.settings.colour_edge is not None else None
        return cached(("labels", key, img_key, _plane_key([plane, *walls]), self.params()), compute)

    def _support(self, pointmap: PointMap, valid: np.ndarray, plane: Plane, key: str
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per-pixel height above `plane`, in-plane coordinates (H, W, 2) and the clean-table pixels, cached
        with the label map's key (a further click on the frame reuses them)."""
        from md3d.perception.surface import cached

        def compute() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            heights = plane.distance(pointmap.points)
            e1, e2 = plane.basis()
            pts = pointmap.points
            ground = np.stack([pts @ e1.astype(np.float32), pts @ e2.astype(np.float32)], -1)
            table = valid & (heights < 0.5 * self.settings.min_height * pts[..., 2])
            return heights, ground, table

        return cached(("support", key, _plane_key([plane]), self.settings.min_height), compute)

    def _labels(self, image: np.ndarray, pm: PointMap, valid: np.ndarray, plane: Plane, walls: list[Plane],
                key: str) -> np.ndarray:
        from scipy.ndimage import label

        from md3d.perception._kernels import boundary_pixels
        from md3d.perception.surface import cached, pixel_step, surface_normals

        h, w = valid.shape
        pts = np.ascontiguousarray(pm.points, dtype=np.float32)
        measured = cached(("measured", key), lambda: pm.valid)
        depth = np.where(measured, pts[..., 2], np.float32(0.0))
        above = (pts.reshape(-1, 3) @ plane.normal.astype(np.float32) + np.float32(plane.offset)).reshape(h, w)
        # Foreground: above the plane by a fraction of the depth, and clear of the measured sensor noise.
        thr = np.maximum(np.float32(self.settings.min_height) * depth, np.float32(self.settings.noise_sigmas * plane.noise) * depth**2)
        fg_all = measured & (above > thr)
        flat = pts.reshape(-1, 3)
        for wall in walls:
            near = np.abs(flat @ wall.normal.astype(np.float32) + np.float32(wall.offset)).reshape(h, w)
            fg_all &= near > self.settings.wall_band * depth
        fg = fg_all & valid
        # Normals from points far enough apart to rise above the sensor's noise (plane.noise: std / depth^2)
        # at the objects' depth: a few px for a clean near view, more for a far, noisy Kinect frame.
        z_ref = float(np.median(depth[fg])) if fg.any() else 0.0
        noisy = int(np.ceil(self.settings.noise_baseline * plane.noise * z_ref * float(pm.K[0, 0])))
        step = max(pixel_step(w, self.settings.normal_step), noisy)
        smooth = max(pixel_step(w, self.settings.smooth), noisy // 2)
        fold = max(pixel_step(w, self.settings.fold_step), 2 * noisy)
        normals = surface_normals(pts, valid, step, smooth, self.settings.max_jump, key=key)
        edges = boundary_pixels(pts, depth, normals, fg,
                                self.settings.max_jump, fold, float(np.cos(np.deg2rad(self.settings.fold_deg))),
                                self.settings.concavity, float(np.cos(np.deg2rad(self.settings.grazing_deg))))
        if self.settings.colour_edge is not None:  # colour steps where the surface runs on smoothly (not shading at a fold)
            edges |= fg & colour_edges(image, self.settings.colour_edge) & smooth_surface(normals, step, 0.94)
        four = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)
        if self.settings.close_gaps > 0:  # bridge gaps of a pixel or two between boundary pieces so they do not leak
            r = pixel_step(w, self.settings.close_gaps)
            # flying pixels (measured, filtered out as depth-edge mixtures) are boundary pieces too: the neck
            # left between the edge bands of two objects in contact is bridged like any other gap
            pieces = edges | (measured & ~valid) if self.settings.close_flying else edges
            edges = close_square(pieces, r) & fg | edges
        labels, n = label(fg & ~edges, structure=four)
        if n:
            sizes = np.bincount(labels.reshape(-1), minlength=n + 1)
            small = sizes < max(4, self.settings.min_component * h * w)
            small[0] = False
            if small.any():  # speckles between boundaries: boundary pixels too, joined to a neighbour below
                keep = np.cumsum(~small) - 1
                keep[small] = 0
                labels = keep[labels].astype(np.int32)
        labels = grow_boundary(labels.astype(np.int32), fg, fg_all, depth, self.settings.max_jump)
        if self.settings.mixed_radius > 0:  # edge pixels to the surface whose depth they are nearest (the table too)
            from md3d.perception._kernels import nearest_surface_owner

            owner = nearest_surface_owner(labels, depth[..., None], fg_all & ~valid, valid & measured, fg,
                                          pixel_step(w, self.settings.mixed_radius), np.inf)
            fg_all = fg_all & (owner >= 0)
            labels = np.maximum(owner, 0).astype(np.int32)
        rest, m = label(fg_all & (labels == 0), structure=np.ones((3, 3), bool))
        if m:  # foreground the growth could not reach (isolated speckles): components of their own
            offset = int(labels.max())
            labels = np.where(rest > 0, rest + offset, labels).astype(np.int32)
        if self.settings.split_tops:  # several tops joined through faces the cues cannot part: one object per top
            up_cos = normals @ plane.normal.astype(np.float32)
            if pts is pm.points:  # the click's in-plane coordinates, computed once per frame
                ground = self._support(pm, valid, plane, key)[1]
            else:
                e1, e2 = (e.astype(np.float32) for e in plane.basis())
                ground = np.stack([pts @ e1, pts @ e2], axis=-1)
            cell = z_ref / float(pm.K[0, 0]) * pixel_step(w, 1.0)
            min_pixels = max(4, int(self.settings.min_component * h * w))
            labels = split_by_tops(labels, above, ground, up_cos, depth, cell, min_pixels, fold,
                                   step=self.settings.min_height, share=self.settings.top_share, neck=self.settings.top_neck)
            # and the other way: pieces of one top cut by what stands on it, sides cut off from their top
            labels = merge_occluded_tops(labels, pts, above, plane, up_cos, depth, min_pixels, fold,
                                         step=self.settings.min_height)
            labels = merge_topless(labels, above, ground, up_cos, depth, min_pixels, fold, cell,
                                   step=self.settings.min_height)
        return labels

    def __call__(
        self,
        image: np.ndarray,
        click: tuple[float, float],
        *,
        pointmap: PointMap,
        valid: np.ndarray,
        plane: Plane,
        voxel_size: float | None = None,
        box: tuple[float, float, float, float] | None = None,
        planes: list[Plane] | None = None,
        points: Sequence[tuple[float, float, int]] | None = None,
    ) -> np.ndarray:
        """Mask (H, W) of the object under `click`, corrected by the prompts `points` (u, v, 1 | 0; see
        segmenters.prompts); PerceptionError if the click is on the table."""
        from md3d.perception.surface import cached

        key = self._key(pointmap, valid)
        labels, boxes = self._label_map(image, pointmap, valid, plane, background_planes(plane, planes), key)
        heights, ground, table = self._support(pointmap, valid, plane, key)  # table: never a hole of the mask
        merge = self.settings.container_merge
        measured = cached(("measured", key), lambda: pointmap.valid)
        mask = object_mask(labels, click, pixel_radius(labels.shape[1], self.settings.click_radius), box, self.settings.fill_holes,
                           merge, heights if merge else None, pointmap.points[..., 2], ground if merge else None,
                           table, boxes=boxes)
        if points:  # a positive prompt off every label may add pixels without depth, never table-coloured table
            addable = ~table
            if any(p[2] and table[int(round(p[1])), int(round(p[0]))] for p in points):  # a low rim, a foot
                from md3d.perception.surface import array_key, cached

                addable |= cached(("unlike table", key, array_key(image), _plane_key([plane]), self.settings.min_height,
                                   self.settings.hole_colour),
                                lambda: table & unlike_table(image, table, self.settings.hole_colour))
            mask = apply_prompts(mask, labels, click, points, pointmap.points, image,
                                 pixel_radius(labels.shape[1], self.settings.click_radius),
                                 pixel_radius(labels.shape[1], PROMPT_REACH), self.settings.hole_colour, addable,
                                 pixel_radius(labels.shape[1], PROMPT_EDGE))
        if self.settings.hole_radius > 0 and not measured.all() and mask.any():
            mask |= colour_fill(mask, labels, image, measured, valid,
                                pixel_radius(labels.shape[1], self.settings.hole_radius), self.settings.hole_colour)
            if points:  # the negative prompts hold against the fill too
                mask = apply_prompts(mask, labels, click, [p for p in points if not p[2]], pointmap.points, image,
                                     pixel_radius(labels.shape[1], self.settings.click_radius), 0, self.settings.hole_colour, None)
            if box is not None:
                from md3d.perception.segmenters.geometric import _box_mask

                mask &= _box_mask(box, mask.shape)
        return mask


def _plane_key(planes: list[Plane]) -> tuple:
    return tuple((tuple(np.round(p.normal, 9)), round(float(p.offset), 9), round(p.noise, 12)) for p in planes)


def _ring(mask: np.ndarray, width: int = 2) -> tuple[tuple[slice, slice], np.ndarray]:
    """The box around `mask` grown by `width` + 1 px and the pixels within `width` px around the mask in it."""
    from scipy.ndimage import binary_dilation

    sl = _bbox(mask, width + 1)
    m = mask[sl]
    return sl, binary_dilation(m, iterations=width) & ~m


def colour_fill(mask: np.ndarray, labels: np.ndarray, image: np.ndarray, measured: np.ndarray,
                valid: np.ndarray, radius: int, max_colour: float) -> np.ndarray:
    """Pixels without depth (grazing or dark surfaces, a projector's shadow) next to `mask` whose colour is
    nearest that of the mask's objects, among the surfaces within `radius` px (the table too, judged by its
    nearest clean pixel), and within `max_colour` (0..255, largest channel) of it: they widen the mask, never
    the 3D (they have no points)."""
    from md3d.perception._kernels import nearest_surface_owner

    sl = _bbox(mask, radius)
    lab, ok = labels[sl], measured[sl]
    owner = nearest_surface_owner(lab, np.asarray(image[sl], dtype=np.float32), ~ok, valid[sl], lab > 0, radius,
                                  max_colour)
    out = np.zeros_like(mask)
    # owner 0: no clean surface within reach (deep in a large hole): the mask's only where the hole is
    # mostly walled by the mask (a shiny lid without depth), not by the table (a sensor's shadow)
    out[sl] = ~ok & (((owner > 0) & np.isin(owner, np.unique(lab[mask[sl] & ok]))) |
                     ((owner == 0) & _walled_by(~ok, mask[sl] & ok, ok)))
    return out


def unlike_table(image: np.ndarray, table: np.ndarray, max_colour: float) -> np.ndarray:
    """Pixels whose colour is more than `max_colour` (0..255, largest channel) from the median colour of the
    `table` pixels: table-level pixels that do not look like the table may be an object's low part."""
    ref = np.median(image[table][::7], axis=0).astype(np.int16)
    return (np.abs(image.astype(np.int16) - ref) > max_colour).any(axis=2)


def _walled_by(holes: np.ndarray, mask: np.ndarray, solid: np.ndarray, share: float = 0.5) -> np.ndarray:
    """The pixels of the connected pieces of `holes` whose border (the `solid` pixels next to them) lies more
    than `share` in `mask`."""
    from scipy.ndimage import grey_dilation, label

    parts, n = label(holes, structure=np.ones((3, 3), bool))
    if not n:
        return np.zeros_like(holes)
    around = grey_dilation(parts, size=(3, 3)) * solid  # a border pixel takes the piece next to it
    total = np.bincount(around.reshape(-1), minlength=n + 1)
    inside = np.bincount(around[mask].reshape(-1), minlength=n + 1)
    walled = inside > share * np.maximum(total, 1)
    walled[0] = False
    return walled[parts]


def close_square(mask: np.ndarray, r: int) -> np.ndarray:
    """The closing of `mask` by a (2 `r` + 1) px square on the image padded by `r` (r closings by 3x3, as
    separable max / min filters)."""
    from scipy.ndimage import maximum_filter, minimum_filter

    grown = maximum_filter(np.pad(mask, r).view(np.uint8), size=2 * r + 1, mode="constant")
    return minimum_filter(grown, size=2 * r + 1, mode="constant").view(bool)[r:-r, r:-r]


def grow_boundary(labels: np.ndarray, measured: np.ndarray, every: np.ndarray, depth: np.ndarray,
                  max_jump: float) -> np.ndarray:
    """`labels` grown into the unlabelled foreground: first through `measured` pixels only, then through
    `every` foreground pixel (flying ones too), so the far side of a sensor's ramp across an occluding edge
    joins the surface behind it rather than the occluder that reaches it through the ramp."""
    from md3d.perception._kernels import grow_labels

    return grow_labels(grow_labels(labels, measured, depth, max_jump), every, depth, max_jump)


def background_planes(support: Plane, planes: list[Plane] | None, share: float = 0.5) -> list[Plane]:
    """The walls among `planes`: across the support (normals over 60 deg apart) and at least `share` as large."""
    return [p for p in planes or () if abs(float(p.normal @ support.normal)) < 0.5 and p.inliers >= share * support.inliers]


def pixel_radius(width: int, radius: float) -> int:
    """`radius` pixels at 640 px width, at an image `width` px wide."""
    from md3d.perception.surface import pixel_step

    return pixel_step(width, radius)


def object_mask(
    labels: np.ndarray,
    click: tuple[float, float],
    radius: int,
    box: tuple[float, float, float, float] | None = None,
    fill_holes: bool = True,
    container_merge: bool = True,
    heights: np.ndarray | None = None,
    depth: np.ndarray | None = None,
    ground: np.ndarray | None = None,
    table: np.ndarray | None = None,
    boxes: list | None = None,
) -> np.ndarray:
    """The clicked object's mask from a label map: the label at (or within `radius` px of) the click, else the
    object whose outline encloses the click (inside a cup); a low component inside another one (a container's
    inner bottom) is that container. `ground` (H, W, 2): in-plane coordinates of every pixel, for the
    footprint test of a container. The mask's holes join it, except the pixels of `table` (clean table seen
    through a ring, a tape roll's inside). `boxes`: scipy's find_objects of `labels`, if at hand."""
    from md3d.perception.segmenters.geometric import _box_mask

    h, w = labels.shape
    u, v = int(round(click[0])), int(round(click[1]))
    lab = int(labels[v, u])
    if lab == 0:
        v0, v1, u0, u1 = max(v - radius, 0), min(v + radius + 1, h), max(u - radius, 0), min(u + radius + 1, w)
        vv, uu = np.nonzero(labels[v0:v1, u0:u1])
        if len(vv):
            i = int(np.argmin((vv + v0 - v) ** 2 + (uu + u0 - u) ** 2))
            lab = int(labels[vv[i] + v0, uu[i] + u0])
    if lab == 0:
        lab = _enclosing(labels, (u, v))
    if lab == 0:
        raise PerceptionError(
            f"segmenter: nothing above the support plane at click ({click[0]:g}, {click[1]:g}); "
            "click on an object standing on the table"
        )
    mask = labels == lab
    if container_merge and heights is not None and depth is not None:
        if boxes is None:
            from scipy.ndimage import find_objects

            boxes = find_objects(labels)
        for _ in range(4):  # a container seen in pieces (a rim occluding its own inside) merges piece by piece
            outer = _container_of(labels, mask, heights, depth, ground, boxes=boxes)
            if not outer:
                break
            mask |= labels == outer
            if ground is not None:  # the container's other pieces: neighbours standing within its footprint
                mask |= _pieces_within(labels, mask, heights, ground, boxes=boxes)
    if box is not None:
        mask &= _box_mask(box, mask.shape)
    if fill_holes and mask.any():
        mask |= _holes(mask) & (labels == 0) & (True if table is None else ~table)
    return mask


def _bbox(mask: np.ndarray, pad: int = 1) -> tuple[slice, slice]:
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    h, w = mask.shape
    return (slice(max(rows[0] - pad, 0), min(rows[-1] + pad + 1, h)),
            slice(max(cols[0] - pad, 0), min(cols[-1] + pad + 1, w)))


def _sub_box(mask: np.ndarray, sl: tuple[slice, slice]) -> tuple[slice, slice]:
    """The image box of the pixels of `mask`, a mask of the image box `sl`."""
    vv, uu = np.nonzero(mask)
    v0, u0 = sl[0].start or 0, sl[1].start or 0
    return slice(v0 + vv.min(), v0 + vv.max() + 1), slice(u0 + uu.min(), u0 + uu.max() + 1)


def _holes(mask: np.ndarray) -> np.ndarray:
    """Pixels enclosed by `mask` (its holes), computed on its bounding box."""
    from scipy.ndimage import binary_fill_holes

    out = np.zeros_like(mask)
    sl = _bbox(mask)
    out[sl] = binary_fill_holes(mask[sl]) & ~mask[sl]
    return out


def _enclosing(labels: np.ndarray, uv: tuple[int, int]) -> int:
    """The smallest object whose outline encloses pixel `uv` (a click on a container's inside), or 0.

    Enclosed: the click is a hole of the object's mask or, where the outline is open on one side of the
    four (a bowl's near rim the sensor blurred into the table), inside the convex hull of the object that
    meets at least two of the other sides."""
    u, v = uv
    row, col = labels[v], labels[:, u]
    hits: dict[int, int] = {}
    open_sides = 0
    for line in (row[:u][::-1], row[u + 1:], col[:v][::-1], col[v + 1:]):
        nz = line[line > 0]
        if len(nz) == 0:
            open_sides += 1
            continue
        hits[int(nz[0])] = hits.get(int(nz[0]), 0) + 1
    if open_sides > 1:
        return 0
    best, best_area = 0, np.inf
    for lab, n in hits.items():
        m = labels == lab
        inside = _holes(m)[v, u] if open_sides == 0 else (n >= 2 and _in_hull(m, u, v))
        if inside and m.sum() < best_area:
            best, best_area = lab, m.sum()
    return best


def _in_hull(mask: np.ndarray, u: int, v: int) -> bool:
    """Whether pixel (u, v) lies inside the convex hull of `mask` in the image."""
    from scipy.spatial import Delaunay, QhullError

    vv, uu = np.nonzero(mask)
    if len(vv) < 3:
        return False
    pts = np.stack([uu, vv], axis=1)[:: max(1, len(vv) // 4000)].astype(np.float64)
    try:
        return bool(Delaunay(pts).find_simplex(np.array([[u, v]], dtype=np.float64))[0] >= 0)
    except QhullError:
        return False


def _container_of(labels: np.ndarray, mask: np.ndarray, heights: np.ndarray, depth: np.ndarray,
                  ground: np.ndarray | None = None, share: float = 0.5, inside: float = 0.9,
                  boxes: list | None = None) -> int:
    """The object around `mask` that stands higher than all of it (its container: the wall of a cup around
    its inner bottom), or 0. Around means it holds at least `share` of the pixels bordering the mask, not
    counting what is in front of it (a robot arm hiding part of the rim) or other low pieces inside; the
    table counts against. Failing that, with `ground`, a neighbour whose rim stands above the mask's median
    height and whose footprint on the table (convex hull) holds `inside` of the mask's is its container (a cup's inside cut off from
    its near rim, which the sensor blurs into the table). `boxes`: find_objects of `labels`."""
    sl, ring = _ring(mask)
    around, z = labels[sl][ring], depth[sl][ring]
    at, mine = _Pieces(labels, boxes=boxes), mask[sl]  # per-label pixels read in their boxes
    top = float(np.percentile(heights[sl][mine], 95))
    z_in = float(np.median(depth[sl][mine]))
    ids = np.unique(around[around > 0])
    high = {int(i) for i in ids if float(np.median(at.values(heights, i))) > top}
    counted = (around == 0) | (np.isin(around, list(high)) & (z > 0.95 * z_in))
    if counted.sum() and high:
        lab = max(high, key=lambda i: int(((around == i) & counted).sum()))
        # and, with `ground`, the inside stands within the container's footprint (a box in front of a taller
        # one borders it on one side only and stands beside it)
        if ((around == lab) & counted).sum() >= share * counted.sum() and (
                ground is None or footprint_share(ground[sl][mine], at.values(ground, lab)) >= share):
            return lab
    if ground is None:
        return 0
    low = float(np.median(heights[sl][mine]))
    for i in sorted(ids, key=lambda i: -int((around == i).sum())):
        if float(np.percentile(at.values(heights, i), 99)) > low and \
                footprint_share(ground[sl][mine], at.values(ground, i)) >= inside:
            return int(i)
    return 0


def _pieces_within(labels: np.ndarray, mask: np.ndarray, heights: np.ndarray, ground: np.ndarray,
                   inside: float = 0.9, boxes: list | None = None) -> np.ndarray:
    """Pixels of the objects bordering `mask` (a container) that are no higher than its rim and stand within
    its footprint (`inside` of their in-plane points in its convex hull): the rest of a cup seen in pieces.
    `boxes`: find_objects of `labels`."""
    sl, ring = _ring(mask)
    at, mine = _Pieces(labels, boxes=boxes), mask[sl]  # per-label pixels read in their boxes
    rim = float(np.percentile(heights[sl][mine], 99))
    out = np.zeros_like(mask)
    for i in np.unique(labels[sl][ring]):
        if i and float(np.median(at.values(heights, i))) <= rim and \
                footprint_share(at.values(ground, i), ground[sl][mine]) >= inside:
            box, piece = at.mask(i)
            out[box] |= piece
    return out


def smooth_surface(normals: np.ndarray, step: int, cos_max: float) -> np.ndarray:
    """Pixels whose normal stays within acos(`cos_max`) of the normals `step` px away in all four directions."""
    n = normals
    ok = np.abs(n).sum(axis=2) > 0
    out = ok.copy()
    for axis in (0, 1):
        for sign in (1, -1):
            shifted = np.roll(n, sign * step, axis=axis)
            out &= np.einsum("ijk,ijk->ij", n, shifted) > cos_max
    return out


def colour_edges(image: np.ndarray, threshold: float) -> np.ndarray:
    """Pixels whose colour differs from a 4-neighbour by more than `threshold` (0..255, largest channel)."""
    img = np.asarray(image, dtype=np.int16)
    out = np.zeros(img.shape[:2], dtype=bool)
    dx = np.abs(img[:, 1:] - img[:, :-1]).max(axis=2) > threshold
    dy = np.abs(img[1:] - img[:-1]).max(axis=2) > threshold
    out[:, 1:] |= dx
    out[:, :-1] |= dx
    out[1:] |= dy
    out[:-1] |= dy
    return out



def split_by_tops(labels: np.ndarray, heights: np.ndarray, ground: np.ndarray, up_cos: np.ndarray,
                  depth: np.ndarray, cell: float, min_pixels: int, ring: int, cos_top: float = 0.85,
                  step: float = 0.006, share: float = 0.01, nested: float = 0.5, neck: float = 0.6,
                  min_radius: float = 0.01, rounds: int = 3) -> np.ndarray:
    """Labels (H, W) with every component that holds several tops split into one object per top.

    Objects rest on the table, so each visible point stands on a column under one top surface. A component
    whose upward-facing pieces (normal within acos(`cos_top`) of "up", at least `min_pixels` and `share` of
    the component) are several tops is several objects joined through faces the sensor cannot part (flush
    side faces, a ramp smeared between two cans). Tops are pieces at heights `step` x depth apart whose
    footprints stand side by side (under `nested` of either inside the other's hull, as a bowl's bottom is
    inside its rim), or the parts of one piece's footprint joined by a neck narrower than `neck` x its
    widest part (two cans of one height in contact; each part at least `min_radius` x depth deep: not
    the uneven width of a thin rim), unless the neck may be the outline of something
    higher within `ring` px (an object stacked on it). Each pixel goes to the top whose footprint on the plane
    (`ground`, (H, W, 2), rastered in cells of `cell`) is nearest, among the tops not lower than the pixel.
    Each part is split again, up to `rounds` deep: a top under `share` of the whole may hold it of a part."""
    from scipy.ndimage import find_objects, label

    out = labels.copy()
    nxt = int(labels.max()) + 1
    queue = [(lab, sl, 0) for lab, sl in enumerate(find_objects(labels), start=1) if sl is not None]
    while queue:
        lab, sl, depth_round = queue.pop()
        comp = out[sl] == lab
        size = int(comp.sum())
        if size < 2 * min_pixels:
            continue
        tops, n = label(comp & (up_cos[sl] > cos_top), structure=np.ones((3, 3), dtype=bool))
        counts = np.bincount(tops.reshape(-1), minlength=n + 1)
        big = [tops == i for i in range(1, n + 1) if counts[i] >= max(min_pixels, share * size)]
        if not big:
            continue
        hs, gs = heights[sl], ground[sl]
        z = float(np.median(depth[sl][comp]))
        tol = step * z
        covered = partial(_stands_under, sl=sl, heights=heights, tol=tol, r=ring)
        seeds = _top_seeds(big, covered, hs, gs, cell, tol, nested, (neck, min_radius * z / cell),
                           max(min_pixels, share * size))
        if len(seeds) < 2:
            continue
        owner = _nearest_top(comp, seeds, hs, gs, cell, tol)
        block = out[sl]
        parts = [lab]
        for k in range(1, len(seeds)):
            block[comp & (owner == k)] = nxt
            parts.append(nxt)
            nxt += 1
        if depth_round + 1 < rounds:  # each part again: a top too small for the whole may be one of a part's
            queue += [(p, _sub_box(block == p, sl), depth_round + 1) for p in parts if (block == p).any()]
    return out


def _top_seeds(pieces: list[np.ndarray], covered: Callable[[np.ndarray], bool], heights: np.ndarray,
               ground: np.ndarray, cell: float, tol: float, nested: float, neck: tuple[float, float],
               min_pixels: float) -> list[np.ndarray]:
    """The tops among upward-facing `pieces` (masks). Pieces at one height (within `tol`) are one candidate
    top, cut into parts where its footprint falls apart or narrows at necks (`neck`: the ratio and the least
    depth in cells, see _neck_parts), unless it is `covered` (something higher stands on or in front of it:
    its outline makes the gaps and necks, as a box stacked on a wider one leaves a ring); tops at different
    heights with one footprint inside the other's hull (`nested`: a bowl's bottom and rim) are one."""
    med = [float(np.median(heights[p])) for p in pieces]
    level = _groups(len(pieces), lambda a, b: abs(med[a] - med[b]) < tol)
    cores: list[np.ndarray] = []
    source: list[int] = []
    for k, members in enumerate(level):
        union = np.logical_or.reduce([pieces[i] for i in members])
        parts = _neck_parts(union, ground, cell, *neck, min_pixels / 4)
        parts = parts if len(parts) > 1 and not covered(union) else [union]
        cores += parts
        source += [k] * len(parts)
    if len(cores) < 2:
        return cores

    def one_top(a: int, b: int) -> bool:
        return source[a] != source[b] and max(footprint_share(ground[cores[a]], ground[cores[b]]),
                                              footprint_share(ground[cores[b]], ground[cores[a]])) >= nested

    return [np.logical_or.reduce([cores[i] for i in members]) for members in _groups(len(cores), one_top)]


def _groups(n: int, joined: Callable[[int, int], bool]) -> list[list[int]]:
    """The connected groups of items 0..n-1 under the pairwise relation `joined` (union-find)."""
    root = list(range(n))

    def find(i: int) -> int:
        while root[i] != i:
            i = root[i]
        return i

    for a in range(n):
        for b in range(a + 1, n):
            if find(a) != find(b) and joined(a, b):
                root[find(b)] = find(a)
    out: dict[int, list[int]] = {}
    for i in range(n):
        out.setdefault(find(i), []).append(i)
    return list(out.values())


def _stands_under(piece: np.ndarray, sl: tuple[slice, slice], heights: np.ndarray, tol: float, r: int,
                  share: float = 0.1) -> bool:
    """Whether more than `share` of the pixels within `r` px around `piece` (a mask in the box `sl` of the
    image) stand higher than it by `tol`: an object on it or in front of it hides part of it."""
    from scipy.ndimage import maximum_filter

    big = _pad(sl, r, heights.shape)
    v0, u0 = big[0].start, big[1].start
    m = np.zeros(heights[big].shape, dtype=bool)
    m[sl[0].start - v0:sl[0].stop - v0, sl[1].start - u0:sl[1].stop - u0] = piece
    ring = maximum_filter(m.view(np.uint8), size=2 * r + 1).view(bool) & ~m  # separable: one square dilation
    top = float(np.median(heights[big][m]))
    return bool((heights[big][ring] > top + tol).mean() > share)


def _raster(points: np.ndarray, lo: np.ndarray, cell: float, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Cell indices (two arrays) of in-plane points (..., 2) in a raster of `shape` from `lo`."""
    idx = np.floor((points - lo) / cell).astype(np.int64)
    return np.clip(idx[..., 0], 0, shape[0] - 1), np.clip(idx[..., 1], 0, shape[1] - 1)


def _neck_parts(piece: np.ndarray, ground: np.ndarray, cell: float, neck: float, min_depth: float,
                min_pixels: float, levels: int = 8) -> list[np.ndarray]:
    """The parts (masks) of a top whose footprint is two or more blobs joined by necks: at the lowest depth
    (distance to the outline) where the footprint's deeper cells fall apart into blobs each at least 1 /
    `neck` times deeper than that level (a neck, not a band as wide as the blob: a ring's arms do not
    count) and at least `min_depth` cells deep, the blobs with at least `min_pixels` pixels."""
    from scipy.ndimage import (
        distance_transform_edt,
        label,
        maximum,
        maximum_filter,
        minimum_filter,
    )

    g = ground[piece]
    lo = g.min(axis=0) - 3 * cell
    shape = tuple(int(x) for x in np.floor((g.max(axis=0) - lo) / cell) + 4)
    raster = np.zeros(shape, dtype=bool)
    cells = _raster(g, lo, cell, shape)
    raster[cells] = True
    # pixels are sparser than cells at grazing views; pieces of one top parted by a crack of noisy normals
    diamond = np.add.outer(np.abs(np.arange(-2, 3)), np.abs(np.arange(-2, 3))) <= 2  # a closing of radius 2
    raster = minimum_filter(maximum_filter(raster.view(np.uint8), footprint=diamond), footprint=diamond).view(bool)
    gaps, k = label(~raster)  # the holes: background pieces off the border (raster has a margin of 3 cells)
    if k > 1:
        raster |= gaps != gaps[0, 0]
    inside = distance_transform_edt(raster)
    for level in np.linspace(1.0, neck * float(inside.max()), levels):
        blobs, n = label(inside > level)
        if n < 2:
            continue
        most = np.asarray(maximum(inside, blobs, np.arange(1, n + 1)))
        deep = np.flatnonzero((most * neck >= level) & (most >= min_depth)) + 1
        if len(deep) < 2:
            continue
        which = np.zeros(piece.shape, dtype=np.int64)
        which[piece] = blobs[cells]
        parts = [p for p in (which == i for i in deep) if p.sum() >= min_pixels]
        if len(parts) >= 2:
            return parts
    return []


def _nearest_top(comp: np.ndarray, seeds: list[np.ndarray], heights: np.ndarray, ground: np.ndarray,
                 cell: float, tol: float) -> np.ndarray:
    """Index of the seed (top) every pixel belongs to: the nearest footprint on the plane among the tops no
    lower than the pixel (within `tol`); the seeds' own pixels stay theirs."""
    from scipy.ndimage import distance_transform_edt

    g = ground[comp]
    lo = g.min(axis=0)
    shape = tuple(int(x) for x in np.floor((g.max(axis=0) - lo) / cell) + 1)
    cu, cv = _raster(ground, lo, cell, shape)
    cost = np.full((len(seeds), *comp.shape), np.inf)
    for k, seed in enumerate(seeds):
        raster = np.ones(shape, dtype=bool)
        raster[cu[seed], cv[seed]] = False
        dist = distance_transform_edt(raster)[cu, cv]
        top = float(np.percentile(heights[seed], 98)) + tol
        cost[k] = np.where(heights <= top, dist, dist + 1e6)
    owner = np.argmin(cost, axis=0)
    for k, seed in enumerate(seeds):
        owner[seed] = k
    return owner


def _pad(sl: tuple[slice, slice], r: int, shape: tuple[int, ...]) -> tuple[slice, slice]:
    """The image box `sl` grown by `r` px on every side, clipped to an image of `shape`."""
    return (slice(max(sl[0].start - r, 0), min(sl[0].stop + r, shape[0])),
            slice(max(sl[1].start - r, 0), min(sl[1].stop + r, shape[1])))


class _Pieces:
    """Per-label lookups of a label map by bounding box (each label's pixels without a full-image pass, in
    the order `arr[labels == i]` gives them); `boxes`: find_objects of `labels`, if at hand."""

    def __init__(self, labels: np.ndarray, top_px: np.ndarray | None = None, boxes: list | None = None) -> None:
        from scipy.ndimage import find_objects

        self.labels, self.top_px = labels, top_px
        self.n = int(labels.max()) if boxes is None else len(boxes)
        self.boxes = find_objects(labels, max_label=self.n) if boxes is None else boxes
        if top_px is not None:
            self.counts = np.bincount(labels[top_px], minlength=self.n + 1)  # upward-facing pixels per label

    def mask(self, i: int, top: bool = False) -> tuple[tuple[slice, slice], np.ndarray]:
        """The box of label `i` and its pixels (only the upward-facing ones with `top`) in that box."""
        sl = self.boxes[i - 1]
        m = self.labels[sl] == i
        return sl, (m & self.top_px[sl]) if top else m

    def values(self, arr: np.ndarray, i: int, top: bool = False) -> np.ndarray:
        """`arr` (H, W, ...) at the pixels of label `i` (its upward-facing ones with `top`)."""
        sl, m = self.mask(i, top)
        return arr[sl][m]

    def around(self, i: int, ring: int) -> tuple[tuple[slice, slice], np.ndarray, np.ndarray]:
        """The box of label `i` grown by `ring` px, its pixels in that box and the pixels within `ring` px
        around them."""
        from scipy.ndimage import maximum_filter

        big = _pad(self.boxes[i - 1], ring, self.labels.shape)
        own = self.labels[big] == i
        return big, own, maximum_filter(own.view(np.uint8), size=2 * ring + 1).view(bool) & ~own


def merge_occluded_tops(labels: np.ndarray, points: np.ndarray, heights: np.ndarray, plane: Plane,
                        up_cos: np.ndarray, depth: np.ndarray, min_pixels: int, ring: int, cos_top: float = 0.85,
                        step: float = 0.006) -> np.ndarray:
    """Labels (H, W) with the pieces of one top that an object standing on it cut apart joined again.

    A box stacked on a wider one hides the middle of the base's top, and the fold along the stacked box's
    foot leaves the visible ring of it in pieces: objects of their own, each with a top at the base's
    height. Labels whose upward-facing pieces (normal within acos(`cos_top`) of up, at least `min_pixels`)
    stand at one height (`step` x depth; `heights` above `plane`) and come within `ring` px of one higher
    object are one object when that object rests on them together (resting_height: their tops surround it
    and hold its footprint, it does not reach down to the table), as the neck rule of split_by_tops leaves
    such a top whole."""
    from md3d.perception.objects import resting_height

    pieces = _Pieces(labels, (up_cos > cos_top) & (labels > 0))
    n = pieces.n
    tops = [i for i in range(1, n + 1) if pieces.counts[i] >= min_pixels]
    if len(tops) < 3:
        return labels
    level = np.full(n + 1, np.nan)
    for i in tops:
        level[i] = float(np.median(pieces.values(heights, i, top=True)))
    root = np.arange(n + 1)

    def find(i: int) -> int:
        while root[i] != i:
            i = root[i]
        return int(i)

    for c in sorted(tops, key=lambda i: -level[i]):
        big, own, near = pieces.around(c, ring)
        tol = step * float(np.median(depth[big][own]))
        lower = [int(b) for b in np.unique(labels[big][near]) if b and level[b] < level[c] - tol]
        for b0 in lower:
            group = [b for b in lower if abs(level[b] - level[b0]) < tol and find(b) != find(b0)]
            if not group:
                continue
            group.append(b0)
            under = np.concatenate([pieces.values(points, b, top=True) for b in group]).astype(np.float64)
            rest = resting_height(pieces.values(points, c).astype(np.float64), under, plane, tol)
            if rest > 0 and abs(rest - level[b0]) < tol:
                for b in group:
                    root[find(b)] = find(b0)
    if (root == np.arange(n + 1)).all():
        return labels
    final = np.array([find(i) for i in range(n + 1)], dtype=np.int32)
    return final[labels]


def merge_topless(labels: np.ndarray, heights: np.ndarray, ground: np.ndarray, up_cos: np.ndarray,
                  depth: np.ndarray, min_pixels: int, ring: int, cell: float, cos_top: float = 0.85,
                  step: float = 0.006, reach: float = 0.01) -> np.ndarray:
    """Labels (H, W) with every piece that has no top of its own (a side face the cues cut off, no
    upward-facing part of `min_pixels`) joined to the object whose top stands over it.

    Objects rest on the table, so a visible side stands under a top: the piece joins the labelled neighbour
    (within `ring` px) whose top is no lower than the piece (within `step` x depth) and whose top's footprint
    on the plane (`ground`, rastered in cells of `cell`) its points lie nearest, if the median distance is
    within `reach` x depth; a piece with no such neighbour stays an object of its own."""
    from scipy.ndimage import distance_transform_edt

    pieces = _Pieces(labels, (up_cos > cos_top) & (labels > 0))
    n = pieces.n
    if n < 2:
        return labels
    final = np.arange(n + 1, dtype=np.int32)
    for a in range(1, n + 1):
        if pieces.counts[a] >= min_pixels or pieces.boxes[a - 1] is None:
            continue
        big, own, near = pieces.around(a, ring)
        if own.sum() < min_pixels:
            continue
        z = float(np.median(depth[big][own]))
        tol, limit = step * z, reach * z / cell
        piece = ground[big][own]
        top = float(np.percentile(heights[big][own], 95))
        best, best_d = 0, np.inf
        for c in np.unique(labels[big][near]):
            c = int(c)
            if c == 0 or pieces.counts[c] < min_pixels:
                continue
            if float(np.percentile(pieces.values(heights, c, top=True), 98)) < top - tol:
                continue
            g = pieces.values(ground, c, top=True)
            lo = np.minimum(g.min(axis=0), piece.min(axis=0)) - cell
            shape = tuple(int(x) for x in np.floor((np.maximum(g.max(axis=0), piece.max(axis=0)) - lo) / cell) + 2)
            if shape[0] * shape[1] > 4_000_000:
                continue
            raster = np.ones(shape, dtype=bool)
            raster[_raster(g, lo, cell, shape)] = False
            d = float(np.median(distance_transform_edt(raster)[_raster(piece, lo, cell, shape)]))
            if d < best_d:
                best, best_d = c, d
        if best and best_d <= limit:
            final[a] = best
    return final[labels]  # targets have tops, so no piece joins a piece that was joined on
