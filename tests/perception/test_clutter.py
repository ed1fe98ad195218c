"""Issue 13: touching objects, any camera angle, amodal centres, the workspace grid, gripper_height, the cache."""

import numpy as np
import pytest

from md3d.errors import InputError, PerceptionError
from md3d.perception import perceive
from md3d.perception.objects import Clicks

from .conftest import DIE_BOX_TUM, depth_cfg, render_box_on_table

SIZE = (240, 426)  # small renders keep the suite fast; the benchmark runs 1280x720


@pytest.fixture(scope="module")
def clutter():
    from md3d.perception.benchmark_scenes import cluttered_scene

    return {el: cluttered_scene(0, el, SIZE) for el in (45.0, 85.0)}


def _masks(scene, segmenter):
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.occupancy import GridConfig
    from md3d.perception.plane import support_plane
    from md3d.perception.pointmap import PointMap

    pm = PointMap.from_depth(scene.depth, scene.K)
    valid = filter_pointmap(pm)
    first = scene.objects[0].click
    plane, planes = support_plane(pm, valid, GridConfig.shipped(), above=pm.points[first[1], first[0]], click=first)
    out = []
    for obj in scene.objects:
        try:
            m = segmenter(scene.rgb, obj.click, pointmap=pm, valid=valid, plane=plane, voxel_size=0.01, planes=planes)
        except PerceptionError:
            m = np.zeros(valid.shape, bool)
        truth = scene.instance == obj.instance_id
        out.append((obj, (m & truth).sum() / (m | truth).sum()))
    return out


@pytest.mark.parametrize("elevation", [45.0, 85.0])
def test_touching_objects_are_separated_where_the_height_only_segmenter_merges_them(clutter, elevation):
    from md3d.perception.segmenters import ConvexitySegmenter, GeometricSegmenter

    scene = clutter[elevation]
    new = [iou for _, iou in _masks(scene, ConvexitySegmenter())]
    old = [iou for _, iou in _masks(scene, GeometricSegmenter())]
    assert len(new) >= 8
    assert np.mean(np.array(new) >= 0.7) >= 0.6, new
    assert np.median(new) > np.median(old) + 0.1, (new, old)


def test_a_click_inside_the_bowl_selects_the_bowl(clutter):
    from md3d.perception.segmenters import ConvexitySegmenter

    ious = {obj.layout: iou for obj, iou in _masks(clutter[85.0], ConvexitySegmenter())}
    assert ious["container"] > 0.8  # seen from the top, the click is on the bowl's inner bottom


def test_centres_of_cluttered_objects_seen_from_the_top(clutter):
    scene = clutter[85.0]
    src = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": scene.depth, "K": scene.K}
    errors = []
    for obj in scene.objects:
        s = perceive(scene.rgb, src, {"object": obj.click, "target": scene.table_click,
                                      "gripper": scene.table_click, "gripper_height": 0.2})
        errors.append(np.linalg.norm(s.object_centre - obj.centre))
        assert s.grid.voxel_size <= 0.02
    assert np.median(errors) < 0.01 and np.mean(np.array(errors) < 0.02) >= 0.8, errors


@pytest.mark.parametrize("tilt", [80.0, 88.0])
def test_support_plane_of_a_camera_looking_straight_down(tilt):
    # The default up_hint [0,-1,0] is far from the table normal here: "up" comes from the scene itself.
    scene = render_box_on_table(sides=(0.3, 0.06, 0.04), tilt_deg=tilt, w=200, h=160, distance=0.1)
    clicks = {"object": scene.object_px, "target": (10, 10), "gripper_xyz": [0.0, 0.0, 0.3]}
    s = perceive(scene.image, depth_cfg(scene.depth, scene.K), clicks)
    assert s.plane.normal @ scene.up > 0.999
    # A long, thin object lying across a top-down view: its centre is not pushed back by a depth guess.
    assert np.linalg.norm(s.object_centre - scene.box_centre) < 0.01
    np.testing.assert_allclose(np.sort(s.object_sides), np.sort(scene.box_sides), atol=0.012)


