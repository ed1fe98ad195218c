"""PSNR, SSIM, trajectory error, Frechet distance and FVD on inputs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.errors import CheckpointError, InputError
from md3d.eval import metrics
from md3d.eval.run import build_fvd_features


def _video(seed: int, shape=(4, 24, 24, 3)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def test_identical_videos_psnr_capped_ssim_one():
    v = _video(0)
    assert np.all(metrics.psnr_per_frame(v, v) == metrics.PSNR_CAP_DB)
    assert metrics.psnr(v, v, cap_db=60.0) == 60.0
    assert metrics.ssim(v, v) == pytest.approx(1.0, abs=1e-9)


def test_psnr_of_a_known_error():
    ref = np.full((2, 16, 16, 3), 100, np.uint8)
    pred = ref + 1  # MSE 1 -> 20 log10(255)
    assert metrics.psnr(pred, ref) == pytest.approx(20 * np.log10(255.0), abs=1e-5)


def test_ssim_drops_with_noise_and_handles_tiny_frames():
    ramp = np.linspace(40, 200, 32)
    v = np.broadcast_to(ramp[None, None, :, None], (3, 32, 32, 3)).astype(np.uint8)
    noisy = np.clip(v.astype(int) + np.random.default_rng(2).integers(-60, 60, v.shape), 0, 255).astype(np.uint8)
    assert metrics.ssim(noisy, v) < 0.5
    tiny = _video(3, (2, 6, 6, 3))
    assert metrics.ssim(tiny, tiny) == pytest.approx(1.0, abs=1e-9)


def test_shape_mismatch_is_an_input_error():
    with pytest.raises(InputError, match="one shape"):
        metrics.psnr(_video(0), _video(0, (4, 24, 20, 3)))


def test_trajectory_error_zero_and_shift():
    ref = np.random.default_rng(0).uniform(0, 64, (10, 2))
    assert metrics.trajectory_error(ref, ref) == 0.0
    assert metrics.trajectory_error(ref + [3.0, 4.0], ref) == pytest.approx(5.0)
    assert np.allclose(metrics.trajectory_errors(ref + [0.0, 2.0], ref), 2.0)


def test_frechet_distance_diagonal_gaussians_closed_form():
    mu1, mu2 = np.array([0.0, 1.0, -2.0]), np.array([1.0, 1.0, 0.0])
    v1, v2 = np.array([1.0, 4.0, 0.25]), np.array([9.0, 1.0, 0.25])
    # For diagonal covariances: |mu1-mu2|^2 + sum (sqrt(v1) - sqrt(v2))^2
    expected = np.sum((mu1 - mu2) ** 2) + np.sum((np.sqrt(v1) - np.sqrt(v2)) ** 2)
    assert metrics.frechet_distance(mu1, np.diag(v1), mu2, np.diag(v2)) == pytest.approx(expected)
    assert expected == pytest.approx(5.0 + 4.0 + 1.0)
    assert metrics.frechet_distance(mu1, np.diag(v1), mu1, np.diag(v1)) == pytest.approx(0.0, abs=1e-9)


def test_frechet_distance_from_samples_converges():
    rng = np.random.default_rng(0)
    a = rng.normal([0, 0], [1, 2], (20000, 2))
    b = rng.normal([3, 0], [1, 1], (20000, 2))
    d = metrics.frechet_distance(*metrics.feature_statistics(a), *metrics.feature_statistics(b))
    assert d == pytest.approx(9.0 + 1.0, rel=0.05)


def test_fvd_skipped_with_a_clear_message_when_no_i3d(tmp_path, hydra_compose):
    import dataclasses

    from md3d.eval.config import evaluate_config

    shipped = evaluate_config(hydra_compose("evaluate", ["generated=g", "reference=r"])).fvd
    feats, note = build_fvd_features(dataclasses.replace(shipped, i3d=None))
    assert feats is None and "FVD skipped" in note and "fvd.i3d" in note
    feats, note = build_fvd_features(dataclasses.replace(shipped, i3d=str(tmp_path / "nope.pt"), required=False))
    assert feats is None and "nope.pt" in note
    with pytest.raises(CheckpointError, match="nope.pt"):
        build_fvd_features(dataclasses.replace(shipped, i3d=str(tmp_path / "nope.pt"), required=True))
    with pytest.raises(CheckpointError, match="fvd.i3d"):
        metrics.I3DFeatures(tmp_path / "nope.pt")


def test_fvd_through_a_torchscript_feature_network(tmp_path):
    """A small TorchScript with the StyleGAN-V I3D call signature exercises the real loading path."""
    import torch

    class TinyI3D(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            torch.manual_seed(0)
            self.conv = torch.nn.Conv3d(3, 6, 3, stride=(2, 8, 8))

        def forward(self, x: torch.Tensor, rescale: bool = False, resize: bool = False,
                    return_features: bool = True) -> torch.Tensor:
            return self.conv(x).mean(dim=(2, 3, 4))

    path = tmp_path / "i3d.pt"
    torch.jit.script(TinyI3D()).save(str(path))
    feats = metrics.I3DFeatures(path, batch_size=3)
    a = [_video(s, (4, 16, 16, 3)) for s in range(8)]
    b = [np.clip(v.astype(int) // 3, 0, 255).astype(np.uint8) for v in a]
    assert feats(a).shape == (8, 6)
    assert metrics.fvd(a, a, feats) == pytest.approx(0.0, abs=1e-6)
    assert metrics.fvd(a, b, feats) > 1e-3
