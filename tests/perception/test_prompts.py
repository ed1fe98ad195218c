"""Issue 22: click-to-fix prompts (object_points, box) on the label map, in perceive, and the real-frame helpers."""

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.perception import perceive
from md3d.perception.objects import Clicks
from md3d.perception.segmenters.prompts import apply_prompts, split_piece

from .conftest import DATA, depth_cfg


def _two_patches():
    """A label map of two pieces side by side (labels 1 and 2) on a flat plane 1 m away, and a third piece
    (label 3) that is two flat faces folded at u = 30 (a crease at 90 degrees)."""
    h, w = 40, 60
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = np.stack([uu * 1e-3, vv * 1e-3, np.ones_like(uu)], axis=-1)
    labels = np.zeros((h, w), np.int32)
    labels[5:15, 5:25] = 1
    labels[5:15, 35:55] = 2
    labels[20:35, 10:50] = 3
    fold = np.where(uu < 30, 1.0, 1.0 + (uu - 30) * 1e-3)  # the right face turns away from the camera
    pts[20:35, :, 2] = fold[20:35]
    return labels, pts, np.full((h, w, 3), 128, np.uint8)


def test_positive_points_join_their_pieces_and_negative_ones_drop_theirs():
    labels, pts, img = _two_patches()
    mask = labels == 1
    joined = apply_prompts(mask, labels, (10, 10), [(45, 10, 1)], pts, img, 2, 10, 30.0)
    np.testing.assert_array_equal(joined, (labels == 1) | (labels == 2))
    dropped = apply_prompts(joined, labels, (10, 10), [(46, 11, 0)], pts, img, 2, 10, 30.0)
    np.testing.assert_array_equal(dropped, labels == 1)  # the negative point's piece holds no positive one
    split = apply_prompts(joined, labels, (10, 10), [(36, 10, 1), (54, 10, 0)], pts, img, 2, 10, 30.0)
    assert split[5:15, 35:40].all() and not split[5:15, 50:55].any()  # one holds both: it is split


def test_a_positive_point_on_a_larger_piece_adds_only_its_part_on_the_near_side_of_the_fold():
    h, w = 44, 70
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = np.stack([uu * 1e-3, vv * 1e-3, np.where(uu < 20, 1.0, 1.0 + (uu - 20) * 1e-3)], axis=-1)
    labels = np.zeros((h, w), np.int32)
    labels[2:8, 5:20] = 1  # the mask so far
    labels[22:32, 10:20] = 4  # a missed part of the object, fused at a fold with a larger neighbour:
    labels[10:40, 20:60] = 4
    img = np.full((h, w, 3), 128, np.uint8)
    out = apply_prompts(labels == 1, labels, (10, 5), [(13, 27, 1)], pts, img, 2, 10, 30.0)
    assert out[2:8, 5:20].all() and out[22:32, 10:20].all() and not out[10:40, 27:60].any()  # cut near u = 20
    # a piece no larger than the mask joins whole
    whole = apply_prompts(labels == 4, labels, (40, 25), [(10, 5, 1)], pts, img, 2, 10, 30.0)
    np.testing.assert_array_equal(whole, labels > 0)


def test_a_positive_point_on_table_level_pixels_unlike_the_table_adds_them_never_the_table(box_scene):
    from md3d.perception.segmenters.convexity import unlike_table

    image = box_scene.image.copy()
    box = np.all(image == (200, 40, 40), axis=2)
    u = box_scene.object_px[0]
    bottom = int(np.nonzero(box[:, u])[0].max())
    strip = np.zeros_like(box)
    strip[bottom + 4:bottom + 9, u - 8:u + 9] = True  # a low red rim on the table, off the box's outline
    image[strip] = (200, 40, 40)
    table = ~box & (box_scene.depth > 0)
    np.testing.assert_array_equal(unlike_table(image, table, 30.0), ~table | strip)
    cfg = depth_cfg(box_scene.depth.copy(), box_scene.K)
    clicks = {"object": box_scene.object_px, "target": box_scene.target_px, "gripper_xyz": [0.1, -0.3, 0.9]}
    plain = perceive(image, cfg, clicks).object_mask
    assert not (plain & strip).any()
    rim = perceive(image, cfg, {**clicks, "object_points": [[u, bottom + 6, 1]]}).object_mask
    np.testing.assert_array_equal(rim, plain | strip)
    tu, tv = box_scene.target_px
    far = perceive(image, cfg, {**clicks, "object_points": [[tu, tv, 1]]}).object_mask
    assert (far & ~plain).sum() == 1 and far[tv, tu]  # the clicked pixel only: table-coloured table stays table


