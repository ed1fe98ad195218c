"""The video generator of a sampling run: the backbone loaded once, on the chosen device and dtype."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from md3d.errors import CheckpointError, InputError
from md3d.pipeline.device import resolve_device, resolve_dtype

if TYPE_CHECKING:
    from md3d.models.base import VideoBackboneModule
    from md3d.pipeline.config import SampleConfig
    from md3d.pipeline.timing import StageTimer


@dataclass(frozen=True)
class ExportSampling:
    """What an export says sampling needs: its backbone, clip length, frame size and frame rate."""

    backbone: str
    num_frames: int
    height: int
    width: int
    fps: float


SAMPLING_BLOCK_KEYS = ("backbone", "num_frames", "height", "width", "fps")  # md3d.json's `sampling` block


def _sampling_block(block: Any, where: str) -> dict[str, Any]:
    """md3d.json's `sampling` block, typed (md3d.utils.trust): only its documented keys, plain values."""
    from md3d.utils.trust import Field, choice, integer, number, parse_fields

    fields = (Field("backbone", choice(("svd", "cogvideox"))), Field("num_frames", integer(2)),
              Field("height", integer(1)), Field("width", integer(1)), Field("fps", number(positive=True)))
    if not isinstance(block, dict):
        raise CheckpointError(f"{where}: expected a mapping, got {type(block).__name__}")
    try:
        return parse_fields(block, fields, where, CheckpointError)
    except InputError as exc:
        raise CheckpointError(str(exc)) from None


def export_sampling(ckpt: str | Path) -> ExportSampling:
    """The sampling settings of a train.py export: md3d.json's `sampling` block when present, else its
    `backbone` and `config` (`num_frames`, `height`, `width`, `sampling.fps` or `fps_default`)."""
    from md3d.models.loading import read_export_meta

    meta = read_export_meta(ckpt)
    config = meta.get("config") or {}
    block = _sampling_block(meta.get("sampling") or {}, f"{ckpt}/md3d.json: sampling")
    fps = block.get("fps") or (config.get("sampling") or {}).get("fps") or config.get("fps_default") or 8
    try:
        return ExportSampling(
            backbone=str(block.get("backbone") or meta.get("backbone") or config["name"]),
            num_frames=int(block.get("num_frames") or config["num_frames"]),
            height=int(block.get("height") or config["height"]),
            width=int(block.get("width") or config["width"]),
            fps=float(fps),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{ckpt}/md3d.json: no sampling settings ({exc}); re-export it with train.py") from exc


def demo_checkpoint(cfg: SampleConfig) -> Path | None:
    """The trained demo model (`demo_ckpt`, relative to the current folder like every path) when this run
    is the built-in demo (no image, no batch, no ckpt) and that export exists; else None."""
    demo = cfg.run.demo_ckpt
    if cfg.run.ckpt or cfg.perception.image is not None or cfg.batch.batch or not demo:
        return None
    path = Path(str(demo))
    return path if (path / "md3d.json").is_file() else None


def checkpoint(cfg: SampleConfig) -> str | None:
    """The weights folder of this run: `ckpt`, else the demo model for the built-in demo, else None."""
    if cfg.run.ckpt:
        return str(cfg.run.ckpt)
    demo = demo_checkpoint(cfg)
    return None if demo is None else str(demo)


def backbone_overridden() -> bool:
    """True when the command line of this sample.py run names a `backbone` key (group or value)."""
    try:
        from hydra.core.hydra_config import HydraConfig

        task = HydraConfig.get().overrides.task
    except (ImportError, ValueError):  # composed without Hydra's runtime (tests, the app): nothing named
        return False
    return any(str(o).lstrip("+~").split("=", 1)[0].split(".", 1)[0] == "backbone" for o in task)


def backbone_for(cfg: SampleConfig) -> dict[str, Any]:
    """The backbone config to load. With an export (`ckpt`, or the demo model) it is the export's own: just
    its name, so md3d.json's settings are used and nothing is repeated, unless the command line names
    `backbone` keys (e.g. backbone.sampling.num_inference_steps=50): then they apply, and a backbone other
    than the export's is refused by the loader."""
    ckpt = checkpoint(cfg)
    if ckpt is None:
        return cfg.backbone_dict
    if demo_checkpoint(cfg) is None and backbone_overridden():
        return cfg.backbone_dict
    return {"name": export_sampling(ckpt).backbone}


def load_generator(cfg: SampleConfig) -> VideoBackboneModule:
    """Load the backbone (weights from `ckpt` when given), move it to `device` / `dtype`, and optionally
    offload its parts to the CPU between uses (`cpu_offload`, CUDA only).

    An export (or the built-in demo's trained model) brings its own backbone and settings."""
    from md3d.models import load_backbone

    LazyGenerator(cfg).check()
    ckpt = checkpoint(cfg)
    device = resolve_device(cfg.run.device)
    dtype = resolve_dtype(cfg.run.dtype, device)
    module = load_backbone(backbone_for(cfg), ckpt)
    module.eval()
    if cfg.run.cpu_offload and device.startswith("cuda"):
        module.to(dtype=dtype)
        _offload(module, device)
    else:
        module.to(device=device, dtype=dtype)
    return module


def _offload(module: VideoBackboneModule, device: str) -> None:
    """Model CPU offload, as diffusers' enable_model_cpu_offload: every component stays on the CPU and is
    moved to `device` when it runs (accelerate hooks; diffusers VAEs trigger them from encode/decode too),
    pushing the previously used one back. Inputs are created on `device` (the module's device)."""
    import torch

    if hasattr(module, "enable_cpu_offload"):
        module.enable_cpu_offload(device)
        return
    from accelerate import cpu_offload_with_hook

    module.to("cpu")
    hook = None
    for child in module.children():
        if any(True for _ in child.parameters()):
            _, hook = cpu_offload_with_hook(child, device, prev_module_hook=hook)
    module._device = torch.device(device)  # LightningModule.device: where generate() builds its tensors


class LazyGenerator:
    """Loads the backbone on first use (after perception and planning succeeded) and keeps it for later jobs."""

    def __init__(self, cfg: SampleConfig, module: VideoBackboneModule | None = None) -> None:
        self.cfg = cfg
        self.module = module
        self.loads = 0  # how many times a backbone was loaded (the app reuses one across runs)

    def get(self, timer: StageTimer | None = None) -> VideoBackboneModule:
        """The loaded module; the first call loads it (timed as stage 'loading' on `timer`)."""
        if self.module is None:
            if timer is None:
                self.module = load_generator(self.cfg)
            else:
                with timer.stage("loading"):
                    self.module = load_generator(self.cfg)
            self.loads += 1
        return self.module

    def check(self) -> None:
        """Fail fast on a checkpoint directory that does not exist (before any other work)."""
        ckpt = self.cfg.run.ckpt
        if self.module is None and ckpt is not None and not Path(str(ckpt)).is_dir():
            raise CheckpointError(f"ckpt: no such directory {ckpt} (give the folder train.py exported)")
