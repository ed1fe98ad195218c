"""Signed distance field: agreement with scipy's EDT, sign convention, trilinear values and gradients."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from md3d.planning import compute_sdf
from md3d.planning.sdf import sample_sdf


def test_sdf_matches_scipy_edt_with_sign():
    rng = np.random.default_rng(0)
    occ = rng.random((17, 23, 11)) < 0.15
    expected = ndimage.distance_transform_edt(~occ) - ndimage.distance_transform_edt(occ)
    sdf = compute_sdf(occ)
    assert sdf.dtype == np.float32 and sdf.shape == occ.shape
    np.testing.assert_allclose(sdf, expected, atol=1e-5)
    assert (sdf[occ] < 0).all() and (sdf[~occ] > 0).all()


def test_sdf_of_a_plane_counts_voxels():
    occ = np.zeros((6, 6, 12), dtype=bool)
    occ[:, :, :3] = True
    sdf = compute_sdf(occ)
    np.testing.assert_allclose(sdf[2, 3, :], [-3, -2, -1, 1, 2, 3, 4, 5, 6, 7, 8, 9])
    assert (compute_sdf(np.zeros((3, 3, 3), bool)) > 0).all()


def test_trilinear_sampling_values_and_gradient():
    rng = np.random.default_rng(1)
    occ = rng.random((10, 10, 10)) < 0.2
    sdf = compute_sdf(occ)
    centres = np.argwhere(np.ones_like(occ))[::37].astype(float)
    values, _ = sample_sdf(sdf, centres)
    np.testing.assert_allclose(values, sdf[tuple(centres.astype(int).T)], rtol=1e-6)
    # a linear field is reproduced exactly, with its constant gradient
    ii, jj, kk = np.indices((8, 9, 10)).astype(np.float32)
    linear = 0.5 * ii - 2.0 * jj + 0.25 * kk
    pts = rng.uniform(0.5, 6.5, size=(20, 3))
    values, grads = sample_sdf(linear, pts)
    np.testing.assert_allclose(values, pts @ [0.5, -2.0, 0.25], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(grads, np.tile([0.5, -2.0, 0.25], (20, 1)), rtol=1e-5)
    # on the real field the gradient is the derivative of the interpolant (central differences)
    h = 1e-4
    pts = rng.uniform(1, 8, size=(30, 3))
    _, grads = sample_sdf(sdf, pts)
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        numeric = (sample_sdf(sdf, pts + e)[0] - sample_sdf(sdf, pts - e)[0]) / (2 * h)
        np.testing.assert_allclose(grads[:, d], numeric, atol=2e-3)
