"""Procedural tabletop scenes: primitives with exact inside tests, cameras around Bridge's prior, sampling."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from md3d.errors import InputError

# Named colours (uint8 RGB). The gripper has its own palette so colour trackers never confuse it with objects.
OBJECT_COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (200, 30, 30),
    "green": (40, 160, 60),
    "blue": (40, 70, 200),
    "yellow": (230, 200, 40),
    "orange": (240, 120, 20),
    "purple": (120, 50, 160),
    "white": (235, 235, 230),
    "cyan": (40, 190, 200),
    "pink": (240, 140, 170),
    "black": (35, 35, 40),
}
GRIPPER_COLOURS: tuple[tuple[int, int, int], ...] = ((230, 0, 230), (255, 60, 200), (200, 0, 255))
TABLE_COLOURS: tuple[tuple[int, int, int], ...] = ((170, 130, 90), (150, 115, 80), (190, 170, 140), (120, 120, 125))
WALL_COLOURS: tuple[tuple[int, int, int], ...] = ((210, 210, 200), (190, 200, 210), (220, 205, 180))
OBSTACLE_COLOURS: tuple[tuple[int, int, int], ...] = ((140, 140, 140), (110, 100, 95), (170, 170, 160))

# Bridge's primary camera (Logitech C920, SimplerEnv calibration): fx = 623.588 px at 640 px width.
BRIDGE_HFOV_DEG = math.degrees(2 * math.atan(320.0 / 623.588))


@dataclass(frozen=True)
class Box:
    """An axis-aligned-in-z box: centre (world, metres), full size (3,), yaw about world z."""

    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-frame AABB (lo, hi)."""
        c, s, y = np.asarray(self.centre), np.asarray(self.size) / 2, self.yaw
        ex = abs(math.cos(y)) * s[0] + abs(math.sin(y)) * s[1]
        ey = abs(math.sin(y)) * s[0] + abs(math.cos(y)) * s[1]
        e = np.array([ex, ey, s[2]])
        return c - e, c + e

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Inside test for world points (N, 3)."""
        d = p - np.asarray(self.centre)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        lx, ly = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        h = np.asarray(self.size) / 2
        return (np.abs(lx) <= h[0]) & (np.abs(ly) <= h[1]) & (np.abs(d[:, 2]) <= h[2])

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """World-frame triangle mesh (vertices (8, 3), triangles (12, 3))."""
        h = np.asarray(self.size) / 2
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * h
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        verts = corners @ rot.T + np.asarray(self.centre)
        tris = np.array(
            [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
             [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
        )
        return verts, tris

    def extent_along(self, axis: np.ndarray) -> float:
        """Full width of the box along a horizontal unit axis."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ux, uy = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        return float(abs(axis @ ux) * self.size[0] + abs(axis @ uy) * self.size[1])


