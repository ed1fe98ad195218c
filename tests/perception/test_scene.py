"""perceive + save_scene end to end: a ray-cast box on a table with known geometry, and the real TUM desk."""

import json

import numpy as np
import pytest

from md3d.errors import InputError, PerceptionError
from md3d.perception import perceive, save_scene
from md3d.perception.plane import Plane, choose_support_plane, fit_planes
from md3d.planning.grid import OccupancyGrid

from .conftest import depth_cfg


@pytest.fixture(scope="module")
def box_estimate(box_scene):
    clicks = {"object": box_scene.object_px, "target": box_scene.target_px, "gripper_xyz": [0.1, -0.3, 0.9]}
    return perceive(box_scene.image, depth_cfg(box_scene.depth, box_scene.K), clicks, {"shape": [48, 48, 48]})


def test_support_plane_normal_points_up_towards_the_camera(box_scene, box_estimate):
    assert box_estimate.plane.normal @ box_scene.up > 0.999
    assert box_estimate.plane.offset == pytest.approx(box_scene.offset, abs=0.01)


def test_choose_support_plane_prefers_the_nearest_plane_below_the_object():
    up = np.array([0.0, -1.0, 0.0])
    floor, desk = Plane(up, 1.5, 900), Plane(up, 0.8, 300)
    wall = Plane(np.array([0.0, 0.0, -1.0]), 3.0, 2000)
    obj = np.array([0.0, 0.6, 2.0])  # 0.2 m above the desk, 0.9 m above the floor
    assert choose_support_plane([wall, floor, desk], above=obj) is desk
    assert choose_support_plane([wall, floor, desk]) is floor  # no reference: the largest up-facing plane


def test_fit_planes_finds_the_table(box_scene):
    from md3d.perception.pointmap import PointMap

    pm = PointMap.from_depth(box_scene.depth, box_scene.K)
    planes = fit_planes(pm.points[pm.valid], distance=0.01)
    assert abs(planes[0].normal @ box_scene.up) > 0.999


def test_object_centre_radius_and_voxels(box_scene, box_estimate):
    s = box_estimate
    vs = s.grid.voxel_size
    assert np.linalg.norm(s.object_centre - box_scene.box_centre) < 1.5 * vs
    assert s.object_height == pytest.approx(box_scene.box_sides[2], abs=vs)
    assert s.object_radius == pytest.approx(box_scene.box_sides.max(), abs=vs)  # the box's largest side
    assert s.object_voxels.any() and not (s.object_voxels & ~s.grid.occupied).any()
    box_px = (box_scene.image == (200, 40, 40)).all(-1)
    assert (s.object_mask & box_px).sum() > 0.6 * box_px.sum()
    assert (s.object_mask & ~box_px).sum() < 0.05 * s.object_mask.sum()
    np.testing.assert_allclose(s.grasp_point, s.object_centre)  # no grasp click: the centre


def test_place_point_is_half_the_object_height_above_the_target_click(box_scene, box_estimate):
    s = box_estimate
    expected = box_scene.target_xyz + box_scene.up * s.object_height / 2
    np.testing.assert_allclose(s.place_point, expected, atol=1e-3)
    np.testing.assert_allclose(s.gripper_start, [0.1, -0.3, 0.9])


def test_gripper_and_grasp_clicks_are_surface_points(box_scene):
    u, v = box_scene.object_px
    clicks = {"object": (u, v), "target": box_scene.target_px, "gripper": (10, 100), "grasp": (u, v - 3)}
    s = perceive(box_scene.image, depth_cfg(box_scene.depth, box_scene.K), clicks, {"shape": [32, 32, 32]})
    np.testing.assert_allclose(s.gripper_start, s.points[100, 10])
    np.testing.assert_allclose(s.grasp_point, s.points[v - 3, u])


