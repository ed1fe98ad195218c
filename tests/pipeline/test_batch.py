"""Batch synthesis: finished jobs are skipped on a rerun, a bad job fails alone, episodes land in shards."""

from __future__ import annotations

import json

import numpy as np
import pytest

from md3d.errors import DataError, InputError
from md3d.io import read_video
from md3d.pipeline.batch import read_jobs, run_batch

from .sample_helpers import compose_cfg


def _job(scene, **extra):
    c = scene["clicks"]
    return {"image": "image.png", "depth": "depth.npy", "intrinsics": scene["intrinsics"], "prompt": scene["prompt"],
            "object": c["object"], "target": c["target"], "gripper": c["gripper"], **extra}


@pytest.mark.slow
def test_batch_resumes_and_isolates_a_bad_job(user_scene, generators, tmp_path):
    from md3d.data.episodes.shards import read_episodes

    jobs = user_scene["dir"] / "jobs.jsonl"
    lines = [_job(user_scene, id="a", seed=1), _job(user_scene, id="bad", image="missing.png"),
             _job(user_scene, id="b", seed=2)]
    jobs.write_text("".join(json.dumps(j) + "\n" for j in lines))
    out = tmp_path / "batch"
    cfg = compose_cfg(f"batch={jobs}", f"out_dir={out}", "num_inference_steps=1")

    first = run_batch(cfg, generators)
    assert first.ran == ["a", "b"] and first.skipped == []
    assert list(first.failed) == ["bad"] and "missing.png" in first.failed["bad"]
    failures = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()]
    assert [f["id"] for f in failures] == ["bad"] and failures[0]["line"] == 2
    assert not (out / "jobs" / "bad").exists()

    episodes = {ep.key: ep for ep in read_episodes(out / "shards")}
    assert sorted(episodes) == ["md3d_sample-a", "md3d_sample-b"]
    with np.load(out / "jobs" / "a" / "plan.npz") as plan:
        np.testing.assert_array_equal(episodes["md3d_sample-a"].gripper, plan["gripper_xyz"])
        np.testing.assert_array_equal(episodes["md3d_sample-a"].closed, plan["gripper_closed"])
    assert episodes["md3d_sample-a"].instruction == user_scene["prompt"]

    # a killed run: job a's folder is gone, b is finished -> only a runs again
    b_done = (out / "jobs" / "b" / "done.json").stat().st_mtime_ns
    a_video = read_video(out / "jobs" / "a" / "video.mp4").astype(np.float32)
    import shutil

    shutil.rmtree(out / "jobs" / "a")
    second = run_batch(cfg, generators)
    assert second.ran == ["a"] and second.skipped == ["b"] and list(second.failed) == ["bad"]
    assert (out / "jobs" / "b" / "done.json").stat().st_mtime_ns == b_done
    # Same job, same seed, same frames, up to MP4 encoding and float summation order (torch's thread count
    # can differ between runs), so the decoded videos are compared with a tolerance, not the bytes.
    again = read_video(out / "jobs" / "a" / "video.mp4").astype(np.float32)
    assert again.shape == a_video.shape and np.abs(again - a_video).mean() < 2.0
    assert len(list(read_episodes(out / "shards"))) == 2


def test_malformed_jobs_file(tmp_path):
    bad = tmp_path / "jobs.jsonl"
    bad.write_text('{"image": "a.png"}\nnot json\n')
    with pytest.raises(InputError, match="line 2"):
        read_jobs(bad)
    bad.write_text('{"image": "a.png", "colour": 3}\n')
    with pytest.raises(InputError, match="unknown keys"):
        read_jobs(bad)
    with pytest.raises(InputError, match="no such jobs file"):
        read_jobs(tmp_path / "none.jsonl")


def test_job_config_resolves_paths_seeds_and_sources(tmp_path):
    from md3d.pipeline.batch import job_config

    cfg = compose_cfg("seed=10")
    job = {"image": "a.png", "depth": "d.npy", "intrinsics": [1, 2, 3, 4], "prompt": "p", "object": [1, 2]}
    jc = job_config(cfg, job, tmp_path, index=3)
    scene = jc.perception.scene
    assert jc.perception.image == str(tmp_path / "a.png") and jc.run.seed == 13
    assert scene["_target_"].endswith("DepthSource") and scene["depth"] == str(tmp_path / "d.npy")
    assert list(scene["intrinsics"]) == [1, 2, 3, 4] and jc.batch.batch is None
    other = {"name": "vggt", "checkpoint": "/w"}  # a conf/scene preset by name: md3d's own _target_
    jc = job_config(cfg, {"image": "/abs.png", "seed": 5, "scene": other}, tmp_path, index=1)
    assert jc.perception.image == "/abs.png" and jc.run.seed == 5
    scene = jc.perception.scene
    assert scene["_target_"] == "md3d.perception.sources.VGGTSource" and scene["checkpoint"] == "/w"
    jc = job_config(cfg, {"image": "/abs.png", "scene": "vggt"}, tmp_path)
    assert jc.perception.scene["_target_"].endswith("VGGTSource")


@pytest.mark.slow
def test_batch_slices_then_merge_into_one_shard_set(user_scene, generators, tmp_path):
    """slice=i num_slices=n runs jobs i, i+n, ... (each slice resumable), merge=true joins their shards."""
    from md3d.data.episodes.shards import read_episodes
    from md3d.pipeline.cli import sample_main

    jobs = tmp_path / "jobs.jsonl"
    lines = [_job(user_scene, id=f"j{k}", seed=k) for k in range(3)]
    for line in lines:
        line["image"] = str(user_scene["image"])
        line["depth"] = str(user_scene["depth"])
    jobs.write_text("".join(json.dumps(j) + "\n" for j in lines))
    out = tmp_path / "sliced"
    common = [f"batch={jobs}", f"out_dir={out}", "num_inference_steps=1", "num_frames=7", "num_slices=2"]
    first = run_batch(compose_cfg(*common, "slice=0"), generators)
    assert first.ran == ["j0", "j2"] and first.num_episodes == 2
    assert (out / "slices" / "00000-of-00002" / "manifest.json").is_file()
    with pytest.raises(DataError, match="not complete"):  # slice 1 is missing
        sample_main(compose_cfg(*common, "merge=true"))
    second = run_batch(compose_cfg(*common, "slice=1"), generators)
    assert second.ran == ["j1"]
    again = run_batch(compose_cfg(*common, "slice=0"), generators)  # a resubmitted slice redoes nothing
    assert again.ran == [] and again.skipped == ["j0", "j2"]
    sample_main(compose_cfg(*common, "merge=true"))
    keys = sorted(ep.key for ep in read_episodes(out))
    assert keys == ["md3d_sample-j0", "md3d_sample-j1", "md3d_sample-j2"]
    with pytest.raises(InputError, match="slice"):
        run_batch(compose_cfg(*common, "slice=2"), generators)


def test_slurm_sample_launcher_composes(hydra_compose):
    cfg = hydra_compose("sample", ["hydra/launcher=slurm_sample"], hydra=True)
    assert cfg.hydra.launcher.gpus_per_node == 1 and "submitit" in cfg.hydra.launcher._target_
