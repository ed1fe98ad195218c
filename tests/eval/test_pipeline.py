"""Matching generated videos to reference episodes and computing per-episode metrics (no shards needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.eval import pipeline
from md3d.eval.report import write_report
from md3d.eval.trackers import ColorTracker
from md3d.io import write_video

from .disc_world import make_episode, shift_after_first


def test_identical_video_scores_perfectly():
    ep = make_episode()
    res = pipeline.evaluate_episode(ep.frames, ep, ColorTracker(points={}))
    assert res.psnr == pipeline.metrics.PSNR_CAP_DB
    assert res.ssim == pytest.approx(1.0)
    # Rasterised discs put a blob centroid within a fraction of a pixel of the true centre.
    assert res.traj_error["robot"] < 0.3
    assert res.traj_error["object"] < 0.5


def test_shifted_video_gives_the_shift_as_trajectory_error():
    ep, k = make_episode(num_frames=8), 3
    res = pipeline.evaluate_episode(shift_after_first(ep.frames, k), ep, ColorTracker(points={}))
    assert res.traj_error["robot"] == pytest.approx(k * 7 / 8, abs=0.2)
    assert np.allclose(res.per_frame["traj_error_robot"][1:], k, atol=0.3)
    assert res.psnr < 40 and res.ssim < 1.0


def test_generated_video_is_resized_to_the_reference_resolution():
    ep = make_episode()
    big = np.repeat(np.repeat(ep.frames, 2, axis=1), 2, axis=2)
    res = pipeline.evaluate_episode(big, ep, ColorTracker(points={}))
    assert any("resized" in n for n in res.notes)
    assert res.traj_error["robot"] < 0.5


def test_against_plan_uses_the_conditioning_tracks():
    ep = make_episode()
    plan = ep.gripper.copy()
    plan[1:, 0] += 0.02  # 1 px at fx = 50 after the shared first frame
    gen = pipeline.Generated(ep.key, ep.frames, plan, ep.object, ep.K)
    res = pipeline.evaluate_episode(ep.frames, ep, ColorTracker(points={}), against="plan", gen=gen)
    assert np.allclose(res.per_frame["traj_error_robot"][1:], 0.02 * float(ep.K[0, 0]), atol=0.3)
    with pytest.raises(InputError, match="plan"):
        pipeline.evaluate_episode(ep.frames, ep, ColorTracker(points={}), against="plan",
                                  gen=pipeline.Generated(ep.key, ep.frames))


def test_load_generated_reads_mp4_files_and_job_folders(tmp_path):
    a, b = make_episode("disc-a"), make_episode("disc-b", seed=1)
    write_video(tmp_path / "disc-a.mp4", a.frames)
    job = tmp_path / "jobs" / "job7"  # the layout of `sample.py batch=... out_dir=DIR`
    job.mkdir(parents=True)
    write_video(job / "video.mp4", b.frames)
    (job / "job.json").write_text(json.dumps({"key": "disc-b"}))
    np.savez(job / "plan.npz", gripper_xyz=b.gripper, object_xyz=b.object, K=b.K * 4, K_video=b.K)
    gen = pipeline.load_generated(tmp_path)
    assert sorted(gen) == ["disc-a", "disc-b"]
    assert gen["disc-a"].gripper is None and np.allclose(gen["disc-b"].gripper, b.gripper)
    assert np.allclose(gen["disc-b"].K, b.K)
    assert gen["disc-b"].frames.shape == b.frames.shape
    with pytest.raises(InputError, match="no such folder"):
        pipeline.load_generated(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no <key>.mp4"):
        pipeline.load_generated(tmp_path / "empty")


def test_unmatched_keys_are_reported(tmp_path):
    refs = {e.key: e for e in (make_episode("disc-a"), make_episode("disc-b", seed=1))}
    gen = {"disc-a": pipeline.Generated("disc-a", refs["disc-a"].frames)}
    res = pipeline.evaluate_method("m", gen, refs, ColorTracker(points={}), progress=False)
    assert res.missing == ["disc-b"]
    prefixed = {"md3d_sample-disc-b": pipeline.Generated("md3d_sample-disc-b", refs["disc-b"].frames)}
    assert [e.key for e in pipeline.evaluate_method("m", prefixed, refs, ColorTracker(points={}), progress=False).episodes] == [
        "disc-b"]
    assert res.missing == ["disc-b"] and "FVD skipped" in res.fvd_note
    with pytest.raises(InputError, match="no generated video matches"):
        pipeline.evaluate_method("m", {"x": gen["disc-a"]}, refs, ColorTracker(points={}), progress=False)
    payload = write_report([res], tmp_path / "report")
    assert payload["results"][0]["traj_error_robot"] < 0.3
    for name in ("results.md", "results.csv", "results.json", "episodes.csv", "per_frame.png"):
        assert (tmp_path / "report" / name).stat().st_size > 0
    assert "1 reference episodes have no generated video" in (tmp_path / "report" / "results.md").read_text()
