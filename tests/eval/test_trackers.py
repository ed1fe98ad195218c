"""The colour tracker on rendered discs, and the CoTracker adapter's loading and I/O contract."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.errors import CheckpointError, InputError
from md3d.eval.pipeline import reference_tracks
from md3d.eval.trackers import ColorTracker, CoTrackerTracker, Tracker, TrackQuery
from md3d.io.video import decode_video, encode_video

from .disc_world import GRIPPER_RGB, OBJECT_RGB, make_episode, shift_after_first


def _queries(tracks):
    return [TrackQuery("robot", tuple(tracks["robot"][0]), GRIPPER_RGB),
            TrackQuery("object", tuple(tracks["object"][0]), OBJECT_RGB)]


def test_color_tracker_follows_the_discs_through_an_mp4_round_trip():
    ep = make_episode(num_frames=10, seed=3)
    ref = reference_tracks(ep)
    frames = decode_video(encode_video(ep.frames))  # codec noise as in real evaluation
    tracker = ColorTracker(points={})  # discs: centroids for both parts
    assert isinstance(tracker, Tracker)
    out = tracker.track(frames, _queries(ref))
    for part in ("robot", "object"):
        assert out[part].visible.all()
        # Before the grasp the object disc is whole; once the gripper disc covers part of it the centroid
        # shifts by at most the occluded area's share, a pixel or so.
        assert np.abs(out[part].uv - ref[part]).max() < 1.5, part
    assert np.abs(out["robot"].uv - ref["robot"]).max() < 0.5


def test_unanchored_tracker_reports_a_global_shift():
    ep = make_episode(seed=1)
    ref = reference_tracks(ep)
    shifted = np.zeros_like(ep.frames)
    shifted[:, :, 3:] = ep.frames[:, :, :-3]
    shifted[:, :, :3] = ep.frames[:, :, :1]
    out = ColorTracker(anchor=False, points={}).track(shifted, _queries(ref))
    assert np.allclose(out["robot"].uv - ref["robot"], [3.0, 0.0], atol=0.3)


def test_anchored_tracker_sees_a_shift_after_the_conditioning_frame():
    ep = make_episode(seed=2)
    ref = reference_tracks(ep)
    out = ColorTracker(points={}).track(shift_after_first(ep.frames, 4), _queries(ref))
    err = out["robot"].uv - ref["robot"]
    assert np.allclose(err[0], 0.0, atol=0.3)
    assert np.allclose(err[1:], [4.0, 0.0], atol=0.3)


def test_bottom_point_follows_the_fingertips_when_the_arm_leaves_the_frame():
    """A bar hanging from the top edge (an arm clipped by the frame): its centroid moves half as fast as
    its tip; the "bottom" point follows the tip."""
    frames = np.full((4, 40, 40, 3), 120, np.uint8)
    for t, tip in enumerate((10, 16, 22, 28)):
        frames[t, :tip, 18:22] = GRIPPER_RGB
    q = [TrackQuery("robot", (19.5, 9.0), GRIPPER_RGB)]
    bottom = ColorTracker(anchor=False).track(frames, q)["robot"].uv
    assert np.allclose(bottom, np.c_[np.full(4, 19.5), [8.0, 14.0, 20.0, 26.0]])
    centroid = ColorTracker(anchor=False, points={}).track(frames, q)["robot"].uv
    assert np.allclose(np.diff(centroid[:, 1]), 3.0)


def test_lost_part_holds_its_position_and_is_not_visible():
    ep = make_episode(seed=0)
    frames = ep.frames.copy()
    frames[3:] = frames[0, 0, 0]  # everything vanishes from frame 3
    ref = reference_tracks(ep)
    out = ColorTracker().track(frames, _queries(ref))["robot"]
    assert out.visible[:3].all() and not out.visible[3:].any()
    assert np.allclose(out.uv[3:], out.uv[2])


def test_color_tracker_needs_a_colour():
    with pytest.raises(InputError, match="gripper_rgb"):
        ColorTracker().track(np.zeros((2, 8, 8, 3), np.uint8), [TrackQuery("robot", (1.0, 1.0))])


def test_cotracker_missing_checkpoint_is_a_clear_error(tmp_path):
    tracker = CoTrackerTracker(tmp_path / "cotracker.pt")
    with pytest.raises(CheckpointError, match="tracker.checkpoint"):
        tracker.track(np.zeros((2, 8, 8, 3), np.uint8), [TrackQuery("robot", (1.0, 1.0))])
    bad = tmp_path / "state.pth"
    bad.write_bytes(b"not torchscript")
    with pytest.raises(CheckpointError, match="repo_dir"):
        CoTrackerTracker(bad).track(np.zeros((2, 8, 8, 3), np.uint8), [TrackQuery("robot", (1.0, 1.0))])


def test_cotracker_adapter_io_with_a_torchscript_model(tmp_path):
    """A TorchScript model with CoTracker's call signature: the adapter passes (t, u, v) queries and
    unpacks (1, T, N, 2) tracks and (1, T, N) visibilities per query."""
    import torch

    class DriftingPoints(torch.nn.Module):
        def forward(self, video: torch.Tensor, queries: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            t = video.shape[1]
            steps = torch.arange(t, dtype=torch.float32).view(1, t, 1, 1)
            tracks = queries[:, None, :, 1:] + steps * torch.tensor([1.0, 0.0])
            vis = (video.mean(dim=(2, 3, 4)) >= 0)[:, :, None].expand(-1, -1, queries.shape[1])
            return tracks, vis

    path = tmp_path / "cotracker_ts.pt"
    torch.jit.script(DriftingPoints()).save(str(path))
    out = CoTrackerTracker(path).track(np.zeros((5, 8, 8, 3), np.uint8),
                                       [TrackQuery("robot", (1.0, 2.0)), TrackQuery("object", (4.0, 5.0))])
    assert np.allclose(out["object"].uv, np.c_[4.0 + np.arange(5), np.full(5, 5.0)])
    assert out["robot"].visible.dtype == bool and out["robot"].visible.all()
