"""Generating for held-out references: the job-folder layout evaluate.py reads, and planner re-planning."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from md3d.errors import InputError
from md3d.eval import generate, pipeline

from .disc_world import make_episode

ROOT = Path(__file__).resolve().parents[2]


def test_generated_folders_are_what_evaluate_reads(tiny_svd, tmp_path):
    eps = [make_episode(f"disc-{i}", num_frames=5, seed=i) for i in range(2)]
    summary = generate.generate_for_references(tiny_svd, eps, tmp_path, num_inference_steps=2, progress=False)
    assert summary.written == ["disc-0", "disc-1"] and not summary.failed
    again = generate.generate_for_references(tiny_svd, eps, tmp_path, num_inference_steps=2, progress=False)
    assert again.skipped == ["disc-0", "disc-1"]  # resumable
    gen = pipeline.load_generated(tmp_path)
    assert sorted(gen) == ["disc-0", "disc-1"]
    g = gen["disc-0"]
    assert g.frames.shape == (5, 16, 16, 3)  # the tiny model's resolution
    assert np.allclose(g.gripper, eps[0].gripper) and g.K[0, 0] == pytest.approx(eps[0].K[0, 0] * 16 / 48)
    # the plan's projection at the reference resolution is the reference track
    plan_uv = pipeline.plan_tracks(g, eps[0].frames.shape[1:3])
    assert np.allclose(plan_uv["robot"], pipeline.reference_tracks(eps[0])["robot"], atol=1e-3)
    assert json.loads((tmp_path / "disc-0" / "job.json").read_text())["trajectory"] == "reference"


def test_decoded_condition_is_written_in_the_same_layout(tiny_svd, tmp_path):
    ep = make_episode("disc-0", num_frames=5)
    summary = generate.generate_for_references(tiny_svd, [ep], tmp_path, mode="condition", progress=False)
    assert summary.written == ["disc-0"]
    assert pipeline.load_generated(tmp_path)["disc-0"].frames.shape == (5, 16, 16, 3)
    assert json.loads((tmp_path / "disc-0" / "job.json").read_text())["mode"] == "decoded condition"


def test_replan_rebuilds_the_synthetic_scene_with_another_planner():
    from md3d.data.synthetic.world import make_episode as synthetic_episode

    ep = synthetic_episode(3, {"image_size": [48, 48], "num_frames": 8})
    tracks = generate.episode_tracks(ep, "replan", {"name": "linear"})
    assert tracks.source == "replan:linear" and tracks.gripper.shape == ep.gripper.shape
    assert np.allclose(tracks.gripper[0], ep.gripper[0], atol=1e-5)  # same start, other path
    assert not np.allclose(tracks.gripper, ep.gripper, atol=1e-3)
    with pytest.raises(InputError, match="scene_seed"):
        generate.episode_tracks(make_episode(), "replan", {"name": "linear"})
    with pytest.raises(InputError, match="trajectory"):
        generate.episode_tracks(ep, "sideways")


def test_other_object_tracks_carry_the_other_objects_mask_and_instruction():
    from md3d.data.synthetic.world import make_episode as synthetic_episode

    for seed in range(6):
        ep = synthetic_episode(seed, {"image_size": [48, 48], "num_frames": 8})
        if ep.meta["num_objects"] >= 2:
            break
    tracks = generate.episode_tracks(ep, "other_object")
    assert tracks.source == "other_object:default"
    mask, radius, instruction = tracks.object_of(ep)
    assert mask.shape == ep.mask.shape and not np.array_equal(mask, ep.mask)
    assert instruction != ep.instruction and radius > 0
    assert np.allclose(tracks.gripper[0], ep.gripper[0], atol=1e-5)  # same start
    # the reference's own tracks keep the reference's object
    own = generate.episode_tracks(ep, "reference").object_of(ep)
    assert own[0] is ep.mask and own[2] == ep.instruction


def test_no_motion_and_vae_round_trip_videos_are_written_in_the_same_layout(tiny_svd, tmp_path):
    ep = make_episode("disc-0", num_frames=5)
    generate.generate_for_references(tiny_svd, [ep], tmp_path / "static", mode="static", progress=False)
    frames = pipeline.load_generated(tmp_path / "static")["disc-0"].frames
    assert frames.shape[0] == 5 and np.abs(frames[1:].astype(int) - frames[:1]).max() <= 12  # mp4: no motion
    generate.generate_for_references(tiny_svd, [ep], tmp_path / "vae", mode="vae", progress=False)
    assert pipeline.load_generated(tmp_path / "vae")["disc-0"].frames.shape == (5, 16, 16, 3)
    assert json.loads((tmp_path / "vae" / "disc-0" / "job.json").read_text())["mode"] == "VAE round trip"
    with pytest.raises(InputError, match="trajectory=reference"):
        generate.generate_for_references(tiny_svd, [ep], tmp_path / "x", mode="vae", trajectory="replan")
    with pytest.raises(InputError, match="mode"):
        generate.generate_for_references(tiny_svd, [ep], tmp_path / "y", mode="nope")


def test_references_can_be_restricted_to_a_split_or_a_list_of_keys(tmp_path):
    from md3d.data.episodes.shards import ShardWriter, write_manifest
    from md3d.errors import DataError

    splits = {}
    for split, names in (("train", ["disc-0", "disc-1"]), ("val", ["disc-2"])):
        writer = ShardWriter(tmp_path, split=split)
        for i, name in enumerate(names):
            writer.write(make_episode(name, num_frames=3, seed=i))
        splits[split] = writer.close()
    write_manifest(tmp_path, splits)
    assert sorted(pipeline.load_references(tmp_path)) == ["disc-0", "disc-1", "disc-2"]
    assert sorted(pipeline.load_references(tmp_path, split="val")) == ["disc-2"]
    assert sorted(pipeline.load_references(str(tmp_path / "*.tar"), split="val")) == ["disc-2"]  # a pattern
    assert sorted(pipeline.load_references(tmp_path, split=["disc-1", "disc-2"])) == ["disc-1", "disc-2"]
    with pytest.raises(DataError, match="not in"):
        pipeline.load_references(tmp_path, split=["disc-9"])
