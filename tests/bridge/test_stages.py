"""Labelling stages one at a time: grasp/release, instruction parsing, lifting and gap filling, grounding
prompt/parse logic, object track, Umeyama validation, detector loading errors."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.data.curation import filters
from md3d.data.curation.filters import Rejected
from md3d.data.curation.labelling.events import closed_flags, find_events, grasp_release, state_confirms_grasp
from md3d.data.curation.labelling.gripper import (
    ColorFingerDetector,
    Detection,
    YoloFingerDetector,
    fill_gaps,
    lift,
    track_gripper,
)
from md3d.data.curation.labelling.grounding import (
    HintBoxGrounder,
    QwenGrounder,
    choose_box,
    grounding_prompt,
    parse_boxes,
)
from md3d.data.curation.labelling.instruction import parse_object_name
from md3d.data.curation.labelling.objects import object_from_mask
from md3d.data.curation.labelling.pointmaps import ClipGeometry
from md3d.data.curation.labelling.validation import umeyama
from md3d.errors import CheckpointError
from md3d.tracks import relatively_static_track


def test_grasp_and_release_from_the_commanded_gripper():
    assert grasp_release([1, 1, 0.98, 0.2, 0, 0, 0.7, 1]) == (3, 6)
    assert grasp_release([1, 1, 1]) == (None, None)
    assert grasp_release([1, 0.56, 0.0]) == (2, None)  # ends holding
    assert grasp_release([0, 0, 1, 1, 0, 1]) == (4, 5)  # starts closed: the first open -> closed change counts
    np.testing.assert_array_equal(closed_flags(6, 2, 4), [0, 0, 1, 1, 0, 0])
    np.testing.assert_array_equal(closed_flags(4, 2, None), [0, 0, 1, 1])


def test_measured_opening_checks_the_grasp():
    cmd = [1, 1, 0, 0, 0]
    assert state_confirms_grasp([1, 1, 1, 0.8, 0.6], 2) is True
    assert state_confirms_grasp([1, 1, 1, 1, 1], 2) is False
    assert state_confirms_grasp([1, 1, 1], 2) is None  # nothing after the command to check
    assert find_events(cmd, [1, 1, 1, 0.8, 0.6], 5) == (2, None)
    with pytest.raises(Rejected) as rej:
        find_events(cmd, [1, 1, 1, 1, 1], 5)
    assert rej.value.reason == filters.GRASP_UNCONFIRMED
    assert find_events(cmd, [1, 1, 1, 1, 1], 5, check_state=False) == (2, None)
    with pytest.raises(Rejected, match=filters.NO_GRASP):
        find_events([1, 1, 1], None, 3)
    with pytest.raises(Rejected, match=filters.NO_RELEASE):
        find_events(cmd, None, 5, require_release=True)


@pytest.mark.parametrize("instruction, name", [
    ("put the red cup in the sink", "red cup"),
    ("put carrot on plate", "carrot"),
    ("put cup from counter or drying rack into sink", "cup"),
    ("flip pot upright which is in sink", "pot"),
    ("turn lever vertical to front", "lever"),
    ("pick up the blue spoon", "blue spoon"),
    ("pick the banana up", "banana"),
    ("Put the yellow cube on top of the green box.", "yellow cube"),
    ("move the pot to the left side of the stove", "pot"),
    ("pick up the purple cube and put it in the cyan bowl", "purple cube"),
    ("take the lid off the pot", "lid"),
    ("", "object"),
])
def test_object_name_parser(instruction, name):
    assert parse_object_name(instruction) == name


def _geometry(T: int = 6, h: int = 20, w: int = 20, z: float = 1.0) -> ClipGeometry:
    from md3d.geometry import unproject

    K = np.array([[20.0, 0, 10], [0, 20, 10], [0, 0, 1]])
    pts = np.stack([unproject(np.full((h, w), z), K) for _ in range(T)]).astype(np.float32)
    return ClipGeometry(pts, np.ones((T, h, w), np.float32), K, metric=True, estimator="test")


def test_lift_uses_the_detection_pixels_and_a_robust_median():
    geo = _geometry()
    pts = geo.points[0].copy()
    pts[5, 5] = [0, 0, 50.0]  # one wild point in the window is ignored by the median
    d = Detection((3, 3, 7, 7))
    p = lift(d, pts, geo.valid(0), window=2)
    assert p[2] == pytest.approx(1.0)
    # A thin finger's own pixels win over the background around its box centre.
    pts[:, :] = pts[:, :] * 2  # background at z = 2
    pts[2:9, 5] = pts[2:9, 5] / 2  # the finger column at z = 1
    finger = Detection((5, 2, 5, 8), pixels=np.argwhere(np.isclose(pts[..., 2], 1.0)))
    assert lift(finger, pts, geo.valid(0), window=2)[2] == pytest.approx(1.0)
    assert lift(Detection((0, 0, 2, 2)), pts, np.zeros((20, 20), bool)) is None


def test_gaps_are_filled_up_to_max_gap_else_rejected():
    xyz = np.arange(8, dtype=float)[:, None].repeat(3, 1)
    measured = np.ones(8, bool)
    measured[[2, 3]] = False
    np.testing.assert_allclose(fill_gaps(np.where(measured[:, None], xyz, 0), measured, max_gap=2), xyz)
    with pytest.raises(Rejected, match=filters.LOST_GRIPPER):
        fill_gaps(xyz, measured, max_gap=1)


def _two_fingers(u: float, v: float = 10.0) -> list[Detection]:
    return [Detection((u - 3, v - 1, u - 2, v + 1)), Detection((u + 2, v - 1, u + 3, v + 1))]


def test_track_gripper_midpoint_fill_and_jump_filter():
    geo = _geometry(T=6)
    dets = [_two_fingers(6 + t) for t in range(6)]
    dets[2] = dets[2][:1]  # one finger lost for a frame: filled
    track = track_gripper(dets, geo, max_gap=1)
    assert track.num_filled == 1
    from md3d.geometry import project

    uv, _ = project(track.xyz, geo.K)
    np.testing.assert_allclose(uv[:, 0], 6 + np.arange(6), atol=0.51)
    jumpy = [_two_fingers(6 + (8 if t == 3 else 0)) for t in range(6)]
    with pytest.raises(Rejected, match=filters.GRIPPER_JUMP):
        track_gripper(jumpy, geo, max_jump=0.2)
    with pytest.raises(Rejected, match=filters.LOST_GRIPPER):
        track_gripper([[] for _ in range(6)], geo)


def test_colour_detector_finds_two_fingers_below_the_palm():
    frame = np.full((30, 30, 3), 120, np.uint8)
    magenta = np.array([230, 0, 230])
    frame[2:12, 13:17] = magenta  # wrist
    frame[12:15, 6:24] = (magenta * 0.6).astype(np.uint8)  # palm, shaded
    frame[15:22, 7:9] = magenta  # left finger
    frame[15:22, 21:23] = (magenta * 0.4).astype(np.uint8)  # right finger in shadow
    dets = ColorFingerDetector(rgb=(230, 0, 230)).detect_frame(frame, magenta.astype(float))
    centres = sorted(d.centre[0] for d in dets)
    assert len(dets) == 2 and centres == pytest.approx([7.5, 21.5])
    assert all(d.centre[1] == pytest.approx(18.0) for d in dets)


def test_relatively_static_object_track():
    g = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0], [4, 0, 0], [5, 0, 0]], float)
    track = relatively_static_track(np.array([2.0, 1.0, 0.0]), g, grasp=2, release=4)
    np.testing.assert_allclose(track[:, 0], [2, 2, 2, 3, 3, 3])  # static, carried at a fixed offset, static
    np.testing.assert_allclose(track[:, 1], 1.0)
    np.testing.assert_allclose(relatively_static_track(np.zeros(3), g, 1, None)[:, 0], [0, 0, 1, 2, 3, 4])


def test_object_centre_and_radius_from_the_mask():
    geo = _geometry(T=1)
    mask = np.zeros((20, 20), bool)
    mask[5:11, 5:15] = True
    centre, radius = object_from_mask(geo.points[0], geo.valid(0), mask, percentile=0)
    x = geo.points[0][mask][:, 0]
    assert centre[0] == pytest.approx((x.min() + x.max()) / 2) and radius == pytest.approx(x.max() - x.min())
    assert object_from_mask(geo.points[0], np.zeros((20, 20), bool), mask) is None


def test_umeyama_recovers_a_similarity_and_reports_the_residual():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    src = rng.normal(size=(30, 3))
    R = Rotation.from_euler("xyz", [20, -40, 75], degrees=True).as_matrix()
    dst = 0.3 * src @ R.T + [1.0, -2.0, 0.5]
    a = umeyama(src, dst)
    assert a.scale == pytest.approx(0.3) and np.allclose(a.R, R) and a.rmse < 1e-9
    np.testing.assert_allclose(a.apply(src), dst, atol=1e-9)
    noisy = umeyama(src, dst + rng.normal(0, 0.01, dst.shape))
    assert 0.012 < noisy.rmse < 0.02  # ~ 0.01 * sqrt(3) per point
    assert umeyama(np.zeros((5, 3)), dst[:5]) is None  # a gripper that never moves cannot be aligned


def test_hint_box_and_qwen_prompt_parse_logic():
    img = np.zeros((100, 200, 3), np.uint8)
    assert HintBoxGrounder(size=0.2)(img, "cup", np.array([50.0, 40.0])) == (40.0, 30.0, 60.0, 50.0)
    assert HintBoxGrounder()(img, "cup", np.array([250.0, 40.0])) is None
    assert "red cup" in grounding_prompt("red cup") and "bbox_2d" in grounding_prompt("red cup")
    # Qwen2.5-VL: JSON in a code fence, pixels of the resized model input (here 2x the image).
    answer = '```json\n[{"bbox_2d": [20, 40, 100, 120], "label": "cup"}, {"bbox_2d": [300, 10, 380, 60]}]\n```'
    boxes = parse_boxes(answer, (100, 200), "absolute", model_size=(200, 400))
    assert boxes == [(10.0, 20.0, 50.0, 60.0), (150.0, 5.0, 190.0, 30.0)]
    # Qwen2-VL: 0-1000 coordinates as (x1,y1),(x2,y2).
    assert parse_boxes("<|box_start|>(100,200),(300,400)<|box_end|>", (100, 200), "relative1000") == [(20.0, 20.0, 60.0, 40.0)]
    assert parse_boxes("no object here", (100, 200)) == []
    assert choose_box(boxes, np.array([30.0, 40.0]), 10) == boxes[0]  # contains the hint
    assert choose_box(boxes, np.array([140.0, 40.0]), 40) == boxes[1]  # nearest centre within reach
    assert choose_box(boxes, np.array([100.0, 90.0]), 5) is None


def test_model_components_fail_clearly_without_weights(tmp_path):
    from md3d.data.curation.labelling.pointmaps import DepthPointMaps

    with pytest.raises(CheckpointError, match="no weights file"):
        YoloFingerDetector(tmp_path / "fingers.pt").load()
    with pytest.raises(CheckpointError, match="no model in"):
        QwenGrounder(tmp_path / "qwen").load()

    class NoDepth:
        id, depth, K = "ep", None, None

    with pytest.raises(Rejected, match=filters.NO_GEOMETRY):
        DepthPointMaps()(NoDepth())


def test_yolo_detector_with_ultralytics(tmp_path):
    pytest.importorskip("ultralytics", reason="ultralytics is optional (it needs torchvision)")
    from ultralytics import YOLO

    weights = tmp_path / "fingers.pt"
    YOLO("yolov8n.yaml").save(str(weights))
    det = YoloFingerDetector(weights, conf=0.0)

    class Ep:
        frames = np.zeros((2, 64, 64, 3), np.uint8)

    out = det(Ep())
    assert len(out) == 2 and all(isinstance(d, Detection) for f in out for d in f)
