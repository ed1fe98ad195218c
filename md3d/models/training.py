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


def build_callbacks(cfg: Any, logger: Any = True) -> list:
    """Instantiate every entry of `cfg.callbacks` (a name -> config mapping). With
    `trainer.enable_progress_bar=false` (cluster logs) the progress bar gives way to plain step lines;
    without a logger (logger=none) the learning-rate monitor, which writes to it, is left out."""
    from hydra.utils import instantiate
    from lightning.pytorch.callbacks import LearningRateMonitor, ProgressBar

    from md3d.utils.training_progress import StepLogLines

    callbacks = [instantiate(c) for c in (cfg.get("callbacks") or {}).values() if c and c.get("_target_")]
    if not logger:
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    if (cfg.get("trainer") or {}).get("enable_progress_bar", True) is False:
        bars = [c for c in callbacks if isinstance(c, ProgressBar)]
        callbacks = [c for c in callbacks if not isinstance(c, ProgressBar)]
        if bars:
            callbacks.append(StepLogLines())
    return callbacks


def quiet_lightning() -> None:
    """Silence two Lightning messages that say nothing about an md3d run: the warning that modules are in
    eval mode at the start of training (md3d keeps its frozen VAE / text and image encoders in eval mode on
    purpose) and the "Tip: ... install litlogger / litmodels" advertisements (rank_zero_info lines)."""
    import logging
    import warnings

    warnings.filterwarnings("ignore", message=r"Found \d+ module\(s\) in eval mode")

    class _NoTips(logging.Filter):
        def filter(self, record: logging.LogRecord) -> bool:
            return not str(record.getMessage()).lstrip().startswith("\N{ELECTRIC LIGHT BULB} Tip:")

    logger = logging.getLogger("lightning.pytorch.utilities.rank_zero")
    if not any(type(f).__name__ == "_NoTips" for f in logger.filters):  # once per process (multirun jobs)
        logger.addFilter(_NoTips())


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


def check_strategy_installed(cfg: Any) -> None:
    """trainer=deepspeed needs the optional DeepSpeed package: say how to install it, before any work."""
    import importlib.util

    target = str(((cfg.get("trainer") or {}).get("strategy") or {}).get("_target_", ""))
    if "DeepSpeed" in target and importlib.util.find_spec("deepspeed") is None:
        raise InputError("trainer=deepspeed needs DeepSpeed, which is not installed: pip install -e .[deepspeed]")


def claim_run_dir(run_dir: Path, ckpt_path: Any) -> None:
    """The run folder's checks and marker, in the launching process only (`is_launching_process`): a run
    stopped before its first checkpoint is simply rerun, an earlier run with checkpoints or an export is
    refused unless resumed (`ckpt_path=`); the marker says the folder is md3d's."""
    from md3d.models.checkpointing import TRAIN_KIND, resumable_checkpoint
    from md3d.utils.atomic import prepare_out_dir, read_marker, write_marker

    prepare_out_dir(run_dir, TRAIN_KIND, resume=True, what="run folder (hydra.run.dir)",
                    foreign=(".hydra", "train.log"))
    earlier = resumable_checkpoint(run_dir)
    if ckpt_path is None and read_marker(run_dir) is not None and (earlier or (run_dir / "export").exists()):
        advice = f"resume it with ckpt_path={earlier} or" if earlier else "it finished (export/):"
        raise InputError(f"run folder (hydra.run.dir): {run_dir} holds an earlier training run; {advice} "
                         "choose a new hydra.run.dir")
    run_dir.mkdir(parents=True, exist_ok=True)
    if read_marker(run_dir) is None:
        write_marker(run_dir, TRAIN_KIND)


def run_training(cfg: Any) -> dict[str, Any]:
    """`fit_and_export` holding the run folder's lock (md3d.utils.lock), taken by the launching process
    only (its DDP workers run inside it): a second train.py into the same run folder is refused."""
    import contextlib

    from md3d.utils.launch import is_launching_process
    from md3d.utils.lock import output_lock

    lock = (output_lock(cfg.run_dir, "run folder (hydra.run.dir)") if is_launching_process()
            else contextlib.nullcontext())
    with lock:
        return fit_and_export(cfg)


