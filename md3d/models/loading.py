"""`load_backbone`: a backbone module from its config: pretrained folder, tiny random build, or an md3d export."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from md3d.errors import CheckpointError, InputError
from md3d.models.base import EXPORT_FORMAT, EXPORT_META, EXPORT_VERSION, VideoBackboneModule
from md3d.models.config import upgrade_export_config
from md3d.utils.plain import to_plain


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
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{meta_path}: not readable JSON ({exc})") from exc
    from md3d.utils.trust import refuse_code

    refuse_code(meta, str(meta_path), CheckpointError)  # an export is passed around: its md3d.json is data
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise CheckpointError(f"{meta_path}: format {meta.get('format') if isinstance(meta, dict) else None!r} "
                              f"is not {EXPORT_FORMAT!r}")
    version = meta.get("version")
    if not isinstance(version, int) or not 1 <= version <= EXPORT_VERSION:
        raise CheckpointError(f"{meta_path}: export format version {version!r} is not one this md3d reads "
                              f"(1 to {EXPORT_VERSION})")
    if not isinstance(meta.get("config"), dict):
        raise CheckpointError(f"{meta_path}: no `config` mapping")
    meta["config"] = upgrade_export_config(meta["config"], version)
    return meta


def _merge(exported: dict, override: dict) -> dict:
    """`exported` with the non-null values of `override` on top, key by key (nested mappings too)."""
    out = dict(exported)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        elif value is not None:
            out[key] = value
    return out


SAMPLING_KEYS = ("sampling", "val", "seed")  # what a config may change on an export it samples from
TRAINING_KEYS = (*SAMPLING_KEYS, "train", "gripper_latent", "object_latent", "condition", "height", "width")
# ... and on one it continues training (init_from=: e.g. fine-tune into the first_frame ablation, the erase
# variant, or at another frame size: the networks are convolutional)


def load_backbone(backbone_cfg: Any, ckpt_dir: str | Path | None = None,
                  for_training: bool = False) -> VideoBackboneModule:
    """Build the backbone module from `backbone_cfg`; with `ckpt_dir`, load the weights of an md3d export.

    The export's own config gives the architecture and how its condition is built; the non-null entries
    of `backbone_cfg` for sampling / val / seed override it (so `sample.py backbone.sampling.num_inference_steps=...`
    still works), and with `for_training` (train.py init_from=) also for train, gripper_latent, object_latent,
    condition, height and width.
    """
    cfg = to_plain(backbone_cfg) if backbone_cfg is not None else {}
    if ckpt_dir is not None:
        meta = read_export_meta(ckpt_dir)
        exported = meta["config"]
        if cfg.get("name") and cfg["name"] != meta["backbone"]:
            raise CheckpointError(f"{ckpt_dir} holds a {meta['backbone']} export, but backbone.name={cfg['name']}")
        override = {k: cfg[k] for k in (TRAINING_KEYS if for_training else SAMPLING_KEYS) if k in cfg}
        cfg = {**_merge(exported, override), "tiny": None, "pretrained": str(ckpt_dir)}
    if "name" not in cfg:
        raise InputError("backbone config has no `name` (svd or cogvideox)")
    return backbone_class(cfg["name"])(cfg)