def test_save_scene_writes_every_output(tmp_path, box_scene, box_estimate):
    paths = save_scene(box_estimate, tmp_path / "out", box_scene.image)
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == sorted(["occupancy.npz", "scene.ply", "mask.png", "scene.json", "overlay.png", "occupancy.png"])
    with np.load(paths["occupancy.npz"]) as z:
        assert set(z.files) >= {"occupied", "origin", "voxel_size", "object_voxels", "unknown"}
        np.testing.assert_array_equal(z["occupied"], box_estimate.grid.occupied)
    grid = OccupancyGrid.load(paths["occupancy.npz"])
    np.testing.assert_array_equal(grid.extras["object_voxels"], box_estimate.object_voxels)
    meta = json.loads(paths["scene.json"].read_text())
    for key in ("object_centre", "object_radius", "grasp_point", "place_point", "gripper_start", "plane_normal"):
        assert key in meta
    np.testing.assert_allclose(meta["object_centre"], box_estimate.object_centre)
    from md3d.io import read_image

    mask = read_image(paths["mask.png"])[..., 0]
    assert set(np.unique(mask)) <= {0, 255}
    np.testing.assert_array_equal(mask > 0, box_estimate.object_mask)
    assert read_image(paths["overlay.png"]).shape == box_scene.image.shape
    import open3d as o3d

    assert len(o3d.io.read_point_cloud(str(paths["scene.ply"])).points) == int(box_estimate.valid.sum())


# The real TUM desk frame: the yellow foam die on the left of the desk. Hand-checked in the image:
# the die spans about u 124..171, v 197..243 (640x480); the desk top around it is at v ~ 215..250.
DIE_CLICK = (148, 222)
DIE_BOX = (124, 197, 171, 243)


def test_tum_click_on_the_die_masks_the_die_not_the_desk(tum):
    clicks = {"object": DIE_CLICK, "target": (470, 235), "gripper": (300, 120)}
    s = perceive(tum["image"], depth_cfg(tum["depth"], tum["K"], tum["scale"]), clicks)
    u0, v0, u1, v1 = DIE_BOX
    inside = np.zeros(s.object_mask.shape, bool)
    inside[v0 : v1 + 1, u0 : u1 + 1] = True
    core = np.zeros_like(inside)
    core[v0 + 6 : v1 - 5, u0 + 6 : u1 - 5] = True
    m = s.object_mask
    assert (m & core).sum() > 0.9 * core.sum()  # covers the die
    assert (m & ~inside).sum() < 0.03 * m.sum()  # and not the desk or anything else
    assert not m[248:262, 60:300].any()  # the desk's front edge under the die
    # Its size: a ~15 cm foam die.
    assert 0.1 < s.object_radius < 0.25 and s.metric


def test_tum_bottle_against_the_back_panel_is_not_merged_with_it(tum):
    # The green bottle on the desk stands against the back panel (hand-checked: u 333..357, v 115..192).
    # Without treating the panel's plane as background the mask would be the whole panel and cabinet.
    clicks = {"object": (345, 150), "target": (470, 235), "gripper": (300, 120)}
    m = perceive(tum["image"], depth_cfg(tum["depth"], tum["K"], tum["scale"]), clicks).object_mask
    inside = np.zeros_like(m)
    inside[110:196, 330:361] = True
    assert m.sum() > 300 and (m & ~inside).sum() < 0.03 * m.sum()
    assert m[140:176, 339:352].mean() > 0.6


def test_click_on_the_table_segments_nothing(box_scene):
    clicks = {"object": box_scene.target_px, "target": box_scene.target_px, "gripper_xyz": [0, 0, 1]}
    with pytest.raises(PerceptionError, match="nothing above the support plane"):
        perceive(box_scene.image, depth_cfg(box_scene.depth, box_scene.K), clicks)


@pytest.mark.parametrize(
    "clicks, match",
    [
        ({"object": (500, 10), "target": (5, 5), "gripper_xyz": [0, 0, 1]}, "outside the 160x120 image"),
        ({"object": (80, 40), "target": (5, 5), "gripper": (-1, 3)}, "gripper: click"),
        ({"object": (80, 40), "target": (5, 5)}, "gripper_xyz"),
        ({"object": (80, 40), "gripper_xyz": [0, 0, 1]}, "target"),
        ({"object": (80, 40), "target": (5, 5), "gripper_xyz": [0, 1]}, "3 finite numbers"),
    ],
)
def test_bad_clicks_are_input_errors(box_scene, clicks, match):
    with pytest.raises(InputError, match=match):
        perceive(box_scene.image, depth_cfg(box_scene.depth, box_scene.K), clicks)


def test_click_on_pixels_without_depth(box_scene):
    depth = box_scene.depth.copy()
    depth[:20, :20] = 0
    clicks = {"object": box_scene.object_px, "target": (5, 5), "gripper_xyz": [0, 0, 1]}
    with pytest.raises(InputError, match="target: click .* no depth"):
        perceive(box_scene.image, depth_cfg(depth, box_scene.K), clicks)


