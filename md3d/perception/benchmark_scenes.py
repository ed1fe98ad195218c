"""Cluttered tabletop scenes with exact instance ids for judging perception (md3d's own synthetic world).

Objects touch each other (a row of boxes side by side, a box stacked on another, cylinders and a ball in
contact), a long object lies flat, a bowl stands open, and a robot arm reaches in from the image border;
the camera looks down from any elevation (30 to 85 deg). The depth can be degraded like a real RGB-D
sensor: blurred across edges (so the gap between touching objects becomes a ramp, as the issue measured),
noise growing with depth squared, and millimetre quantisation. This module only builds scenes; the
training-data world (md3d.data.synthetic.scene_gen / synthetic) is untouched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from md3d.data.synthetic.scene_gen import (
    OBJECT_COLOURS,
    TABLE_COLOURS,
    Box,
    Camera,
    GripperSpec,
    Part,
    Primitive,
    Scene,
    bowl,
    cylinder,
    intrinsics,
    look_at,
    sphere,
)


@dataclass(frozen=True)
class ObjectTruth:
    """One object of a benchmark scene: its instance id, exact centre (camera frame, metres) and a click."""

    name: str
    instance_id: int
    centre: np.ndarray
    layout: str  # side-by-side | stacked | contact | lying | container
    click: tuple[int, int]
    visible_pixels: int


@dataclass
class ClutterScene:
    """A rendered benchmark view: RGB, (sensor-like) depth, exact depth, K, instance ids and the objects."""

    name: str
    elevation_deg: float
    rgb: np.ndarray
    depth: np.ndarray
    exact_depth: np.ndarray
    K: np.ndarray
    instance: np.ndarray
    objects: list[ObjectTruth]
    table_click: tuple[int, int]
    robot_ids: tuple[int, ...]
    scene: Scene

    def solid(self, points: np.ndarray) -> np.ndarray:
        """Whether camera-frame points (N, 3) lie inside an object or the robot (not the table)."""
        world = self.scene.camera.cam_to_world(np.asarray(points, dtype=np.float64))
        inside = np.zeros(len(world), dtype=bool)
        for part in self.scene.parts:
            if part.kind != "table":
                inside |= part.shape.contains(world)
        return inside


def _layout(rng: np.random.Generator) -> list[tuple[str, str, Primitive]]:
    """(name, layout, primitive) of every object, in world metres on a table whose top is z = 0."""
    parts: list[tuple[str, str, Primitive]] = []
    rot = rng.uniform(0, 2 * math.pi)
    c, s = math.cos(rot), math.sin(rot)

    def at(x: float, y: float) -> tuple[float, float]:
        return (c * x - s * y, s * x + c * y)

    # A row of three boxes side by side, faces in contact, different heights.
    x = -0.17
    heights = rng.permutation([rng.uniform(0.035, 0.05), rng.uniform(0.06, 0.075), rng.uniform(0.085, 0.11)])
    for i in range(3):
        wx, wy = rng.uniform(0.04, 0.065), rng.uniform(0.045, 0.07)
        cx, cy = at(x + wx / 2, -0.12)
        parts.append((f"row box {i}", "side-by-side", Box((cx, cy, heights[i] / 2), (wx, wy, heights[i]), rot)))
        x += wx
    # A box stacked on a wider one.
    bw, bh = rng.uniform(0.09, 0.11), rng.uniform(0.035, 0.05)
    tw, th = rng.uniform(0.04, 0.06), rng.uniform(0.04, 0.06)
    bx, by = at(0.14, -0.1)
    yaw2 = rot + rng.uniform(-0.5, 0.5)
    parts.append(("stack base", "stacked", Box((bx, by, bh / 2), (bw, bw * 0.9, bh), rot)))
    parts.append(("stack top", "stacked", Box((bx, by, bh + th / 2), (tw, tw, th), yaw2)))
    # Two cylinders and a ball in contact.
    r1, r2, r3 = rng.uniform(0.022, 0.032), rng.uniform(0.02, 0.03), rng.uniform(0.022, 0.03)
    h1, h2 = rng.uniform(0.06, 0.1), rng.uniform(0.04, 0.07)
    p1 = np.array(at(-0.12, 0.08))
    d = np.array(at(1.0, 0.0)) - np.array(at(0.0, 0.0))
    p2 = p1 + d * (r1 + r2)
    perp = np.array([-d[1], d[0]])
    p3 = p1 + perp * (r1 + r3)
    parts.append(("can", "contact", cylinder(*p1, r1, h1)))
    parts.append(("cylinder", "contact", cylinder(*p2, r2, h2)))
    parts.append(("ball", "contact", sphere(*p3, r3)))
    # A long object lying flat across the view, and an open bowl.
    lx, ly = at(0.1, 0.1)
    parts.append(("long bar", "lying", Box((lx, ly, 0.0125), (rng.uniform(0.14, 0.18), 0.03, 0.025),
                                           rot + rng.uniform(-0.6, 0.6))))
    wx_, wy_ = at(0.0, 0.2)
    parts.append(("bowl", "container", bowl(wx_, wy_, rng.uniform(0.06, 0.075), rng.uniform(0.04, 0.05))))
    return parts


def _robot(rng: np.random.Generator, camera: Camera) -> list[Primitive]:
    """A robot arm entering from the image border: a horizontal link, a wrist and two open fingers."""
    right = camera.R[0]  # the camera's x axis in world coordinates
    side = right[:2] / max(np.linalg.norm(right[:2]), 1e-9) * (1 if rng.random() < 0.5 else -1)
    tip = side * rng.uniform(0.24, 0.28)
    height = rng.uniform(0.16, 0.22)
    length = 0.6
    yaw = math.atan2(side[1], side[0])
    mid = tip + side * length / 2
    link = Box((float(mid[0]), float(mid[1]), height), (length, 0.06, 0.06), yaw)
    grip = GripperSpec(rgb=(230, 0, 230))
    fingers = [
        Box((b.centre[0] + tip[0], b.centre[1] + tip[1], b.centre[2] + height - 0.1), b.size, yaw)
        for b in grip.parts(closed=False)[:3]  # type: ignore[union-attr]
    ]
    wrist = cylinder(float(tip[0]), float(tip[1]), 0.02, 0.1, z0=height - 0.1 + 0.035)
    return [link, wrist, *fingers]


def degrade_depth(depth: np.ndarray, rng: np.random.Generator, blur: int = 1, noise: float = 1.5e-3,
                  step: float = 1e-3) -> np.ndarray:
    """A depth sensor's view of exact depth: a (2 blur + 1)^2 px box blur at 640 px width (gaps between
    touching objects become ramps, edges mix), noise of std `noise` x depth^2, quantised to `step` metres."""
    from scipy.ndimage import uniform_filter

    h, w = depth.shape
    r = max(1, int(round(blur * w / 640)))
    ok = (depth > 0).astype(np.float64)
    num = uniform_filter(np.where(depth > 0, depth, 0.0).astype(np.float64), 2 * r + 1, mode="nearest")
    den = uniform_filter(ok, 2 * r + 1, mode="nearest")
    out = np.where(depth > 0, num / np.maximum(den, 1e-9), 0.0)
    out = out + rng.normal(0.0, 1.0, out.shape) * noise * out**2
    out = np.round(out / step) * step
    return np.where(depth > 0, out, 0.0).astype(np.float32)


def drop_depth(depth: np.ndarray, exact: np.ndarray, K: np.ndarray, rng: np.random.Generator,
               grazing_deg: float = 78.0, shadow: float = 2.0, speckle: float = 0.003) -> np.ndarray:
    """`depth` with the holes of a structured-light sensor (0 = no depth), judged on the `exact` depth:
    surfaces seen at more than `grazing_deg` incidence (80% of their pixels), the projector's shadow on
    the far side of each occluding edge (`shadow` px at 640 px width, right of anything 3% nearer: the
    projector sits to the camera's left), and random speckles (`speckle` of the pixels, in 3x3 blobs)."""
    from scipy.ndimage import binary_dilation

    h, w = exact.shape
    vv, uu = np.mgrid[:h, :w]
    z = exact.astype(np.float64)
    pts = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    n = np.cross(np.gradient(pts, axis=1), np.gradient(pts, axis=0))
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)
    cos = np.abs((n * pts).sum(-1)) / np.maximum(np.linalg.norm(pts, axis=-1), 1e-12)
    drop = (cos < np.cos(np.deg2rad(grazing_deg))) & (rng.random((h, w)) < 0.8)
    nearest_left = np.full((h, w), np.inf)
    for k in range(1, max(1, int(round(shadow * w / 640))) + 1):
        nearest_left[:, k:] = np.minimum(nearest_left[:, k:], np.where(z[:, :-k] > 0, z[:, :-k], np.inf))
    drop |= (z > 0) & (nearest_left < 0.97 * z)
    drop |= binary_dilation(rng.random((h, w)) < speckle / 9)
    return np.where(drop, 0.0, depth).astype(depth.dtype)


