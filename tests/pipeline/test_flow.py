"""The flow between tools: an export is all sampling needs, untrained weights are said out loud, progress
is printed while long work runs, and the condition stage shows what the backbone paints."""

from __future__ import annotations

import json

import numpy as np
import pytest

from md3d.io import read_video

from .sample_helpers import REPO, compose_cfg, user_overrides


@pytest.mark.slow
def test_cogvideox_export_samples_with_ckpt_alone(tmp_path, capsys):
    """`sample.py ckpt=assets/demo_cogvideox`: no backbone=, frames or size repeated (md3d.json has them)."""
    from md3d.pipeline.cli import sample_main
    from md3d.pipeline.generator import export_sampling

    export = REPO / "assets" / "demo_cogvideox"
    info = export_sampling(export)
    assert info.backbone == "cogvideox"
    out = tmp_path / "cog"
    sample_main(compose_cfg(f"ckpt={export}", f"out_dir={out}", "num_inference_steps=1"))
    assert read_video(out / "video.mp4").shape == (info.num_frames, info.height, info.width, 3)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["estimators"]["backbone"] == "cogvideox" and meta["estimators"]["weights"] == str(export)
    assert meta["fps"] == info.fps and meta["warnings"] == []
    assert "warning:" not in capsys.readouterr().err


def test_export_sampling_prefers_the_sampling_block(tmp_path):
    from md3d.pipeline.generator import export_sampling

    meta = json.loads((REPO / "assets" / "demo_svd" / "md3d.json").read_text())
    (tmp_path / "md3d.json").write_text(json.dumps(meta))
    old = export_sampling(tmp_path)
    assert (old.backbone, old.num_frames, old.height, old.width) == ("svd", 9, 64, 64)
    meta["sampling"] = {"backbone": "svd", "num_frames": 14, "height": 32, "width": 48, "fps": 7}
    (tmp_path / "md3d.json").write_text(json.dumps(meta))
    new = export_sampling(tmp_path)
    assert (new.num_frames, new.height, new.width, new.fps) == (14, 32, 48, 7.0)


@pytest.mark.slow
def test_real_image_without_checkpoint_warns_and_progress_is_printed(user_scene, tmp_path, capsys):
    from md3d.pipeline.cli import sample_main

    out = tmp_path / "noise"
    sample_main(compose_cfg(*user_overrides(user_scene, out_dir=out, num_inference_steps=2, num_frames=7)))
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("warning: no trained checkpoint")]
    assert len(warnings) == 2 and "random-initialised" in warnings[0]  # before the run and after the table
    for stage in ("[1/5] perceive", "[2/5] plan", "[3/5] condition", "[4/5] generate", "[5/5] write"):
        assert f"md3d {stage}" in err
    assert "md3d denoising" in err and "2/2" in err
    page = (out / "report.html").read_text()
    assert 'class="warning"' in page and "no trained checkpoint" in page
    assert json.loads((out / "meta.json").read_text())["warnings"] == [warnings[0].removeprefix("warning: ")]


def test_condition_stage_equals_what_the_backbone_paints(generators):
    from md3d.pipeline import stages
    from md3d.pipeline.inputs import inputs_from_config
    from md3d.pipeline.settings import num_frames

    cfg = compose_cfg("num_frames=7")
    inputs = inputs_from_config(cfg)
    scene = stages.perceive(cfg, inputs)
    motion = stages.plan(cfg, scene, num_frames(cfg))
    module = generators.get()
    cond = stages.condition(module, inputs, scene, motion, 0.03)
    seen: list[tuple[str, int, int]] = []
    result = stages.generate(module, cond, 2, report=lambda s, d, t: seen.append((s, d, t)))
    np.testing.assert_array_equal(cond.masks, result.condition_masks)
    assert cond.video.shape == result.frames.shape
    assert [d for s, d, t in seen] == [0, 1, 2, 2] and {t for _, _, t in seen} == {2}


def test_numba_notice_once_and_cache_check(monkeypatch, capsys):
    from md3d.pipeline import jit

    jit.warm()
    assert jit.needs_compiling() == []  # every kernel is compiled (or in numba's cache) now
    monkeypatch.setattr(jit, "_announced", False)
    assert jit.compile_notice() is False and capsys.readouterr().err == ""
    monkeypatch.setattr(jit, "_announced", False)
    monkeypatch.setattr(jit, "needs_compiling", lambda: ["_astar"])
    monkeypatch.setattr(jit, "warm", lambda: 0.0)
    assert jit.compile_notice() is True
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[0].startswith("md3d: numba is compiling 1 ") and len(lines) == 2
    assert jit.compile_notice() is False  # once per process


def test_export_brings_its_own_backbone_settings():
    """Composed without a command line (the app, tests): the export's settings win over the default group."""
    from md3d.pipeline.generator import backbone_for

    cfg = compose_cfg(f"ckpt={REPO / 'assets' / 'demo_svd'}")  # the default backbone group is `demo` (tiny SVD)
    assert backbone_for(cfg) == {"name": "svd"}
    assert backbone_for(compose_cfg())["name"] == "svd"