def test_thin_object_stands_out_of_the_support_plane():
    scene = render_box_on_table(sides=(0.12, 0.12, 0.012), tilt_deg=70.0, distance=0.3)
    clicks = {"object": scene.object_px, "target": (10, 10), "gripper_xyz": [0.0, 0.0, 0.3]}
    s = perceive(scene.image, depth_cfg(scene.depth, scene.K), clicks)
    box_px = (scene.image == (200, 40, 40)).all(-1)
    assert (s.object_mask & box_px).sum() > 0.8 * box_px.sum()
    assert s.object_height == pytest.approx(0.012, abs=0.004)


def test_gripper_height_raises_a_table_click_along_the_normal(box_scene):
    clicks = {"object": box_scene.object_px, "target": box_scene.target_px, "gripper": (10, 100),
              "gripper_height": 0.2}
    s = perceive(box_scene.image, depth_cfg(box_scene.depth, box_scene.K), clicks, {"shape": [32, 32, 32]})
    np.testing.assert_allclose(s.gripper_start, s.points[100, 10] + 0.2 * s.plane.normal, atol=1e-6)
    assert s.clicks.as_dict()["gripper_height"] == 0.2
    assert not s.gripper_voxels.any()  # the table below the gripper is not cleared as if it were the robot


@pytest.mark.parametrize(
    "clicks, match",
    [
        ({"object": (1, 1), "target": (2, 2), "gripper_xyz": [0, 0, 1], "gripper_height": 0.2}, "needs gripper"),
        ({"object": (1, 1), "target": (2, 2), "gripper": (3, 3), "gripper_height": "high"}, "gripper_height"),
        ({"object": (1, 1), "target": (2, 2), "gripper": (3, 3), "gripper_xyz": [0, 0, 1], "gripper_height": 0.1},
         "either"),
    ],
)
def test_bad_gripper_height_is_an_input_error(clicks, match):
    with pytest.raises(InputError, match=match):
        Clicks.from_any(clicks, (10, 10))


def test_gripper_height_is_a_perception_config_key(hydra_compose):
    from md3d.perception.config import clicks_from_config

    cfg = hydra_compose("perception", ["image=x.png", "object=[1,2]", "target=[3,4]", "gripper=[5,6]",
                                       "gripper_height=0.25"])
    clicks = clicks_from_config(cfg)
    assert clicks["gripper_height"] == 0.25 and clicks["gripper"] == [5, 6]
    assert Clicks.from_any({k: v for k, v in clicks.items() if v is not None}, (10, 10)).gripper_height == 0.25


def test_a_second_click_on_the_same_frame_reuses_the_label_map(box_scene, monkeypatch):
    from md3d.perception.segmenters import ConvexitySegmenter
    from md3d.perception.surface import clear_cache

    calls = []
    original = ConvexitySegmenter._labels
    monkeypatch.setattr(ConvexitySegmenter, "_labels", lambda self, *a: calls.append(1) or original(self, *a))
    clear_cache()
    cfg = depth_cfg(box_scene.depth.copy(), box_scene.K)
    clicks = {"object": box_scene.object_px, "target": box_scene.target_px, "gripper_xyz": [0.1, -0.3, 0.9]}
    a = perceive(box_scene.image, cfg, clicks)
    b = perceive(box_scene.image, depth_cfg(box_scene.depth.copy(), box_scene.K), clicks)  # equal content
    assert len(calls) == 1
    np.testing.assert_array_equal(a.object_mask, b.object_mask)
    moved = box_scene.depth.copy()
    moved[0, 0] += 0.01
    perceive(box_scene.image, depth_cfg(moved, box_scene.K), clicks)
    assert len(calls) == 2  # different content, a new label map


def test_column_densify_fills_under_the_object():
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.occupancy import GridConfig, occupancy_from_pointmap
    from md3d.perception.plane import support_plane
    from md3d.perception.pointmap import PointMap

    box_scene = render_box_on_table(tilt_deg=60.0, distance=0.6)  # the top in view
    pm = PointMap.from_depth(box_scene.depth, box_scene.K)
    valid = filter_pointmap(pm)
    plane, _ = support_plane(pm, valid, GridConfig.shipped())
    frame = (box_scene.box_centre - 0.4, 0.8 / 32)
    cfg = GridConfig.shipped(shape=(32, 32, 32), densify="column")
    col = occupancy_from_pointmap(pm, valid, cfg, frame, plane).occupied
    none = occupancy_from_pointmap(pm, valid, GridConfig.shipped(shape=(32, 32, 32), densify="none"), frame).occupied
    idx = np.floor((box_scene.box_centre - frame[0]) / frame[1]).astype(int)
    assert col[tuple(idx)] and not none[tuple(idx)]  # the box's inside is solid only with completion
    assert col.sum() > none.sum()
    with pytest.raises(InputError, match="support plane"):
        occupancy_from_pointmap(pm, valid, cfg, frame)


