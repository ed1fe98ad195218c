"""`load_backbone`: a backbone module from its config: pretrained folder, tiny random build, or an md3d export."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from md3d.errors import CheckpointError, InputError
from md3d.models.base import EXPORT_FORMAT, EXPORT_META, VideoBackboneModule, to_plain


def backbone_class(name: str) -> type[VideoBackboneModule]:
    """The module class for a backbone name (`svd` or `cogvideox`)."""
    if name == "svd":
        from md3d.models.svd import SVDModule

        return SVDModule
    if name == "cogvideox":
        from md3d.models.cogvideox import CogVideoXModule

        return CogVideoXModule
    raise InputError(f"backbone.name must be svd or cogvideox, got {name!r}")


def read_export_meta(ckpt_dir: str | Path) -> dict:
    """The md3d.json of an export folder; CheckpointError when it is not one."""
    meta_path = Path(ckpt_dir) / EXPORT_META
    if not meta_path.is_file():
        raise CheckpointError(f"{ckpt_dir} is not an md3d export (no {EXPORT_META}); run train.py to make one")
    try:
        meta = json.loads(meta_path.read_text())
    except (ValueError, OSError) as exc:
        raise CheckpointError(f"{meta_path}: unreadable ({exc})") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{meta_path}: expected a JSON object")
    if meta.get("format") != EXPORT_FORMAT:
        raise CheckpointError(f"{meta_path}: format {meta.get('format')!r} is not {EXPORT_FORMAT!r}")
    return meta


def load_backbone(backbone_cfg: Any, ckpt_dir: str | Path | None = None) -> VideoBackboneModule:
    """Build the backbone module from `backbone_cfg`; with `ckpt_dir`, load the weights of an md3d export.

    The export's own config gives the architecture; `backbone_cfg` entries for sampling, training and
    gripper latents override it (so `sample.py backbone.sampling.num_inference_steps=...` still works).
    """
    cfg = to_plain(backbone_cfg) if backbone_cfg is not None else {}
    if ckpt_dir is not None:
        meta = read_export_meta(ckpt_dir)
        exported = meta["config"]
        if cfg.get("name") and cfg["name"] != meta["backbone"]:
            raise CheckpointError(f"{ckpt_dir} holds a {meta['backbone']} export, but backbone.name={cfg['name']}")
        for key in ("sampling", "train", "gripper_latent", "val", "seed"):
            if key in cfg:
                exported[key] = cfg[key]
        cfg = {**exported, "tiny": None, "pretrained": str(ckpt_dir)}
    if "name" not in cfg:
        raise InputError("backbone config has no `name` (svd or cogvideox)")
    return backbone_class(cfg["name"])(cfg)
