"""Two-process training on CPU (gloo): per-rank / per-micro-batch randomness, EMA per optimizer step, FSDP.

Each test launches tests/train/dist_worker.py, which Lightning relaunches once per rank.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.multiprocess

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.multiprocess
WORKER = ROOT / "tests" / "train" / "dist_worker.py"


def _run(strategy: str, out: Path, *extra: str) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1",
           "MASTER_PORT": str(29500 + os.getpid() % 1000 + 2 * (strategy == "fsdp") + bool(extra))}
    proc = subprocess.run([sys.executable, str(WORKER), "--strategy", strategy, "--out", str(out), *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    return [json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)]


def test_ddp_ranks_and_micro_batches_draw_their_own_noise_and_ema_follows_optimizer_steps(tmp_path):
    ranks = _run("ddp", tmp_path)
    for info in ranks:
        assert info["global_step"] == 2
        levels = info["noise_levels"]
        assert len(levels) == 4  # 2 optimizer steps x 2 accumulated micro-batches
        assert len(set(levels)) == 4, levels  # every micro-batch its own sigma
        assert info["ema_updates"] == 2  # once per optimizer step, not per micro-batch
    assert not set(ranks[0]["noise_levels"]) & set(ranks[1]["noise_levels"])  # every rank its own


def test_fsdp_cogvideox_checkpoint_holds_the_block_weights_and_exports(tmp_path):
    from md3d.models import load_backbone

    ranks = _run("fsdp", tmp_path)
    assert ranks[0]["noise_levels"] != ranks[1]["noise_levels"]
    ckpt = torch.load(tmp_path / "last.ckpt", weights_only=True, map_location="cpu")
    sd = ckpt["state_dict"]
    exported = load_backbone(None, ckpt_dir=tmp_path / "export")
    trainable = {f"transformer.{n}" for n, _ in exported.transformer.named_parameters()}
    assert set(sd) == trainable  # all of the transformer (blocks included), nothing frozen
    assert any(".transformer_blocks.0." in k for k in sd)
    assert not any("_fsdp_wrapped_module" in k for k in sd)
    assert len(list((tmp_path / "val_videos").glob("*.mp4"))) == 1  # generated on both ranks, written by rank 0
    for name, value in exported.transformer.state_dict().items():
        torch.testing.assert_close(value, sd[f"transformer.{name}"])
    from tests.models.conftest import compose_backbone

    untrained = load_backbone(compose_backbone("cogvideox_tiny")).transformer.state_dict()
    assert any(not torch.equal(untrained[n], v) for n, v in exported.transformer.state_dict().items())
    meta = json.loads((tmp_path / "export" / "md3d.json").read_text())
    assert meta["global_step"] == 2 and meta["sampling"]["backbone"] == "cogvideox"



def test_fsdp_lora_over_a_bf16_base_checkpoints_fp32_adapters_and_exports_them_merged(tmp_path):
    from md3d.models import load_backbone
    from tests.models.conftest import compose_backbone

    _run("fsdp", tmp_path, "--lora")
    sd = torch.load(tmp_path / "last.ckpt", weights_only=True, map_location="cpu")["state_dict"]
    assert sd and all(".lora_" in k and ".transformer_blocks." in k for k in sd)  # the blocks' adapters
    assert {v.dtype for v in sd.values()} == {torch.float32}
    exported = load_backbone(None, ckpt_dir=tmp_path / "export").transformer.state_dict()
    assert not any("lora" in k for k in exported)  # merged into the plain transformer
    assert any(v.abs().sum() > 0 for k, v in sd.items() if ".lora_B." in k)  # the adapters trained
    base = load_backbone(compose_backbone("cogvideox_tiny")).transformer.state_dict()
    adapted = [k for k in exported if k.endswith(("to_q.weight", "to_k.weight", "to_v.weight", "to_out.0.weight"))]
    bf16 = torch.bfloat16  # the base trained in frozen_dtype
    assert adapted and any(not torch.equal(exported[k].to(bf16), base[k].to(bf16)) for k in adapted)  # merged in