# The real TUM desk: hand-checked object boxes (u0, v0, u1, v1) in the 640x480 colour image.
TUM_OBJECTS = {
    "die": ((148, 222), DIE_BOX_TUM),
    "blue mug": ((540, 212), (531, 199, 555, 228)),
    "green bottle": ((345, 150), (330, 110, 360, 195)),
    "striped folder": ((195, 175), (163, 138, 230, 212)),
}


@pytest.mark.parametrize("name", sorted(TUM_OBJECTS))
def test_tum_objects_get_a_compact_mask_a_centre_on_them_and_centimetre_voxels(tum, name):
    from md3d.geometry import project

    click, (u0, v0, u1, v1) = TUM_OBJECTS[name]
    # target and gripper on the desk near the object, the gripper 20 cm above its table click
    clicks = {"object": click, "target": (click[0] - 60, 235), "gripper": (click[0] - 30, 232), "gripper_height": 0.2}
    s = perceive(tum["image"], depth_cfg(tum["depth"], tum["K"], tum["scale"]), clicks)
    m = s.object_mask
    inside = np.zeros_like(m)
    inside[v0 - 3 : v1 + 4, u0 - 3 : u1 + 4] = True
    assert m.sum() > 150 and (m & ~inside).sum() < 0.05 * m.sum()
    uv, _ = project(s.object_centre[None], s.K)
    u, v = uv[0]
    assert u0 <= u <= u1 and v0 <= v <= v1 + 6  # the centre projects onto the object (its middle is lower)
    assert s.grid.voxel_size <= 0.02


def test_icl_chair_grid_and_centre(icl):
    from md3d.geometry import project

    s = perceive(icl["image"], icl["cfg"], {"object": (470, 262), "target": (420, 420), "gripper": (300, 400),
                                            "gripper_height": 0.3})
    uv, _ = project(s.object_centre[None], s.K)
    u, v = uv[0]
    assert 400 < u < 610 and 230 < v < 380  # on the chair
    assert s.plane.normal @ np.array([0.0, -1.0, 0.0]) > 0.95
    assert s.grid.voxel_size < 0.05  # a chair-sized workspace, not the room


def test_box_hint_restricts_the_default_segmenter(box_scene):
    u, v = box_scene.object_px
    box = (u - 10, v - 30, u + 10, v + 8)
    clicks = {"object": (u, v), "target": box_scene.target_px, "gripper_xyz": [0.1, -0.3, 0.9], "box": box}
    m = perceive(box_scene.image, depth_cfg(box_scene.depth, box_scene.K), clicks, {"shape": [32, 32, 32]}).object_mask
    vv, uu = np.nonzero(m)
    assert m.sum() > 100 and uu.min() >= box[0] and uu.max() <= box[2] and vv.min() >= box[1] and vv.max() <= box[3]


def test_footprint_axis_follows_the_sides_of_a_partly_seen_box():
    from md3d.perception.objects import footprint_axis

    # A 10 x 9 cm box footprint at 30 deg, its far corner hidden: the principal axis of what is seen points
    # along the diagonal, the smallest rectangle along the sides.
    rng = np.random.default_rng(0)
    local = rng.uniform([-0.05, -0.045], [0.05, 0.045], (4000, 2))
    local = local[~((local[:, 0] > 0.0) & (local[:, 1] > 0.0))]
    t = np.deg2rad(30.0)
    rot = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    axis = footprint_axis(local @ rot.T)
    angle = np.rad2deg(np.arctan2(axis[1], axis[0])) % 90.0
    assert min(abs(angle - 30.0), abs(angle - 120.0 % 90.0)) < 2.0, angle


def test_footprint_axis_of_degenerate_points_is_the_principal_axis():
    from md3d.perception.objects import footprint_axis

    line = np.stack([np.linspace(0, 1, 50), np.zeros(50)], axis=1)  # collinear: no hull
    assert abs(abs(footprint_axis(line)[0]) - 1.0) < 1e-6


