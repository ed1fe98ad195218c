"""Stage 4a: ground the object name to a box near the gripper's grasp position (Qwen-VL, or a hint box)."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Protocol

import numpy as np

from md3d.errors import CheckpointError

Box = tuple[float, float, float, float]


class Grounder(Protocol):
    """Finds the named object's box in an image, near a hint pixel; None when it finds nothing."""

    name: str

    def __call__(self, image: np.ndarray, object_name: str, hint_uv: np.ndarray) -> Box | None:
        """Box (x0, y0, x1, y1) in pixels of the object, or None."""
        ...


class HintBoxGrounder:
    """A square box of `size` x min(H, W) centred on the hint (the gripper at the grasp): no model."""

    name = "hint"

    def __init__(self, size: float = 0.25) -> None:
        self.size = float(size)

    def __call__(self, image: np.ndarray, object_name: str, hint_uv: np.ndarray) -> Box | None:
        """The hint box, clipped to the image; None if the hint is outside the image."""
        h, w = image.shape[:2]
        u, v = (float(x) for x in hint_uv)
        if not (0 <= u < w and 0 <= v < h):
            return None
        r = self.size * min(h, w) / 2.0
        return (max(0.0, u - r), max(0.0, v - r), min(w - 1.0, u + r), min(h - 1.0, v + r))


def grounding_prompt(object_name: str) -> str:
    """The instruction given to Qwen-VL: one JSON box per instance of the object."""
    return (f"Locate every {object_name} in the image and output their bounding boxes in JSON as "
            f'[{{"bbox_2d": [x1, y1, x2, y2], "label": "{object_name}"}}].')


_NUM = r"-?\d+(?:\.\d+)?"
_BOX_RE = re.compile(rf"\[\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*,\s*({_NUM})\s*\]")
_QWEN2_BOX_RE = re.compile(rf"\(\s*({_NUM})\s*,\s*({_NUM})\s*\)\s*,?\s*\(\s*({_NUM})\s*,\s*({_NUM})\s*\)")


def parse_boxes(text: str, image_size: tuple[int, int], coords: str = "absolute",
                model_size: tuple[int, int] | None = None) -> list[Box]:
    """Boxes in a Qwen-VL answer: JSON `bbox_2d` lists, bare [x1, y1, x2, y2], or Qwen2's `(x1,y1),(x2,y2)`.

    `coords` is "absolute" (Qwen2.5-VL: pixels of the model's resized input, of size `model_size` (H, W),
    default the image's) or "relative1000" (Qwen2-VL: 0-1000). Boxes are returned in pixels of an image of
    `image_size` (H, W), corners ordered, clipped.
    """
    h, w = image_size
    mh, mw = model_size or image_size
    found: list[tuple[float, ...]] = []
    try:
        data = json.loads(re.sub(r"^```(?:json)?|```$", "", text.strip(), flags=re.M).strip())
        items = data if isinstance(data, list) else [data]
        for it in items:
            if isinstance(it, dict) and isinstance(it.get("bbox_2d"), list) and len(it["bbox_2d"]) == 4:
                found.append(tuple(float(x) for x in it["bbox_2d"]))
    except (json.JSONDecodeError, TypeError, ValueError):
        pass
    if not found:
        found = [tuple(float(x) for x in m) for m in _BOX_RE.findall(text)]
        found += [tuple(float(x) for x in m) for m in _QWEN2_BOX_RE.findall(text)]
    boxes = []
    for x0, y0, x1, y1 in found:
        if coords == "relative1000":
            x0, x1, y0, y1 = x0 * w / 1000, x1 * w / 1000, y0 * h / 1000, y1 * h / 1000
        elif coords == "absolute":
            x0, x1, y0, y1 = x0 * w / mw, x1 * w / mw, y0 * h / mh, y1 * h / mh
        else:
            raise ValueError(f"grounding: coords must be 'absolute' or 'relative1000', got {coords!r}")
        x0, x1 = sorted((min(max(x0, 0.0), w - 1.0), min(max(x1, 0.0), w - 1.0)))
        y0, y1 = sorted((min(max(y0, 0.0), h - 1.0), min(max(y1, 0.0), h - 1.0)))
        if x1 > x0 and y1 > y0:
            boxes.append((x0, y0, x1, y1))
    return boxes


