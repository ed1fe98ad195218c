"""Object, target and gripper in 3D: clicks to surface points, the object's box, centre, radius and voxels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.plane import Plane

Pixel = tuple[float, float]
Prompt = tuple[float, float, int]  # (u, v, 1 = on the object / 0 = not on it)


@dataclass(frozen=True)
class Clicks:
    """User clicks in image pixels (u right, v down) and an optional gripper position in camera metres."""

    object: Pixel
    target: Pixel
    gripper: Pixel | None = None
    grasp: Pixel | None = None
    gripper_xyz: tuple[float, float, float] | None = None
    box: tuple[float, float, float, float] | None = None  # optional object box [u0, v0, u1, v1]
    # With `gripper_height`, `gripper` is a click on the table below the gripper and the start is that
    # surface point raised this far along the support-plane normal (metres, or scene units up to scale).
    gripper_height: float | None = None
    # Further clicks that correct the object's mask: (u, v, 1) on the object, (u, v, 0) not on it.
    object_points: tuple[Prompt, ...] | None = None

    @classmethod
    def from_any(cls, clicks: Clicks | Mapping[str, Any], image_shape: Sequence[int]) -> Clicks:
        """Validate a mapping of clicks against the image size (H, W, ...); InputError names the bad one."""
        if isinstance(clicks, Clicks):
            data: Mapping[str, Any] = clicks.__dict__
        elif isinstance(clicks, Mapping):
            data = clicks
        else:
            raise InputError(f"clicks: expected a mapping of object/target/gripper/grasp, got {type(clicks).__name__}")
        h, w = int(image_shape[0]), int(image_shape[1])
        unknown = sorted(set(data) - set(CLICK_FIELDS))
        if unknown:
            raise InputError(f"clicks: unknown keys {unknown}")
        for name in ("object", "target"):
            if data.get(name) is None:
                raise InputError(f"{name}: a click [u, v] is required")
        if data.get("gripper") is None and data.get("gripper_xyz") is None:
            raise InputError("gripper: give a click gripper=[u,v] or a 3D start gripper_xyz=[x,y,z] (camera metres)")
        pix = {k: _pixel(data.get(k), k, w, h) for k in ("object", "target", "gripper", "grasp")}
        xyz = data.get("gripper_xyz")
        xyz = None if xyz is None else tuple(_numbers(xyz, "gripper_xyz", 3))
        box = data.get("box")
        if box is not None:
            box = tuple(_numbers(box, "box", 4))
            if not (box[0] < box[2] and box[1] < box[3]):
                raise InputError(f"box: expected [u0, v0, u1, v1] with u0 < u1 and v0 < v1, got {list(box)}")
        lift = data.get("gripper_height")
        if lift is not None:
            (lift,) = _numbers([lift] if np.isscalar(lift) else lift, "gripper_height", 1)
            if data.get("gripper") is None:
                raise InputError("gripper_height: needs gripper=[u,v], a click on the table below the gripper")
            if data.get("gripper_xyz") is not None:
                raise InputError("gripper_height: give either gripper_xyz or gripper=[u,v] with gripper_height")
        points = object_points(data.get("object_points"), w, h)
        return cls(box=box, gripper_xyz=xyz, gripper_height=lift, object_points=points,  # type: ignore[arg-type]
                   **pix)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form."""
        out: dict[str, Any] = {
            k: (None if v is None else float(v) if np.isscalar(v) else [float(x) for x in v])
            for k, v in self.__dict__.items() if k != "object_points"
        }
        out["object_points"] = None if self.object_points is None else [[float(u), float(v), int(p)]
                                                                         for u, v, p in self.object_points]
        return out


CLICK_FIELDS = ("object", "target", "gripper", "grasp", "gripper_xyz", "box", "gripper_height", "object_points")


