"""train.py as a user launches it on two CPU processes (gloo), with the shipped trainer configs (DDP, FSDP:
bf16-mixed, gradient clipping on): Lightning starts train.py again for rank 1, which joins the run folder
rank 0 claimed; every train.mode a backbone allows; a resume from last.ckpt in the same folder; the export
loads afterwards. One launch per (strategy, mode) checks everything that launch can show.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.multiprocess

CPU2 = ["trainer.accelerator=cpu", "trainer.devices=2", "trainer.limit_val_batches=1",
        "backbone.val.num_videos=0", "trainer.enable_progress_bar=false"]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    e = {k: v for k, v in os.environ.items() if k not in ("RANK", "LOCAL_RANK", "NODE_RANK", "WORLD_SIZE")}
    e.update(MD3D_CACHE=str(tmp_path_factory.mktemp("md3d_cache")), OMP_NUM_THREADS="1", WANDB_MODE="offline",
             PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    return e


def _train(args: list[str], env: dict) -> subprocess.CompletedProcess:
    res = subprocess.run([sys.executable, "train.py", *args], cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=900)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-4000:])
    return res


def _check_run(run: Path, res: subprocess.CompletedProcess, steps: int, mode: str) -> dict[str, torch.Tensor]:
    """What every launch must leave: one marker, the step budget reached on rank 0's lines, a checkpoint of
    the trainable weights only, an export that loads with those weights."""
    from md3d.models import load_backbone
    from md3d.utils.atomic import MARKER, read_marker

    assert read_marker(run)["kind"] == "train" and len(list(run.glob(MARKER))) == 1
    out = res.stdout + res.stderr
    assert f"train: step {steps}/{steps}" in out  # the per-step lines of enable_progress_bar=false
    assert "earlier md3d train output" not in out and "in eval mode" not in out and "Tip:" not in out
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["global_step"] == steps
    sd = ckpt["state_dict"]
    assert sd and not any("_fsdp_wrapped_module" in k for k in sd)
    if mode == "lora":
        assert all(".lora_" in k for k in sd)
    meta = json.loads((run / "export" / "md3d.json").read_text())
    assert meta["global_step"] == steps
    exported = load_backbone(None, ckpt_dir=run / "export")
    if mode != "lora":  # a LoRA export is merged (its weights are base + B A, no adapter names)
        own = exported.state_dict()
        for k, v in sd.items():
            torch.testing.assert_close(own[k], v.to(own[k].dtype))
    return sd


@pytest.mark.parametrize("trainer", ["ddp", "fsdp"])
def test_train_py_two_processes_then_resume_in_the_same_run_folder(trainer, env, tmp_path):
    run = tmp_path / "run"
    common = ["experiment=smoke_svd", f"trainer={trainer}", *CPU2, f"hydra.run.dir={run}"]
    res = _train([*common, "trainer.max_steps=2"], env)
    first = _check_run(run, res, 2, "temporal")  # SVD's default train.mode
    res = _train([*common, "trainer.max_steps=4", f"ckpt_path={run / 'checkpoints' / 'last.ckpt'}"], env)
    resumed = _check_run(run, res, 4, "temporal")
    assert set(first) == set(resumed) and any(not torch.equal(first[k], resumed[k]) for k in first)


@pytest.mark.parametrize(("experiment", "mode"), [
    ("smoke_svd", "full"), ("smoke_svd", "lora"), ("smoke_cogvideox", "full"), ("smoke_cogvideox", "lora"),
])
def test_fsdp_trains_every_mode_through_train_py(experiment, mode, env, tmp_path):
    """SVD's temporal mode (its default) runs in the test above."""
    run = tmp_path / "run"
    res = _train([f"experiment={experiment}", "trainer=fsdp", *CPU2, "trainer.max_steps=1",
                  f"backbone.train.mode={mode}", f"hydra.run.dir={run}"], env)
    _check_run(run, res, 1, mode)