def test_cup_seen_in_pieces_merges_by_footprint():
    from md3d.perception.segmenters.convexity import object_mask

    # Label 1: a cup's wall (a ring rising from the table to the rim), label 2: its inside, which climbs the
    # far wall above the wall's median height, so the "higher than all of it" ring test fails; the inside
    # stands within the wall's footprint, so the wall is its container.
    h, w = 24, 24
    vv, uu = np.mgrid[:h, :w]
    r = np.hypot(vv - 11.5, uu - 11.5)
    labels = np.zeros((h, w), np.int32)
    labels[(r < 11) & (r >= 6)] = 1
    labels[r < 6] = 2
    heights = np.where(labels == 1, 0.05 * (11 - r) / 5, 0.0)
    heights[labels == 2] = np.where(vv[labels == 2] < 8, 0.04, 0.01)
    ground = np.stack([uu, vv], axis=-1).astype(np.float64) * 0.01
    depth = np.ones((h, w))
    mask = object_mask(labels, (11, 11), 1, heights=heights, depth=depth, ground=ground)
    assert mask[labels > 0].all()
    without = object_mask(labels, (11, 11), 1, heights=heights, depth=depth)
    assert not without[labels == 1].any()


def _convexity_fields() -> list[str]:
    import dataclasses

    from md3d.perception.segmenters.convexity import ConvexitySettings

    return [f.name for f in dataclasses.fields(ConvexitySettings)]


@pytest.mark.parametrize("name", _convexity_fields())
def test_every_convexity_setting_is_part_of_the_label_map_cache_key(name):
    from md3d.perception.segmenters import ConvexitySegmenter

    shipped = ConvexitySegmenter()
    value = getattr(shipped.settings, name)
    changed = (not value) if isinstance(value, bool) else 12.5 if value is None else value * 2 + 1
    assert ConvexitySegmenter(**{name: changed}).params() != shipped.params()


def test_convexity_settings_are_the_yaml_keys():
    from md3d.utils.registry import settable_keys

    assert set(_convexity_fields()) == set(settable_keys("segmenter", "convexity"))


def test_convexity_refuses_an_unknown_setting():
    from md3d.errors import InputError
    from md3d.perception.segmenters import ConvexitySegmenter

    with pytest.raises(InputError, match="unknown key.*fold_angle"):
        ConvexitySegmenter(fold_angle=30.0)


def _tops_scene(h: int = 80, w: int = 120):
    """Flat arrays for split_by_tops: in-plane coordinates = pixel position in mm, depth 1 m, nothing up."""
    vv, uu = np.mgrid[:h, :w]
    ground = np.stack([uu, vv], axis=-1).astype(np.float32) * 1e-3
    return vv, uu, ground, np.zeros((h, w), np.float32), np.zeros((h, w), np.float32), np.ones((h, w), np.float32)


def _split(labels, heights, ground, up_cos, depth):
    from md3d.perception.segmenters.convexity import split_by_tops

    return split_by_tops(labels, heights, ground, up_cos, depth, 1e-3, 50, 5)


def test_boxes_of_two_heights_joined_by_a_flush_front_face_are_split_by_their_tops():
    vv, uu, ground, heights, up_cos, depth = _tops_scene()
    # Two box tops side by side (5 and 8 cm high) parted by the taller one's side face, one front face below
    # both (flush: no fold, no depth step), all one component; the front face's points stand on the tops'
    # front edge (v = 39) on the plane.
    top, face = (vv >= 10) & (vv < 40) & (uu >= 10) & (uu < 90), (vv >= 40) & (vv < 60) & (uu >= 10) & (uu < 90)
    tall = np.where(uu >= 50, 0.08, 0.05)
    heights[top] = tall[top]
    up_cos[top & ((uu < 48) | (uu >= 50))] = 1.0
    heights[face] = (tall * (60 - vv) / 20)[face]
    ground[face, 1] = 39e-3
    labels = (top | face).astype(np.int32)
    out = _split(labels, heights, ground, up_cos, depth)
    left, right = labels.astype(bool) & (uu < 46), labels.astype(bool) & (uu >= 52)  # the side face: either
    assert len(np.unique(out[left])) == 1 and len(np.unique(out[right])) == 1
    assert out[left][0] != out[right][0] and out[left][0] > 0 and out[right][0] > 0