@dataclass(frozen=True)
class Lathe:
    """A solid of revolution about a vertical axis: base point (world) and a closed (r, z) profile polygon."""

    base: tuple[float, float, float]
    profile: tuple[tuple[float, float], ...]
    segments: int = 32

    @property
    def radius(self) -> float:
        """Largest radius of the profile."""
        return max(r for r, _ in self.profile)

    @property
    def height(self) -> float:
        """Height of the profile above its base."""
        return max(z for _, z in self.profile) - min(z for _, z in self.profile)

    @property
    def centre(self) -> tuple[float, float, float]:
        """Centre of the bounding box."""
        zs = [z for _, z in self.profile]
        return (self.base[0], self.base[1], self.base[2] + (min(zs) + max(zs)) / 2)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """World-frame AABB (lo, hi)."""
        zs = [z for _, z in self.profile]
        b, r = np.asarray(self.base), self.radius
        return b + [-r, -r, min(zs)], b + [r, r, max(zs)]

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Inside test for world points (N, 3): point-in-polygon of (r, z) against the profile."""
        d = p - np.asarray(self.base)
        r, z = np.hypot(d[:, 0], d[:, 1]), d[:, 2]
        poly = np.asarray(self.profile)
        inside = np.zeros(len(p), bool)
        for (r0, z0), (r1, z1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
            crosses = (z0 > z) != (z1 > z)
            with np.errstate(divide="ignore", invalid="ignore"):
                r_at = r0 + (z - z0) * (r1 - r0) / (z1 - z0)
            inside ^= crosses & (r < r_at)
        return inside

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """World-frame triangle mesh of the profile revolved in `segments` steps."""
        poly = np.asarray(self.profile, float)
        n, s = len(poly), self.segments
        ang = np.linspace(0, 2 * np.pi, s, endpoint=False)
        verts = np.zeros((n, s, 3))
        verts[..., 0] = poly[:, :1] * np.cos(ang)
        verts[..., 1] = poly[:, :1] * np.sin(ang)
        verts[..., 2] = poly[:, 1:]
        idx = np.arange(n * s).reshape(n, s)
        i0, i1 = idx, np.roll(idx, -1, axis=0)
        j0, j1 = i0, np.roll(i0, -1, axis=1)
        k0, k1 = i1, np.roll(i1, -1, axis=1)
        tris = np.concatenate([np.stack([j0, k0, k1], -1), np.stack([j0, k1, j1], -1)]).reshape(-1, 3)
        return verts.reshape(-1, 3) + np.asarray(self.base), tris

    def extent_along(self, axis: np.ndarray) -> float:
        """Full width along a horizontal axis (the diameter)."""
        return 2.0 * self.radius


Primitive = Box | Lathe


def cylinder(x: float, y: float, radius: float, height: float, z0: float = 0.0) -> Lathe:
    """A solid cylinder standing on height z0."""
    return Lathe((x, y, z0), ((0.0, 0.0), (radius, 0.0), (radius, height), (0.0, height)))


def sphere(x: float, y: float, radius: float, z0: float = 0.0, rings: int = 12) -> Lathe:
    """A sphere resting on height z0."""
    a = np.linspace(-np.pi / 2, np.pi / 2, rings + 1)
    prof = tuple((float(radius * np.cos(t)) if 0 < i < rings else 0.0, float(radius * (1 + np.sin(t))))
                 for i, t in enumerate(a))
    return Lathe((x, y, z0), prof)


def bowl(x: float, y: float, radius: float, height: float, wall: float = 0.008) -> Lathe:
    """An open bowl: flared wall, flat bottom of thickness `wall`; the rim is an obstacle for carrying."""
    rb = 0.7 * radius
    return Lathe(
        (x, y, 0.0),
        ((0.0, 0.0), (rb, 0.0), (radius, height), (radius - wall, height),
         (rb - wall, wall), (0.0, wall)),
    )


def plate(x: float, y: float, radius: float, height: float = 0.012) -> Lathe:
    """A flat plate with a small lip."""
    return Lathe(
        (x, y, 0.0),
        ((0.0, 0.0), (0.8 * radius, 0.0), (radius, height), (radius - 0.006, height),
         (0.8 * radius, height * 0.5), (0.0, height * 0.5)),
    )


@dataclass(frozen=True)
class Part:
    """A named, coloured primitive placed in the scene."""

    name: str
    kind: str  # "object", "target", "obstacle", "table", "wall"
    shape: Primitive
    rgb: tuple[int, int, int]


@dataclass(frozen=True)
class Camera:
    """Pinhole camera: intrinsics K at (height, width) and world-to-camera rotation R and eye (world)."""

    K: np.ndarray
    R: np.ndarray
    eye: np.ndarray
    height: int
    width: int

    def world_to_cam(self, p: np.ndarray) -> np.ndarray:
        """Map world points (..., 3) to the OpenCV camera frame."""
        return (np.asarray(p, float) - self.eye) @ self.R.T

    def cam_to_world(self, p: np.ndarray) -> np.ndarray:
        """Map camera-frame points (..., 3) to the world frame."""
        return np.asarray(p, float) @ self.R + self.eye

    def world_dir_to_cam(self, d: np.ndarray) -> np.ndarray:
        """Rotate world directions into the camera frame."""
        return np.asarray(d, float) @ self.R.T


def look_at(eye: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """World-to-camera rotation (rows x right, y down, z forward) for a camera at eye looking at target."""
    f = np.asarray(target, float) - np.asarray(eye, float)
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    c, s = math.cos(roll), math.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    return np.stack([x, y, f])


def intrinsics(height: int, width: int, hfov_deg: float, dcx: float = 0.0, dcy: float = 0.0) -> np.ndarray:
    """Square-pixel intrinsics for an image of (height, width) and a horizontal field of view."""
    fx = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[fx, 0, (width - 1) / 2 + dcx], [0, fx, (height - 1) / 2 + dcy], [0, 0, 1]], float)


@dataclass(frozen=True)
class GripperSpec:
    """Gripper geometry (metres): two fingers along world x, palm, and a wrist link going up."""

    rgb: tuple[int, int, int]
    finger_length: float = 0.05
    finger_width: float = 0.018
    finger_thickness: float = 0.012
    open_gap: float = 0.09
    closed_gap: float = 0.04
    palm_height: float = 0.02
    wrist_radius: float = 0.018
    wrist_length: float = 0.12

    def parts(self, closed: bool) -> list[Primitive]:
        """Primitives of the gripper with its finger midpoint at the world origin."""
        gap = self.closed_gap if closed else self.open_gap
        half_l = self.finger_length / 2
        fx = gap / 2 + self.finger_thickness / 2
        fingers = [Box((sx * fx, 0.0, 0.0), (self.finger_thickness, self.finger_width, self.finger_length))
                   for sx in (-1.0, 1.0)]
        span = self.open_gap + 2 * self.finger_thickness + 0.01
        palm = Box((0.0, 0.0, half_l + self.palm_height / 2), (span, self.finger_width * 1.6, self.palm_height))
        wrist = cylinder(0.0, 0.0, self.wrist_radius, self.wrist_length, z0=half_l + self.palm_height)
        return [*fingers, palm, wrist]


@dataclass(frozen=True)
class Scene:
    """A tabletop scene: static parts, the object to move (index into parts), target, camera, gripper, light."""

    parts: tuple[Part, ...]
    object_index: int
    target_index: int
    place_xyz: tuple[float, float, float]  # world position of the object centre once placed
    gripper_start: tuple[float, float, float]  # world finger midpoint
    camera: Camera
    gripper: GripperSpec
    light_dir: tuple[float, float, float]  # world direction towards the light
    table_texture: float = 0.06
    seed: int = 0
    obstacle: str = "none"

    @property
    def object(self) -> Part:
        """The part to pick."""
        return self.parts[self.object_index]

    @property
    def target(self) -> Part:
        """The part to place onto/into."""
        return self.parts[self.target_index]

    def with_camera(self, camera: Camera) -> Scene:
        """The same scene seen from another camera."""
        return replace(self, camera=camera)


@dataclass
class SceneConfig:
    """Ranges the scene sampler draws from (metres, degrees)."""

    image_size: tuple[int, int] = (128, 128)
    min_objects: int = 2
    max_objects: int = 6
    obstacle_prob: float = 0.6
    obstacles: tuple[str, ...] = ("wall", "sink_edge")
    targets: tuple[str, ...] = ("bowl", "plate", "towel")
    camera_distance: tuple[float, float] = (0.5, 0.62)
    camera_elevation_deg: tuple[float, float] = (40.0, 58.0)
    camera_azimuth_deg: tuple[float, float] = (-15.0, 15.0)
    camera_roll_deg: tuple[float, float] = (-2.0, 2.0)
    hfov_deg: tuple[float, float] = (BRIDGE_HFOV_DEG - 4.0, BRIDGE_HFOV_DEG + 4.0)
    principal_jitter: float = 0.01  # fraction of the image size
    table_texture: float = 0.06
    gripper_kw: dict = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict | None) -> SceneConfig:
        """Build from a plain dict (Hydra), rejecting unknown keys."""
        d = dict(d or {})
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InputError(f"scene config: unknown keys {sorted(unknown)}")
        if "image_size" in d:
            d["image_size"] = image_size_pair(d["image_size"])
        for k in ("obstacles", "targets", "camera_distance", "camera_elevation_deg", "camera_azimuth_deg",
                  "camera_roll_deg", "hfov_deg"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


def image_size_pair(size: int | tuple[int, int] | list[int]) -> tuple[int, int]:
    """Normalise an image size given as an int or (height, width), checking 16..1024 px."""
    h, w = (int(size), int(size)) if np.isscalar(size) else (int(size[0]), int(size[1]))
    if not (16 <= h <= 1024 and 16 <= w <= 1024):
        raise InputError(f"image_size: expected 16..1024 px per side, got {(h, w)}")
    return h, w


def sample_camera(rng: np.random.Generator, cfg: SceneConfig, look: np.ndarray) -> Camera:
    """A camera looking down at `look` from Bridge's over-the-shoulder range of poses and fields of view."""
    h, w = cfg.image_size
    dist = rng.uniform(*cfg.camera_distance)
    el = math.radians(rng.uniform(*cfg.camera_elevation_deg))
    az = math.radians(rng.uniform(*cfg.camera_azimuth_deg))
    eye = look + dist * np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
    R = look_at(eye, look, math.radians(rng.uniform(*cfg.camera_roll_deg)))
    j = cfg.principal_jitter
    K = intrinsics(h, w, rng.uniform(*cfg.hfov_deg), rng.uniform(-j, j) * w, rng.uniform(-j, j) * h)
    return Camera(K=K, R=R, eye=eye, height=h, width=w)


