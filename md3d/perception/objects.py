"""Object, target and gripper in 3D: clicks to surface points, the object's box, centre, radius and voxels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.plane import Plane

Pixel = tuple[float, float]


@dataclass(frozen=True)
class Clicks:
    """User clicks in image pixels (u right, v down) and an optional gripper position in camera metres."""

    object: Pixel
    target: Pixel
    gripper: Pixel | None = None
    grasp: Pixel | None = None
    gripper_xyz: tuple[float, float, float] | None = None
    box: tuple[float, float, float, float] | None = None  # optional object box [u0, v0, u1, v1]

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
        unknown = sorted(set(data) - {"object", "target", "gripper", "grasp", "gripper_xyz", "box"})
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
        return cls(box=box, gripper_xyz=xyz, **pix)  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, list[float] | None]:
        """JSON-friendly form."""
        return {k: (None if v is None else [float(x) for x in v]) for k, v in self.__dict__.items()}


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
    sides: np.ndarray  # (3,) across the view, along the view (both horizontal), height
    axes: np.ndarray  # (3, 3) rows: the box axes in the camera frame

    @property
    def radius(self) -> float:
        """The paper's object radius: the largest side of the box."""
        return float(np.max(self.sides))

    @property
    def height(self) -> float:
        """Height above the support plane."""
        return float(self.sides[2])


def object_box(points: np.ndarray, plane: Plane, percentile: float = 2.0) -> ObjectBox:
    """Box of an object's visible points standing on `plane`, completed behind what the camera sees.

    One view shows only the object's front, so the depth of the box along the viewing direction is taken as
    at least its width across it (objects are assumed about as deep as they are wide), extending away from
    the camera; the bottom is on the plane.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 3:
        raise PerceptionError("object: fewer than 3 points with depth inside the object mask")
    up = plane.normal
    view = pts.mean(axis=0)
    view = view - (view @ up) * up  # horizontal viewing direction
    if np.linalg.norm(view) < 1e-9:  # camera looking straight down: any horizontal axis
        view = np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    along = view / np.linalg.norm(view)
    across = np.cross(up, along)
    a, b, c = pts @ across, pts @ along, plane.distance(pts)
    lo_a, hi_a = np.percentile(a, [percentile, 100 - percentile])
    lo_b, hi_b = np.percentile(b, [percentile, 100 - percentile])
    top = max(float(np.percentile(c, 100 - percentile)), 1e-6)
    width = hi_a - lo_a
    hi_b = max(hi_b, lo_b + width)
    mid = np.array([(lo_a + hi_a) / 2, (lo_b + hi_b) / 2])
    # Coordinates along `across`/`along` are plane-parallel offsets; rebuild the 3D centre on the plane.
    foot = plane.project(np.zeros(3))  # plane point nearest the camera, origin of the in-plane coordinates
    centre = foot + (mid[0] - foot @ across) * across + (mid[1] - foot @ along) * along + (top / 2) * up
    return ObjectBox(centre=centre, sides=np.array([width, hi_b - lo_b, top]), axes=np.stack([across, along, up]))
