"""sample.py end to end on CPU with tiny backbones (SVD, CogVideoX): every output, the plan, the overlay, control levels."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from md3d.geometry import project
from md3d.io import read_video
from md3d.pipeline.writer import OUTPUT_FILES
from md3d.viz.overlay import GRIPPER_COLOR

from .sample_helpers import compose_cfg, user_overrides

pytestmark = pytest.mark.slow


def _run(overrides, generators):
    from md3d.pipeline.inputs import inputs_from_config
    from md3d.pipeline.run import run_job

    cfg = compose_cfg(*overrides)
    return run_job(cfg, inputs_from_config(cfg), generators, cfg.output.out_dir, cfg.to_yaml())


def _check_outputs(folder):
    missing = [name for name in OUTPUT_FILES if not (folder / name).is_file()]
    assert not missing, f"missing outputs {missing}"
    assert (folder / "done.json").is_file()
    assert not list(folder.parent.glob(f".{folder.name}.*")), "temporary folder left behind"
    page = (folder / "report.html").read_text()
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)  # works offline, no CDN
    for name in ("video.mp4", "overlay.mp4", "condition.mp4"):
        assert read_video(folder / name).shape[0] == json.loads((folder / "plan.json").read_text())["num_frames"]


def test_demo_without_arguments_writes_every_output(demo_run):
    _check_outputs(demo_run)
    summary = json.loads((demo_run / "plan.json").read_text())
    assert summary["source"] == "planner" and summary["image"] == "demo"
    assert summary["num_frames"] == 14
    assert {"perception", "planning", "editing", "generation"} <= set(summary["timings"])


def test_plan_npz_equals_the_planner_for_the_same_scene(demo_run):
    from md3d.planning import OccupancyGrid, Plan, plan_pick_and_place

    cfg = compose_cfg()
    scene = json.loads((demo_run / "scene.json").read_text())
    with np.load(demo_run / "occupancy.npz") as z:
        grid = OccupancyGrid(occupied=z["occupied"], origin=z["origin"], voxel_size=float(z["voxel_size"]))
        object_voxels = z["object_voxels"]
    expected = plan_pick_and_place(grid, start=scene["gripper_start"], grasp=scene["grasp_point"],
                                   place=scene["place_point"], num_frames=14, object_voxels=object_voxels,
                                   config=cfg.plan,
                                   object_centre=scene["object_centre"])
    saved = Plan.load(demo_run / "plan.npz")
    for name in ("gripper_xyz", "object_xyz", "gripper_closed", "stage"):
        np.testing.assert_allclose(getattr(saved, name), getattr(expected, name), rtol=0, atol=1e-6, err_msg=name)
    for a, b in zip(saved.optimized_paths, expected.optimized_paths, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_overlay_draws_the_projected_plan(demo_run):
    with np.load(demo_run / "plan.npz") as z:
        gripper, K_video, uv_saved = z["gripper_xyz"], z["K_video"], z["gripper_uv"]
    overlay = read_video(demo_run / "overlay.mp4").astype(int)
    uv, _ = project(gripper, K_video)
    np.testing.assert_allclose(uv_saved, uv, atol=1e-3)
    h, w = overlay.shape[1:3]
    checked = 0
    for t, (u, v) in enumerate(np.rint(uv).astype(int)):
        if 0 <= u < w and 0 <= v < h:
            diff = np.abs(overlay[t, v, u] - np.array(GRIPPER_COLOR)).max()
            assert diff < 70, f"frame {t}: overlay at the projected gripper ({u}, {v}) is {overlay[t, v, u]}"
            checked += 1
    assert checked >= len(uv) // 2


def test_user_clicks_with_affordance(user_scene, generators, tmp_path):
    mask = user_scene["object_mask"]
    vs, us = np.nonzero(mask)
    grasp = [float(us.min() + 1), float(vs[us == us.min()].mean())]  # the object's left edge
    out = tmp_path / "user"
    result = _run(user_overrides(user_scene, out_dir=out, grasp=f"[{grasp[0]},{grasp[1]}]", seed=3,
                                 num_inference_steps=1), generators)
    _check_outputs(out)
    scene = json.loads((out / "scene.json").read_text())
    assert np.linalg.norm(np.subtract(scene["grasp_point"], scene["object_centre"])) > 0.005
    stage = result.motion.stage
    last_approach = int(np.flatnonzero(stage == 0)[-1])
    # the approach ends where the affordance click put the grasp, not at the object's centre
    np.testing.assert_allclose(result.motion.gripper_xyz[last_approach], scene["grasp_point"], atol=1e-3)
    assert json.loads((out / "plan.json").read_text())["seed"] == 3


def test_trajectory_file_skips_planning_is_used_unchanged_and_same_seed_same_video(demo_run, generators, tmp_path,
                                                                                    monkeypatch):
    import md3d.planning

    def no_planning(*args, **kwargs):
        raise AssertionError("planning must be skipped when a trajectory is given")

    monkeypatch.setattr(md3d.planning, "plan_pick_and_place", no_planning)
    out = tmp_path / "traj"
    result = _run([f"trajectory={demo_run / 'plan.npz'}", f"out_dir={out}"], generators)
    _check_outputs(out)
    with np.load(demo_run / "plan.npz") as given, np.load(out / "plan.npz") as used:
        for name in ("gripper_xyz", "object_xyz", "gripper_closed", "stage"):
            assert np.array_equal(given[name], used[name]), name
    assert result.motion.source == "trajectory"
    assert json.loads((out / "plan.json").read_text())["source"] == "trajectory"
    # same scene, same motion, same seed (0, the default) -> the same video as the demo run
    # Equal up to MP4 encoding (x264 is multithreaded); both runs use one torch thread (conftest).
    a, b = read_video(out / "video.mp4").astype(np.float32), read_video(demo_run / "video.mp4").astype(np.float32)
    assert a.shape == b.shape and np.abs(a - b).mean() < 2.0


def test_pixel_trajectory_with_the_cogvideox_backbone(user_scene, tmp_path):
    """(N, 2) pixels lifted through the point map, N frames generated by the tiny CogVideoX (1 + 4k frames)."""
    from md3d.pipeline.generator import LazyGenerator

    c = user_scene["clicks"]
    uv = np.linspace(c["gripper"], c["object"], 4).tolist() + np.linspace(c["object"], c["target"], 5).tolist()
    traj = tmp_path / "uv.json"
    traj.write_text(json.dumps(uv))
    out = tmp_path / "uvrun"
    overrides = user_overrides(user_scene, out_dir=out, trajectory=traj, backbone="cogvideox_tiny",
                               num_inference_steps=1)
    result = _run(overrides, LazyGenerator(compose_cfg("backbone=cogvideox_tiny")))
    _check_outputs(out)
    depth = np.load(user_scene["depth"])
    fx, fy, cx, cy = user_scene["intrinsics"]
    u, v = np.rint(np.asarray(uv)).astype(int).T
    z = depth[v, u]
    expected = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1)
    np.testing.assert_allclose(result.motion.gripper_xyz, expected, atol=1e-5)
    assert result.motion.gripper_closed.any() and len(read_video(out / "video.mp4")) == 9


def test_demo_uses_the_trained_demo_model_when_present(demo_run, generators, tmp_path):
    """demo_ckpt: the built-in demo loads that export; an export of the same weights gives the same video."""
    from md3d.pipeline.generator import LazyGenerator

    export = tmp_path / "demo_export"
    generators.get().export(export)
    out = tmp_path / "demo_ckpt_run"
    cfg_overrides = [f"demo_ckpt={export}", f"out_dir={out}"]
    result = _run(cfg_overrides, LazyGenerator(compose_cfg(*cfg_overrides)))
    assert json.loads((out / "meta.json").read_text())["estimators"]["weights"] == str(export)
    assert result.num_frames == 14
    # Equal up to MP4 encoding (x264 is multithreaded); both runs use one torch thread (conftest).
    a, b = read_video(out / "video.mp4").astype(np.float32), read_video(demo_run / "video.mp4").astype(np.float32)
    assert a.shape == b.shape and np.abs(a - b).mean() < 2.0
