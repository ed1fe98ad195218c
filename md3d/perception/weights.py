"""Locating pretrained weights in local directories, with errors that say where to put them."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from md3d.errors import CheckpointError


def checkpoint_dir(path: str | os.PathLike | None, what: str, how: str) -> Path:
    """The existing directory `path`, or CheckpointError naming `what` it is for and `how` to obtain it."""
    if path is None or str(path) in ("", "???"):
        raise CheckpointError(f"{what}: no checkpoint directory given; {how}")
    p = Path(path).expanduser()
    if not p.is_dir():
        raise CheckpointError(f"{what}: checkpoint directory {p} not found; {how}")
    return p


def from_pretrained(cls: Any, path: Path, what: str, **kwargs: Any) -> Any:
    """`cls.from_pretrained(path)` for a local directory, turning loading failures into CheckpointError."""
    try:
        return cls.from_pretrained(str(path), local_files_only=True, **kwargs)
    except (OSError, ValueError, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{what}: cannot load {path} ({first})") from exc


def torch_device(name: str) -> Any:
    """A torch device from a config string, falling back to CPU when CUDA is asked for but absent."""
    import torch

    if name.startswith("cuda") and not torch.cuda.is_available():
        return torch.device("cpu")
    return torch.device(name)
