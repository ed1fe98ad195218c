"""VGGT over a whole clip: md3d's post-processing (resize, per-frame intrinsics, extrinsics to the first
camera, confidence) with a small torch module that returns VGGT-shaped outputs from known depth."""

from __future__ import annotations

import numpy as np
import torch

from md3d.data.curation.bridge import BridgeEpisode
from md3d.data.curation.labelling.pointmaps import DepthPointMaps, VGGTPointMaps, vggt_outputs_to_clip


class FakeVGGT(torch.nn.Module):
    """Returns the given depth (resized to the model input), confidence 5 and a given pose encoding."""

    def __init__(self, depth: np.ndarray, K: np.ndarray, poses: np.ndarray | None = None) -> None:
        super().__init__()
        self.depth, self.K, self.poses = torch.as_tensor(depth), K, poses
        self.anchor = torch.nn.Parameter(torch.zeros(1))

    def forward(self, x):  # noqa: ANN001, ANN201 - VGGT's call signature
        B, S, _, h, w = x.shape
        H, W = self.depth.shape[1:]
        d = torch.nn.functional.interpolate(self.depth[:, None], size=(h, w), mode="nearest")[:, 0]
        fov_w = 2 * np.arctan((W / 2) / self.K[0, 0])
        fov_h = 2 * np.arctan((H / 2) / self.K[1, 1])
        pose = np.zeros((S, 9))
        pose[:, 6] = 1.0  # identity quaternion (x, y, z, w)
        if self.poses is not None:
            pose[:, :7] = self.poses
        pose[:, 7], pose[:, 8] = fov_h, fov_w
        return {"depth": d[None, ..., None], "depth_conf": torch.full((1, S, h, w), 5.0),
                "pose_enc": torch.as_tensor(pose)[None]}


def _episode(T: int = 3, H: int = 42, W: int = 56) -> BridgeEpisode:
    K = np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])
    depth = np.full((T, H, W), 1.0, np.float32)
    depth[:, 10:20, 10:20] = 0.8
    state = np.zeros((T, 7), np.float32)
    return BridgeEpisode("e", "bridge_rlds", "pick up the cup", state, np.ones((T, 7)), np.zeros((T, H, W, 3), np.uint8),
                         depth=depth, K=K)


def test_clip_pointmaps_from_a_static_camera_match_the_depth():
    ep = _episode()
    clip = VGGTPointMaps(model=FakeVGGT(ep.depth, ep.K), resolution=70, conf_percentile=0)(ep)
    exact = DepthPointMaps(intrinsics=None)(ep)
    assert clip.points.shape == exact.points.shape and clip.metric is False and clip.estimator == "vggt"
    np.testing.assert_allclose(clip.K[0, 0], ep.K[0, 0], rtol=1e-6)
    inner = np.s_[:, 2:-2, 2:-2]  # away from the border, where resizing mixes rows
    close = np.isclose(clip.points[inner][..., 2], exact.points[inner][..., 2], atol=1e-5).mean()
    assert close > 0.9 and (clip.confidence > 0).all()


def test_points_move_into_the_first_camera_frame():
    ep = _episode(T=2)
    from scipy.spatial.transform import Rotation

    q = Rotation.from_euler("z", 90, degrees=True).as_quat()  # x, y, z, w
    poses = np.array([[0, 0, 0, 0, 0, 0, 1], [0.1, 0.2, 0.3, *q]])
    outputs = FakeVGGT(ep.depth, ep.K, poses)(torch.zeros(1, 2, 3, 42, 56))
    static = vggt_outputs_to_clip(outputs, (42, 56), conf_percentile=0, static_camera=True)
    moved = vggt_outputs_to_clip(outputs, (42, 56), conf_percentile=0)
    np.testing.assert_allclose(moved.points[0], static.points[0], atol=1e-6)
    R = Rotation.from_quat(q).as_matrix()
    # Camera 1 is camera-from-world [R | t]: its points in the world (camera 0) are R^T (p - t).
    np.testing.assert_allclose(moved.points[1], (static.points[1] - [0.1, 0.2, 0.3]) @ R, atol=1e-5)
