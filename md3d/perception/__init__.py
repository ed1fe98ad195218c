"""Scene perception: one image (+ depth or a network) and clicks -> occupancy grid, object, target, gripper.

Typical use (the same keys as `conf/perception.yaml`, which `sample.py` composes)::

    from md3d.perception import perceive, save_scene
    scene = perceive(
        image,                                              # uint8 (H, W, 3) RGB
        scene_cfg={"_target_": "md3d.perception.sources.DepthSource",
                   "depth": "depth.png", "depth_scale": 1000, "intrinsics": [fx, fy, cx, cy]},
        clicks={"object": [u, v], "target": [u, v], "gripper": [u, v]},   # or gripper_xyz=[x, y, z], or
        # gripper=[u, v] on the table below the gripper with gripper_height=0.2 (along the table normal)
        grid_cfg={"shape": [64, 64, 64], "extrude": 4},     # over perception.yaml's grid: (GridConfig)
        segmenter_cfg=None,                                 # None = ConvexitySegmenter
    )
    scene.grid               # md3d.planning OccupancyGrid (extras: object_voxels, unknown, gripper_voxels)
    scene.object_centre, scene.object_radius, scene.grasp_point, scene.place_point, scene.gripper_start
    save_scene(scene, out_dir, image)  # occupancy.npz, scene.ply, mask.png, scene.json, overlay.png, occupancy.png

`scene_cfg`/`segmenter_cfg` are `_target_` configs (conf/scene/*.yaml, conf/segmenter/*.yaml) or ready
objects: a source is any callable image -> PointMap; a segmenter follows `segmenters.Segmenter`.
The camera frame is OpenCV's; points are metres when the source is metric (depth files, synthetic,
metric depth models) and up to scale for VGGT, so the grid's lengths are in voxels.
"""

from md3d.perception.grid_config import GridConfig
from md3d.perception.objects import Clicks
from md3d.perception.plane import Plane
from md3d.perception.pointmap import PointMap, PointMapSource
from md3d.perception.scene import SceneEstimate, perceive, save_scene, scene_summary

__all__ = [
    "Clicks",
    "GridConfig",
    "Plane",
    "PointMap",
    "PointMapSource",
    "SceneEstimate",
    "perceive",
    "save_scene",
    "scene_summary",
]
