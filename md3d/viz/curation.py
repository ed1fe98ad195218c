"""Contact sheets of curated episodes: the 3D labels projected over the frames, to check a curation by eye.

`python -m md3d.viz.curation shards=DIR out=DIR/preview count=8` writes one PNG per episode of the shards in DIR:
frames across the clip with the gripper (disc when closed, ring when open) and object tracks, the first frame
with the object mask, and a caption (key, instruction, grasp/release, alignment RMSE).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from md3d.data.episodes.schema import Episode

GRIPPER_COLOR = (60, 220, 60)
OBJECT_COLOR = (255, 140, 0)


def label_sheet(ep: Episode, panels: int = 6, scale: int = 3) -> np.ndarray:
    """One uint8 image: the masked first frame, then `panels` frames with the projected label tracks."""
    from PIL import Image, ImageDraw

    from md3d.geometry import project
    from md3d.viz.overlay import draw_tracks, overlay_masks

    uv_g, _ = project(ep.gripper, ep.K)
    uv_o, _ = project(ep.object, ep.K)
    video = draw_tracks(ep.frames, [uv_o, uv_g], [OBJECT_COLOR, GRIPPER_COLOR], filled=[True, ep.closed])
    picks = np.unique(np.linspace(0, ep.num_frames - 1, panels).round().astype(int))
    tiles = [overlay_masks(ep.frames[0], ep.mask[None])[0], *video[picks]]
    strip = np.concatenate(tiles, axis=1).repeat(scale, 0).repeat(scale, 1)
    meta = ep.meta
    rmse = meta.get("alignment_rmse")
    caption = (f"{ep.key}  '{meta.get('instruction', '')}'  object={meta.get('object_name')}  "
               f"grasp={meta.get('grasp_frame')} release={meta.get('release_frame')}  frames={picks.tolist()}"
               + ("" if rmse is None else f"  rmse={rmse:.4f}"))
    canvas = Image.new("RGB", (strip.shape[1], strip.shape[0] + 16), (255, 255, 255))
    canvas.paste(Image.fromarray(strip), (0, 16))
    ImageDraw.Draw(canvas).text((4, 2), caption, fill=(0, 0, 0))
    return np.asarray(canvas)


def write_label_sheets(shards: str | os.PathLike, out_dir: str | os.PathLike, count: int = 8) -> list[Path]:
    """Write label sheets of the first `count` episodes of a shard folder; return the PNG paths."""
    from md3d.data.episodes.shards import read_episodes
    from md3d.io import write_image

    out, paths = Path(out_dir), []
    for i, ep in enumerate(read_episodes(shards)):
        if i >= count:
            break
        paths.append(write_image(out / f"{ep.key}.png", label_sheet(ep)))
    return paths


@dataclass
class SheetOptions:
    """Options of `python -m md3d.viz.curation` (`key=value`)."""

    shards: str = field(default="???", metadata={"help": "curated shard folder (with manifest.json) or shard pattern"})
    out: str | None = field(default=None, metadata={"help": "output folder (default: SHARDS/preview)"})
    count: int = field(default=8, metadata={"help": "episodes to draw"})


def main(argv: list[str] | None = None) -> None:
    """CLI: label sheets for a curated shard folder."""
    from md3d.utils.cli import parse_overrides, reports_errors

    args = parse_overrides(argv, SheetOptions(), "python -m md3d.viz.curation", __doc__.splitlines()[0])

    @reports_errors
    def run() -> None:
        paths = write_label_sheets(args.shards, args.out or Path(args.shards) / "preview", args.count)
        print(f"wrote {len(paths)} label sheets to {paths[0].parent if paths else args.out}")

    run()


if __name__ == "__main__":
    main()