def fit_and_export(cfg: Any) -> dict[str, Any]:
    """Fit the backbone on the DataModule of `cfg.data`, then export it (rank 0); returns the output paths."""
    import lightning as L
    from hydra.utils import instantiate

    from md3d.models import load_backbone
    from md3d.models.checkpointing import check_checkpoint, checkpoint_plugins, write_skip_report
    from md3d.utils.cli import instantiate_checked
    from md3d.utils.launch import is_launching_process

    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path and ckpt_path != "last":
        if not Path(ckpt_path).is_dir():  # DeepSpeed's checkpoint is a folder, which it checks itself
            check_checkpoint(ckpt_path)
    run_dir = Path(cfg.run_dir)
    if is_launching_process():  # the ranks a launcher starts join the folder the launching process claimed
        claim_run_dir(run_dir, ckpt_path)
    quiet_lightning()
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    check_data_matches_backbone(cfg)
    check_strategy_installed(cfg)
    datamodule = instantiate_checked(cfg.data, "data")  # bad data settings fail before the model is built
    module = load_backbone(cfg.backbone, ckpt_dir=cfg.get("init_from"), for_training=True)
    logger = build_logger(cfg, run_dir)
    plugins = checkpoint_plugins(cfg.trainer)
    trainer = instantiate(cfg.trainer, default_root_dir=str(run_dir), logger=logger,
                          callbacks=build_callbacks(cfg, logger), **({"plugins": plugins} if plugins else {}))
    try:
        try:
            trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
        except SystemExit:  # Lightning ends a Ctrl-C with sys.exit(1): report it as the interruption it is
            if trainer.interrupted:
                raise KeyboardInterrupt from None
            raise
        export_dir = export_trained(module, trainer, run_dir / "export") if cfg.get("export", True) else None
    finally:
        finish_loggers(logger)
        if trainer.is_global_zero and hasattr(datamodule, "skipped"):
            write_skip_report(run_dir, datamodule.skipped)
    ckpt_cb = getattr(trainer, "checkpoint_callback", None)
    last = Path(ckpt_cb.last_model_path) if ckpt_cb is not None and ckpt_cb.last_model_path else None
    return {"run_dir": run_dir, "export": export_dir, "last_ckpt": last, "is_global_zero": trainer.is_global_zero}


def export_trained(module: Any, trainer: Any, directory: Path) -> Path | None:
    """Export the trained module (rank 0 writes; None on other ranks). Called on EVERY rank: under FSDP
    the full state is gathered collectively (offloaded to the CPU, on rank 0 only) and loaded into a fresh,
    unwrapped copy of the module that rank 0 exports; under DeepSpeed ZeRO-3 the partitioned parameters are
    gathered around rank 0's export (a CUDA-only path, not exercised by the CPU tests); otherwise (DDP,
    ZeRO-2, one device) rank 0 exports the module itself."""
    from lightning.pytorch.strategies import FSDPStrategy

    strategy = trainer.strategy
    if getattr(strategy, "zero_stage_3", False):  # DeepSpeed ZeRO-3: gather the partitioned weights (collective)
        import deepspeed

        with deepspeed.zero.GatheredParameters(list(module.parameters()), modifier_rank=None):
            out = module.export(directory) if trainer.is_global_zero else None
        strategy.barrier("md3d-export")
        return out
    if not isinstance(strategy, FSDPStrategy):
        return module.export(directory) if trainer.is_global_zero else None
    from torch.distributed.fsdp import FullStateDictConfig, StateDictType
    from torch.distributed.fsdp import FullyShardedDataParallel as FSDP

    with FSDP.state_dict_type(strategy.model, StateDictType.FULL_STATE_DICT,
                              FullStateDictConfig(offload_to_cpu=strategy.root_device.type != "cpu",
                                                  rank0_only=True)):
        state = strategy.model.state_dict()
    out = None
    if trainer.is_global_zero:
        fresh = type(module)(module.cfg)
        keep = set(fresh._trainable_named())
        trained = {k: v for k, v in state.items() if k in keep}
        missing = keep - set(trained)
        if missing:
            raise RuntimeError(f"FSDP export: gathered state lacks {len(missing)} trained weights, e.g. "
                               f"{sorted(missing)[0]}")
        fresh.load_state_dict(trained, strict=False)
        fresh.train_fps = list(module.train_fps)
        fresh.train_sources = set(module.train_sources)
        out = fresh.export(directory, global_step=int(trainer.global_step))
    strategy.barrier("md3d-export")
    return out


BLOCK_CLASSES = (
    "diffusers.models.transformers.cogvideox_transformer_3d:CogVideoXBlock",
    "diffusers.models.attention:BasicTransformerBlock",
    "diffusers.models.attention:TemporalBasicTransformerBlock",
    "diffusers.models.resnet:SpatioTemporalResBlock",
)


