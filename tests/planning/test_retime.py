"""Time reallocation: frames per stage by arc length, speeds following the velocity profile."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.planning.polyline import path_length
from md3d.planning.retime import retime, split_frames
from md3d.planning.velocity import PROFILES, get_profile


def test_split_frames_is_proportional_with_a_minimum_of_two():
    assert split_frames([1.0, 2.0, 1.0], 48) == [12, 24, 12]
    counts = split_frames([0.01, 5.0, 3.0], 30)
    assert sum(counts) == 30 and counts[0] == 2 and counts[1] > counts[2]
    assert split_frames([0.0, 0.0, 0.0], 9) == [3, 3, 3]
    with pytest.raises(InputError, match="num_frames"):
        split_frames([1.0, 1.0, 1.0], 5)


@pytest.mark.parametrize("name", PROFILES)
def test_profiles_have_unit_area_and_monotone_progress(name):
    prof = get_profile(name)
    u = np.linspace(0, 1, 2001)
    progress = prof.progress(u)
    assert progress[0] == pytest.approx(0) and progress[-1] == pytest.approx(1)
    assert (np.diff(progress) >= -1e-12).all()
    np.testing.assert_allclose(np.gradient(progress, u)[5:-5], prof.speed(u)[5:-5], atol=2e-3)


def _paths():
    t = np.linspace(0, np.pi, 40)
    curve = np.stack([np.cos(t), np.sin(t), 0.1 * t], axis=1)  # irregularly spaced points on an arc
    curve = curve[np.unique(np.round(np.sort(np.random.default_rng(0).uniform(0, 39, 25))).astype(int))]
    a = np.array([[2.0, 0, 0], [1.0, 0, 0], curve[0]])
    return [a, curve, np.array([curve[-1], [0.0, -2, 0], [2.0, 0, 0]])]


@pytest.mark.parametrize("name", ["sine", "trapezoid", "minjerk"])
def test_reallocated_speed_follows_the_profile(name):
    paths = _paths()
    prof = get_profile(name)
    out = retime(paths, 49, prof)
    assert out.positions.shape == (49, 3) and out.stage.shape == (49,)
    np.testing.assert_array_equal(out.positions[0], paths[0][0])
    expected = np.zeros(49)
    frame = 1
    for path, n in zip(paths, out.frames_per_stage, strict=True):
        u_mid = (np.arange(n) + 0.5) / n
        expected[frame : frame + n] = prof.speed(u_mid) * path_length(path) / n
        np.testing.assert_allclose(out.positions[frame + n - 1], path[-1])
        frame += n
    corr = np.corrcoef(out.speeds_after[1:], expected[1:])[0, 1]
    assert corr >= 0.95
    assert corr > np.corrcoef(out.speeds_before[1:], expected[1:])[0, 1]


def test_constant_profile_gives_equal_steps_within_a_stage():
    paths = [np.array([[0.0, 0, 0], [3.0, 0, 0]]), np.array([[3.0, 0, 0], [3.0, 4, 0]]),
             np.array([[3.0, 4, 0], [0.0, 0, 0]])]
    out = retime(paths, 25, get_profile("constant"))
    assert out.frames_per_stage == [6, 8, 10]
    for k, length, n in zip(range(3), (3, 4, 5), out.frames_per_stage, strict=True):
        np.testing.assert_allclose(out.speeds_after[out.stage == k][-n:], length / n)
    assert out.speeds_after[0] == 0 and out.speeds_before[0] == 0