def object_points(value: Any, w: int, h: int) -> tuple[Prompt, ...] | None:
    """Validated `object_points` [[u, v, 1 | 0], ...] inside a `w` x `h` image (None or [] = none)."""
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise InputError(f"object_points: expected a list of [u, v, 1|0], got {value!r}")
    out = []
    for item in value:
        u, v, positive = _numbers(item, "object_points", 3)
        if positive not in (0.0, 1.0):
            raise InputError(f"object_points: the third value is 1 (on the object) or 0 (not on it), got {item!r}")
        _pixel((u, v), "object_points", w, h)
        out.append((u, v, int(positive)))
    return tuple(out) or None


def _numbers(value: Any, name: str, n: int) -> list[float]:
    try:
        vals = [float(x) for x in value]
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected {n} numbers, got {value!r}") from exc
    if len(vals) != n or not all(np.isfinite(vals)):
        raise InputError(f"{name}: expected {n} finite numbers, got {value!r}")
    return vals


def _pixel(value: Any, name: str, w: int, h: int) -> Pixel | None:
    if value is None:
        return None
    u, v = _numbers(value, name, 2)
    if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
        raise InputError(f"{name}: click ({u:g}, {v:g}) is outside the {w}x{h} image")
    return (u, v)


def surface_point(points: np.ndarray, valid: np.ndarray, click: Pixel, name: str, radius: int = 3) -> np.ndarray:
    """3D point (3,) at the valid pixel nearest `click` within `radius` px; InputError where there is no depth."""
    h, w = valid.shape
    u, v = int(round(click[0])), int(round(click[1]))
    v0, v1, u0, u1 = max(v - radius, 0), min(v + radius + 1, h), max(u - radius, 0), min(u + radius + 1, w)
    vv, uu = np.nonzero(valid[v0:v1, u0:u1])
    if len(vv) == 0:
        raise InputError(f"{name}: click ({click[0]:g}, {click[1]:g}) is on pixels with no depth; click elsewhere")
    i = int(np.argmin((vv + v0 - v) ** 2 + (uu + u0 - u) ** 2))
    return points[vv[i] + v0, uu[i] + u0].astype(np.float64)


@dataclass(frozen=True)
class ObjectBox:
    """The object's box in the support plane's frame, and the quantities the planner and latent editor need."""

    centre: np.ndarray  # (3,) camera frame
    sides: np.ndarray  # (3,) along the footprint's long axis, across it (both horizontal), height
    axes: np.ndarray  # (3, 3) rows: the box axes in the camera frame

    @property
    def radius(self) -> float:
        """The paper's object radius: the largest side of the box."""
        return float(np.max(self.sides))

    @property
    def height(self) -> float:
        """Height above the support plane."""
        return float(self.sides[2])

    def corners(self) -> np.ndarray:
        """The eight corners (8, 3) in the camera frame."""
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
        return self.centre + (signs * self.sides / 2) @ self.axes


