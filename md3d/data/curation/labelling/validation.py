"""Stage 7: validate the lifted 3D gripper track against proprioception with a similarity (Umeyama) fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Alignment:
    """dst ~ scale * R @ src + t, with the root-mean-square residual in dst's units."""

    scale: float
    R: np.ndarray
    t: np.ndarray
    rmse: float

    def apply(self, src: np.ndarray) -> np.ndarray:
        """Map points (N, 3) from the source frame to the destination frame."""
        return self.scale * np.asarray(src, dtype=np.float64) @ self.R.T + self.t


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Alignment | None:
    """Least-squares similarity transform from src (N, 3) to dst (N, 3) (Umeyama 1991); None if degenerate."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3 or len(src) < 3:
        return None
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float((xs**2).sum() / len(src))
    if var_s < 1e-12:
        return None
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    scale = float(np.trace(np.diag(D) @ S) / var_s) if with_scale else 1.0
    t = mu_d - scale * R @ mu_s
    resid = dst - (scale * xs @ R.T + scale * mu_s @ R.T + t)
    return Alignment(scale, R, t, float(np.sqrt((resid**2).sum(1).mean())))
