"""Tiny backbones and synthetic batches in the DataModule's batch format."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

CONF = Path(__file__).resolve().parents[2] / "conf"


def compose_backbone(name: str, overrides: list[str] | None = None):
    """The composed `conf/backbone/<name>.yaml` (with its defaults)."""
    from tests.conftest import compose_config

    return compose_config(name, overrides or [], group="backbone")


def make_batch(b: int, t: int, size: int, seed: int = 0) -> dict:
    """A random batch with a gripper sweeping over the image and an object carried after frame t // 2."""
    g = torch.Generator().manual_seed(seed)
    f = size * 1.2
    K = torch.tensor([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1.0]])
    s = torch.linspace(0, 1, t)
    grip = torch.stack([0.3 * s - 0.15, 0.1 * s, 1.0 + 0.2 * s], 1)
    obj = grip.clone() + torch.tensor([0.0, 0.05, 0.0])
    obj[: t // 2] = obj[t // 2]
    closed = s >= 0.5
    mask = torch.zeros(size, size)
    uv = (K @ (obj[0] / obj[0, 2]))[:2].round().long()
    r = max(2, size // 8)
    mask[max(0, uv[1] - r): uv[1] + r, max(0, uv[0] - r): uv[0] + r] = 1
    return {
        "frames": torch.rand(b, t, 3, size, size, generator=g) * 2 - 1,
        "gripper": grip.expand(b, t, 3).clone(),
        "object": obj.expand(b, t, 3).clone(),
        "closed": closed.expand(b, t).clone(),
        "mask": mask.expand(b, size, size).clone(),
        "K": K.expand(b, 3, 3).clone(),
        "object_radius": torch.full((b,), 0.08),
        "gripper_radius": torch.full((b,), 0.04),
        "fps": torch.full((b,), 5.0),
        "instruction": [f"put the block {i} on the plate" for i in range(b)],
        "key": [f"test-{i}" for i in range(b)],
    }


def sample_inputs(batch: dict, i: int = 0) -> dict:
    """generate(...) keyword arguments for sample i of a batch (image, trajectory, prompt)."""
    from md3d.latent_edit import TrajectoryCondition

    img = ((batch["frames"][i, 0].permute(1, 2, 0) + 1) * 127.5).round().clamp(0, 255).to(torch.uint8).numpy()
    traj = TrajectoryCondition(K=batch["K"][i], gripper_xyz=batch["gripper"][i], object_xyz=batch["object"][i],
                               closed=batch["closed"][i], object_mask=batch["mask"][i] > 0.5,
                               object_radius=0.08, gripper_radius=0.04)
    return {"image": img, "trajectory": traj, "prompt": batch["instruction"][i]}


@pytest.fixture(scope="session")
def svd_cfg():
    return compose_backbone("svd_tiny")


@pytest.fixture(scope="session")
def cog_cfg():
    return compose_backbone("cogvideox_tiny")


@pytest.fixture
def rng():
    return np.random.default_rng(0)


# Tiny models are dominated by per-op overhead; one thread avoids oversubscribing the shared CPU.
torch.set_num_threads(1)
