"""Atomic, weights_only checkpoints (AtomicCheckpointIO) and the CSV logger that appends on resume."""

from __future__ import annotations

import csv
import pickle
import zipfile

import pytest
import torch

from md3d.errors import CheckpointError
from md3d.models.checkpointing import AppendingCSVLogger, AtomicCheckpointIO, checkpoint_plugins


def test_save_is_beside_the_final_name_and_loads_weights_only(tmp_path):
    io = AtomicCheckpointIO()
    path = tmp_path / "ckpts" / "last.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(3)}, "global_step": 4}, path)
    assert [p.name for p in path.parent.iterdir()] == ["last.ckpt"]
    loaded = io.load_checkpoint(path)
    assert loaded["global_step"] == 4 and torch.equal(loaded["state_dict"]["w"], torch.ones(3))


def test_text_truncated_and_malicious_checkpoints_are_one_line_errors(tmp_path):
    io = AtomicCheckpointIO()
    text = tmp_path / "notes.ckpt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not a torch checkpoint"):
        io.load_checkpoint(text)
    good = tmp_path / "good.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.zeros(1000)}}, good)
    half = tmp_path / "half.ckpt"
    half.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="half.ckpt"):
        io.load_checkpoint(half)
    flag = tmp_path / "PWNED"

    class Evil:
        def __reduce__(self):
            return (exec, (f"open({str(flag)!r}, 'w')",))

    evil = tmp_path / "evil.ckpt"
    with zipfile.ZipFile(evil, "w") as z:
        z.writestr("archive/data.pkl", pickle.dumps({"x": Evil()}, protocol=2))
        z.writestr("archive/version", "3\n")
    with pytest.raises(CheckpointError, match="unsafe unpickling") as info:
        io.load_checkpoint(evil)
    assert "\n" not in str(info.value) and not flag.exists()


def test_csv_logger_appends_when_resumed_into_the_same_folder(tmp_path):
    first = AppendingCSVLogger(save_dir=str(tmp_path), name="csv", version="")
    first.log_metrics({"train/loss": 1.0}, step=0)
    first.log_metrics({"train/loss": 0.5}, step=1)
    first.save()
    resumed = AppendingCSVLogger(save_dir=str(tmp_path), name="csv", version="")
    resumed.log_metrics({"train/loss": 0.25}, step=2)
    resumed.log_metrics({"train/loss": 0.2, "val/loss": 0.3}, step=3)  # a new column: rewritten atomically
    resumed.save()
    with open(tmp_path / "csv" / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3]
    assert rows[0]["train/loss"] == "1.0" and rows[3]["val/loss"] == "0.3"


def test_plugin_is_skipped_where_the_strategy_writes_its_own_checkpoints():
    from omegaconf import OmegaConf

    assert isinstance(checkpoint_plugins(OmegaConf.create({"accelerator": "cpu"}))[0], AtomicCheckpointIO)
    deepspeed = OmegaConf.create({"strategy": {"_target_": "lightning.pytorch.strategies.DeepSpeedStrategy"}})
    sharded = OmegaConf.create({"strategy": {"_target_": "x.FSDPStrategy", "state_dict_type": "sharded"}})
    assert checkpoint_plugins(deepspeed) == [] and checkpoint_plugins(sharded) == []