def object_box(points: np.ndarray, plane: Plane, percentile: float = 1.0, bottom: float = 0.0) -> ObjectBox:
    """Amodal box of an object resting on `plane` from its visible points: every visible point stands on a
    solid column down to the plane (or to `bottom` above it, for an object stacked on another), so the
    footprint is the points' projection onto the plane (oriented by its principal axes) and the box spans it
    from the bottom to the top; no guess of the hidden depth."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 3:
        raise PerceptionError("object: fewer than 3 points with depth inside the object mask")
    up = plane.normal
    e1, e2 = plane.basis()
    foot = plane.project(pts)
    ab = np.stack([foot @ e1, foot @ e2], axis=1)
    major = footprint_axis(ab, percentile)
    axis_a = major[0] * e1 + major[1] * e2
    axis_b = np.cross(up, axis_a)
    a, b, c = pts @ axis_a, pts @ axis_b, plane.distance(pts)
    lo_a, hi_a = np.percentile(a, [percentile, 100 - percentile])
    lo_b, hi_b = np.percentile(b, [percentile, 100 - percentile])
    top = max(float(np.percentile(c, 100 - percentile)), bottom + 1e-6)
    origin = plane.project(np.zeros(3))  # plane point nearest the camera: in-plane coordinates start here
    centre = (origin + ((lo_a + hi_a) / 2 - origin @ axis_a) * axis_a + ((lo_b + hi_b) / 2 - origin @ axis_b) * axis_b
              + ((top + bottom) / 2) * up)
    return ObjectBox(centre=centre, sides=np.array([hi_a - lo_a, hi_b - lo_b, top - bottom]),
                     axes=np.stack([axis_a, axis_b, up]))


def half_turn_box(box: ObjectBox, points: np.ndarray, plane: Plane, depth: np.ndarray, K: np.ndarray,
                  tolerance: float, reach: float = 0.5, share: float = 0.02, margin: float = 0.01,
                  steps: int = 25) -> ObjectBox:
    """`box` moved back along the horizontal view ray to the centre about which a half turn of the object
    (about the vertical axis through that centre) carries the fewest visible `points` (N, 3) in front of the
    measured surface (`depth` (H, W), 0 = no reading, seen through `K`) by more than `tolerance`.

    Boxes, cans and bottles look the same after a half turn about their vertical axis, so their hidden back
    is their visible front turned about the centre: turned about a centre too near the camera, the visible
    side lands where the camera sees free space (a bottle's silhouette rim, seen from the side, lands in
    front of its own near side), while a box whose top shows its whole footprint turns onto itself. Seen
    from an elevation e above the plane, a rounded object hides a crescent of its footprint about (1 - sin e)
    x its radius deep, so shifts up to `reach` x (1 - sin e) x the object's width across the view are tried
    (none from straight above); the nearest whose share of such points is within `margin` of the least (or
    at most `share`) is kept. The sides stay the visible footprint's (a guess widens no grid)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    up = plane.normal
    ray = box.centre - (box.centre @ up) * up
    if len(pts) < 30 or np.linalg.norm(ray) < 1e-9:
        return box
    sin_e = abs(float(box.centre @ up)) / float(np.linalg.norm(box.centre))
    ray /= np.linalg.norm(ray)
    pts = pts[:: max(1, len(pts) // 1500)]
    lo, hi = np.percentile(pts @ np.cross(up, ray), [2, 98])
    h, w = depth.shape
    shifts = np.linspace(0.0, reach * (1.0 - sin_e) * float(hi - lo), steps)
    wrong = np.empty(steps)
    for k, s in enumerate(shifts):
        arm = box.centre + s * ray - pts
        turned = pts + 2 * (arm - np.outer(arm @ up, up))  # the half turn keeps each point's height
        z = np.maximum(turned[:, 2], 1e-9)
        u = np.round(K[0, 0] * turned[:, 0] / z + K[0, 2]).astype(np.int64)
        v = np.round(K[1, 1] * turned[:, 1] / z + K[1, 2]).astype(np.int64)
        seen = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (turned[:, 2] > 0)
        measured = np.zeros(len(pts))
        measured[seen] = depth[v[seen], u[seen]]
        wrong[k] = float(np.mean((measured > 0) & (turned[:, 2] < measured - tolerance)))
    s = float(shifts[int(np.flatnonzero(wrong <= max(wrong.min() + margin, share))[0])])
    return ObjectBox(centre=box.centre + s * ray, sides=box.sides, axes=box.axes)


def footprint_axis(ab: np.ndarray, percentile: float = 1.0) -> np.ndarray:
    """Unit 2D direction (2,) of the long side of the smallest-area rectangle around in-plane points (N, 2),
    sides trimmed at `percentile`: the sides of a box however much of it is hidden (the principal axis of a
    partly seen, near-square footprint points anywhere); the principal axis where there is no hull."""
    from scipy.spatial import ConvexHull, QhullError

    centred = ab - ab.mean(axis=0)
    evals, evecs = np.linalg.eigh(centred.T @ centred)
    major = evecs[:, int(np.argmax(evals))]
    try:
        hull = centred[ConvexHull(centred).vertices]
    except (QhullError, ValueError):
        return major
    edges = np.roll(hull, -1, axis=0) - hull
    centred = centred[:: max(1, len(centred) // 3000)]  # the sides' percentiles need no more points
    angles = np.unique(np.round(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2), 4))
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (M, 2): one side of each candidate rectangle
    a = centred @ dirs.T
    b = centred @ np.stack([-dirs[:, 1], dirs[:, 0]], axis=1).T
    lo_a, hi_a = np.percentile(a, [percentile, 100 - percentile], axis=0)
    lo_b, hi_b = np.percentile(b, [percentile, 100 - percentile], axis=0)
    i = int(np.argmin((hi_a - lo_a) * (hi_b - lo_b)))
    d = dirs[i]
    return d if hi_a[i] - lo_a[i] >= hi_b[i] - lo_b[i] else np.array([-d[1], d[0]])


def resting_height(
    points: np.ndarray, others: np.ndarray, plane: Plane, tolerance: float, sectors: int = 8, min_sectors: int = 4,
    inside: float = 0.5,
) -> float:
    """Height above `plane` of what the object (visible `points`) rests on: the table (0), or the top of
    another object it is stacked on. Stacked means its lowest visible points are well above the table and
    one top among the other surfaces (`others`, upward-facing points of other objects) below them (a level
    within `tolerance`; the highest such) surrounds its footprint on at least `min_sectors` of `sectors`
    sides and holds `inside` of it in its hull: the object stands on that top, which runs on under it (a
    box in front of a taller one covers only the front; cans in a cluster stand beside their neighbours).
    Seen from straight above, the stacked object's sides are hidden, so its bottom is that top's height."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    oth = np.asarray(others, dtype=np.float64).reshape(-1, 3)
    h = plane.distance(pts)
    low = float(np.percentile(h, 3))
    if low < 2 * tolerance or len(oth) < sectors:
        return 0.0
    oh = plane.distance(oth)
    e1, e2 = plane.basis()
    ab = np.stack([pts @ e1, pts @ e2], axis=1)
    oab = np.stack([oth @ e1, oth @ e2], axis=1)
    centre = (ab.min(axis=0) + ab.max(axis=0)) / 2
    reach = 0.5 * float(np.max(ab.max(axis=0) - ab.min(axis=0)))
    rel = oab - centre
    near = (np.hypot(rel[:, 0], rel[:, 1]) < 1.5 * reach + tolerance) & (oh > 2 * tolerance) & (oh < low + tolerance)
    if near.sum() < sectors:
        return 0.0
    sector = (((np.arctan2(rel[:, 1], rel[:, 0]) + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors)
    bins = np.floor(oh[near] / tolerance).astype(int)
    for b in np.unique(bins)[::-1]:  # the highest top below the object first
        ring = near & (np.abs(oh - (b + 0.5) * tolerance) < tolerance)
        if ring.sum() >= sectors and len(np.unique(sector[ring])) >= min_sectors and \
                footprint_share(ab, oab[ring]) >= inside:
            return float(np.median(oh[ring]))
    return 0.0


def footprint_share(inner: np.ndarray, outer: np.ndarray, n: int = 4000) -> float:
    """Share of in-plane points `inner` (N, 2) inside the convex hull of `outer` (M, 2), each subsampled to ~n
    (the hull is triangulated from its vertices only: the same region, far cheaper)."""
    from scipy.spatial import ConvexHull, Delaunay, QhullError

    outer = outer[:: max(1, len(outer) // n)].astype(np.float64)
    inner = inner[:: max(1, len(inner) // n)].astype(np.float64)
    try:
        tri = Delaunay(outer[ConvexHull(outer).vertices])
    except (QhullError, ValueError):
        return 0.0
    return float((tri.find_simplex(inner) >= 0).mean())


def round_box(points: np.ndarray, plane: Plane, bottom: float = 0.0, noise: float = 0.0,
              max_rms: float = 0.06, min_arc_deg: float = 90.0, min_height: float = 0.5) -> ObjectBox | None:
    """The box of a sphere or an upright cylinder resting on `plane` (or on a top `bottom` above it) that its
    visible points (N, 3) fit, or None when neither explains them: the completion of a round object whose
    far side is hidden (by itself, or by a neighbour), which the visible footprint's box would pull towards
    the camera. A fit counts when its residual is under `max_rms` x its radius (or three times the sensor's
    noise, `noise` x depth^2), its radius is at most the visible extent, the points it is fitted
    to span `min_arc_deg` around its centre (a cylinder: the side points, which lie on a circle, while a
    box's two faces do not), a cylinder stands at least `min_height` x its radius high (a curved object
    lying flat, a banana, traces an arc too), and a sphere rests on what is below it and shows its top (a
    bowl is a sphere's lower cap)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 30:
        return None
    pts = pts[:: max(1, len(pts) // 4000)]
    up = plane.normal
    e1, e2 = plane.basis()
    ab = np.stack([pts @ e1, pts @ e2], axis=1)
    h = plane.distance(pts)
    extent = float(np.max(np.percentile(ab, 98, axis=0) - np.percentile(ab, 2, axis=0)))
    floor = 3.0 * noise * float(np.median(pts[:, 2])) ** 2
    top = float(np.percentile(h, 99))
    axes = np.stack([e1, e2, up])

    sphere = _fit_round(pts)
    if sphere is not None:
        c, r, rms = sphere
        hc = float(plane.distance(c[None])[0])
        rests = abs(hc - bottom - r) < 0.15 * r
        crown = float(np.mean(h > hc + 0.3 * r))  # a ball shows its top; a bowl (a sphere's lower cap) does not
        if rms < max(max_rms * r, floor) and rests and crown > 0.2 and r <= extent and \
                _arc_deg(ab - np.array([c @ e1, c @ e2])) >= min_arc_deg:
            return ObjectBox(centre=c, sides=np.full(3, 2 * r), axes=axes)

    side = h < bottom + 0.85 * (top - bottom)  # below the top face's rim
    if side.sum() >= 20:
        circle = _fit_round(ab[side])
        if circle is not None:
            c2, r, rms = circle
            inside = np.hypot(*(ab - c2).T) <= r + max(0.1 * r, floor)
            if rms < max(max_rms * r, floor) and r <= extent and inside.mean() > 0.98 and \
                    top - bottom >= min_height * r and _arc_deg(ab[side] - c2) >= min_arc_deg:
                origin = plane.project(np.zeros(3))
                centre = (origin + (c2[0] - origin @ e1) * e1 + (c2[1] - origin @ e2) * e2
                          + ((top + bottom) / 2) * up)
                return ObjectBox(centre=centre, sides=np.array([2 * r, 2 * r, top - bottom]), axes=axes)
    return None


def _fit_round(pts: np.ndarray) -> tuple[np.ndarray, float, float] | None:
    """Centre, radius and residual rms of the least-squares sphere (points (N, 3)) or circle ((N, 2))
    through the points, refit on those within 2.5 rms of the first fit; None when degenerate."""
    keep = np.ones(len(pts), dtype=bool)
    out = None
    for _ in range(2):
        p = pts[keep]
        if len(p) < 10:
            return out
        a = np.concatenate([2 * p, np.ones((len(p), 1))], axis=1)
        sol, *_ = np.linalg.lstsq(a, (p**2).sum(axis=1), rcond=None)
        c = sol[:-1]
        r2 = float(sol[-1] + c @ c)
        if r2 <= 0:
            return None
        r = float(np.sqrt(r2))
        res = np.linalg.norm(pts - c, axis=1) - r
        rms = float(np.sqrt(np.mean(res[keep] ** 2)))
        out = (c, r, rms)
        keep = np.abs(res) <= 2.5 * rms + 1e-12
    return out


def _arc_deg(rel: np.ndarray, bins: int = 72) -> float:
    """Degrees of the circle around the origin that in-plane offsets (N, 2) cover, in 5-degree bins."""
    ang = np.floor((np.arctan2(rel[:, 1], rel[:, 0]) + np.pi) / (2 * np.pi) * bins).astype(int) % bins
    return 360.0 * len(np.unique(ang)) / bins
