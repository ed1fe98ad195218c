"""Sphere-to-circle perspective projection and circle rasterisation, straight at latent resolution."""

from __future__ import annotations

import numpy as np
import torch

from md3d.errors import InputError
from md3d.geometry import as_intrinsics


def _as_tensor(x: object, dtype: torch.dtype = torch.float32, device: torch.device | None = None) -> torch.Tensor:
    if isinstance(x, torch.Tensor):
        return x.to(dtype=dtype, device=device)
    return torch.as_tensor(np.asarray(x), dtype=dtype, device=device)


def project_spheres(
    centres: object,
    radius: object,
    K: object,
    spatial_factor: int = 1,
    min_depth: float = 1e-6,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Project spheres (T, 3) of radius r (scalar or (T,)) to circles at latent resolution.

    Image-space centre `(fx X/Z + cx, fy Y/Z + cy)` and radii `(fx r / Z, fy r / Z)` (K at image resolution:
    an ellipse when the pixels are not square, e.g. after a non-uniform resize), then
    divided by the VAE's spatial factor with the pixel-centre convention of `md3d.geometry.scale_intrinsics`
    (pixel u -> latent cell `(u + 0.5) / f - 0.5`). Returns centres (T, 2) as (x, y) in latent cells and
    radii (T, 2) as (x, y) in latent cells; spheres at or behind the camera (Z <= min_depth) get radius 0.
    """
    Kd = as_intrinsics(np.asarray(K.detach().cpu() if isinstance(K, torch.Tensor) else K))
    c = _as_tensor(centres)
    if c.ndim != 2 or c.shape[-1] != 3:
        raise InputError(f"sphere centres: expected (T, 3), got {tuple(c.shape)}")
    if spatial_factor < 1:
        raise InputError(f"spatial_factor must be >= 1, got {spatial_factor}")
    r = _as_tensor(radius, device=c.device).expand(c.shape[0])
    z = c[:, 2]
    valid = z > min_depth
    safe_z = torch.where(valid, z, torch.ones_like(z))
    fx, fy, cx, cy = (float(v) for v in (Kd[0, 0], Kd[1, 1], Kd[0, 2], Kd[1, 2]))
    u = fx * c[:, 0] / safe_z + cx
    v = fy * c[:, 1] / safe_z + cy
    f = float(spatial_factor)
    uv = torch.stack([(u + 0.5) / f - 0.5, (v + 0.5) / f - 0.5], dim=-1)
    radii = torch.stack([torch.where(valid, fx * r / safe_z / f, torch.zeros_like(z)),
                         torch.where(valid, fy * r / safe_z / f, torch.zeros_like(z))], dim=-1)
    return uv, radii


def circle_masks(centres: torch.Tensor, radii: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Rasterise circles / ellipses (T, 2) (x, y) with radii (T,) or (T, 2) (x, y) as bool masks (T, height,
    width); cell (i, j) sits at (j, i).

    A cell is inside when its centre lies within the ellipse; every shape with positive radii also covers
    the cell nearest its centre (when that cell is on the grid) so that far, tiny spheres still mark one
    latent cell instead of vanishing.
    """
    r = radii if radii.ndim == 2 else radii[:, None].expand(-1, 2)
    ys = torch.arange(height, device=centres.device, dtype=centres.dtype).view(1, height, 1)
    xs = torch.arange(width, device=centres.device, dtype=centres.dtype).view(1, 1, width)
    cx = centres[:, 0].view(-1, 1, 1)
    cy = centres[:, 1].view(-1, 1, 1)
    positive = (r > 0).all(dim=1)
    rx = torch.where(positive, r[:, 0], torch.ones_like(r[:, 0])).view(-1, 1, 1)
    ry = torch.where(positive, r[:, 1], torch.ones_like(r[:, 1])).view(-1, 1, 1)
    dx2, dy2 = (xs - cx) ** 2, (ys - cy) ** 2
    round_ = (rx == ry).view(-1, 1, 1)  # square pixels: the plain circle test (bit-identical to before)
    inside = torch.where(round_, dx2 + dy2 <= rx**2, dx2 / rx**2 + dy2 / ry**2 <= 1.0)
    masks = inside & positive.view(-1, 1, 1)
    # the cell nearest the centre, for shapes too small to reach it (radii >= sqrt(2)/2 always do)
    small = positive & (r.min(dim=1).values < 0.7072)
    if bool(small.any()):
        near = torch.round(centres).long()
        on = small & (near[:, 0] >= 0) & (near[:, 0] < width) & (near[:, 1] >= 0) & (near[:, 1] < height)
        t = torch.nonzero(on).flatten()
        masks[t, near[t, 1], near[t, 0]] = True
    return masks
