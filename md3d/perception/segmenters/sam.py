"""Segment Anything through transformers (SamModel + SamProcessor) from a local directory: click -> mask."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from md3d.errors import PerceptionError
from md3d.perception.weights import checkpoint_dir, from_pretrained, torch_device

HOW = "save a SAM model and processor there with save_pretrained, e.g. facebook/sam-vit-base"


class SamSegmenter:
    """`segmenter=sam`: SAM's mask for a positive point click (and optional box); best of three by IoU score."""

    def __init__(self, model_dir: str | os.PathLike | None, device: str = "cpu", multimask: bool = True) -> None:
        self.model_dir = model_dir
        self.device = device
        self.multimask = bool(multimask)
        self._loaded: tuple[Any, Any] | None = None

    def load(self) -> tuple[Any, Any]:
        """(processor, model), loaded on first use."""
        if self._loaded is None:
            from transformers import SamModel, SamProcessor

            path = checkpoint_dir(self.model_dir, "segmenter=sam", HOW)
            processor = from_pretrained(SamProcessor, path, "segmenter=sam")
            model = from_pretrained(SamModel, path, "segmenter=sam")
            self._loaded = (processor, model.to(torch_device(self.device)).eval())
        return self._loaded

    def __call__(
        self,
        image: np.ndarray,
        click: tuple[float, float],
        *,
        box: tuple[float, float, float, float] | None = None,
        **_: Any,
    ) -> np.ndarray:
        """Mask (H, W) bool of the object under `click`; PerceptionError if SAM returns an empty mask."""
        import torch

        processor, model = self.load()
        kwargs: dict[str, Any] = {"input_points": [[[float(click[0]), float(click[1])]]]}
        if box is not None:
            kwargs["input_boxes"] = [[[float(b) for b in box]]]
        inputs = processor(images=image, return_tensors="pt", **kwargs).to(next(model.parameters()).device)
        with torch.inference_mode():
            out = model(**inputs, multimask_output=self.multimask)
        masks = processor.image_processor.post_process_masks(
            out.pred_masks.cpu(), inputs["original_sizes"].cpu(), inputs["reshaped_input_sizes"].cpu()
        )[0][0]  # (num_masks, H, W) for the first image and prompt
        best = int(torch.argmax(out.iou_scores[0, 0]).item()) if masks.shape[0] > 1 else 0
        mask = masks[best].numpy().astype(bool)
        if not mask.any():
            raise PerceptionError(f"segmenter=sam: empty mask at click ({click[0]:g}, {click[1]:g})")
        return mask
