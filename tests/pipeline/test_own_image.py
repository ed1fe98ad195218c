"""The own-image journey with the defaults: masks reach the latent grid by area, frames keep their aspect ratio,
a failed run keeps what it made, the kernel warm-up covers a first run, and a real RGB-D frame gives a video."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from md3d.errors import InputError
from md3d.latent_edit import TrajectoryCondition
from md3d.latent_edit.pooling import pool_object_vector

from .sample_helpers import REPO, compose_cfg, user_overrides

CLUTTER = REPO.parent / "shared" / "data" / "real_clutter"
THIN = CLUTTER / "ycbv0002_000020"  # label 18: a marker pen, 24x115 px of a 640x480 frame


def _real_mask(frame: Path, label: int) -> np.ndarray:
    from PIL import Image

    if not (frame / "labels.png").is_file():
        pytest.skip(f"real data not present ({frame})")
    return np.asarray(Image.open(frame / "labels.png")) == label


def _condition(mask: np.ndarray, K: np.ndarray | None = None) -> TrajectoryCondition:
    h, w = mask.shape
    K = np.array([[500.0, 0, w / 2], [0, 500.0, h / 2], [0, 0, 1]]) if K is None else K
    track = np.tile([0.0, 0.0, 1.0], (5, 1))
    return TrajectoryCondition(K=K, gripper_xyz=track, object_xyz=track, closed=np.zeros(5, bool), object_mask=mask,
                               object_radius=0.02, gripper_radius=0.03)


def test_a_thin_real_object_survives_at_16x16():
    import torch.nn.functional as F

    from md3d.pipeline.framing import fit_condition

    mask = _real_mask(THIN, 18)
    nearest = F.interpolate(torch.as_tensor(mask, dtype=torch.float32)[None, None], size=(16, 16),
                            mode="nearest-exact")
    assert nearest.sum() == 0  # what sampling the mask at cell centres did: the pen was gone
    cond = _condition(mask)
    small = cond.to_resolution(16, 16)
    assert small.object_mask.sum() >= 4 and set(np.unique(small.object_mask)) == {0.0, 1.0}
    image = np.zeros((*mask.shape, 3), np.uint8)
    for frame in ((16, 16), (16, 32), (64, 64)):  # the tiny backbones and a wide frame
        _, fitted, fit = fit_condition(image, cond, frame)
        at_frame = fitted.to_resolution(*frame)
        assert at_frame.object_mask.any(), frame
        latent = torch.randn(4, frame[0] // 2, frame[1] // 2)  # a VAE's factor-2 latent grid
        assert torch.isfinite(pool_object_vector(latent, at_frame.object_mask)).all()
    latent8 = torch.randn(4, 8, 8)  # a 64x64 frame through a factor-8 VAE (the demo export's size)
    assert torch.isfinite(pool_object_vector(latent8, cond.to_resolution(64, 64).object_mask)).all()


def test_frames_keep_their_aspect_ratio_and_k_follows():
    from md3d.geometry import project
    from md3d.pipeline.framing import fit_condition, fit_window

    mask = np.zeros((720, 1280), bool)
    mask[400:420, 1000:1010] = True  # an object right of centre: the crop slides to keep it
    K = np.array([[900.0, 0, 640], [0, 900.0, 360], [0, 0, 1]])
    cond = _condition(mask, K)
    image = np.random.default_rng(0).integers(0, 255, (720, 1280, 3), dtype=np.uint8)
    cropped, fitted, fit = fit_condition(image, cond, (64, 64))
    assert (fit.width, fit.height) == (720, 720) and fit.mode == "crop"
    assert fit.x0 <= 1000 and fit.x0 + fit.width >= 1010  # the object is inside the window
    assert cropped.shape == (720, 720, 3) and np.array_equal(cropped, image[:, fit.x0:fit.x0 + 720])
    assert fitted.object_mask.sum() == mask.sum()
    point = np.array([[0.1, 0.05, 1.0]])
    (u, v), (u2, v2) = project(point, K)[0][0], project(point, fitted.K)[0][0]
    assert (u2, v2) == pytest.approx((u - fit.x0, v - fit.y0))  # the same scene point, the same pixel
    centred = fit_window((720, 1280), (64, 64))
    assert (centred.x0, centred.width) == (280, 720)
    padded_image, padded, pfit = fit_condition(image, cond, (64, 64), "pad")
    assert (pfit.x0, pfit.y0, pfit.width, pfit.height) == (0, -280, 1280, 1280)
    assert padded_image.shape == (1280, 1280, 3) and padded.object_mask.sum() == mask.sum()
    assert padded.K[1, 2] == pytest.approx(360 + 280)
    with pytest.raises(InputError, match="frame_fit"):
        fit_window((720, 1280), (64, 64), "squash")


def test_the_crop_keeps_the_object_and_an_empty_frame_fails_before_loading():
    from md3d.pipeline.framing import check_object_in_frame, fit_condition

    mask = np.zeros((100, 400), bool)
    mask[50, 2] = True  # the object at the image's left edge, the tracks far to its right
    cond = _condition(mask)
    track = np.tile([0.3, 0.0, 1.0], (5, 1))  # u = 500 * 0.3 + 200 = 350
    far = TrajectoryCondition(K=cond.K, gripper_xyz=track, object_xyz=track, closed=np.zeros(5, bool),
                              object_mask=mask, object_radius=0.02, gripper_radius=0.03)
    _, fitted, fit = fit_condition(np.zeros((100, 400, 3), np.uint8), far, (16, 16))
    assert fit.x0 <= 2 and fitted.object_mask.any()  # all of it does not fit: the object comes first
    check_object_in_frame(fitted, fit)
    blank = TrajectoryCondition(K=fitted.K, gripper_xyz=track, object_xyz=track, closed=np.zeros(5, bool),
                                object_mask=np.zeros(fitted.size, bool), object_radius=0.02, gripper_radius=0.03)
    with pytest.raises(InputError, match="frame_fit=pad"):
        check_object_in_frame(blank, fit)


def test_a_failed_run_keeps_its_perception_and_plan(tmp_path, user_scene):
    from md3d.errors import CheckpointError
    from md3d.pipeline.inputs import inputs_from_config
    from md3d.pipeline.run import FAILED_KIND, run_job
    from md3d.utils.atomic import read_marker

    class BrokenWeights:
        """Weights that cannot be loaded (what a truncated export does)."""

        def get(self, timer=None):
            raise CheckpointError("ckpt: unet/diffusion_pytorch_model.safetensors is truncated")

    cfg = compose_cfg(*user_overrides(user_scene))
    out = tmp_path / "run"
    with pytest.raises(CheckpointError):
        run_job(cfg, inputs_from_config(cfg), BrokenWeights(), out, keep_failed=True)
    assert not out.exists()
    failed = tmp_path / "run.failed"
    assert read_marker(failed)["kind"] == FAILED_KIND
    for name in ("mask.png", "overlay.png", "occupancy.png", "plan_3d.png", "velocity.png"):
        assert (failed / name).is_file(), name
    with pytest.raises(CheckpointError):  # a second failure replaces md3d's own failed folder
        run_job(cfg, inputs_from_config(cfg), BrokenWeights(), out, keep_failed=True)
    assert (failed / "mask.png").is_file()


def _run(args: list[str], env: dict, cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory) -> dict:
    """A fresh numba cache filled by `make install`'s warm-up (python -m md3d.pipeline.jit)."""
    cache = tmp_path_factory.mktemp("numba_cache")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    proc = _run(["-m", "md3d.pipeline.jit"], env, REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "missing from the cache now: none" in proc.stdout
    return env


NOISE = ("[transformers]", "torchvision", "Setting accelerator", "Writing model shards", "Loading weights", "LeafSpec")


def test_after_the_warm_up_the_demo_compiles_nothing_and_prints_only_md3d_lines(warm_cache, tmp_path):
    proc = _run([str(REPO / "sample.py"), f"out_dir={tmp_path / 'demo'}"], warm_cache, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "numba is compiling" not in proc.stderr and "compiling kernels" not in proc.stderr
    assert not [n for n in NOISE if n in proc.stderr], proc.stderr[-3000:]


def test_a_real_rgbd_frame_with_the_defaults_gives_a_video(warm_cache, tmp_path):
    frame = CLUTTER / "ocid_20180824-131651"
    if not (frame / "depth.npy").is_file():
        pytest.skip(f"real data not present ({frame})")
    out = tmp_path / "own"
    proc = _run([str(REPO / "sample.py"), f"image={frame / 'color.png'}", "prompt=put the ball next to the box",
                 "object=[369,337]", "target=[220,300]", "gripper_xyz=[0.0,-0.1,0.6]", "scene=depth",
                 f"scene.depth={frame / 'depth.npy'}", f"scene.intrinsics={frame / 'K.json'}", f"out_dir={out}"],
                warm_cache, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert Path(proc.stdout.strip().splitlines()[-1]) == out.resolve()
    assert (out / "video.mp4").stat().st_size > 0 and "numba is compiling" not in proc.stderr
    frame_info = json.loads((out / "plan.json").read_text())["frame"]
    assert frame_info["fit"] == "crop" and frame_info["window_xywh"][2:] == [480, 480]  # 4:3 into a square frame


def test_a_real_image_with_a_synthetic_only_model_warns(user_scene):
    from md3d.pipeline.settings import domain_warning, run_warnings

    demo_model = REPO / "assets" / "demo_svd"
    meta = json.loads((demo_model / "md3d.json").read_text())
    assert meta["data"]["sources"] == ["synthetic"]
    cfg = compose_cfg(*user_overrides(user_scene), f"ckpt={demo_model}")
    warning = domain_warning(cfg, str(user_scene["image"]))
    assert warning and "trained only on md3d's synthetic world" in warning and "64x64" in warning
    assert warning in run_warnings(cfg, str(user_scene["image"]))
    assert domain_warning(compose_cfg(f"demo_ckpt={demo_model}"), None) is None  # the demo scene is that world


def test_kernel_compilation_inside_a_stage_is_its_own_row():
    import numba

    from md3d.pipeline.run import COMPILING, _stage
    from md3d.pipeline.timing import StageTimer

    @numba.njit(cache=False)
    def kernel(x):  # a fresh kernel: it compiles on its first call, as one missing from a stale cache does
        return x * 2.0

    timer = StageTimer()
    with _stage(timer, "planning"):
        kernel(3.0)
    with _stage(timer, "perception"):
        kernel(4.0)  # compiled already: nothing moves
    assert timer.seconds[COMPILING] > 0 and timer.seconds["planning"] >= 0
    assert "perception" in timer.seconds and list(timer.seconds).count(COMPILING) == 1


def test_known_third_party_noise_is_silenced_at_its_source():
    import logging
    import warnings

    from lightning.pytorch.utilities._pytree import _tree_flatten

    from md3d.utils.quiet import silence_known_noise  # what importing md3d runs

    with warnings.catch_warnings(record=True) as seen:
        silence_known_noise()
        _tree_flatten({"a": torch.zeros(2)})  # Lightning's LeafSpec check
    assert not [w for w in seen if "LeafSpec" in str(w.message)]
    record = logging.LogRecord("DeepSpeed", logging.WARNING, __file__, 1, "Setting accelerator to CPU. If you ...",
                               None, None)
    assert not logging.getLogger("DeepSpeed").filter(record)
    other = logging.LogRecord("DeepSpeed", logging.WARNING, __file__, 1, "a real DeepSpeed warning", None, None)
    assert logging.getLogger("DeepSpeed").filter(other)  # everything else still shows