def choose_box(boxes: list[Box], hint_uv: np.ndarray, max_distance: float) -> Box | None:
    """The box containing the hint (smallest such), else the one whose centre is nearest within `max_distance`."""
    u, v = (float(x) for x in hint_uv)
    inside = [b for b in boxes if b[0] <= u <= b[2] and b[1] <= v <= b[3]]
    if inside:
        return min(inside, key=lambda b: (b[2] - b[0]) * (b[3] - b[1]))
    if not boxes:
        return None
    dist = [np.hypot((b[0] + b[2]) / 2 - u, (b[1] + b[3]) / 2 - v) for b in boxes]
    i = int(np.argmin(dist))
    return boxes[i] if dist[i] <= max_distance else None


class QwenGrounder:
    """Qwen-VL (Qwen2-VL / Qwen2.5-VL through transformers) from a local directory, prompted for boxes.

    `coords="auto"` reads the model type: Qwen2-VL answers in 0-1000 coordinates, later versions in pixels
    of their resized input.
    """

    name = "qwen"

    def __init__(self, model_dir: str | os.PathLike, device: str = "cpu", max_new_tokens: int = 128,
                 coords: str = "auto", max_distance: float = 0.15, dtype: str = "float32") -> None:
        self.model_dir = Path(model_dir)
        self.device = device
        self.max_new_tokens = int(max_new_tokens)
        self.coords = coords
        self.max_distance = float(max_distance)
        self.dtype = dtype
        self._model = None
        self._tokenizer = None
        self._processor = None

    def load(self) -> None:
        """Load model, tokenizer and image processor once; CheckpointError if the directory is unusable.

        The tokenizer and image processor are loaded on their own rather than through Qwen's processor,
        whose video half needs torchvision; the image tokens are expanded here exactly as it does.
        """
        if self._model is not None:
            return
        if not (self.model_dir / "config.json").is_file():
            raise CheckpointError(f"grounding=qwen: no model in {self.model_dir} (need config.json and weights)")
        import torch
        from transformers import AutoImageProcessor, AutoModelForImageTextToText, AutoTokenizer

        try:
            self._tokenizer = AutoTokenizer.from_pretrained(self.model_dir)
            self._processor = AutoImageProcessor.from_pretrained(self.model_dir)
            self._model = AutoModelForImageTextToText.from_pretrained(
                self.model_dir, dtype=getattr(torch, self.dtype)).to(self.device).eval()
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"grounding=qwen: cannot load {self.model_dir} ({exc})") from exc

    def generate(self, image: np.ndarray, object_name: str) -> tuple[str, tuple[int, int]]:
        """Qwen-VL's raw answer to the grounding prompt, and the (H, W) the model saw the image at."""
        import torch
        from PIL import Image

        self.load()
        tok, cfg = self._tokenizer, self._model.config
        vision = self._processor(images=[Image.fromarray(image)], return_tensors="pt")
        grid = vision["image_grid_thw"]
        merge = int(getattr(self._processor, "merge_size", 2))
        n_image_tokens = int(grid.prod()) // (merge * merge)
        messages = [{"role": "user", "content": [{"type": "image"},
                                                 {"type": "text", "text": grounding_prompt(object_name)}]}]
        text = tok.apply_chat_template(messages, add_generation_prompt=True, tokenize=False)
        pad = tok.convert_ids_to_tokens(cfg.image_token_id)
        text = text.replace(pad, pad * n_image_tokens, 1)
        ids = tok(text, return_tensors="pt")
        inputs = {**ids, "pixel_values": vision["pixel_values"], "image_grid_thw": grid}
        inputs = {k: v.to(self.device) for k, v in inputs.items()}
        with torch.no_grad():
            out = self._model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False,
                                       pad_token_id=tok.pad_token_id)
        answer = tok.decode(out[0, ids["input_ids"].shape[1]:], skip_special_tokens=True)
        patch = int(getattr(self._processor, "patch_size", 14))
        _, gh, gw = (int(x) for x in grid[0])
        return answer, (gh * patch, gw * patch)

    def __call__(self, image: np.ndarray, object_name: str, hint_uv: np.ndarray) -> Box | None:
        """The grounded box nearest the hint, or None."""
        h, w = image.shape[:2]
        answer, model_size = self.generate(image, object_name)
        coords = self.coords
        if coords == "auto":
            coords = "relative1000" if self._model.config.model_type == "qwen2_vl" else "absolute"
        boxes = parse_boxes(answer, (h, w), coords, model_size)
        return choose_box(boxes, hint_uv, self.max_distance * max(h, w))