def in_view(camera: Camera, pts_world: np.ndarray, margin: float = 0.06) -> bool:
    """Whether all world points project inside the image with a margin (fraction of the size)."""
    pc = camera.world_to_cam(pts_world)
    if np.any(pc[:, 2] <= 0.05):
        return False
    u = camera.K[0, 0] * pc[:, 0] / pc[:, 2] + camera.K[0, 2]
    v = camera.K[1, 1] * pc[:, 1] / pc[:, 2] + camera.K[1, 2]
    mu, mv = margin * camera.width, margin * camera.height
    return bool(np.all((u >= mu) & (u <= camera.width - 1 - mu) & (v >= mv) & (v <= camera.height - 1 - mv)))


def _corners(shape: Primitive) -> np.ndarray:
    lo, hi = shape.bounds()
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _sample_object(rng: np.random.Generator, x: float, y: float) -> tuple[Primitive, str]:
    kind = rng.choice(["box", "cylinder", "sphere"], p=[0.45, 0.35, 0.2])
    if kind == "box":
        a = rng.uniform(0.03, 0.055)
        if rng.random() < 0.5:
            size, noun = (a, a, a), "cube"
        else:
            size, noun = (a, rng.uniform(0.03, 0.06), rng.uniform(0.03, 0.07)), "block"
        return Box((x, y, size[2] / 2), size, float(rng.uniform(-0.4, 0.4))), noun
    if kind == "cylinder":
        r, hgt = rng.uniform(0.015, 0.028), rng.uniform(0.04, 0.09)
        return cylinder(x, y, r, hgt), "can" if hgt > 0.07 else "cylinder"
    return sphere(x, y, rng.uniform(0.018, 0.03)), "ball"


