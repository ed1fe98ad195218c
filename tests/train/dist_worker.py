"""Two-process CPU (gloo) training runs for tests/train/test_distributed.py; Lightning relaunches this script
once per rank. Each rank writes rank<r>.json: the noise level / timestep of every micro-batch and the EMA
update count; FSDP runs also save a checkpoint and an export.

    python tests/train/dist_worker.py --strategy ddp|fsdp --out DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "models"))


WEIGHTS_ONLY = False


class RepeatedBatch(torch.utils.data.Dataset):
    """The same batch again and again (as if every rank read the same clips)."""

    def __init__(self, batch: dict, n: int) -> None:
        self.batch, self.n = batch, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict:
        return self.batch


def main() -> None:
    """One rank of the run."""
    import lightning as L
    from conftest import compose_backbone, make_batch

    from md3d.models import load_backbone
    from md3d.models.training import block_wrap_policy, export_trained, fsdp_strategy

    ap = argparse.ArgumentParser()
    ap.add_argument("--strategy", choices=["ddp", "fsdp"], required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--lora", action="store_true", help="FSDP of LoRA adapters over a bf16 frozen base")
    args = ap.parse_args()
    torch.set_num_threads(1)
    out = Path(args.out)
    ddp = args.strategy == "ddp"
    name = "svd_tiny" if ddp else "cogvideox_tiny"
    overrides = ["train.cond_dropout=0.5", "train.warmup_steps=1", "val.num_inference_steps=1",
                 *(["train.ema_decay=0.9", "train.mode=full", "val.num_videos=0"] if ddp else ["val.num_videos=1"]),
                 *(["train.mode=lora", "train.lora_rank=4", "frozen_dtype=bfloat16"] if args.lora else [])]
    module = load_backbone(compose_backbone(name, overrides))
    c = module.config
    batch = make_batch(1, c.num_frames, c.height)
    seen: list[float] = []
    key = "timestep" if not ddp else None

    def record(_m, args_, kwargs):  # the denoiser's noise-level input: c_noise (SVD) / timestep (CogVideoX)
        t = kwargs[key] if key else args_[1]
        seen.append(float(torch.as_tensor(t).float().reshape(-1)[0]))

    module.denoiser.register_forward_pre_hook(record, with_kwargs=True)
    ema_updates = [0]
    if module.ema is not None:
        update = module.ema.update

        def counted() -> None:
            ema_updates[0] += 1
            update()

        module.ema.update = counted
    strategy = "ddp" if ddp else fsdp_strategy(auto_wrap_policy=block_wrap_policy(), state_dict_type="full")
    trainer = L.Trainer(accelerator="cpu", devices=2, strategy=strategy, max_steps=2, accumulate_grad_batches=2,
                        val_check_interval=4, check_val_every_n_epoch=None,
                        limit_val_batches=0 if ddp else 1, num_sanity_val_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, default_root_dir=str(out), use_distributed_sampler=False)
    loader = torch.utils.data.DataLoader(RepeatedBatch(batch, 8), batch_size=None)
    # FSDP: one validation batch at the end renders a video on every rank (collective forwards), rank 0 writes
    trainer.fit(module, train_dataloaders=loader, val_dataloaders=None if ddp else loader)
    info = {"rank": trainer.global_rank, "noise_levels": seen, "ema_updates": ema_updates[0],
            "global_step": trainer.global_step}
    if not ddp:
        trainer.save_checkpoint(out / "last.ckpt", weights_only=WEIGHTS_ONLY)
        export_trained(module, trainer, out / "export")
    (out / f"rank{trainer.global_rank}.json").write_text(json.dumps(info))


if __name__ == "__main__":
    main()
