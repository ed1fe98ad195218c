"""A one-process DeepSpeed ZeRO-2 engine on CPU (gloo) around a tiny md3d module, for tests/train/test_deepspeed.py.

Lightning's DeepSpeedStrategy runs only on CUDA, so this drives the same DeepSpeed calls it makes: a training
step, `save_checkpoint(client_state=<checkpoint without state_dict>, exclude_frozen_parameters=True)` and
`load_checkpoint(load_module_strict=False)` into a fresh module, whose `on_load_checkpoint` gets the client state.

    python tests/train/ds_worker.py OUT_DIR
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def _engine(module: torch.nn.Module):
    import deepspeed

    params = [p for p in module.parameters() if p.requires_grad]
    engine, *_ = deepspeed.initialize(model=module, model_parameters=params, config={
        "train_batch_size": 1, "zero_optimization": {"stage": 2},
        "optimizer": {"type": "AdamW", "params": {"lr": 1e-2, "torch_adam": True}}})
    return engine


def main() -> None:
    """Train one step, checkpoint, resume into a fresh module; write what was saved and restored."""
    import deepspeed

    from md3d.models import load_backbone
    from tests.models.conftest import compose_backbone, make_batch

    out = Path(sys.argv[1])
    for key, value in (("MASTER_ADDR", "127.0.0.1"), ("MASTER_PORT", "29611"), ("RANK", "0"), ("WORLD_SIZE", "1"),
                       ("LOCAL_RANK", "0")):
        os.environ.setdefault(key, value)
    torch.set_num_threads(1)
    deepspeed.init_distributed(dist_backend="gloo")
    cfg = compose_backbone("svd_tiny", ["train.mode=temporal", "train.ema_decay=0.9", "train.cond_dropout=0"])
    module = load_backbone(cfg)
    engine = _engine(module)
    engine.backward(module.compute_loss(make_batch(1, 5, 16), module._generator(0)))
    engine.step()
    module.ema.update()
    checkpoint = {"epoch": 0, "global_step": 1, "state_dict": module.state_dict()}
    module.on_save_checkpoint(checkpoint)
    client = {k: v for k, v in checkpoint.items() if k not in ("state_dict", "optimizer_states")}  # as Lightning
    engine.save_checkpoint(str(out / "ckpt"), tag="checkpoint", client_state=client, exclude_frozen_parameters=True)
    saved = torch.load(out / "ckpt" / "checkpoint" / "mp_rank_00_model_states.pt", weights_only=False)["module"]

    fresh = load_backbone(cfg)
    fresh_engine = _engine(fresh)
    _, restored = fresh_engine.load_checkpoint(str(out / "ckpt"), tag="checkpoint", load_module_strict=False)
    fresh.on_load_checkpoint(restored)
    trained = module._trainable_named()
    same = all(torch.equal(p, fresh._trainable_named()[n]) for n, p in trained.items())
    ema = all(torch.equal(s, fresh.ema.shadow[n]) for n, s in module.ema.shadow.items())
    (out / "result.json").write_text(json.dumps({
        "saved": sorted(saved), "trainable": sorted(trained), "total": len(module.state_dict()),
        "weights_restored": same, "ema_restored": ema, "client_has_state_dict": "state_dict" in restored}))


if __name__ == "__main__":
    main()
