"""Shard sets complete or refused, bounded skips, data.generate never touches files, exact loader resume."""

from __future__ import annotations

import shutil

import pytest

from md3d.data.episodes.shards import SkipCounter, read_episodes, resolve_shards, write_shards
from md3d.errors import DataError, InputError


@pytest.fixture(scope="module")
def shard_set(tmp_path_factory, small_episodes_module):
    out = tmp_path_factory.mktemp("set") / "shards"
    write_shards(small_episodes_module, out, max_count=2)
    return out


@pytest.fixture(scope="module")
def small_episodes_module():
    from md3d.data.synthetic.world import SyntheticSource

    return list(SyntheticSource(4, 0, {"image_size": 32, "num_frames": 9}).iter_episodes(0, 1))


def test_missing_or_disagreeing_manifest_is_refused_unless_allow_partial(shard_set, tmp_path):
    assert len(resolve_shards(shard_set, "train")) == 2
    killed = shutil.copytree(shard_set, tmp_path / "killed")
    (killed / "manifest.json").unlink()
    with pytest.raises(DataError, match="no manifest.json.*allow_partial=true"):
        resolve_shards(killed, "train")
    assert len(list(read_episodes(killed, allow_partial=True, decode_frames=False))) == 4
    mixed = shutil.copytree(shard_set, tmp_path / "mixed")
    shutil.copy(mixed / "train-000000.tar", mixed / "train-000007.tar")  # a shard of another run
    with pytest.raises(DataError, match="disagrees.*train-000007.tar not in the manifest"):
        resolve_shards(mixed, "train")
    (mixed / "train-000001.tar").unlink()
    with pytest.raises(DataError, match="train-000001.tar missing"):
        list(read_episodes(mixed))
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(DataError, match="empty shard folder"):
        resolve_shards(empty)


def test_writer_removes_only_shards_its_manifest_lists(shard_set, tmp_path, small_episodes_module):
    out = shutil.copytree(shard_set, tmp_path / "out")
    (out / "train-000009.tar").write_bytes(b"the user's own tar")
    write_shards(small_episodes_module[:1], out)
    assert (out / "train-000009.tar").read_bytes() == b"the user's own tar"
    assert not (out / "train-000001.tar").exists()  # md3d's earlier shard, listed in its manifest


def test_skips_are_bounded_and_warnings_capped(caplog):
    counter = SkipCounter(max_skips=50)
    with pytest.warns(UserWarning):
        for i in range(49):
            counter(DataError(f"bad {i}"))
    assert counter.count == 49
    assert sum("skipping corrupt" in r.message for r in caplog.records) <= 10
    counter.ok()
    counter(DataError("after a good one"))  # the run of skips restarted
    with pytest.raises(DataError, match="data.max_skips=50"):
        for _ in range(49):
            counter(DataError("bad"))
    with pytest.raises(InputError):
        SkipCounter(max_skips=0)


def test_generate_never_touches_a_folder_with_files(shard_set, tmp_path):
    from md3d.data.synthetic.world import ensure_synthetic_shards

    killed = shutil.copytree(shard_set, tmp_path / "killed")
    (killed / "manifest.json").unlink()
    before = sorted((p.name, p.stat().st_size) for p in killed.iterdir())
    with pytest.raises(DataError, match="no manifest.json"):
        ensure_synthetic_shards(killed, num_episodes=2, resolution=32, num_frames=9)
    assert sorted((p.name, p.stat().st_size) for p in killed.iterdir()) == before


def test_datamodule_rejects_bad_sizes(shard_set):
    from md3d.data.loading.datamodule import EpisodeDataModule

    for bad in ({"batch_size": 0}, {"num_workers": -1}, {"max_skips": 0}):
        with pytest.raises(InputError, match=next(iter(bad))):
            EpisodeDataModule(shard_set, **bad)


def test_resumable_loader_continues_the_same_pass():
    import torch

    from md3d.data.loading.clips import ResumableLoader

    class Stream(torch.utils.data.IterableDataset):
        def __init__(self) -> None:
            self.epoch = 0

        def __iter__(self):
            g = torch.Generator().manual_seed(self.epoch)
            self.epoch += 1
            return iter(torch.randperm(10, generator=g).tolist())

    full = ResumableLoader(Stream(), batch_size=2)
    first_pass, second_pass, third_pass = ([b.tolist() for b in full] for _ in range(3))
    part = ResumableLoader(Stream(), batch_size=2)
    it = iter(part)
    for _ in range(3):  # the trainer consumed 2, Lightning's fetcher holds the 3rd
        next(it)
    state = part.state_dict()
    assert state["pass"] == 0 and state["batches"] == 2 and not state["done"]
    resumed = ResumableLoader(Stream(), batch_size=2)
    resumed.load_state_dict(state)
    assert [b.tolist() for b in resumed] == first_pass[2:]
    assert [b.tolist() for b in resumed] == second_pass
    ended = resumed.state_dict()
    assert ended["done"] and ended["pass"] == 1
    after = ResumableLoader(Stream(), batch_size=2)
    after.load_state_dict(ended)  # saved at the end of a pass: resume starts the next one
    assert [b.tolist() for b in after] == third_pass


def test_a_pass_with_no_batch_is_one_data_error():
    import torch

    from md3d.data.loading.clips import ResumableLoader

    class Empty(torch.utils.data.IterableDataset):
        def __iter__(self):
            return iter([])

    with pytest.raises(DataError, match="no readable sample"):
        list(ResumableLoader(Empty(), batch_size=2))