def test_two_cans_of_one_height_are_cut_at_the_neck_of_their_tops():
    vv, uu, ground, heights, up_cos, depth = _tops_scene()
    # Two 2 cm discs in contact at one height, the gap between them smeared into a bridge, sides around them.
    d1, d2 = np.hypot(uu - 35, vv - 40), np.hypot(uu - 75, vv - 40)
    top = (d1 < 20) | (d2 < 20) | ((np.abs(vv - 40) < 5) & (np.abs(uu - 55) < 5))
    side = ~top & ((d1 < 23) | (d2 < 23))
    heights[top], up_cos[top], heights[side] = 0.07, 1.0, 0.035
    labels = (top | side).astype(np.int32)
    out = _split(labels, heights, ground, up_cos, depth)
    a, b = out[(d1 < 15)], out[(d2 < 15)]
    assert len(np.unique(a)) == 1 and len(np.unique(b)) == 1 and a[0] != b[0]
    assert (out[(d1 < 23) & (uu < 50) & (labels > 0)] == a[0]).all()


def test_a_bowl_and_a_stack_base_keep_their_tops_whole():
    vv, uu, ground, heights, up_cos, depth = _tops_scene()
    # A bowl: a rim of uneven width (one height) around a lower inner bottom; one component.
    r = np.hypot(uu - 30, vv - 40)
    rim = (r >= 17) & (r < np.where(uu < 30, 22, 19))
    bottom = r < 10
    wall = (r >= 10) & (r < 17)
    heights[rim], heights[bottom], heights[wall] = 0.045, 0.01, 0.03
    up_cos[rim | bottom] = 1.0
    # A stack base: its top a U around the box standing on it (label 2, higher), open at the back.
    base = (uu >= 60) & (uu < 115) & (vv >= 20) & (vv < 75)
    stacked = (uu >= 70) & (uu < 105) & (vv < 55)
    ring = base & ~stacked
    heights[ring], up_cos[ring] = 0.04, 1.0
    heights[stacked & (vv >= 5)], up_cos[stacked & (vv >= 5)] = 0.09, 1.0
    labels = np.zeros(heights.shape, np.int32)
    labels[rim | bottom | wall] = 1
    labels[stacked & (vv >= 5)] = 2
    labels[ring] = 3
    assert (_split(labels, heights, ground, up_cos, depth) == labels).all()


def test_a_box_stacked_on_another_seen_from_straight_above_rests_on_its_top():
    from md3d.perception.objects import resting_height
    from md3d.perception.plane import Plane

    plane = Plane(np.array([0.0, 0.0, 1.0]), 0.0)
    grid = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, 41), np.linspace(-0.05, 0.05, 41)), -1).reshape(-1, 2)
    top = np.c_[grid[np.abs(grid).max(1) < 0.025], np.full((np.abs(grid).max(1) < 0.025).sum(), 0.09)]
    ring = grid[np.abs(grid).max(1) >= 0.03]
    base = np.c_[ring, np.full(len(ring), 0.04)]
    assert abs(resting_height(top, base, plane, 0.005) - 0.04) < 1e-6  # only its top face is seen
    beside = base[base[:, 0] > 0.03]  # a lower box on one side only: the top rests on the table
    assert resting_height(top, beside, plane, 0.005) == 0.0


def test_a_box_in_front_of_a_taller_one_is_not_inside_it():
    from md3d.perception.segmenters.convexity import object_mask

    # Label 1: a low box; label 2: a taller box behind it, bordering it in the image on three sides. Its
    # footprint on the table lies behind the low box's, so it is no container of it.
    h, w = 40, 80
    vv, uu = np.mgrid[:h, :w]
    labels = np.zeros((h, w), np.int32)
    labels[(vv < 20) & (uu < 80)] = 2
    labels[(vv >= 20) & (vv < 30) & ((uu < 10) | (uu >= 70))] = 2
    labels[(vv >= 20) & (vv < 30) & (uu >= 10) & (uu < 70)] = 1
    heights = np.where(labels == 2, 0.08, np.where(labels == 1, 0.03, 0.0))
    ground = np.stack([uu, vv], axis=-1).astype(np.float64) * 0.01
    ground[labels == 2, 1] -= 0.4  # behind
    depth = np.ones((h, w))
    mask = object_mask(labels, (40, 25), 1, heights=heights, depth=depth, ground=ground)
    assert (mask == (labels == 1)).all()
    assert object_mask(labels, (40, 25), 1, heights=heights, depth=depth)[labels == 2].all()  # the old rule


