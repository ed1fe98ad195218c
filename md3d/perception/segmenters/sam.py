"""Segment Anything through transformers (SamModel + SamProcessor) from a local directory: click -> mask."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError, PerceptionError
from md3d.perception.weights import checkpoint_dir, from_pretrained, torch_device
from md3d.utils.typed import preset_settings

HOW = "save a SAM model and processor there with save_pretrained, e.g. facebook/sam-vit-base"


@dataclass(frozen=True)
class SamSettings:
    """Every setting of `segmenter=sam` (conf/segmenter/sam.yaml, where each is documented and valued)."""

    model_dir: str | os.PathLike | None  # a local SAM / SAM 2 folder (save_pretrained layout); `???` until given
    device: str
    multimask: bool  # best of SAM's three masks by predicted IoU

    def __post_init__(self) -> None:
        if self.model_dir is not None:
            object.__setattr__(self, "model_dir", str(self.model_dir))
        if not isinstance(self.device, str):
            raise InputError(f"segmenter.device: expected a device name (cpu, cuda, cuda:N), got {self.device!r}")
        if not isinstance(self.multimask, bool):
            raise InputError(f"segmenter.multimask: expected true or false, got {self.multimask!r}")


class SamSegmenter:
    """`segmenter=sam`: SAM's mask for the click and the prompts (`points`: positive / negative, and an
    optional box), as SAM's point_coords / point_labels / box; best of three by predicted IoU.

    The folder's config picks the classes: SamModel + SamProcessor, or Sam2Model + Sam2Processor for a
    SAM 2 checkpoint (model_type "sam2")."""

    def __init__(self, settings: SamSettings | None = None, **changes: Any) -> None:
        """`settings` (default: conf/segmenter/sam.yaml's) with `changes` laid over them (`model_dir=DIR`);
        Hydra's `_target_` instantiation passes every key of the YAML as a change."""
        self.settings: SamSettings = preset_settings(SamSettings, "segmenter", "sam", settings, changes)
        self._loaded: tuple[Any, Any] | None = None

    def load(self) -> tuple[Any, Any]:
        """(processor, model), loaded on first use."""
        if self._loaded is None:
            path = checkpoint_dir(self.settings.model_dir, "segmenter=sam", HOW)
            processor_cls, model_cls = sam_classes(path)
            processor = from_pretrained(processor_cls, path, "segmenter=sam")
            model = from_pretrained(model_cls, path, "segmenter=sam")
            self._loaded = (processor, model.to(torch_device(self.settings.device)).eval())
        return self._loaded

    def __call__(
        self,
        image: np.ndarray,
        click: tuple[float, float],
        *,
        box: tuple[float, float, float, float] | None = None,
        points: Sequence[tuple[float, float, int]] | None = None,
        **_: Any,
    ) -> np.ndarray:
        """Mask (H, W) bool of the object under `click`; PerceptionError if SAM returns an empty mask."""
        import torch

        processor, model = self.load()
        kwargs = sam_prompts(click, points, box)
        inputs = processor(images=image, return_tensors="pt", **kwargs).to(next(model.parameters()).device)
        with torch.inference_mode():
            out = model(**{k: v for k, v in inputs.items() if k not in ("original_sizes", "reshaped_input_sizes")},
                        multimask_output=self.settings.multimask)
        sizes = [inputs["original_sizes"].cpu()]
        if "reshaped_input_sizes" in inputs:  # SAM; SAM 2's processor resizes without padding
            sizes.append(inputs["reshaped_input_sizes"].cpu())
        post = getattr(processor, "post_process_masks", None) or processor.image_processor.post_process_masks
        masks = post(out.pred_masks.cpu(), *sizes)[0][0]  # (num_masks, H, W) for the first image and prompt
        best = int(torch.argmax(out.iou_scores[0, 0]).item()) if masks.shape[0] > 1 else 0
        mask = masks[best].numpy().astype(bool)
        if not mask.any():
            raise PerceptionError(f"segmenter=sam: empty mask at click ({click[0]:g}, {click[1]:g})")
        return mask


def sam_prompts(click: tuple[float, float], points: Sequence[tuple[float, float, int]] | None,
                box: tuple[float, float, float, float] | None) -> dict[str, Any]:
    """The processor's prompt arguments: one prompt of every point (the click first, positive) with its
    label (1 on the object, 0 not on it), and the box, for one image."""
    coords = [[float(click[0]), float(click[1])]] + [[float(u), float(v)] for u, v, _ in points or ()]
    labels = [1] + [int(p) for _, _, p in points or ()]
    kwargs: dict[str, Any] = {"input_points": [[coords]], "input_labels": [[labels]]}
    if box is not None:
        kwargs["input_boxes"] = [[[float(b) for b in box]]]
    return kwargs


def sam_classes(path: Path) -> tuple[Any, Any]:
    """(processor class, model class) for the checkpoint in `path`: SAM 2's for model_type "sam2"."""
    try:
        model_type = json.loads((path / "config.json").read_text()).get("model_type", "sam")
    except (OSError, ValueError):
        model_type = "sam"  # from_pretrained reports the missing or broken config
    if str(model_type).startswith("sam2"):
        from transformers import Sam2Model, Sam2Processor

        return Sam2Processor, Sam2Model
    from transformers import SamModel, SamProcessor

    return SamProcessor, SamModel
