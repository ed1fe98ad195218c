"""Shards: bit-exact round trip, manifest, seeded shuffle, corrupt members skipped and counted, rank/worker splits."""

from __future__ import annotations

import io
import json
import tarfile

import numpy as np
import pytest

from md3d.data.episodes.shards import (
    ShardWriter,
    SkipCounter,
    episode_pipeline,
    episode_to_sample,
    read_episodes,
    read_manifest,
    resolve_shards,
    sample_to_episode,
    write_manifest,
    write_shards,
)
from md3d.errors import DataError


def test_round_trip_bit_exact(tmp_path, small_episodes, make_rendered_episode):
    eps = small_episodes[:5]
    eps[0] = make_rendered_episode(0, latents=True)
    manifest = write_shards(eps, tmp_path, split="train", max_count=2, shuffle_seed=3, generator={"who": "test"})
    assert manifest["counts"] == {"train": 5}
    assert manifest["schema_version"] == 1 and manifest["generator"]["who"] == "test"
    shards = manifest["splits"]["train"]["shards"]
    assert [s["name"] for s in shards] == ["train-000000.tar", "train-000001.tar", "train-000002.tar"]
    assert [s["count"] for s in shards] == [2, 2, 1]
    assert sorted(manifest["splits"]["train"]["keys"]) == sorted(e.key for e in eps)
    assert read_manifest(tmp_path) == manifest
    assert not list(tmp_path.glob(".*")), "temporary files left behind"

    back = {e.key: e for e in read_episodes(tmp_path)}
    assert set(back) == {e.key for e in eps}
    for ep in eps:
        got = back[ep.key]
        for name in ("gripper", "object", "closed", "mask", "K"):
            a, b = getattr(ep, name), getattr(got, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), name
        assert got.meta == ep.meta
        assert got.frames.shape == ep.frames.shape
        assert np.abs(got.frames.astype(int) - ep.frames).mean() < 4.0  # H.264 is lossy; labels are not
        assert set(got.latents) == set(ep.latents)
        for k, v in ep.latents.items():
            assert np.array_equal(got.latents[k], v)


def test_members_follow_the_schema(small_episodes):
    sample = episode_to_sample(small_episodes[0])
    assert set(sample) == {"__key__", "video.mp4", "gripper.npy", "object.npy", "closed.npy", "mask.png", "K.npy",
                           "meta.json"}
    closed = np.load(io.BytesIO(sample["closed.npy"]))
    assert closed.dtype == np.uint8
    from PIL import Image

    mask = np.asarray(Image.open(io.BytesIO(sample["mask.png"])))
    assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    assert json.loads(sample["meta.json"])["fps"] == 5.0


def test_shuffle_is_seeded_and_shards_are_reproducible(tmp_path, small_episodes):
    a = write_shards(small_episodes, tmp_path / "a", shuffle_seed=1)
    b = write_shards(small_episodes, tmp_path / "b", shuffle_seed=1)
    c = write_shards(small_episodes, tmp_path / "c", shuffle_seed=2)
    ka, kc = a["splits"]["train"]["keys"], c["splits"]["train"]["keys"]
    assert ka == b["splits"]["train"]["keys"] and ka != kc and sorted(ka) == sorted(kc)
    # Label members are byte-identical (x264's multithreaded output may differ in bits, so not the video).
    ea, eb = list(read_episodes(tmp_path / "a")), list(read_episodes(tmp_path / "b"))
    for x, y in zip(ea, eb, strict=True):
        assert x.key == y.key and x.meta == y.meta
        assert all(np.array_equal(getattr(x, n), getattr(y, n)) for n in ("gripper", "object", "closed", "mask", "K"))


def test_byte_limit_and_stale_shards_and_split_merge(tmp_path, small_episodes):
    write_shards(small_episodes, tmp_path, max_count=1)
    assert len(resolve_shards(tmp_path, "train")) == 6
    man = write_shards(small_episodes[:2], tmp_path, max_bytes=1)  # every sample alone; stale shards removed
    assert sorted(p.name for p in tmp_path.glob("train-*.tar")) == ["train-000000.tar", "train-000001.tar"]
    man = write_shards(small_episodes[2:3], tmp_path, split="val")
    assert man["counts"] == {"train": 2, "val": 1}
    assert len(resolve_shards(tmp_path)) == 3 and len(resolve_shards(tmp_path, "val")) == 1
    assert resolve_shards(str(tmp_path / "train-{000000..000001}.tar")) == resolve_shards(tmp_path, "train")
    with pytest.raises(DataError, match="nothing matches"):
        resolve_shards(str(tmp_path / "nope-*.tar"))
    with pytest.raises(DataError, match="duplicate"):
        write_shards([small_episodes[0], small_episodes[0]], tmp_path / "dup")


