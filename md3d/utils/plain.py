"""Config values as plain Python: what Hydra composes (DictConfig, ListConfig) and what md3d's own objects
hold (tuples) become the dicts and lists a JSON file, a manifest or a dataclass takes."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from md3d.errors import InputError


def to_plain(value: Any) -> Any:
    """`value` as plain containers, recursively: a DictConfig / ListConfig resolved (a missing `???` stays
    `???`), a mapping as a new dict, a tuple or list as a new list; anything else is returned as it is."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover - omegaconf is a dependency
        pass
    else:
        if isinstance(value, (DictConfig, ListConfig)):
            return OmegaConf.to_container(value, resolve=True)
    if isinstance(value, Mapping):
        return {k: to_plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [to_plain(v) for v in value]
    return value


def config_group(cfg: Any, what: str) -> dict[str, Any]:
    """A config group (a mapping, DictConfig or None for none) as a plain dict without its `_`-prefixed keys
    (Hydra's `_target_`); anything else is an InputError naming `what`."""
    values = to_plain({} if cfg is None else cfg)
    if not isinstance(values, dict):
        raise InputError(f"{what}: expected a mapping or DictConfig, got {type(cfg).__name__}")
    return {str(k): v for k, v in values.items() if not str(k).startswith("_")}