def test_a_negative_point_in_the_clicked_piece_splits_it_at_the_fold():
    labels, pts, img = _two_patches()
    piece = labels == 3
    kept = split_piece(piece, pts, [(15, 27)], [(45, 27)])
    assert kept[20:35, 10:28].all() and not kept[20:35, 33:50].any()
    fixed = apply_prompts(piece, labels, (15, 27), [(45, 27, 0)], pts, img, 2, 10, 30.0)
    np.testing.assert_array_equal(fixed, kept)


def test_a_positive_point_off_every_label_adds_its_colour_region():
    labels, pts, img = _two_patches()
    img = img.copy()
    img[16:19, 5:25] = (200, 30, 30)  # a red strip below piece 1 that the label map left to the table
    out = apply_prompts(labels == 1, labels, (10, 10), [(12, 17, 1)], pts, img, 0, 20, 30.0)
    assert out[16:19, 5:25].all() and out.sum() == (labels == 1).sum() + 3 * 20


def test_object_points_are_validated_with_the_clicks():
    base = {"object": [5, 5], "target": [6, 6], "gripper_xyz": [0, 0, 1]}
    c = Clicks.from_any({**base, "object_points": [[1, 2, 1], [3, 4, 0]]}, (10, 10))
    assert c.object_points == ((1.0, 2.0, 1), (3.0, 4.0, 0))
    assert c.as_dict()["object_points"] == [[1.0, 2.0, 1], [3.0, 4.0, 0]]
    assert Clicks.from_any({**base, "object_points": []}, (10, 10)).object_points is None
    for bad, match in (([[1, 2, 2]], "third value"), ([[1, 2]], "3 finite numbers"), ([[11, 2, 1]], "outside"),
                       ("1,2,1", "list of")):
        with pytest.raises(InputError, match=match):
            Clicks.from_any({**base, "object_points": bad}, (10, 10))


@pytest.fixture(scope="module")
def two_boxes():
    """A clutter render at small size with objects in contact (the benchmark's scene, seed 0, 60 deg)."""
    pytest.importorskip("open3d")
    from md3d.perception.benchmark_scenes import cluttered_scene

    return cluttered_scene(0, 60.0, (240, 426))


def test_perceive_takes_object_points_and_the_mask_follows_them(two_boxes):
    sc = two_boxes
    source = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": sc.depth, "K": sc.K}
    a, b = sc.objects[0], sc.objects[1]
    clicks = {"object": a.click, "target": sc.table_click, "gripper": sc.table_click, "gripper_height": 0.2}
    one = perceive(sc.rgb, source, clicks).object_mask
    both = perceive(sc.rgb, source, {**clicks, "object_points": [[*b.click, 1]]}).object_mask
    assert both[b.click[1], b.click[0]] and not one[b.click[1], b.click[0]]
    assert (both & one).sum() == one.sum()
    est = perceive(sc.rgb, source, {**clicks, "object_points": [[*b.click, 1]]})
    assert est.clicks.as_dict()["object_points"] == [[float(b.click[0]), float(b.click[1]), 1]]


def test_geometric_segmenter_refuses_prompts(box_scene):
    cfg = depth_cfg(box_scene.depth.copy(), box_scene.K)
    clicks = {"object": box_scene.object_px, "target": box_scene.target_px, "gripper_xyz": [0.1, -0.3, 0.9],
              "object_points": [[*box_scene.object_px, 1]]}
    with pytest.raises(InputError, match="geometric takes one click"):
        perceive(box_scene.image, cfg, clicks, segmenter_cfg={"_target_": "md3d.perception.segmenters.GeometricSegmenter"})


def test_next_click_goes_to_the_largest_error_region():
    from md3d.perception.benchmark_real import clicks_to_reach, merged_into, next_click

    truth = np.zeros((30, 40), bool)
    truth[5:25, 5:20] = True
    mask = truth.copy()
    mask[5:25, 14:20] = False  # a missed strip 6 px wide
    mask[2:4, 30:32] = True  # a small wrong blob
    u, v, positive = next_click(mask, truth)
    assert positive == 1 and truth[v, u] and not mask[v, u]
    wrong = truth.copy()
    wrong[5:25, 20:35] = True
    u, v, positive = next_click(wrong, truth)
    assert positive == 0 and wrong[v, u] and not truth[v, u]
    assert next_click(truth, truth) is None
    assert clicks_to_reach([0.5, 0.86, 0.95], 0.85, 10) == 2 and clicks_to_reach([0.5, 0.6], 0.85, 10) == 10
    labels = np.zeros((30, 40), np.int32)
    labels[truth] = 1
    labels[5:25, 20:35] = 2
    assert merged_into(wrong, labels, 1) == [2] and merged_into(truth, labels, 1) == []


