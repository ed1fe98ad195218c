"""Video metrics of the paper: PSNR, SSIM, FVD (Frechet distance of I3D features) and trajectory error."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import CheckpointError, InputError

# Identical frames have infinite PSNR; each frame's PSNR is capped here so a video mean stays finite
# (a frame that differs by one grey level in one pixel of a 64x64 frame is ~84 dB, so the cap never hides
# a real difference at the resolutions we evaluate).
PSNR_CAP_DB = 100.0

# The input resolution and value range of the common FVD I3D TorchScript (the StyleGAN-V /
# fvd-comparison export): (B, 3, T, 224, 224) float in [-1, 1], features before the classifier.
I3D_SIZE = 224
I3D_MIN_FRAMES = 9


def _check_pair(pred: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred, ref = np.asarray(pred), np.asarray(ref)
    if pred.shape != ref.shape or pred.ndim != 4 or pred.shape[-1] != 3:
        raise InputError(f"metrics: expected two (T, H, W, 3) videos of one shape, got {pred.shape} and {ref.shape}")
    return pred, ref


def _to_torch(video: np.ndarray) -> Any:
    import torch

    return torch.from_numpy(np.ascontiguousarray(video)).permute(0, 3, 1, 2).to(torch.float64)


def psnr_per_frame(pred: np.ndarray, ref: np.ndarray, cap_db: float = PSNR_CAP_DB) -> np.ndarray:
    """PSNR in dB of each frame of two uint8 (T, H, W, 3) videos, capped at `cap_db` (identical frames)."""
    from torchmetrics.functional.image import peak_signal_noise_ratio

    pred, ref = _check_pair(pred, ref)
    values = peak_signal_noise_ratio(
        _to_torch(pred), _to_torch(ref), data_range=255.0, reduction="none", dim=(1, 2, 3)
    )
    return np.minimum(values.numpy(), cap_db)


def ssim_per_frame(pred: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """SSIM of each frame of two uint8 (T, H, W, 3) videos (Gaussian window 11, sigma 1.5, as Wang et al.)."""
    from torchmetrics.functional.image import structural_similarity_index_measure

    pred, ref = _check_pair(pred, ref)
    kernel = min(11, *[s - (1 - s % 2) for s in pred.shape[1:3]])  # odd and no larger than the frame
    values = structural_similarity_index_measure(
        _to_torch(pred), _to_torch(ref), data_range=255.0, reduction="none", kernel_size=kernel
    )
    return values.numpy()


def psnr(pred: np.ndarray, ref: np.ndarray, cap_db: float = PSNR_CAP_DB) -> float:
    """Mean over frames of the capped per-frame PSNR (dB)."""
    return float(np.mean(psnr_per_frame(pred, ref, cap_db)))


def ssim(pred: np.ndarray, ref: np.ndarray) -> float:
    """Mean over frames of the per-frame SSIM."""
    return float(np.mean(ssim_per_frame(pred, ref)))


def trajectory_errors(tracked: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per-frame L2 distance (pixels) between a tracked (T, 2) and a reference (T, 2) 2D track."""
    a, b = np.asarray(tracked, dtype=np.float64), np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 2:
        raise InputError(f"trajectory error: expected two (T, 2) tracks, got {a.shape} and {b.shape}")
    return np.linalg.norm(a - b, axis=1)


def trajectory_error(tracked: np.ndarray, reference: np.ndarray) -> float:
    """TrajError (RoboMaster): mean L2 pixel distance between a tracked and a reference 2D track."""
    return float(np.mean(trajectory_errors(tracked, reference)))


