"""Shared fixtures of the evaluation tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_svd():
    """The random-initialised tiny SVD of conf/backbone/svd_tiny.yaml (one per test module)."""
    from md3d.models import load_backbone
    from tests.conftest import compose_config

    return load_backbone(compose_config("train", ["backbone=svd_tiny"]).backbone)
