"""Eq. 1-5 optimiser: analytic gradients against finite differences and torch autograd; Adam against torch."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from md3d.planning import compute_sdf
from md3d.planning.optimize import optimize_path, trajectory_loss

WEIGHTS = dict(w_len=0.7, w_acc=1.3, w_cur=0.9, w_col=2.0, eps=1e-6)
UNIT = dict(w_len=1.0, w_acc=1.0, w_cur=1.0, w_col=1.0, eps=1e-6)  # the terms come back unweighted anyway


def _reference():
    import torch

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "reference_planner.py"
    spec = importlib.util.spec_from_file_location("reference_planner", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return torch, module


@pytest.fixture(scope="module")
def problem():
    occ = np.zeros((20, 20, 20), dtype=bool)
    occ[8:12, 8:12, :] = True
    rng = np.random.default_rng(0)
    points = np.linspace([2.3, 2.1, 5.2], [17.1, 17.3, 6.3], 12) + rng.normal(0, 0.7, (12, 3))
    return compute_sdf(occ), points


def test_gradient_matches_finite_differences(problem):
    sdf, p = problem
    _, grad, terms = trajectory_loss(p, sdf, 3.0, **WEIGHTS)
    assert all(v > 0 for v in terms.values())  # every term is active, so every branch is checked
    numeric = np.zeros_like(p)
    h = 1e-5
    for i in range(len(p)):
        for d in range(3):
            q = p.copy()
            q[i, d] += h
            up = trajectory_loss(q, sdf, 3.0, **WEIGHTS)[0]
            q[i, d] -= 2 * h
            down = trajectory_loss(q, sdf, 3.0, **WEIGHTS)[0]
            numeric[i, d] = (up - down) / (2 * h)
    np.testing.assert_allclose(grad, numeric, atol=1e-5 * np.abs(grad).max())


def test_losses_and_gradient_match_torch_autograd(problem):
    torch, ref = _reference()
    sdf, p = problem
    total, grad, terms = trajectory_loss(p, sdf, 3.0, **WEIGHTS)
    pt = torch.tensor(p, dtype=torch.float64, requires_grad=True)
    field = torch.from_numpy(sdf).double()
    ref_terms = ref.reference_losses(pt, field, 3.0)
    for name, value in ref_terms.items():
        assert terms[name] == pytest.approx(float(value.detach()), rel=1e-9)
    ref.reference_total(pt, field, 3.0, **WEIGHTS).backward()
    assert total == pytest.approx(float(ref.reference_total(pt, field, 3.0, **WEIGHTS).detach()), rel=1e-9)
    np.testing.assert_allclose(grad, pt.grad.numpy(), rtol=1e-7, atol=1e-9)


def test_adam_matches_torch_adam_and_keeps_endpoints(problem):
    _, ref = _reference()
    sdf, p = problem
    ours = optimize_path(p, sdf, 3.0, iterations=40, lr=0.1, **WEIGHTS)
    theirs = ref.reference_optimize(p, sdf, 3.0, iterations=40, lr=0.1, **WEIGHTS)
    np.testing.assert_allclose(ours, theirs, atol=1e-6)
    np.testing.assert_array_equal(ours[[0, -1]], p[[0, -1]])
    assert trajectory_loss(ours, sdf, 3.0, **WEIGHTS)[0] < trajectory_loss(p, sdf, 3.0, **WEIGHTS)[0]


def test_curvature_term_is_the_papers_formula():
    # a right-angle corner: v = (1, 0, 0), a = (-1, 1, 0): ||v x a||^2 = 1, (||v||^3)^2 = 1
    p = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    far = np.full((4, 4, 4), 100.0, dtype=np.float32)
    terms = trajectory_loss(p, far, 1.0, **UNIT)[2]
    assert terms["cur"] == pytest.approx(0.5 * 1 / (1 + 1e-6))
    assert terms["acc"] == pytest.approx(0.5 * 2)
    assert terms["len"] == pytest.approx(2.0)
    assert terms["col"] == 0.0
    # doubling the step keeps the cross/velocity ratio scale-dependent exactly as written: 4^2 / (2^3)^2
    terms2 = trajectory_loss(2 * p, far, 1.0, **UNIT)[2]
    assert terms2["cur"] == pytest.approx(0.5 * 16 / (64 + 1e-6))