def test_image_depth_size_mismatch_and_empty_depth(box_scene):
    clicks = {"object": box_scene.object_px, "target": box_scene.target_px, "gripper_xyz": [0, 0, 1]}
    with pytest.raises(InputError, match="must match"):
        perceive(box_scene.image[:100], depth_cfg(box_scene.depth, box_scene.K), clicks)
    with pytest.raises(InputError, match="every pixel"):
        perceive(box_scene.image, depth_cfg(np.full_like(box_scene.depth, np.nan), box_scene.K), clicks)
    with pytest.raises(InputError, match="intrinsics"):
        perceive(box_scene.image, depth_cfg(box_scene.depth, [1.0, 2.0]), clicks)


def test_synthetic_demo_scene_matches_its_ground_truth():
    from md3d.data.synthetic.world import demo_scene

    demo = demo_scene()
    cfg = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": demo.depth, "K": demo.K}
    s = perceive(demo.rgb, cfg, dict(demo.clicks))
    vs = s.grid.voxel_size
    assert np.linalg.norm(s.object_centre - demo.object_centre) < 1.5 * vs
    iou = (s.object_mask & demo.object_mask).sum() / (s.object_mask | demo.object_mask).sum()
    assert iou > 0.75
    assert s.object_voxels.any() and s.metric
    # The clicked gripper is not an obstacle to its own start.
    assert s.gripper_voxels.any() and not (s.grid.occupied & s.gripper_voxels).any()
    assert not s.grid.occupied[tuple(s.grid.voxel_index(s.gripper_start))]
    kept = perceive(demo.rgb, cfg, dict(demo.clicks), {"clear_gripper": False})
    assert kept.grid.occupied[tuple(kept.grid.voxel_index(kept.gripper_start))]


def test_icl_living_room_chair_from_millimetre_depth_and_open3d_json(icl):
    s = perceive(icl["image"], icl["cfg"], {"object": (470, 262), "target": (250, 420), "gripper_xyz": [0.0, 0.0, 1.0]})
    assert s.plane.normal @ np.array([0.0, -1.0, 0.0]) > 0.95  # the floor; the camera is held level
    m = s.object_mask
    assert m[250:280, 440:580].mean() > 0.8  # the chair's seat (hand-checked in the image)
    assert not m[400:, :].any()  # not the floor in front of it
    assert not m[20:120, 270:340].any() and not m[20:120, 500:600].any()  # nor the wall behind it


def test_synthetic_source_defaults_to_the_demo_scene_and_needs_both_arrays(box_scene):
    from md3d.perception.pointmap import PointMap
    from md3d.perception.sources import SyntheticSource

    with pytest.raises(InputError, match="both depth"):
        SyntheticSource(depth=box_scene.depth)(box_scene.image)
    from md3d.data.synthetic.world import demo_scene

    demo = demo_scene()
    pm = SyntheticSource()(demo.rgb)
    np.testing.assert_allclose(pm.points, PointMap.from_depth(demo.depth, demo.K).points)


def test_perceive_is_deterministic(tum):
    clicks = {"object": DIE_CLICK, "target": (470, 235), "gripper": (300, 120)}
    a, b = (perceive(tum["image"], depth_cfg(tum["depth"], tum["K"], tum["scale"]), clicks) for _ in range(2))
    np.testing.assert_array_equal(a.plane.normal, b.plane.normal)
    np.testing.assert_array_equal(a.grid.occupied, b.grid.occupied)
    np.testing.assert_array_equal(a.object_mask, b.object_mask)
    np.testing.assert_array_equal(a.place_point, b.place_point)


def test_choose_support_plane_for_a_click_on_the_table_is_the_table():
    up = np.array([0.0, -1.0, 0.0])
    floor, desk = Plane(up, 1.5, 900), Plane(up, 0.8, 300)
    on_desk = np.array([0.0, 0.8, 2.0])
    assert choose_support_plane([floor, desk], above=on_desk, min_height=0.02) is desk


def test_click_on_the_demo_table_segments_nothing():
    from md3d.data.synthetic.world import demo_scene

    demo = demo_scene()
    cfg = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": demo.depth, "K": demo.K}
    with pytest.raises(PerceptionError, match="nothing above the support plane"):
        perceive(demo.rgb, cfg, {**demo.clicks, "object": (30, 220)})
