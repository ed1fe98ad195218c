"""A finished job folder as an episode of the curated-data schema (so synthesised videos can feed training)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import DataError

SOURCE = "md3d_sample"
_OBJECT_RE = re.compile(
    r"^(?:please\s+)?(?:put|place|move|pick up|pick|push|drag|set|bring|take|transfer|stack)\s+(?:the\s+|a\s+|an\s+)?"
    r"(.+?)\s+(?:in|on|into|onto|to|inside|at|next to|near|under|from|towards?|and|then)\b",
    re.IGNORECASE,
)


def object_name(prompt: str) -> str:
    """The manipulated object's name from an instruction ("put the red cube on the plate" -> "red cube")."""
    m = _OBJECT_RE.match(prompt.strip())
    return m.group(1).strip() if m else "object"


def episode_meta(prompt: str, fps: float, grasp_frame: int, release_frame: int, object_radius: float,
                 gripper_radius: float, image_size: tuple[int, int], estimators: dict[str, str],
                 **extra: Any) -> dict[str, Any]:
    """meta.json of a generated episode (md3d.data.episodes.schema.REQUIRED_META plus extras)."""
    return {
        "instruction": prompt,
        "object_name": object_name(prompt),
        "fps": float(fps),
        "source": SOURCE,
        "grasp_frame": int(grasp_frame),
        "release_frame": int(release_frame),
        "object_radius": float(object_radius),
        "gripper_radius": float(gripper_radius),
        "image_size": [int(image_size[0]), int(image_size[1])],
        "estimators": estimators,
        **extra,
    }


def episode_from_folder(folder: str | Path, key: str | None = None) -> Any:
    """Read a finished job folder (video.mp4, plan.npz, mask.png, meta.json) into an md3d Episode."""
    from md3d.data.episodes.schema import Episode, make_key
    from md3d.io import read_image, read_video
    from md3d.pipeline.folders import first_frame_mask

    folder = Path(folder)
    try:
        frames = read_video(folder / "video.mp4")
        with np.load(folder / "plan.npz", allow_pickle=False) as z:
            gripper, obj, closed, K = z["gripper_xyz"], z["object_xyz"], z["gripper_closed"], z["K_video"]
            window = tuple(z["frame_window"]) if "frame_window" in z.files else None
        mask = read_image(folder / "mask.png")[..., 0] > 127
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"{folder}: not a finished sample folder ({exc})") from exc
    return Episode(key=key or make_key(SOURCE, folder.name), frames=frames, gripper=gripper, object=obj,
                   closed=closed, mask=first_frame_mask(mask, frames.shape, window), K=K, meta=meta)