def frechet_distance(mu1: np.ndarray, sigma1: np.ndarray, mu2: np.ndarray, sigma2: np.ndarray) -> float:
    """Frechet distance between N(mu1, sigma1) and N(mu2, sigma2): |mu1-mu2|^2 + Tr(S1 + S2 - 2 (S1 S2)^1/2)."""
    from scipy import linalg

    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    s1, s2 = np.atleast_2d(np.asarray(sigma1, np.float64)), np.atleast_2d(np.asarray(sigma2, np.float64))
    if mu1.shape != mu2.shape or s1.shape != s2.shape or s1.shape != (mu1.size, mu1.size):
        raise InputError(f"frechet distance: inconsistent shapes {mu1.shape} {s1.shape} {mu2.shape} {s2.shape}")
    covmean, _ = linalg.sqrtm(s1 @ s2, disp=False)
    if not np.all(np.isfinite(covmean)):
        # Singular product (few samples): regularise as in the reference FID code.
        offset = np.eye(s1.shape[0]) * 1e-6
        covmean = linalg.sqrtm((s1 + offset) @ (s2 + offset))
    covmean = np.real(covmean)
    diff = mu1 - mu2
    return float(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(covmean))


def feature_statistics(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and covariance (D, D) of features (N, D)."""
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[0] < 2:
        raise InputError(f"feature statistics: need (N >= 2, D) features, got {f.shape}")
    return f.mean(axis=0), np.cov(f, rowvar=False)


class I3DFeatures:
    """I3D video features for FVD, from a local TorchScript file (or a torch.save'd nn.Module)."""

    def __init__(self, path: str | os.PathLike, device: str = "cpu", batch_size: int = 4) -> None:
        import torch

        p = Path(path)
        if not p.is_file():
            raise CheckpointError(f"fvd: no I3D network at {p} (give eval fvd.i3d=PATH to i3d_torchscript.pt)")
        try:
            self.net = torch.jit.load(str(p), map_location=device).eval()
            self._kwargs: dict[str, Any] = {"rescale": False, "resize": False, "return_features": True}
        except RuntimeError:
            self.net = torch.load(p, map_location=device, weights_only=False).eval()
            self._kwargs = {}
        self.device = device
        self.batch_size = batch_size

    def _forward(self, x: Any) -> Any:
        if self._kwargs:
            try:
                return self.net(x, **self._kwargs)
            except RuntimeError:  # a TorchScript without the StyleGAN-V keyword arguments
                self._kwargs = {}
        return self.net(x)

    def __call__(self, videos: list[np.ndarray]) -> np.ndarray:
        """Features (N, D) of uint8 (T, H, W, 3) videos, resized to 224x224, values in [-1, 1]."""
        import torch
        import torch.nn.functional as F

        out = []
        with torch.no_grad():
            for i in range(0, len(videos), self.batch_size):
                chunk = []
                for v in videos[i : i + self.batch_size]:
                    x = torch.from_numpy(np.ascontiguousarray(v)).float().permute(0, 3, 1, 2)
                    x = F.interpolate(x, size=(I3D_SIZE, I3D_SIZE), mode="bilinear", align_corners=False)
                    if x.shape[0] < I3D_MIN_FRAMES:  # I3D's temporal pooling needs a minimum length
                        x = torch.cat([x, x[-1:].expand(I3D_MIN_FRAMES - x.shape[0], -1, -1, -1)])
                    chunk.append(x.permute(1, 0, 2, 3) / 127.5 - 1.0)
                feats = self._forward(torch.stack(chunk).to(self.device))
                out.append(feats.reshape(feats.shape[0], -1).cpu().numpy())
        return np.concatenate(out).astype(np.float64)


def fvd(generated: list[np.ndarray], reference: list[np.ndarray], features: I3DFeatures) -> float:
    """Frechet Video Distance between two sets of uint8 videos, using I3D features."""
    if len(generated) < 2 or len(reference) < 2:
        raise InputError(f"fvd: needs at least 2 videos per set, got {len(generated)} and {len(reference)}")
    mu1, s1 = feature_statistics(features(generated))
    mu2, s2 = feature_statistics(features(reference))
    return frechet_distance(mu1, s1, mu2, s2)
