"""Latent editing against an independent per-cell computation on random inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from md3d.errors import InputError
from md3d.geometry import project, scale_intrinsics
from md3d.latent_edit import (
    GripperLatentConfig,
    LatentVectors,
    TrajectoryCondition,
    build_edited_latent,
    build_pooled_edited_latent,
    circle_masks,
    cogvideox_temporal_pool,
    condition_masks,
    gripper_vectors,
    pad_latent_frames,
    pool_object_vector,
    project_spheres,
    unpad_latent_frames,
)

F = 8  # VAE spatial factor
H, W = 96, 128
K = np.array([[110.0, 0, 63.5], [0, 105.0, 47.5], [0, 0, 1]])


def _random_tracks(rng: np.random.Generator, t: int) -> tuple[np.ndarray, np.ndarray]:
    z = rng.uniform(0.6, 2.0, size=(t, 1))
    uv = rng.uniform([0, 0], [W, H], size=(t, 2))
    xy = (uv - K[[0, 1], [2, 2]]) / K[[0, 1], [0, 1]] * z
    return np.concatenate([xy, z], 1).astype(np.float32), rng.uniform(-0.2, 0.2, size=(t, 3)).astype(np.float32)


def _cond(grip, obj, closed, object_radius, gripper_radius, mask=None) -> TrajectoryCondition:
    return TrajectoryCondition(K=K, gripper_xyz=grip, object_xyz=obj, closed=closed,
                               object_mask=np.ones((H, W)) if mask is None else mask,
                               object_radius=object_radius, gripper_radius=gripper_radius)


def _gripper_config(**kw) -> GripperLatentConfig:
    base = {"vector_file": None, "bias_scale": 0.5, "bias_units": "absolute", "open_bias_file": None,
            "closed_bias_file": None}
    return GripperLatentConfig(**{**base, **kw})


def _reference_masks(centres: np.ndarray, radius: float, h: int, w: int) -> np.ndarray:
    """Independent rasteriser: latent-resolution intrinsics, then a loop over cells (an ellipse: fx != fy)."""
    k_lat = scale_intrinsics(K, 1 / F, 1 / F)
    uv, z = project(centres, k_lat)
    out = np.zeros((len(centres), h, w), bool)
    for t in range(len(centres)):
        rx, ry = k_lat[0, 0] * radius / z[t], k_lat[1, 1] * radius / z[t]
        for i in range(h):
            for j in range(w):
                d2 = ((j - uv[t, 0]) / rx) ** 2 + ((i - uv[t, 1]) / ry) ** 2
                near = (j == np.round(uv[t, 0])) and (i == np.round(uv[t, 1]))
                out[t, i, j] = d2 <= 1.0 or near
    return out


def test_projection_matches_pinhole_formula():
    rng = np.random.default_rng(0)
    pts, _ = _random_tracks(rng, 20)
    uv, r = project_spheres(pts, 0.05, K, F)
    u = K[0, 0] * pts[:, 0] / pts[:, 2] + K[0, 2]
    v = K[1, 1] * pts[:, 1] / pts[:, 2] + K[1, 2]
    np.testing.assert_allclose(uv[:, 0].numpy(), (u + 0.5) / F - 0.5, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(uv[:, 1].numpy(), (v + 0.5) / F - 0.5, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(r[:, 0].numpy(), K[0, 0] * 0.05 / pts[:, 2] / F, rtol=1e-5)
    np.testing.assert_allclose(r[:, 1].numpy(), K[1, 1] * 0.05 / pts[:, 2] / F, rtol=1e-5)  # fy, not fx


def test_radius_shrinks_with_distance_and_behind_camera_is_empty():
    pts = np.array([[0, 0, 1.0], [0, 0, 2.0], [0, 0, -1.0]], np.float32)
    _, r = project_spheres(pts, 0.1, K, F)
    torch.testing.assert_close(r[0], 2 * r[1])
    assert (r[2] == 0).all()
    masks = circle_masks(*project_spheres(pts, 0.1, K, F), H // F, W // F)
    assert masks[0].sum() > masks[1].sum() > 0 and masks[2].sum() == 0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_circle_masks_match_reference(seed):
    rng = np.random.default_rng(seed)
    pts, _ = _random_tracks(rng, 6)
    radius = float(rng.uniform(0.02, 0.15))
    got = circle_masks(*project_spheres(pts, radius, K, F), H // F, W // F).numpy()
    np.testing.assert_array_equal(got, _reference_masks(pts, radius, H // F, W // F))


def test_edited_latent_matches_independent_painting():
    rng = np.random.default_rng(4)
    t, c, h, w = 9, 4, H // F, W // F
    grip, _ = _random_tracks(rng, t)
    obj, _ = _random_tracks(rng, t)
    closed = rng.random(t) > 0.5
    first = torch.randn(c, h, w, generator=torch.Generator().manual_seed(0))
    vo, vg, bo, bc = (torch.randn(c) for _ in range(4))
    cond = _cond(grip, obj, closed, 0.12, 0.05)
    got = build_edited_latent(first, cond, F, LatentVectors(vo, vg, bo, bc)).numpy()

    om, gm = _reference_masks(obj, 0.12, h, w), _reference_masks(grip, 0.05, h, w)
    ref = np.repeat(first.numpy()[None], t, 0)
    for k in range(1, t):
        gv = (vg + (bc if closed[k] else bo)).numpy()
        for i in range(h):
            for j in range(w):
                if om[k, i, j]:
                    ref[k, :, i, j] = vo.numpy()
                if gm[k, i, j]:
                    ref[k, :, i, j] = gv
    np.testing.assert_allclose(got, ref, rtol=0, atol=0)
    # frame 0 is the first-frame latent, untouched even where circles fall
    assert torch.equal(torch.as_tensor(got[0]), first)
    labels = condition_masks(h, w, cond, F)
    assert labels.dtype == np.uint8 and labels.shape == (t, h, w) and not labels[0].any()
    np.testing.assert_array_equal(labels[1:] == 2, gm[1:])


def test_painted_values_are_pooled_vectors():
    c, h, w = 16, H // F, W // F
    first = torch.randn(c, h, w)
    mask = np.zeros((H, W), bool)
    mask[40:64, 48:80] = True  # cells 5..7 x 6..9 fully covered
    vo = pool_object_vector(first, mask)
    torch.testing.assert_close(vo, first[:, 5:8, 6:10].mean(dim=(1, 2)))
    grip = np.array([[0.0, 0.0, 1.0]] * 5, np.float32)
    obj = np.array([[0.3, 0.2, 1.5]] * 5, np.float32)
    closed = np.array([0, 0, 1, 1, 0], bool)
    cond = _cond(grip, obj, closed, 0.1, 0.04, mask)
    vg, bo, bc = gripper_vectors(first, cond, F, _gripper_config(bias_scale=0.25))
    torch.testing.assert_close(bo, torch.full((c,), 0.25))
    torch.testing.assert_close(bc, torch.full((c,), -0.25))
    # scaled units: one unit of the unit-variance latent in the condition's units (SVD: 1 / 0.18215)
    _, bo_s, bc_s = gripper_vectors(first, cond, F, _gripper_config(bias_scale=0.25, bias_units="scaled"), 5.0)
    torch.testing.assert_close(bo_s, torch.full((c,), 1.25))
    torch.testing.assert_close(bc_s, torch.full((c,), -1.25))
    ed = build_edited_latent(first, cond, F, LatentVectors(vo, vg, bo, bc))
    om, gm = (condition_masks(h, w, cond, F) == v for v in (1, 2))
    for k in range(1, 5):
        cells = ed[k].permute(1, 2, 0)
        assert torch.allclose(cells[torch.as_tensor(om[k])], vo.expand(int(om[k].sum()), c))
        want = vg + (bc if closed[k] else bo)
        assert torch.allclose(cells[torch.as_tensor(gm[k])], want.expand(int(gm[k].sum()), c))


def test_gripper_vector_from_file(tmp_path):
    first = torch.randn(4, 6, 8)
    np.save(tmp_path / "g.npy", np.arange(4, dtype=np.float32))
    cond = _cond(np.array([[0, 0, 1.0]]), np.array([[0, 0, 1.0]]), [False], 0.05, 0.05)
    vg, _, _ = gripper_vectors(first, cond, F, _gripper_config(vector_file=str(tmp_path / "g.npy")))
    torch.testing.assert_close(vg, torch.arange(4, dtype=torch.float32))
    with pytest.raises(InputError, match="expected 4 values"):
        np.save(tmp_path / "bad.npy", np.zeros(3, np.float32))
        gripper_vectors(first, cond, F, _gripper_config(vector_file=str(tmp_path / "bad.npy")))


def test_empty_object_mask_raises():
    with pytest.raises(InputError, match="object mask is empty"):
        pool_object_vector(torch.randn(4, 6, 8), np.zeros((48, 64), bool))


@pytest.mark.parametrize(("t", "want"), [(9, 3), (49, 13), (1, 1), (5, 2)])
def test_cogvideox_pool_shapes_and_values(t, want):
    x = torch.randn(t, 3, 2, 2)
    y = cogvideox_temporal_pool(x, dim=0)
    assert y.shape == (want, 3, 2, 2)
    assert torch.equal(y[0], x[0])
    for k in range(1, want):
        torch.testing.assert_close(y[k], x[1 + 4 * (k - 1): 1 + 4 * k].mean(0))


def test_cogvideox_pool_rejects_bad_length():
    with pytest.raises(InputError, match="1 \\+ 4k"):
        cogvideox_temporal_pool(torch.randn(8, 2, 2, 2))


def test_cogvideox15_padding_mirrors_diffusers():
    x = torch.randn(2, 13, 4, 3, 5)
    p = pad_latent_frames(x, 2, dim=1)
    assert p.shape[1] == 14 and torch.equal(p[:, 0], x[:, 0]) and torch.equal(p[:, 1:], x)
    # diffusers' image latent for 1.5: first_frame = lat[:, : n % p_t]; cat([first_frame, lat])
    ref = torch.cat([x[:, : x.shape[1] % 2], x], dim=1)
    assert torch.equal(p, ref)
    assert torch.equal(unpad_latent_frames(p, 13), x)
    assert pad_latent_frames(x, None) is x and pad_latent_frames(p, 2) is p


@pytest.mark.parametrize("t", [9, 49])
def test_pooled_builder_equals_build_then_pool(t):
    rng = np.random.default_rng(t)
    c, h, w = 16, H // F, W // F
    grip, _ = _random_tracks(rng, t)
    obj, _ = _random_tracks(rng, t)
    closed = rng.random(t) > 0.5
    first = torch.randn(c, h, w)
    args = (first, _cond(grip, obj, closed, 0.2, 0.1), F, LatentVectors(*(torch.randn(c) for _ in range(4))))
    want = cogvideox_temporal_pool(build_edited_latent(*args))
    got = build_pooled_edited_latent(*args)
    assert got.shape == (1 + (t - 1) // 4, c, h, w)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    assert torch.equal(got[0], first)


def test_trajectory_condition_validates_once_and_resizes():
    grip = np.zeros((5, 3), np.float32) + [0, 0, 1]
    with pytest.raises(InputError, match="object_xyz"):
        _cond(grip, grip[:4], np.zeros(5, bool), 0.1, 0.05)
    with pytest.raises(InputError, match="closed"):
        _cond(grip, grip, np.zeros(4, bool), 0.1, 0.05)
    with pytest.raises(InputError, match="gripper_radius"):
        _cond(grip, grip, np.zeros(5, bool), 0.1, 0.0)
    mask = np.zeros((H, W), bool)
    mask[10:30, 20:40] = True
    cond = _cond(grip, grip, np.zeros(5, bool), 0.1, 0.05, mask)
    assert cond.num_frames == 5 and cond.size == (H, W) and cond.object_mask.dtype == np.float32
    half = cond.to_resolution(H // 2, W // 2)
    assert half.size == (H // 2, W // 2) and half.object_mask[5:15, 10:20].all() and half.object_mask.sum() == 100
    np.testing.assert_allclose(half.K, scale_intrinsics(K, 0.5, 0.5))
    assert cond.to_resolution(H, W) is cond


def test_erase_variant_fills_start_cells_with_the_surrounding_table():
    from md3d.latent_edit import ObjectLatentConfig, latent_vectors, source_fill

    c, h, w = 4, H // F, W // F
    first = torch.randn(c, h, w, generator=torch.Generator().manual_seed(1))
    mask = np.zeros((H, W), bool)
    mask[40:56, 48:64] = True  # cells 5..6 x 6..7
    cells, fill = source_fill(first, mask)
    assert cells.sum() == 4 and cells[5:7, 6:8].all()
    ring = torch.zeros(h, w, dtype=torch.bool)
    ring[4:8, 5:9] = True
    ring[5:7, 6:8] = False
    torch.testing.assert_close(fill, first[:, ring].mean(dim=1))
    # the object moves away after frame 1; the gripper stays far from both
    t = 4
    obj = np.array([[0.0, 0.0, 1.0]] * t, np.float32)
    K = np.array([[100.0, 0, 56], [0, 100.0, 44], [0, 0, 1]])
    obj[2:] = [[0.3, -0.3, 1.0]] * 2
    grip = np.array([[-0.4, 0.35, 1.0]] * t, np.float32)
    from md3d.latent_edit import TrajectoryCondition

    cond = TrajectoryCondition(K=K, gripper_xyz=grip, object_xyz=obj, closed=np.zeros(t, bool), object_mask=mask,
                               object_radius=0.05, gripper_radius=0.03)
    keep = build_edited_latent(first, cond, F, latent_vectors(first, cond, F, _gripper_config(),
                                                              object_config=ObjectLatentConfig("keep")))
    vec = latent_vectors(first, cond, F, _gripper_config(), object_config=ObjectLatentConfig("erase"))
    erase = build_edited_latent(first, cond, F, vec)
    assert torch.equal(erase[0], first) and torch.equal(keep[0], first)
    start = erase[3].permute(1, 2, 0)[cells]
    torch.testing.assert_close(start, fill.expand_as(start))  # the object left: only table at its start
    torch.testing.assert_close(keep[3].permute(1, 2, 0)[cells], first.permute(1, 2, 0)[cells])
    om = torch.as_tensor(condition_masks(h, w, cond, F) == 1)
    for k in range(1, t):  # where the object is painted both variants agree
        torch.testing.assert_close(erase[k].permute(1, 2, 0)[om[k]], keep[k].permute(1, 2, 0)[om[k]])
    pooled = build_pooled_edited_latent(first, cond, F, vec, temporal_factor=1)
    torch.testing.assert_close(pooled, erase)
    with pytest.raises(InputError, match="object_latent.source"):
        ObjectLatentConfig("hide")
