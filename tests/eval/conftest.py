"""Shared fixtures of the evaluation tests."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_svd():
    """The random-initialised tiny SVD of conf/backbone/svd_tiny.yaml (one per test module)."""
    from hydra import compose, initialize_config_dir

    from md3d.models import load_backbone

    with initialize_config_dir(str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=["backbone=svd_tiny"])
    return load_backbone(cfg.backbone)
