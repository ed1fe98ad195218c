"""Shared fixtures: the composed sample config, one loaded demo backbone, and the demo scene as user files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from .sample_helpers import REPO, compose_cfg

torch.set_num_threads(1)  # the in-process runs match the demo subprocess (OMP_NUM_THREADS=1 below)


@pytest.fixture(scope="session")
def generators():
    """The demo backbone, loaded once for every in-process run."""
    from md3d.pipeline.generator import LazyGenerator

    handle = LazyGenerator(compose_cfg())
    handle.get()
    return handle


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory) -> Path:
    """`python sample.py` with no arguments, run from an empty folder; returns the folder it printed last."""
    cwd = tmp_path_factory.mktemp("demo_cwd")
    # One torch thread, as the in-process runs it is compared with (tests/models/conftest.py): float sums in
    # another order change a random-initialised model's video, so "same seed, same video" needs the same threads.
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(REPO / "sample.py")], cwd=cwd, capture_output=True, text=True,
                          timeout=600, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = Path(proc.stdout.strip().splitlines()[-1])
    assert out.is_absolute() and out.is_dir()
    assert out.parent == (cwd / "outputs" / "sample").resolve()
    return out


@pytest.fixture(scope="session")
def user_scene(tmp_path_factory) -> dict:
    """The synthetic demo scene saved as a user would have it: image.png, depth.npy, intrinsics, clicks."""
    from md3d.data.synthetic.world import demo_scene
    from md3d.io import write_image

    demo = demo_scene()
    folder = tmp_path_factory.mktemp("user_scene")
    write_image(folder / "image.png", demo.rgb)
    np.save(folder / "depth.npy", demo.depth.astype(np.float32))
    K = demo.K
    return {
        "dir": folder,
        "image": folder / "image.png",
        "depth": folder / "depth.npy",
        "intrinsics": [float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2])],
        "clicks": {k: [float(x) for x in v] for k, v in demo.clicks.items()},
        "object_mask": demo.object_mask,
        "prompt": demo.instruction,
    }