def test_a_mask_leaked_onto_a_surface_behind_is_left_out_of_the_box():
    from md3d.perception.scene import _one_body

    # A 1 m deep object in columns 0-19 and 24-29 (a thin occluder in front at 20-23), and a piece of a
    # surface 20 cm behind it in columns 32-39, joined to it through a column of flying pixels (30, 31).
    h, w = 20, 40
    vv, uu = np.mgrid[:h, :w]
    z = np.where(uu < 30, 1.0, np.where(uu < 32, 1.1, 1.2))
    points = np.stack([(uu - 20) * 1e-3 * z, (vv - 10) * 1e-3 * z, z], axis=-1).astype(np.float32)
    pixels = (uu < 20) | (uu >= 24)
    valid = (uu < 30) | (uu >= 32)
    body = _one_body(pixels, valid, points, (5.0, 10.0), 0.09)
    assert body[:, :20].all() and body[:, 24:30].all()
    assert not body[:, 31:].any()  # the flying pixels next to the body (column 30) stay with it


def test_the_far_side_of_a_smeared_edge_joins_the_surface_behind():
    from md3d.perception.segmenters.convexity import grow_boundary

    # One row: an occluder (label 1, depth 1.00) | two flying pixels of its smeared edge | four boundary
    # pixels of the surface behind (unlabelled, depth 1.05) | that surface (label 2). Growing through the
    # flying pixels at once, the occluder would reach the near boundary pixels first.
    depth = np.array([[1.0] * 4 + [1.02, 1.04] + [1.05] * 8], dtype=np.float32)
    labels = np.array([[1] * 4 + [0] * 6 + [2] * 4], dtype=np.int32)
    every = np.ones_like(labels, dtype=bool)
    measured = every.copy()
    measured[0, 4:6] = False
    out = grow_boundary(labels, measured, every, depth, 0.05)
    assert (out[0, 6:] == 2).all() and (out[0, :4] == 1).all() and (out[0, 4:6] > 0).all()  # flying: either side
    from md3d.perception._kernels import grow_labels

    assert grow_labels(labels, every, depth, 0.05)[0, 6] == 1  # breadth first, the ramp lets the occluder in


def test_edge_pixels_go_to_the_surface_whose_depth_they_are_nearest():
    from md3d.perception._kernels import nearest_surface_owner

    # One row: an object (label 1, 1.00 m) | three pixels of its smeared edge | the table (1.10 m). The edge
    # pixels were all grown into the object; each goes to the surface whose depth it is nearest.
    depth = np.array([[1.0] * 4 + [1.02, 1.05, 1.08] + [1.1] * 4], dtype=np.float32)[..., None]
    labels = np.array([[1] * 7 + [0] * 4], dtype=np.int32)
    mixed = np.zeros(labels.shape, dtype=bool)
    mixed[0, 4:7] = True
    foreground = np.array([[True] * 7 + [False] * 4])
    out = nearest_surface_owner(labels, depth, mixed, ~mixed, foreground, 4, np.inf)
    assert out[0].tolist() == [1] * 4 + [1, 1, -1] + [0] * 4  # -1: the background (table or wall)
    lone = nearest_surface_owner(labels, depth, mixed, np.zeros_like(mixed), foreground, 4, np.inf)
    assert (lone == labels).all()  # no clean pixel around: labels stay


def test_pixels_without_depth_join_the_surface_of_their_colour():
    from md3d.perception._kernels import nearest_surface_owner

    # One row: a red object (label 1) | four pixels without depth: red, red, grey, blue | the grey table.
    red, grey, blue = [200.0, 30, 30], [120.0, 120, 120], [30.0, 30, 200]
    colour = np.array([[red] * 3 + [red, red, grey, blue] + [grey] * 3], dtype=np.float32)
    labels = np.array([[1] * 3 + [0] * 7], dtype=np.int32)
    hole = np.zeros(labels.shape, dtype=bool)
    hole[0, 3:7] = True
    foreground = np.array([[True] * 3 + [False] * 7])
    out = nearest_surface_owner(labels, colour, hole, ~hole, foreground, 5, 30.0)
    assert out[0, 3:7].tolist() == [1, 1, -1, 0]  # blue resembles neither: it keeps no label


