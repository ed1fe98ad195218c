"""SVD's EDM preconditioning and training noise levels against diffusers' EDMEulerScheduler."""

from __future__ import annotations

import math

import torch
from diffusers import EDMEulerScheduler

from md3d.models.edm import edm_loss_weight, edm_preconditioning, sample_lognormal_sigmas


def test_preconditioning_matches_edm_euler_scheduler():
    sched = EDMEulerScheduler(sigma_min=0.002, sigma_max=700.0, sigma_data=1.0, prediction_type="v_prediction")
    sigma = torch.tensor([0.002, 0.1, 1.0, 7.3, 700.0])
    x = torch.randn(5, 3, 4)
    out = torch.randn(5, 3, 4)
    c_skip, c_out, c_in, c_noise = edm_preconditioning(sigma.view(-1, 1, 1), 1.0, "v_prediction")
    for i, s in enumerate(sigma):
        torch.testing.assert_close(c_in[i] * x[i], sched.precondition_inputs(x[i], s))
        torch.testing.assert_close(c_noise[i].reshape(()), sched.precondition_noise(s))
        torch.testing.assert_close(c_skip[i] * x[i] + c_out[i] * out[i], sched.precondition_outputs(x[i], out[i], s))


def test_epsilon_preconditioning_matches_too():
    sched = EDMEulerScheduler(sigma_data=0.5, prediction_type="epsilon")
    s = torch.tensor(2.5)
    x, out = torch.randn(4), torch.randn(4)
    c_skip, c_out, c_in, _ = edm_preconditioning(s, 0.5, "epsilon")
    torch.testing.assert_close(c_skip * x + c_out * out, sched.precondition_outputs(x, out, s))
    torch.testing.assert_close(c_in * x, sched.precondition_inputs(x, s))


def test_loss_weight_makes_unit_weighted_error_in_f_space():
    # lambda * c_out^2 == 1: the weighted denoised error equals the error of the raw network output
    sigma = torch.tensor([0.01, 0.5, 3.0, 40.0])
    _, c_out, _, _ = edm_preconditioning(sigma, 1.0)
    torch.testing.assert_close(edm_loss_weight(sigma, 1.0) * c_out**2, torch.ones(4))


def test_lognormal_sigmas_have_the_configured_moments():
    s = sample_lognormal_sigmas(200_000, 0.7, 1.6, torch.Generator().manual_seed(0))
    logs = torch.log(s)
    assert math.isclose(logs.mean().item(), 0.7, abs_tol=0.02)
    assert math.isclose(logs.std().item(), 1.6, abs_tol=0.02)