def _corrupt_set(tmp_path, eps):
    good = [episode_to_sample(e) for e in eps]
    bad_video = dict(good[1], **{"video.mp4": good[1]["video.mp4"][: len(good[1]["video.mp4"]) // 3]})
    bad_npy = dict(good[2], **{"gripper.npy": b"\x93NUMPY garbage"})
    missing = {k: v for k, v in good[3].items() if k != "K.npy"}
    bad_json = dict(good[4], **{"meta.json": b"{not json"})
    with ShardWriter(tmp_path, max_count=3, shuffle_seed=None) as w:
        for s in (good[0], bad_video, bad_npy, missing, bad_json, good[5]):
            w.write(s)
    write_manifest(tmp_path, {"train": w.close()})
    return {good[0]["__key__"], good[5]["__key__"]}


def test_corrupt_members_are_skipped_and_counted(tmp_path, small_episodes):
    expect = _corrupt_set(tmp_path, small_episodes)
    counter = SkipCounter()
    with pytest.warns(UserWarning, match="skipping corrupt sample"):
        keys = {e.key for e in read_episodes(tmp_path, counter=counter)}
    assert keys == expect
    assert counter.count == 4


def test_truncated_shard_is_skipped(tmp_path, small_episodes):
    write_shards(small_episodes, tmp_path, max_count=3, shuffle_seed=None)
    tar = tmp_path / "train-000001.tar"
    tar.write_bytes(tar.read_bytes()[: tar.stat().st_size // 2])
    with pytest.raises(DataError, match="disagrees"):  # the manifest no longer matches: refused up front
        list(read_episodes(tmp_path))
    counter = SkipCounter()
    with pytest.warns(UserWarning):
        keys = [e.key for e in read_episodes(tmp_path, counter=counter, allow_partial=True)]
    assert set(keys) >= {e.key for e in small_episodes[:3]} and len(keys) < 6
    assert counter.count >= 1


def test_sample_to_episode_names_the_missing_member(small_episodes):
    s = episode_to_sample(small_episodes[0])
    del s["mask.png"]
    with pytest.raises(DataError, match="mask.png"):
        sample_to_episode(s)


def test_two_ranks_read_disjoint_shards(tmp_path, small_episodes, monkeypatch):
    write_shards(small_episodes, tmp_path, max_count=1)
    seen = []
    for rank in (0, 1):
        monkeypatch.setenv("RANK", str(rank))
        monkeypatch.setenv("WORLD_SIZE", "2")
        seen.append({e.key for e in episode_pipeline(tmp_path, decode_frames=False)})
    assert seen[0] and seen[1] and not seen[0] & seen[1]
    assert seen[0] | seen[1] == {e.key for e in small_episodes}


@pytest.mark.multiprocess
def test_more_workers_than_shards(tmp_path, small_episodes):
    import torch

    from md3d.data.loading.clips import EpisodeStream

    write_shards(small_episodes, tmp_path)  # 1 shard, 2 workers
    ds = EpisodeStream(shards=tmp_path, decode_frames=False)
    loader = torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2, multiprocessing_context="forkserver")
    keys = [e.key for e in loader]
    assert sorted(keys) == sorted(e.key for e in small_episodes)


def test_resampled_mode_needs_an_epoch_size(tmp_path, small_episodes):
    from md3d.errors import InputError

    write_shards(small_episodes, tmp_path, max_count=2)
    with pytest.raises(InputError, match="epoch_size"):
        episode_pipeline(tmp_path, resampled=True)
    keys = [e.key for e in episode_pipeline(tmp_path, resampled=True, epoch_size=9, decode_frames=False)]
    assert len(keys) == 9 and set(keys) <= {e.key for e in small_episodes}


def test_tar_members_have_no_timestamps(tmp_path, small_episodes):
    write_shards(small_episodes[:1], tmp_path)
    with tarfile.open(tmp_path / "train-000000.tar") as tar:
        names = tar.getnames()
        assert all(m.mtime == 0 for m in tar.getmembers())
    assert all(n.startswith(small_episodes[0].key + ".") for n in names)


def test_a_list_of_shard_folders_from_hydra_resolves_to_all_of_them(tmp_path, small_episodes):
    """`data.train_shards=[a,b]` arrives as an OmegaConf ListConfig, not a list."""
    from omegaconf import OmegaConf

    write_shards(small_episodes[:2], tmp_path / "a")
    write_shards(small_episodes[2:5], tmp_path / "b")
    spec = OmegaConf.create({"s": [str(tmp_path / "a"), str(tmp_path / "b")]}).s
    assert resolve_shards(spec, "train") == resolve_shards(tmp_path / "a", "train") + resolve_shards(tmp_path / "b",
                                                                                                      "train")
    assert len(list(read_episodes(spec, "train"))) == 5
