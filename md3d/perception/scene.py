"""`perceive`: one image (+ depth or a network) and clicks -> occupancy, object, target and gripper in 3D."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.filtering import filter_pointmap
from md3d.perception.objects import (
    Clicks,
    half_turn_box,
    object_box,
    resting_height,
    round_box,
    surface_point,
)
from md3d.perception.occupancy import (
    GridConfig,
    complete_to_plane,
    extrude,
    occupancy_from_pointmap,
    scene_frame,
    voxelise,
    workspace_frame,
)
from md3d.perception.plane import Plane, support_plane
from md3d.perception.pointmap import PointMap, build
from md3d.utils.atomic import atomic_path, write_text_atomic

if TYPE_CHECKING:
    from md3d.planning import OccupancyGrid

DEFAULT_SEGMENTER = {"_target_": "md3d.perception.segmenters.ConvexitySegmenter"}
# the half turn's depth tolerance where the sensor's noise is unknown or nil (a render): a fraction of the depth
HALF_TURN_FLOOR = 0.003


@dataclass
class SceneEstimate:
    """Everything perception recovers from one view, in the camera frame (metres when the source is metric)."""

    points: np.ndarray  # (H, W, 3)
    confidence: np.ndarray  # (H, W)
    K: np.ndarray  # (3, 3)
    valid: np.ndarray  # (H, W) pixels kept after filtering
    grid: OccupancyGrid
    unknown: np.ndarray  # bool grid, space hidden behind surfaces or out of view
    plane: Plane
    object_mask: np.ndarray  # (H, W) bool
    object_voxels: np.ndarray  # bool grid
    gripper_voxels: np.ndarray  # bool grid: the clicked robot's voxels, removed from `grid.occupied`
    object_centre: np.ndarray
    object_radius: float
    object_sides: np.ndarray
    grasp_point: np.ndarray
    place_point: np.ndarray
    gripper_start: np.ndarray
    clicks: Clicks
    metric: bool = True
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def plane_normal(self) -> np.ndarray:
        """Unit normal of the support plane ("up")."""
        return self.plane.normal

    @property
    def object_height(self) -> float:
        """Object height above the support plane."""
        return float(self.object_sides[2])


@dataclass
class SegmentationFrame:
    """What a segmenter sees of one frame for one object click: the image, point map, the pixels kept after
    filtering, the support plane under the click with the scene's other planes, and the segmenters' scale
    (the voxel of a grid over the scene). The app keeps one to redraw a mask after each prompt."""

    image: np.ndarray
    pointmap: PointMap
    valid: np.ndarray
    plane: Plane
    planes: list[Plane]
    voxel_size: float

    @classmethod
    def of(cls, image: np.ndarray, pm: PointMap, valid: np.ndarray, click: tuple[float, float],
           cfg: GridConfig) -> SegmentationFrame:
        """The frame of `pm` (filtered to `valid`) for an object click; InputError where it has no depth."""
        above = surface_point(pm.points, valid, click, "object")
        plane, planes = support_plane(pm, valid, cfg, above=above, click=click)
        return cls(image, pm, valid, plane, planes, scene_frame(pm, valid, cfg)[1])

    def mask(self, segmenter: Any, click: tuple[float, float], box: tuple[float, float, float, float] | None = None,
             points: Any = None) -> np.ndarray:
        """The segmenter's (H, W) bool mask for the click, its box and prompts (passed only when given)."""
        prompts = {} if not points else {"points": points}
        mask = np.asarray(segmenter(self.image, click, pointmap=self.pointmap, valid=self.valid, plane=self.plane,
                                    voxel_size=self.voxel_size, box=box, planes=self.planes, **prompts), dtype=bool)
        if mask.shape != self.valid.shape:
            raise PerceptionError(f"segmenter returned a {mask.shape} mask for a {self.valid.shape} image")
        return mask


def segmentation_frame(image: np.ndarray, scene_cfg: Any, click: tuple[float, float],
                       grid_cfg: GridConfig | Mapping[str, Any] | None = None) -> SegmentationFrame:
    """The SegmentationFrame of `image` for an object click, as perceive builds it (same source, filter and
    plane), for redrawing the mask after each further prompt without the rest of perception."""
    image = _as_image(image)
    cfg = GridConfig.from_any(grid_cfg)
    pm: PointMap = build(scene_cfg, "scene")(image)
    pm.check_image(image)
    return SegmentationFrame.of(image, pm, filter_pointmap(pm, cfg.edge_threshold, cfg.min_confidence), click, cfg)


