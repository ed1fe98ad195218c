"""EpisodeDataModule: the batch format, frame sampling, resize/crop with K, latents, skipped samples."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from md3d.data.episodes.shards import ShardWriter, episode_to_sample, write_manifest, write_shards
from md3d.data.loading.clips import ClipTransform, frame_indices
from md3d.data.loading.datamodule import EpisodeDataModule
from md3d.geometry import project


def test_frame_indices():
    idx, s = frame_indices(20, 5, 3)
    assert s == 3 and idx.tolist() == [0, 3, 6, 9, 12]
    idx, s = frame_indices(10, 5, 3)  # too long a stride: shrink it
    assert s == 2 and idx.tolist() == [0, 2, 4, 6, 8]
    idx, s = frame_indices(3, 5, 1)  # too few frames: hold the last one
    assert idx.tolist() == [0, 1, 2, 2, 2]


def test_clip_transform_resizes_and_keeps_projection(make_rendered_episode):
    ep = make_rendered_episode(2, size=64, num_frames=8)
    s = ClipTransform((32, 48), num_frames=4, stride=2)(ep)
    assert s["frames"].shape == (4, 3, 32, 48) and s["frames"].dtype == torch.float32
    assert -1.0 <= s["frames"].min() and s["frames"].max() <= 1.0
    assert s["mask"].shape == (32, 48) and set(s["mask"].unique().tolist()) <= {0.0, 1.0} and s["mask"].sum() > 0
    assert s["fps"] == pytest.approx(ep.meta["fps"] / 2)
    assert torch.equal(s["gripper"], torch.from_numpy(ep.gripper[[0, 2, 4, 6]]))
    # The object centre projects to the same relative place before and after the resize + crop.
    (u0, v0), _ = project(ep.object[0], ep.K)
    (u1, v1), _ = project(ep.object[0], s["K"].numpy())
    scale = 48 / 64  # 64x64 -> 48x48 covers 32x48, then 8 rows are cropped off the top
    assert u1 == pytest.approx((u0 + 0.5) * scale - 0.5, abs=1e-3)
    assert v1 == pytest.approx((v0 + 0.5) * scale - 0.5 - 8, abs=1e-3)
    m = s["mask"].numpy()
    vs, us = np.nonzero(m)
    assert np.hypot(us.mean() - u1, vs.mean() - v1) < 4


def test_start_jitter_never_passes_the_grasp(make_rendered_episode):
    ep = make_rendered_episode(1, size=64, num_frames=8)  # grasp at frame 3
    t = ClipTransform(64, num_frames=3, start_jitter=5, seed=1)
    starts = {int(np.argmin(np.linalg.norm(ep.gripper - t(ep)["gripper"][0].numpy(), axis=1))) for _ in range(30)}
    assert starts == {0, 1, 2}


@pytest.fixture(scope="module")
def shard_dir(tmp_path_factory, small_episodes, make_rendered_episode):
    d = tmp_path_factory.mktemp("dm")
    eps = [make_rendered_episode(s, latents=True) for s in range(3)] + small_episodes[3:]
    write_shards(eps[:5], d, max_count=2)
    write_shards(eps[5:], d, split="val")
    return d


def test_batches_follow_the_contract(shard_dir):
    dm = EpisodeDataModule(shard_dir, shard_dir, image_size=32, num_frames=4, batch_size=2, num_workers=0)
    batches = list(dm.train_dataloader())
    assert sum(len(b["key"]) for b in batches) == 5
    b = batches[0]
    B = len(b["key"])
    assert b["frames"].shape == (B, 4, 3, 32, 32) and b["frames"].dtype == torch.float32
    assert b["gripper"].shape == (B, 4, 3) and b["object"].shape == (B, 4, 3)
    assert b["closed"].shape == (B, 4) and b["closed"].dtype == torch.bool
    assert b["mask"].shape == (B, 32, 32) and b["K"].shape == (B, 3, 3)
    for k in ("object_radius", "gripper_radius", "fps"):
        assert b[k].shape == (B,)
    assert isinstance(b["instruction"], list) and isinstance(b["key"][0], str)
    assert "latents" not in b
    val = list(dm.val_dataloader())
    assert [k for v in val for k in v["key"]] == ["synthetic-t5"]


def test_latents_are_loaded_when_asked(shard_dir):
    dm = EpisodeDataModule([str(shard_dir / "train-000000.tar")], image_size=64, num_frames=3, stride=2,
                           batch_size=2, num_workers=0, latents_backbone="svd_tiny")
    b = next(iter(dm.train_dataloader()))
    assert b["latents"].shape == (2, 3, 4, 8, 8)


@pytest.mark.multiprocess
def test_resampled_ddp_epoch_and_workers(shard_dir, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    dm = EpisodeDataModule(shard_dir, image_size=32, num_frames=2, batch_size=1, num_workers=2,
                           persistent_workers=False)
    keys = [k for b in dm.train_dataloader() for k in b["key"]]
    assert len(keys) == 4  # ceil(5 / 2 ranks) = 3 per rank -> 2 per worker


@pytest.mark.filterwarnings("ignore:md3d.data")
@pytest.mark.multiprocess
def test_corrupt_sample_is_skipped_and_counted(tmp_path, small_episodes):
    good = [episode_to_sample(e) for e in small_episodes[:3]]
    good[1]["video.mp4"] = good[1]["video.mp4"][:200]
    with ShardWriter(tmp_path, max_count=2, shuffle_seed=None) as w:
        for s in good:
            w.write(s)
    write_manifest(tmp_path, {"train": w.close()})
    dm = EpisodeDataModule(tmp_path, image_size=32, num_frames=2, batch_size=1, num_workers=2,
                           persistent_workers=False)
    keys = sorted(k for b in dm.train_dataloader() for k in b["key"])
    assert keys == sorted([small_episodes[0].key, small_episodes[2].key])
    assert dm.skipped == 1


def test_missing_val_split_gives_no_val_loader(tmp_path, small_episodes):
    write_shards(small_episodes[:1], tmp_path)
    dm = EpisodeDataModule(tmp_path, tmp_path, image_size=32, num_frames=2, num_workers=0)
    assert dm.val_dataloader() == []
    from md3d.data.episodes.shards import episode_pipeline
    from md3d.errors import DataError

    with pytest.raises(DataError, match="no val shards"):
        episode_pipeline(tmp_path, "val")


def test_missing_shards_fail_at_setup_with_one_clear_error(tmp_path):
    """Before Lightning iterates the loader (where the error would be wrapped in another one)."""
    from md3d.errors import DataError

    dm = EpisodeDataModule([str(tmp_path / "a"), str(tmp_path / "b")], image_size=32, num_frames=2, batch_size=1,
                           num_workers=0, epoch_size=4)
    with pytest.raises(DataError, match="nothing matches"):
        dm.setup("fit")