def _interior_pixel(mask: np.ndarray) -> tuple[int, int]:
    """The mask pixel farthest from its outline (a natural click)."""
    from scipy.ndimage import distance_transform_edt

    d = distance_transform_edt(mask)
    v, u = np.unravel_index(int(np.argmax(d)), d.shape)
    return int(u), int(v)


def cluttered_scene(
    seed: int, elevation_deg: float, image_size: tuple[int, int] = (720, 1280), sensor: bool = True,
    min_pixels: float = 3e-4, holes: bool = False,
) -> ClutterScene:
    """A cluttered table seen from `elevation_deg` above the horizon, with exact instance ids.

    Objects with fewer visible pixels than `min_pixels` x image area are left out of `objects`. With
    `holes`, the depth also has a structured-light sensor's missing pixels (drop_depth).
    """
    from md3d.data.synthetic.render import SceneRenderer, part_instance_id

    rng = np.random.default_rng([seed, int(round(elevation_deg * 10))])
    h, w = image_size
    el, az = math.radians(elevation_deg), rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(0.8, 0.95)
    look = np.array([0.0, 0.0, 0.0])
    eye = look + dist * np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
    camera = Camera(K=intrinsics(h, w, 62.0), R=look_at(eye, look), eye=eye, height=h, width=w)
    colours = list(rng.permutation(list(OBJECT_COLOURS)))
    objects = _layout(rng)
    parts = [Part("table", "table", Box((0.0, 0.0, -0.02), (2.5, 2.5, 0.04)),
                  TABLE_COLOURS[int(rng.integers(len(TABLE_COLOURS)))])]
    parts += [Part(name, "object", prim, OBJECT_COLOURS[colours[i % len(colours)]])
              for i, (name, _, prim) in enumerate(objects)]
    first_robot = len(parts)
    parts += [Part("robot", "obstacle", prim, (230, 0, 230)) for prim in _robot(rng, camera)]
    scene = Scene(parts=tuple(parts), object_index=1, target_index=2, place_xyz=(0.0, 0.0, 0.0),
                  gripper_start=(0.0, 0.0, 0.3), camera=camera, gripper=GripperSpec(rgb=(230, 0, 230)),
                  light_dir=tuple(np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87])),
                  table_texture=0.06, seed=seed)
    frame = SceneRenderer(scene).render(None, False, None)
    truths = []
    for i, (name, layout, prim) in enumerate(objects):
        iid = part_instance_id(i + 1)
        mask = frame.instance == iid
        if mask.sum() < min_pixels * h * w:
            continue
        truths.append(ObjectTruth(name, iid, camera.world_to_cam(np.asarray(prim.centre, dtype=np.float64)),
                                  layout, _interior_pixel(mask), int(mask.sum())))
    table = (frame.instance == part_instance_id(0))
    depth = degrade_depth(frame.depth, rng) if sensor else frame.depth
    if holes:  # its own generator: the scene and the other degradations stay those of the same seed
        depth = drop_depth(depth, frame.depth, camera.K,
                           np.random.default_rng([seed, int(round(elevation_deg * 10)), 1]))
    return ClutterScene(
        name=f"seed {seed} el {elevation_deg:g}", elevation_deg=float(elevation_deg), rgb=frame.rgb, depth=depth,
        exact_depth=frame.depth, K=camera.K, instance=frame.instance, objects=truths,
        table_click=_interior_pixel(table), robot_ids=tuple(part_instance_id(i) for i in range(first_robot, len(parts))),
        scene=scene,
    )