def perceive(
    image: np.ndarray,
    scene_cfg: Any,
    clicks: Clicks | Mapping[str, Any],
    grid_cfg: GridConfig | Mapping[str, Any] | None = None,
    segmenter_cfg: Any = None,
) -> SceneEstimate:
    """Reconstruct the scene of `image`: point map (from `scene_cfg`), occupancy, support plane, object mask and
    3D object/target/grasp/gripper points.

    `scene_cfg` and `segmenter_cfg` are `_target_` configs (conf/scene, conf/segmenter) or ready objects;
    `clicks` holds object, target, gripper (or gripper_xyz), optional grasp and box, in pixels.
    """
    from md3d.planning import OccupancyGrid

    image = _as_image(image)
    clicks = Clicks.from_any(clicks, image.shape)
    cfg = GridConfig.from_any(grid_cfg)
    t: dict[str, float] = {}

    t0 = time.perf_counter()
    pm: PointMap = build(scene_cfg, "scene")(image)
    pm.check_image(image)
    t["pointmap"] = time.perf_counter() - t0

    valid = filter_pointmap(pm, cfg.edge_threshold, cfg.min_confidence)
    object_pt = surface_point(pm.points, valid, clicks.object, "object")
    target_pt = surface_point(pm.points, valid, clicks.target, "target")
    gripper_pt = None if clicks.gripper is None else surface_point(pm.points, valid, clicks.gripper, "gripper")
    t0 = time.perf_counter()
    seen = SegmentationFrame.of(image, pm, valid, clicks.object, cfg)
    plane, planes = seen.plane, seen.planes
    t["plane"] = time.perf_counter() - t0

    if clicks.gripper_xyz is not None:
        gripper = np.asarray(clicks.gripper_xyz, dtype=np.float64)
    elif clicks.gripper_height is not None:  # a click on the table below the gripper, raised along "up"
        gripper = gripper_pt + clicks.gripper_height * plane.normal  # type: ignore[operator]
    else:
        gripper = gripper_pt  # type: ignore[assignment]
    fixed = [object_pt, target_pt, gripper] + ([] if clicks.grasp is None else
                                                [surface_point(pm.points, valid, clicks.grasp, "grasp")])
    workspace = cfg.bounds is None and cfg.fit == "workspace"
    vs0 = seen.voxel_size

    t0 = time.perf_counter()
    segmenter = build(segmenter_cfg if segmenter_cfg is not None else DEFAULT_SEGMENTER, "segmenter")
    mask = seen.mask(segmenter, clicks.object, clicks.box, clicks.object_points)
    on_object = _one_body(_object_pixels(pm, valid, mask, plane, cfg.plane_band), valid, pm.points, clicks.object,
                          3 * cfg.edge_threshold if cfg.edge_threshold else 0.09)
    if on_object.sum() < 3:
        raise PerceptionError(
            f"object: the click ({clicks.object[0]:g}, {clicks.object[1]:g}) segments nothing standing on the table"
        )
    t["segment"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    obj_pts = pm.points[on_object].astype(np.float64)
    bottom = resting_height(obj_pts, _surroundings(pm, valid, mask, plane, cfg.plane_band), plane,
                            cfg.plane_band * float(np.median(obj_pts[:, 2])))
    box = object_box(obj_pts, plane, bottom=bottom)
    rounded = round_box(pm.points[on_object & valid], plane, bottom, plane.noise) if cfg.round_fit else None
    if rounded is not None:  # a ball or a can: its visible surface fixes the whole, however much of it is hidden
        box = rounded
    spanned = box  # the grid spans the box of what is seen
    if rounded is None and cfg.half_turn:  # a box, a bottle: its hidden back is its front turned about the vertical
        z = float(np.median(obj_pts[:, 2]))
        box = half_turn_box(box, obj_pts, plane, np.where(valid, pm.points[..., 2], 0.0), pm.K,
                            max(3 * plane.noise * z**2, HALF_TURN_FLOOR * z))
    rest = Plane(plane.normal, plane.offset - bottom)  # the object is solid down to what it stands on
    t["completion"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if workspace:
        frame = workspace_frame(np.concatenate([np.stack(fixed), spanned.corners()]), plane, box.radius, cfg)
    else:
        frame = scene_frame(pm, valid, cfg)
    occ = occupancy_from_pointmap(pm, valid, cfg, frame, plane)
    origin, vs = occ.origin, occ.voxel_size
    # The object is solid down to the table (amodal completion), not just its visible skin.
    object_voxels = complete_to_plane(obj_pts, rest, origin, vs, cfg.shape) | voxelise(obj_pts, origin, vs, cfg.shape)
    occupied = occ.occupied | object_voxels
    unknown = occ.unknown & ~object_voxels
    t["occupancy"] = time.perf_counter() - t0

    place = target_pt + plane.normal * box.height / 2
    grasp = box.centre if clicks.grasp is None else fixed[3]

    gripper_voxels = np.zeros_like(occupied)
    if cfg.clear_gripper and clicks.gripper is not None and clicks.gripper_height is None:
        # The robot seen in the image moves with the trajectory: it is not an obstacle to its own path.
        try:
            gmask = segmenter(image, clicks.gripper, pointmap=pm, valid=valid, plane=plane, voxel_size=vs0,
                              planes=planes)
        except PerceptionError:
            gmask = None  # e.g. a gripper touching the table; keep the grid as observed
        if gmask is not None:
            gpts = pm.points[np.asarray(gmask, dtype=bool) & valid & ~mask]
            gripper_voxels = extrude(voxelise(gpts, origin, vs, cfg.shape), origin, vs, cfg.extrude)
            gripper_voxels &= occupied & ~object_voxels
            occupied = occupied & ~gripper_voxels

    return SceneEstimate(
        points=pm.points,
        confidence=pm.confidence,
        K=pm.K,
        valid=valid,
        grid=OccupancyGrid(
            occupied, origin, vs,
            extras={"object_voxels": object_voxels, "unknown": unknown, "gripper_voxels": gripper_voxels},
        ),
        unknown=unknown,
        plane=plane,
        object_mask=mask,
        object_voxels=object_voxels,
        gripper_voxels=gripper_voxels,
        object_centre=box.centre,
        object_radius=box.radius,
        object_sides=box.sides,
        grasp_point=grasp,
        place_point=place,
        gripper_start=gripper,
        clicks=clicks,
        metric=pm.metric,
        timings=t,
    )


def _object_pixels(pm: PointMap, valid: np.ndarray, mask: np.ndarray, plane: Plane, band: float) -> np.ndarray:
    """The mask's measured pixels above the table, minus flying-pixel edges below the object's top beyond one
    pixel ring (a sensor's ramp across the silhouette would stretch the footprint); all of them when that
    leaves under half (an object seen at grazing angles)."""
    from scipy.ndimage import binary_dilation

    from md3d.perception.surface import pixel_step

    height = plane.distance(pm.points)
    raised = mask & pm.valid & (height > band * pm.points[..., 2] / 2)
    inner = raised & valid
    if inner.sum() < 0.5 * raised.sum():
        return raised
    ring = binary_dilation(inner, iterations=pixel_step(mask.shape[1], 1.0))
    # a top face seen at a grazing angle is all "flying" at low resolution, but stays at the top's height
    top = height >= float(np.percentile(height[inner], 90)) - band * pm.points[..., 2]
    return inner | (raised & (ring | top))


def _one_body(pixels: np.ndarray, valid: np.ndarray, points: np.ndarray, click: tuple[float, float], gap: float,
              n: int = 2000) -> np.ndarray:
    """`pixels` minus the pieces (8-connected through `valid` pixels, not flying ones) that stand apart from
    the clicked piece's body in 3D by more than `gap` x depth, and the flying pixels next to them: a mask
    that leaked across a smeared occluding edge onto a surface behind (whose points would stretch the
    footprint); pieces parted by a thin occluder in front stay."""
    from scipy.ndimage import binary_dilation, label
    from scipy.spatial import cKDTree

    parts, k = label(pixels & valid, structure=np.ones((3, 3), dtype=bool))
    if k < 2:
        return pixels
    sizes = np.bincount(parts.reshape(-1), minlength=k + 1)
    sizes[0] = 0
    vv, uu = np.nonzero(parts)
    near = np.hypot(uu - click[0], vv - click[1]) <= 2
    main = int(parts[vv[near], uu[near]][0]) if near.any() else int(np.argmax(sizes))
    body = points[parts == main].astype(np.float64)
    tree = cKDTree(body[:: max(1, len(body) // n)])
    z = float(np.median(body[:, 2]))
    keep = parts == main
    for i in range(1, k + 1):
        if i != main and sizes[i]:
            piece = points[parts == i].astype(np.float64)
            if float(tree.query(piece[:: max(1, len(piece) // n)])[0].min()) <= gap * z:
                keep |= parts == i
    if keep.sum() == (parts > 0).sum():
        return pixels
    return keep | (pixels & ~valid & binary_dilation(keep))


def _surroundings(pm: PointMap, valid: np.ndarray, mask: np.ndarray, plane: Plane, band: float) -> np.ndarray:
    """Upward-facing points above the table outside the object's mask (the tops of other objects), in the
    image box around it (twice its size)."""
    from md3d.perception.surface import NORMAL_SMOOTH, NORMAL_STEP, array_key, pixel_step, surface_normals

    vv, uu = np.nonzero(mask)
    h, w = mask.shape
    dv, du = int(vv.max() - vv.min()) // 2 + 2, int(uu.max() - uu.min()) // 2 + 2
    sl = (slice(max(vv.min() - dv, 0), min(vv.max() + dv + 1, h)), slice(max(uu.min() - du, 0), min(uu.max() + du + 1, w)))
    normals = surface_normals(pm.points, valid, pixel_step(w, NORMAL_STEP), pixel_step(w, NORMAL_SMOOTH),
                              key=array_key(pm.points, pm.confidence, valid))[sl]
    pts = pm.points[sl].astype(np.float64)
    keep = valid[sl] & ~mask[sl] & (plane.distance(pts) > band * pts[..., 2]) & (normals @ plane.normal > 0.85)
    return pts[keep]


def _as_image(image: np.ndarray) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise InputError(f"image: expected uint8 (H, W, 3) RGB, got {arr.dtype} {arr.shape}")
    return arr


def scene_summary(scene: SceneEstimate) -> dict[str, Any]:
    """The scene.json content: 3D points in camera coordinates (metres if metric) plus grid and camera."""

    def vec(a: np.ndarray) -> list[float]:
        return [float(x) for x in np.asarray(a).reshape(-1)]

    h, w = scene.valid.shape
    return {
        "object_centre": vec(scene.object_centre),
        "object_radius": float(scene.object_radius),
        "object_sides": vec(scene.object_sides),
        "grasp_point": vec(scene.grasp_point),
        "place_point": vec(scene.place_point),
        "gripper_start": vec(scene.gripper_start),
        "plane_normal": vec(scene.plane.normal),
        "plane_offset": float(scene.plane.offset),
        "grid_origin": vec(scene.grid.origin),
        "voxel_size": float(scene.grid.voxel_size),
        "grid_shape": [int(s) for s in scene.grid.occupied.shape],
        "K": [vec(row) for row in scene.K],
        "image_size": [int(w), int(h)],
        "metric": bool(scene.metric),
        "clicks": scene.clicks.as_dict(),
        "timings": {k: round(float(v), 6) for k, v in scene.timings.items()},
    }


def save_scene(scene: SceneEstimate, out_dir: str | os.PathLike, image: np.ndarray) -> dict[str, Path]:
    """Write occupancy.npz, scene.ply, mask.png, scene.json, overlay.png and occupancy.png into `out_dir`.

    Each file is written atomically; returns the paths by name.
    """
    import open3d as o3d

    from md3d.io import write_image
    from md3d.viz.occupancy import render_overlay

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        name: out / name
        for name in ("occupancy.npz", "scene.ply", "mask.png", "scene.json", "overlay.png", "occupancy.png")
    }
    scene.grid.save(paths["occupancy.npz"])  # extras: object_voxels, unknown
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene.points[scene.valid].astype(np.float64)))
    pcd.colors = o3d.utility.Vector3dVector(np.asarray(image)[scene.valid].astype(np.float64) / 255.0)
    with atomic_path(paths["scene.ply"]) as tmp:
        if not o3d.io.write_point_cloud(str(tmp), pcd):
            raise PerceptionError(f"cannot write {paths['scene.ply']}")
    write_image(paths["mask.png"], (scene.object_mask * 255).astype(np.uint8))
    write_text_atomic(paths["scene.json"], json.dumps(scene_summary(scene), indent=2) + "\n")
    write_image(paths["overlay.png"], render_overlay(image, scene.object_mask, scene.clicks))
    write_image(paths["occupancy.png"], render_scene_occupancy(scene))
    return paths


def render_scene_occupancy(scene: SceneEstimate) -> np.ndarray:
    """`md3d.viz.occupancy.render_occupancy` of a scene's grid (markers: object centre, place, gripper start)."""
    from md3d.viz.occupancy import render_occupancy
    from md3d.viz.table import scene_table_frame

    grid = scene.grid
    markers = {"object centre": scene.object_centre, "place": scene.place_point, "gripper start": scene.gripper_start}
    return render_occupancy(
        grid.occupied, grid.origin, grid.voxel_size, scene.object_voxels, scene.unknown, markers, up=scene.plane.normal,
        frame=scene_table_frame(scene),
    )