def test_a_small_top_of_a_part_is_split_off_when_the_part_is_looked_at_again():
    from md3d.perception.segmenters.convexity import split_by_tops

    vv, uu, ground, heights, up_cos, depth = _tops_scene(80, 160)
    # One component: a big top (4 cm), a second big top (8 cm), and a small top (6 cm) that holds under
    # `share` of the whole component but more of the part it falls in once the big tops are parted.
    big1 = (vv >= 5) & (vv < 75) & (uu >= 5) & (uu < 70)
    big2 = (vv >= 5) & (vv < 75) & (uu >= 90) & (uu < 155)
    small = (vv >= 30) & (vv < 38) & (uu >= 72) & (uu < 88)
    face = (vv >= 5) & (vv < 75) & (uu >= 70) & (uu < 90) & ~small
    heights[big1], heights[big2], heights[small], heights[face] = 0.04, 0.08, 0.06, 0.03
    up_cos[big1 | big2 | small] = 1.0
    labels = (big1 | big2 | small | face).astype(np.int32)
    share = 1.2 * small.sum() / labels.sum()
    once = split_by_tops(labels, heights, ground, up_cos, depth, 1e-3, 50, 5, share=share, rounds=1)
    again = split_by_tops(labels, heights, ground, up_cos, depth, 1e-3, 50, 5, share=share)
    assert len(np.unique(once[labels > 0])) == 2
    assert len(np.unique(again[labels > 0])) == 3
    assert len(np.unique(again[small])) == 1 and again[small][0] not in (again[big1][0], again[big2][0])


def _stack(base_right_level: float = 0.04, stacked_foot: float = 0.04):
    """Labels of a base's top cut in two (labels 1, 3) by a box standing on it (label 2), or beside them."""
    vv, uu, ground, heights, up_cos, depth = _tops_scene(80, 120)
    base = (uu >= 10) & (uu < 110) & (vv >= 10) & (vv < 70)
    stacked = (uu >= 40) & (uu < 80) & (vv >= 5) & (vv < 75)
    left, right = base & ~stacked & (uu < 40), base & ~stacked & (uu >= 80)
    heights[left], heights[right], up_cos[left | right] = 0.04, base_right_level, 1.0
    heights[stacked], up_cos[stacked] = 0.09, 1.0
    side = stacked & (vv >= 50)  # its front face, down to where it stands
    heights[side], up_cos[side] = stacked_foot + (0.09 - stacked_foot) * (74 - vv[side]) / 24.0, 0.0
    labels = np.zeros(heights.shape, np.int32)
    labels[left], labels[stacked], labels[right] = 1, 2, 3
    points = np.concatenate([ground, heights[..., None]], axis=-1)
    return labels, points, heights, up_cos, depth


def test_the_pieces_of_a_top_cut_by_a_box_standing_on_it_are_one_object():
    from md3d.perception.plane import Plane
    from md3d.perception.segmenters.convexity import merge_occluded_tops

    plane = Plane(np.array([0.0, 0.0, 1.0]), 0.0)
    labels, points, heights, up_cos, depth = _stack()
    out = merge_occluded_tops(labels, points, heights, plane, up_cos, depth, 50, 5)
    assert out[labels == 1][0] == out[labels == 3][0] and len(np.unique(out[labels == 1])) == 1
    assert (out[labels == 2] != out[labels == 1][0]).all()
    # A box that reaches down to the table stands beside the two, not on them; two tops of other heights
    # are two objects.
    for level, foot in ((0.04, 0.0), (0.06, 0.04)):
        labels, points, heights, up_cos, depth = _stack(level, foot)
        assert (merge_occluded_tops(labels, points, heights, plane, up_cos, depth, 50, 5) == labels).all()


def test_a_side_face_cut_off_from_its_top_joins_the_object_whose_top_stands_over_it():
    from md3d.perception.segmenters.convexity import merge_topless

    vv, uu, ground, heights, up_cos, depth = _tops_scene(80, 120)
    top = (uu >= 10) & (uu < 50) & (vv >= 10) & (vv < 40)  # label 1: a 6 cm box's top
    face = (uu >= 10) & (uu < 50) & (vv >= 42) & (vv < 60)  # label 2: its front face, cut off by a crack
    other = (uu >= 70) & (uu < 110) & (vv >= 10) & (vv < 60)  # label 3: a lower box farther on
    heights[top], up_cos[top] = 0.06, 1.0
    heights[face] = 0.06 * (60 - vv[face]) / 18.0
    ground[face, 1] = 39e-3  # the face stands on the top's front edge
    heights[other], up_cos[other] = 0.03, 1.0
    labels = np.zeros(heights.shape, np.int32)
    labels[top], labels[face], labels[other] = 1, 2, 3
    out = merge_topless(labels, heights, ground, up_cos, depth, 50, 5, 1e-3)
    assert (out[face] == 1).all() and (out[top] == 1).all() and (out[other] == 3).all()
    ground[face, 1] = 0.2  # a face whose points stand far from any top stays an object of its own
    assert (merge_topless(labels, heights, ground, up_cos, depth, 50, 5, 1e-3)[face] == 2).all()