def _footprint(shape: Primitive) -> float:
    lo, hi = shape.bounds()
    return 0.5 * float(np.hypot(hi[0] - lo[0], hi[1] - lo[1]))


def sample_scene(rng: np.random.Generator, cfg: SceneConfig | None = None, seed: int = 0,
                 max_tries: int = 200) -> Scene:
    """Draw a random scene: object, target, optional obstacle between them, distractors, camera, gripper."""
    cfg = cfg or SceneConfig()
    look = np.array([0.0, 0.05, 0.0])
    for _ in range(max_tries):
        camera = sample_camera(rng, cfg, look)
        colour_names = list(rng.permutation(list(OBJECT_COLOURS)))
        table_rgb = TABLE_COLOURS[rng.integers(len(TABLE_COLOURS))]
        parts: list[Part] = [
            Part("table", "table", Box((0.0, 0.3, -0.02), (2.0, 2.0, 0.04)), table_rgb),
            Part("back wall", "wall", Box((0.0, 0.42, 0.3), (2.0, 0.04, 0.6)),
                 WALL_COLOURS[rng.integers(len(WALL_COLOURS))]),
        ]
        # The object and the target sit on opposite sides of the workspace so something can stand between.
        ang = rng.uniform(-0.5, 0.5) + (0 if rng.random() < 0.5 else np.pi)
        sep = rng.uniform(0.18, 0.28)
        mid = look[:2] + rng.uniform(-0.04, 0.04, 2)
        d = np.array([math.cos(ang), math.sin(ang)])
        o_xy, t_xy = mid - d * sep / 2, mid + d * sep / 2
        obj_shape, noun = _sample_object(rng, *o_xy)
        obj_col = colour_names.pop()
        target_kind = str(rng.choice(list(cfg.targets)))
        tgt_col = colour_names.pop()
        if target_kind == "bowl":
            tr = rng.uniform(max(0.055, _footprint(obj_shape) + 0.02), 0.08)
            tgt_shape: Primitive = bowl(*t_xy, tr, rng.uniform(0.035, 0.05))
            support_z = 0.008
        elif target_kind == "plate":
            tr = rng.uniform(max(0.055, _footprint(obj_shape) + 0.015), 0.08)
            tgt_shape = plate(*t_xy, tr)
            support_z = 0.006
        else:
            side = rng.uniform(0.11, 0.15)
            tgt_shape = Box((t_xy[0], t_xy[1], 0.003), (side, side, 0.006), float(rng.uniform(-0.3, 0.3)))
            support_z = 0.006
        obj_lo, obj_hi = obj_shape.bounds()
        half_h = (obj_hi[2] - obj_lo[2]) / 2
        place = (float(t_xy[0]), float(t_xy[1]), float(support_z + half_h + 0.004))
        obj_part = Part(f"{obj_col} {noun}", "object", obj_shape, OBJECT_COLOURS[obj_col])
        tgt_part = Part(f"{tgt_col} {target_kind}", "target", tgt_shape, OBJECT_COLOURS[tgt_col])
        parts += [obj_part, tgt_part]
        obstacle = "none"
        if cfg.obstacles and rng.random() < cfg.obstacle_prob:
            obstacle = str(rng.choice(list(cfg.obstacles)))
            yaw = float(ang + np.pi / 2)
            col = OBSTACLE_COLOURS[rng.integers(len(OBSTACLE_COLOURS))]
            if obstacle == "wall":
                size = (rng.uniform(0.12, 0.2), rng.uniform(0.012, 0.02), rng.uniform(0.06, 0.11))
            else:  # a sink edge: a long low ridge across the whole path
                size = (rng.uniform(0.3, 0.45), rng.uniform(0.03, 0.05), rng.uniform(0.025, 0.045))
            parts.append(Part(obstacle.replace("_", " "), "obstacle",
                              Box((float(mid[0]), float(mid[1]), size[2] / 2), size, yaw), col))
        n_objects = int(rng.integers(cfg.min_objects, cfg.max_objects + 1))
        placed = [(o_xy, _footprint(obj_shape)), (t_xy, _footprint(tgt_shape))]
        if obstacle != "none":
            placed.append((mid, _footprint(parts[-1].shape)))
        for _k in range(n_objects - 1):
            for _attempt in range(30):
                xy = look[:2] + rng.uniform([-0.22, -0.14], [0.22, 0.2])
                shape, noun_d = _sample_object(rng, *xy)
                fp = _footprint(shape)
                if all(np.linalg.norm(xy - c) > fp + r + 0.02 for c, r in placed) and in_view(
                        camera, _corners(shape), 0.02):
                    col = colour_names.pop()
                    parts.append(Part(f"{col} {noun_d}", "object", shape, OBJECT_COLOURS[col]))
                    placed.append((xy, fp))
                    break
        start_xy = look[:2] + rng.uniform([-0.1, 0.02], [0.1, 0.14])
        start = (float(start_xy[0]), float(start_xy[1]), float(rng.uniform(0.15, 0.21)))
        gripper = GripperSpec(rgb=GRIPPER_COLOURS[rng.integers(len(GRIPPER_COLOURS))],
                              closed_gap=obj_shape.extent_along(np.array([1.0, 0.0, 0.0])), **cfg.gripper_kw)
        key_pts = np.concatenate([_corners(obj_shape), _corners(tgt_shape), [start, place]])
        if not in_view(camera, key_pts):
            continue
        el = rng.uniform(0.9, 1.3)
        az = rng.uniform(-0.8, 0.8)
        light = (math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el) * 0.5, math.sin(el))
        light = tuple(float(v) for v in np.asarray(light) / np.linalg.norm(light))
        return Scene(parts=tuple(parts), object_index=2, target_index=3, place_xyz=place, gripper_start=start,
                     camera=camera, gripper=gripper, light_dir=light, table_texture=cfg.table_texture,
                     seed=seed, obstacle=obstacle)
    raise InputError(f"scene sampler: no valid scene in {max_tries} tries; widen the camera or workspace ranges")