def test_the_void_band_variant_ignores_a_thin_band_around_the_true_outline():
    from md3d.perception.benchmark_real import iou, next_click, void_band

    truth = np.zeros((40, 50), bool)
    truth[10:30, 10:35] = True
    truth[0:8, 40:50] = True  # a second piece cut by the image border: the border is no outline
    assert void_band(truth, 0) is None
    band = void_band(truth, 3)
    assert band[10, 20] and band[7, 20] and band[12, 20] and not band[14, 20] and not band[20, 20]
    assert not band[0, 45] and band[8, 45] and not band[3, 45]
    shifted = truth.copy()  # the inner piece offset by 2 px from the image, as a label projected from a pose
    shifted[10:30, 10:35] = False
    shifted[12:32, 12:37] = True
    assert iou(shifted, truth) < 0.85 and iou(shifted, truth, band) == 1.0
    assert next_click(shifted, truth) is not None and next_click(shifted, truth, band) is None
    missed = shifted.copy()
    missed[15:25, 15:30] = False  # a real miss inside: still the next click, positive, outside the band
    u, v, positive = next_click(missed, truth, band)
    assert positive == 1 and truth[v, u] and not band[v, u]


def test_a_frame_scaled_for_timing_keeps_its_geometry_and_clicks():
    from md3d.geometry import unproject_pixel
    from md3d.perception.benchmark_real import RealFrame, RealObject, upscaled

    h, w = 48, 64
    depth = np.linspace(0.5, 1.0, h * w, dtype=np.float32).reshape(h, w)
    labels = np.zeros((h, w), np.int32)
    labels[20:30, 10:20] = 1
    labels[0:4, 40:50] = 2  # cut off by the crop below
    K = np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]])
    frame = RealFrame("f", "test", np.zeros((h, w, 3), np.uint8), depth, K, labels,
                      [RealObject(1, (15, 25), 100), RealObject(2, (45, 2), 40)])
    big = upscaled(frame, (72, 128))
    assert big.depth.shape == big.labels.shape == (72, 128) and big.rgb.shape == (72, 128, 3)
    assert [o.label for o in big.objects] == [1]
    (u, v), = [o.click for o in big.objects]
    assert big.labels[v, u] == 1 and big.objects[0].pixels == 400
    # a pixel's 3D point is the same before and after: K follows the scale and the crop
    small = unproject_pixel(np.array([[15.0, 25.0]]), depth[25, 15][None], K)
    scaled = unproject_pixel(np.array([[30.5, 38.5]]), big.depth[38, 30][None], big.K)
    np.testing.assert_allclose(scaled, small, atol=1e-6)


REAL = DATA / "real_clutter"


@pytest.mark.skipif(not REAL.is_dir(), reason="real_clutter frames not present")
def test_real_frames_load_with_their_objects_and_centres():
    from md3d.perception.benchmark_real import load_frames

    frames = load_frames(REAL)
    assert {f.source for f in frames} <= {"YCB-Video", "OCID"} and len(frames) >= 2
    for f in frames:
        assert f.rgb.shape[:2] == f.depth.shape == f.labels.shape
        for obj in f.objects:
            u, v = obj.click
            assert f.labels[v, u] == obj.label
            assert (obj.centre is not None) == (f.source == "YCB-Video")


def _ring(h=40, w=40):
    """A ring label (1) around a middle of clean table, with a pixel hole in the ring itself."""
    vv, uu = np.mgrid[0:h, 0:w]
    r = np.hypot(vv - 20, uu - 20)
    labels = ((r >= 8) & (r < 14)).astype(np.int32)
    return labels, r


def test_a_ring_does_not_take_the_table_inside_it_but_fills_its_own_pinholes():
    from md3d.perception.segmenters.convexity import object_mask

    labels, r = _ring()
    labels[20, 31] = 0  # a pinhole in the ring (no depth there)
    table = (r < 8) | (r >= 14)
    mask = object_mask(labels, (20, 30), 1, table=table)
    assert mask[20, 31] and not mask[20, 20] and not mask[(r < 8)].any()
    assert object_mask(labels, (20, 30), 1)[20, 20]  # without the table test the inside would be filled