def _visible(points, normals, eye):
    """The points of a closed surface whose normals face `eye`."""
    return points[np.einsum("ij,ij->i", normals, eye - points) > 0]


def test_round_objects_are_completed_from_their_visible_side():
    from md3d.perception.objects import object_box, round_box
    from md3d.perception.plane import Plane

    rng = np.random.default_rng(0)
    plane = Plane(np.array([0.0, 0.0, 1.0]), 0.0)
    eye = np.array([-0.6, 0.0, 0.4])  # 34 deg above the table
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ball_c = np.array([0.0, 0.0, 0.03])
    ball = _visible(ball_c + 0.03 * d, d, eye)
    ball = ball[ball[:, 1] < 0.01]  # and a neighbour hides part of it
    box = round_box(ball, plane)
    assert box is not None and np.linalg.norm(box.centre - ball_c) < 1e-3 and abs(box.sides[0] - 0.06) < 2e-3
    assert np.linalg.norm(object_box(ball, plane).centre - ball_c) > 5e-3  # the visible footprint's box

    t = rng.uniform(0, 2 * np.pi, 6000)
    z = rng.uniform(0, 0.08, 6000)
    ring = np.c_[0.1 + 0.025 * np.cos(t), 0.025 * np.sin(t), z]
    side = _visible(ring, np.c_[np.cos(t), np.sin(t), np.zeros_like(t)], eye)
    rr, tt = 0.025 * np.sqrt(rng.uniform(0, 1, 3000)), rng.uniform(0, 2 * np.pi, 3000)
    lid = np.c_[0.1 + rr * np.cos(tt), rr * np.sin(tt), np.full(3000, 0.08)]
    can = np.concatenate([side, lid])
    can = can[can[:, 1] > -0.012]  # partly hidden
    box = round_box(can, plane)
    assert box is not None and np.linalg.norm(box.centre - [0.1, 0.0, 0.04]) < 1.5e-3

    g = rng.uniform(-1, 1, (8000, 3)) * [0.04, 0.03, 0.025] + [0.0, 0.0, 0.025]  # a box's visible faces
    faces = np.concatenate([np.c_[g[:3000, :2], np.full(3000, 0.05)],
                            np.c_[np.full(2500, -0.04), g[3000:5500, 1:]],
                            np.c_[g[5500:, 0], np.full(2500, -0.03), g[5500:, 2]]])
    assert round_box(faces, plane) is None
    low = d[:, 2] < 0
    bowl = np.array([0.0, 0.0, 0.06]) + 0.04 * d[low]  # a bowl: a sphere's lower cap, its inside seen
    assert round_box(_visible(bowl, -d[low], eye + [0, 0, 0.3]), plane) is None  # no ball: it shows no top


def test_round_fit_centres_a_ball_and_a_can_in_the_pipeline():
    from md3d.perception.benchmark_scenes import cluttered_scene

    scene = cluttered_scene(0, 45.0, SIZE)
    src = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": scene.depth, "K": scene.K}
    for obj in scene.objects:
        if obj.name not in ("ball", "can"):
            continue
        clicks = {"object": obj.click, "target": scene.table_click, "gripper": scene.table_click,
                  "gripper_height": 0.2}
        fitted = perceive(scene.rgb, src, clicks)
        footprint = perceive(scene.rgb, src, clicks, {"round_fit": False, "half_turn": False})
        err = np.linalg.norm(fitted.object_centre - obj.centre)
        assert err < 2e-3 and err < 0.5 * np.linalg.norm(footprint.object_centre - obj.centre), obj.name
        assert fitted.object_sides[0] == pytest.approx(fitted.object_sides[1])  # round: one diameter
