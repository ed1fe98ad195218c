"""3D views in the table's frame (up = the support plane's normal, origin on the table, the image's right is
the view's right), and click marks / mask outlines sized with the image."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.viz.table import TableFrame


def _tilted(deg: float) -> tuple[np.ndarray, float]:
    """A table 0.8 m from a camera pitched `deg` degrees down from horizontal (90: top-down): normal, offset."""
    a = np.deg2rad(deg)
    normal = np.array([0.0, -np.cos(a), -np.sin(a)])  # towards the camera (camera y is down, z forward)
    return normal, 0.8


@pytest.mark.parametrize("deg", [20.0, 60.0, 89.0, 90.0])
def test_the_table_frame_is_upright_and_keeps_the_images_right(deg):
    normal, offset = _tilted(deg)
    table_point = -offset * normal  # the foot of the camera on the table plane
    frame = TableFrame.from_plane(normal, offset, anchor=table_point + [0.05, 0.0, 0.0])
    assert np.allclose(frame.up, normal)
    assert np.allclose(frame.axes @ frame.axes.T, np.eye(3))
    assert np.allclose(np.cross(frame.axes[0], frame.axes[1]), frame.axes[2])  # right-handed
    assert frame.to_table(frame.origin) == pytest.approx([0, 0, 0])
    assert frame.to_table(table_point)[2] == pytest.approx(0.0, abs=1e-9)  # the table is at height 0
    assert frame.to_table(np.zeros(3))[2] == pytest.approx(offset)  # the camera is `offset` above it
    right_of = table_point + np.array([0.1, 0.0, 0.0])  # a point to the image's right (camera +x)
    assert frame.to_table(right_of)[0] - frame.to_table(table_point)[0] == pytest.approx(0.1)
    if deg == 90.0:  # top-down: the image's top (camera -y) is forward
        assert frame.to_table(table_point + [0, -0.1, 0])[1] - frame.to_table(table_point)[1] == pytest.approx(0.1)


def test_the_app_view_is_in_the_table_frame():
    from md3d.app.figures import plan_figure

    normal, offset = _tilted(90.0)
    frame = TableFrame.from_plane(normal, offset, anchor=[0.0, 0.0, 0.8])
    table = np.array([[x, y, 0.8] for x in (-0.1, 0.1) for y in (-0.1, 0.1)])  # voxels on the table
    path = np.array([[0.0, 0.0, 0.6], [0.1, 0.0, 0.7]])  # above it, towards the image's right
    payload = {"voxels": table.tolist(), "paths": {"gripper": path.tolist()}, "points": {"start": [0, 0, 0.6]},
               "up": frame.up.tolist(), "table_origin": frame.origin.tolist()}
    fig = plan_figure(payload)
    occupied = next(t for t in fig.data if t.name == "occupied")
    assert np.allclose(occupied.z, 0.0)
    track = next(t for t in fig.data if t.name == "gripper track")
    assert track.z[0] == pytest.approx(0.2) and track.x[1] > track.x[0]  # above the table, moving right
    assert fig.layout.scene.zaxis.title.text.startswith("height above the table")


def test_click_marks_and_mask_outlines_grow_with_the_image():
    from md3d.viz.occupancy import render_overlay

    for (h, w), stroke in (((64, 64), 1), ((720, 1280), 3)):
        image = np.full((h, w, 3), 128, np.uint8)
        mask = np.zeros((h, w), bool)
        mask[h // 4:h // 2, w // 4:w // 2] = True
        out = render_overlay(image, mask, {"target": (3 * w // 4, 3 * h // 4)})
        changed = np.any(out != image, axis=-1)
        mark = np.argwhere(changed[h // 2 + 2:, w // 2 + 2:])  # the target's cross alone
        span = mark.max(axis=0) - mark.min(axis=0) + 1
        assert span.min() >= min(h, w) / 16  # arms a fixed share of the picture, not a fixed pixel count
        row = changed[3 * h // 4 - 4 * stroke, w // 2 + 2:]  # across the vertical arm, off its centre
        assert row.sum() >= stroke
        outline = changed[h // 2:h // 2 + 3 * stroke + 2, 3 * w // 8]  # below the mask's lower edge
        assert outline[:stroke].all()
