"""One training run from a composed `conf/train.yaml`: data, backbone, trainer, logger, fit, export."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from md3d.errors import InputError


def _set_wandb_dirs(run_dir: Path) -> None:
    """Keep every wandb file of this job under its run folder (offline runs need no network)."""
    for var, sub in (("WANDB_DIR", ""), ("WANDB_CACHE_DIR", "wandb_cache"), ("WANDB_CONFIG_DIR", "wandb_config"),
                     ("WANDB_DATA_DIR", "wandb_data"), ("WANDB_ARTIFACT_DIR", "wandb_artifacts")):
        path = run_dir / sub if sub else run_dir
        path.mkdir(parents=True, exist_ok=True)
        os.environ[var] = str(path)


def build_logger(cfg: Any, run_dir: Path) -> Any:
    """The Lightning logger of `cfg.logger` (False for logger=none)."""
    from hydra.utils import instantiate

    if not cfg.get("logger") or not cfg.logger.get("_target_"):
        return False
    if "Wandb" in str(cfg.logger._target_):
        _set_wandb_dirs(run_dir)
    return instantiate(cfg.logger)


def build_callbacks(cfg: Any) -> list:
    """Instantiate every entry of `cfg.callbacks` (a name -> config mapping)."""
    from hydra.utils import instantiate

    return [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c and c.get("_target_")]


def finish_loggers(logger: Any) -> None:
    """Close wandb between jobs of a multirun so the next job gets its own run."""
    if logger and type(logger).__name__ == "WandbLogger":
        import wandb

        wandb.finish()


def check_data_matches_backbone(cfg: Any) -> None:
    """The DataModule must yield clips at the backbone's resolution and length."""
    size = cfg.data.get("image_size")
    want = [int(cfg.backbone.height), int(cfg.backbone.width)]
    have = [int(size), int(size)] if isinstance(size, int) else [int(v) for v in size]
    if have != want:
        raise InputError(f"data.image_size={have} must equal [backbone.height, backbone.width]={want}")
    if int(cfg.data.num_frames) != int(cfg.backbone.num_frames):
        raise InputError(f"data.num_frames={cfg.data.num_frames} must equal backbone.num_frames="
                         f"{cfg.backbone.num_frames}")


def run_training(cfg: Any) -> dict[str, Any]:
    """Fit the backbone on the DataModule of `cfg.data`, then export it (rank 0); returns the output paths."""
    import lightning as L
    from hydra.utils import instantiate

    from md3d.models import load_backbone
    from md3d.models.checkpointing import TRAIN_KIND, check_checkpoint, checkpoint_plugins, write_skip_report
    from md3d.utils.atomic import prepare_out_dir, read_marker, write_marker
    from md3d.utils.cli import instantiate_checked

    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path and ckpt_path != "last":
        check_checkpoint(ckpt_path)
    run_dir = Path(cfg.run_dir)
    prepare_out_dir(run_dir, TRAIN_KIND, resume=bool(ckpt_path), what="run folder (hydra.run.dir)",
                    foreign=(".hydra", "train.log"))
    if ckpt_path is None and read_marker(run_dir) is not None:
        raise InputError(f"run folder (hydra.run.dir): {run_dir} holds an earlier training run; resume it with "
                         f"ckpt_path={run_dir / 'checkpoints' / 'last.ckpt'} or choose a new hydra.run.dir")
    run_dir.mkdir(parents=True, exist_ok=True)
    if read_marker(run_dir) is None:
        write_marker(run_dir, TRAIN_KIND)
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    check_data_matches_backbone(cfg)
    datamodule = instantiate_checked(cfg.data, "data")  # bad data settings fail before the model is built
    module = load_backbone(cfg.backbone, ckpt_dir=cfg.get("init_from"))
    logger = build_logger(cfg, run_dir)
    plugins = checkpoint_plugins(cfg.trainer)
    trainer = instantiate(cfg.trainer, default_root_dir=str(run_dir), logger=logger,
                          callbacks=build_callbacks(cfg), **({"plugins": plugins} if plugins else {}))
    try:
        trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
        export_dir = None
        if cfg.get("export", True) and trainer.is_global_zero:
            export_dir = module.export(run_dir / "export")
    finally:
        finish_loggers(logger)
        if trainer.is_global_zero and hasattr(datamodule, "skipped"):
            write_skip_report(run_dir, datamodule.skipped)
    ckpt_cb = getattr(trainer, "checkpoint_callback", None)
    last = Path(ckpt_cb.last_model_path) if ckpt_cb is not None and ckpt_cb.last_model_path else None
    return {"run_dir": run_dir, "export": export_dir, "last_ckpt": last, "is_global_zero": trainer.is_global_zero}


def block_wrap_policy() -> set[type]:
    """FSDP wrapping units: the transformer / UNet blocks of both backbones."""
    from diffusers.models.attention import BasicTransformerBlock, TemporalBasicTransformerBlock
    from diffusers.models.resnet import SpatioTemporalResBlock
    from diffusers.models.transformers.cogvideox_transformer_3d import CogVideoXBlock

    return {CogVideoXBlock, BasicTransformerBlock, TemporalBasicTransformerBlock, SpatioTemporalResBlock}