def _block_types() -> tuple[type, ...]:
    from md3d.models.components import resolve_class

    return tuple(resolve_class(spec) for spec in BLOCK_CLASSES)


def _is_wrap_unit(module: Any, blocks: tuple[type, ...]) -> bool:
    """Blocks are FSDP units; so is every LoRA A / B layer (fp32, trainable), so that a block's own flat
    parameter holds only its frozen base weights (one dtype: the frozen_dtype) in LoRA mode."""
    import torch

    if isinstance(module, blocks):
        return True
    return isinstance(module, torch.nn.Linear) and getattr(module, "_md3d_lora", False)


def block_wrap_policy() -> Any:
    """FSDP auto-wrap policy: the transformer / UNet blocks of both backbones and the LoRA layers."""
    import functools

    from torch.distributed.fsdp.wrap import lambda_auto_wrap_policy

    blocks = _block_types()
    return functools.partial(lambda_auto_wrap_policy, lambda_fn=lambda m: _is_wrap_unit(m, blocks))


def fsdp_strategy(**kwargs: Any) -> Any:
    """Lightning's FSDPStrategy that leaves the frozen components (VAE, text / image encoders) out of
    the sharding (`ignored_states`): they are never trained and may be in another dtype (frozen_dtype)
    than the denoiser, which FSDP's flat parameters do not allow. They are moved to the device as is.
    On CPU (gloo, e.g. the tests) FSDP is given `device_id=cpu`, which Lightning leaves unset."""
    import contextlib
    import dataclasses

    import torch
    from lightning.pytorch.strategies import FSDPStrategy

    class MD3DFSDPStrategy(FSDPStrategy):
        """FSDP over the denoiser only (see `fsdp_strategy`)."""

        def _setup_model(self, model: Any) -> Any:
            frozen = list(model.frozen_modules()) if hasattr(model, "frozen_modules") else []
            if frozen:
                self.kwargs["ignored_states"] = frozen
            if self.root_device.type == "cpu":
                from torch.distributed.fsdp import FullyShardedDataParallel

                wrapped = FullyShardedDataParallel(
                    module=model, cpu_offload=self.cpu_offload, mixed_precision=self.mixed_precision_config,
                    sharding_strategy=self.sharding_strategy, device_id=torch.device("cpu"), **self.kwargs)
            else:
                wrapped = super()._setup_model(model)
            for m in frozen:
                m.to(self.root_device)
            return wrapped

        @property
        def mixed_precision_config(self) -> Any:
            """Lightning's, except that the batch reaches the module in its own dtypes: FSDP casts the root
            module's floating inputs to the compute dtype by default, which would round the cameras and the
            3D tracks of the trajectory condition to bfloat16 (the model casts what the denoiser takes;
            autocast matches the dtypes inside it)."""
            config = super().mixed_precision_config
            if config is not None:
                config = dataclasses.replace(config, cast_root_forward_inputs=False)
            return config

        def _autocast(self) -> Any:
            """Autocast on a CPU as Lightning's FSDP precision does on CUDA (its autocast is CUDA-only), so
            the layers of the units FSDP holds in the compute dtype take the fp32 inputs the same way."""
            precision = str(getattr(self.precision_plugin, "precision", ""))
            if self.root_device.type != "cpu" or "mixed" not in precision:
                return contextlib.nullcontext()
            return torch.autocast("cpu", dtype=torch.bfloat16 if precision.startswith("bf16") else torch.float16)

        def training_step(self, *args: Any, **kwargs: Any) -> Any:
            with self._autocast():
                return super().training_step(*args, **kwargs)

        def validation_step(self, *args: Any, **kwargs: Any) -> Any:
            with self._autocast():
                return super().validation_step(*args, **kwargs)

        def lightning_module_state_dict(self) -> dict[str, Any]:
            """The full state dict on rank 0; offloading to the CPU only from an accelerator (FSDP's
            offload of tensors already on the CPU frees memory the state dict still points to)."""
            if self._state_dict_type != "full" or self.root_device.type != "cpu":
                return super().lightning_module_state_dict()
            from torch.distributed.fsdp import FullStateDictConfig, StateDictType
            from torch.distributed.fsdp import FullyShardedDataParallel as FSDP

            with FSDP.state_dict_type(self.model, StateDictType.FULL_STATE_DICT,
                                      FullStateDictConfig(offload_to_cpu=False, rank0_only=True)):
                return self.model.state_dict()

    return MD3DFSDPStrategy(**kwargs)
