"""draw_tracks / overlay_masks: markers land exactly on the track, trails stop at the current frame."""

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.viz.overlay import draw_tracks, overlay_masks


def test_marker_at_each_tracked_pixel_and_input_untouched():
    frames = np.zeros((6, 40, 50, 3), np.uint8)
    uv = np.stack([np.linspace(5, 44, 6), np.linspace(30, 6, 6)], axis=1)
    out = draw_tracks(frames, [uv], [(255, 0, 0)], filled=[np.array([1, 0, 1, 0, 1, 0], bool)])
    assert frames.max() == 0
    for t in range(6):
        u, v = np.rint(uv[t]).astype(int)
        assert tuple(out[t, v, u]) == (255, 0, 0)


def test_trail_only_shows_the_past():
    frames = np.zeros((3, 30, 60, 3), np.uint8)
    uv = np.array([[5.0, 15.0], [30.0, 15.0], [55.0, 15.0]])
    out = draw_tracks(frames, [uv], [(0, 255, 0)], radius=2)
    assert out[0, :, 20:40].max() == 0  # frame 0: nothing drawn between the first and second point
    assert out[1, 15, 18, 1] > 0  # frame 1: the trail from point 0 to point 1
    assert out[1, :, 40:50].max() == 0  # ... but not ahead of the marker


def test_later_track_marker_not_hidden_and_nan_skipped():
    frames = np.zeros((2, 20, 20, 3), np.uint8)
    a = np.array([[10.0, 10.0], [np.nan, np.nan]])
    b = np.array([[2.0, 2.0], [10.0, 10.0]])
    out = draw_tracks(frames, [a, b], [(255, 0, 0), (0, 0, 255)])
    assert tuple(out[0, 10, 10]) == (255, 0, 0)
    assert tuple(out[1, 10, 10]) == (0, 0, 255)


def test_bad_shapes_raise():
    with pytest.raises(InputError):
        draw_tracks(np.zeros((3, 8, 8, 3), np.uint8), [np.zeros((2, 2))], [(1, 2, 3)])
    with pytest.raises(InputError):
        draw_tracks(np.zeros((3, 8, 8, 3), np.uint8), [np.zeros((3, 2))], [])


def test_overlay_masks_upsamples_labels():
    image = np.full((8, 8, 3), 100, np.uint8)
    masks = np.zeros((2, 2, 2), np.uint8)
    masks[1, 0, 0] = 1
    masks[1, 1, 1] = 2
    out = overlay_masks(image, masks, colors=[(0, 0, 255), (255, 0, 0)], alpha=1.0)
    assert out.shape == (2, 8, 8, 3)
    assert np.all(out[0] == 100)
    assert np.all(out[1, :4, :4] == (0, 0, 255)) and np.all(out[1, 4:, 4:] == (255, 0, 0))
    assert np.all(out[1, :4, 4:] == 100)