def test_a_click_inside_a_bowl_whose_near_rim_is_open_selects_the_bowl():
    from md3d.perception.segmenters.convexity import object_mask

    labels, r = _ring()
    vv, _ = np.mgrid[0:40, 0:40]
    labels[(vv > 26) & (np.abs(np.arange(40) - 20) < 5)[None, :]] = 0  # the near rim is missing: open below
    mask = object_mask(labels, (20, 20), 1)
    assert mask[labels == 1].all()


def test_colour_fill_leaves_pixels_far_from_any_surface():
    from md3d.perception.segmenters.convexity import colour_fill

    h, w = 60, 80
    labels = np.zeros((h, w), np.int32)
    labels[10:20, 10:30] = 1
    measured = np.ones((h, w), bool)
    measured[5:60, 35:80] = False  # a large hole of the table's depth beside the object
    measured[12:18, 29:31] = False  # and a small one in its edge
    image = np.full((h, w, 3), 200, np.uint8)  # the table
    image[10:20, 10:31] = 100  # the object, and its edge without depth
    image[5:60, 35:80] = 100  # the hole, of the object's colour too
    mask = labels == 1
    mask[30:40, 10:20] = True  # measured label-0 pixels in the mask (a filled hole of the table)
    out = colour_fill(mask, labels, image, measured, measured, 8, 30.0)
    assert out[13:18, 30].all()  # next to the object, its colour
    assert not out[30:60, 50:80].any()  # deep in the hole: no surface within reach, not the mask's


def test_a_curved_object_lying_flat_is_no_upright_cylinder():
    from md3d.perception.objects import round_box
    from md3d.perception.plane import Plane

    plane = Plane(np.array([0.0, -1.0, 0.0]), 0.5)  # y = 0.5 is the table, up is -y
    t = np.linspace(-1.2, 1.2, 400)
    arc = np.stack([0.09 * np.sin(t), np.zeros_like(t), 1.0 - 0.09 * np.cos(t)], axis=1)  # a banana's curve
    pts = np.concatenate([arc + [0, 0.5 - dh, 0] for dh in np.linspace(0.0, 0.035, 8)])
    assert round_box(pts, plane) is None
    tall = np.concatenate([arc + [0, 0.5 - dh, 0] for dh in np.linspace(0.0, 0.12, 20)])  # a can's side
    box = round_box(tall, plane)
    assert box is not None and abs(box.sides[0] - 0.18) < 0.01


def test_colour_fill_takes_a_large_hole_walled_by_the_mask():
    from md3d.perception.segmenters.convexity import colour_fill

    h, w = 60, 80
    labels = np.zeros((h, w), np.int32)
    labels[10:50, 10:60] = 1
    measured = np.ones((h, w), bool)
    measured[15:45, 15:58] = False  # a shiny lid without depth, open to the table on no side but one edge
    measured[20:30, 58:62] = False  # joined to a small table hole at the right
    labels[~measured] = 0
    image = np.full((h, w, 3), 100, np.uint8)
    out = colour_fill(labels == 1, labels, image, measured, measured, 4, 30.0)
    assert out[30, 36] and out[15:45, 15:58].all()  # deep inside, no surface within 4 px: walled by the mask


def test_the_real_frame_benchmark_runs_on_any_folder_of_that_layout(two_boxes, tmp_path):
    import json
    import subprocess
    import sys

    from PIL import Image

    from md3d.io import write_image

    from .conftest import ROOT

    sc = two_boxes
    frame = tmp_path / "ycbv_test"
    frame.mkdir()
    write_image(frame / "color.png", sc.rgb)
    np.save(frame / "depth.npy", sc.depth.astype(np.float32))
    K = sc.K
    (frame / "K.json").write_text(json.dumps({"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]}))
    labels = np.zeros(sc.instance.shape, np.uint8)
    for k, obj in enumerate(sc.objects[:3], start=1):
        labels[sc.instance == obj.instance_id] = k
    Image.fromarray(labels).save(frame / "labels.png")
    (frame / "gt.json").write_text(json.dumps({"objects": {"1": {"centre": sc.objects[0].centre.tolist()}}}))
    r = subprocess.run([sys.executable, "benchmarks/bench_segmentation.py", "--real", str(tmp_path), "--methods",
                        "convexity", "true-mask"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "| convexity | YCB-Video | 3 |" in r.stdout and "| true-mask | all | 3 | 1.000 | 100% (3) | 100% | 0 |" in r.stdout
    assert "NoC@85" in r.stdout and "| convexity | held-out | 3 |" in r.stdout
    assert "| convexity (void 5 px) | all | 3 |" in r.stdout  # the void-band variant beside the strict rows
