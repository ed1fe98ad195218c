"""Typed configs: a composed YAML mapping validated once into frozen dataclasses (unknown or missing keys fail).

The dataclasses declare the keys and their types but no defaults, so the YAML stays the single source of
every value. A field marked `flat()` is a dataclass whose keys sit at its parent's level (sample.yaml keeps
the perception keys at its top, yet the run holds them as one `PerceptionConfig`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterable, Mapping
from typing import Any

from md3d.errors import InputError
from md3d.utils.plain import to_plain

FLAT = "md3d.flat"


def require_one_of(key: str, value: Any, options: Iterable[str]) -> None:
    """InputError naming `key` when `value` is not one of `options`."""
    options = tuple(options)
    if value not in options:
        raise InputError(f"{key}: expected one of {', '.join(options)}, got {value!r}")


def flat() -> Any:
    """A dataclass field whose own keys are read from (and written to) its parent's level."""
    return dataclasses.field(metadata={FLAT: True})


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _optional_dataclass(tp: Any) -> type | None:
    """The dataclass in `X` or `X | None`, else None."""
    if _is_dataclass_type(tp):
        return tp
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        inner = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(inner) == 1 and _is_dataclass_type(inner[0]):
            return inner[0]
    return None


def _is_flat(f: dataclasses.Field) -> bool:
    return bool(f.metadata.get(FLAT))


def key_set(cls: type) -> set[str]:
    """The keys a mapping for `cls` holds at its own level (those of its flat fields included)."""
    hints = typing.get_type_hints(cls)
    keys: set[str] = set()
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        keys |= key_set(hints[f.name]) if _is_flat(f) else {f.name}
    return keys


def plain(data: Any) -> Any:
    """A DictConfig as a resolved plain container; anything else unchanged."""
    try:
        from omegaconf import DictConfig, ListConfig, OmegaConf
    except ImportError:  # pragma: no cover
        return data
    if isinstance(data, (DictConfig, ListConfig)):
        return OmegaConf.to_container(data, resolve=True)
    return data


def build_dataclass(cls: type, data: Any, path: str) -> Any:
    """`cls(**data)` with nested (and flat) dataclasses built the same way; an unknown or missing key, or a
    value the dataclass refuses, raises InputError naming it (`path.key`)."""
    if isinstance(data, cls):
        return data
    data = plain(data)
    if not isinstance(data, Mapping):
        raise InputError(f"{path or 'config'}: expected a mapping, got {type(data).__name__}")
    keys = key_set(cls)
    unknown = sorted(str(k) for k in set(data) - keys)
    if unknown:
        raise InputError(f"{path or 'config'}: unknown key(s) {', '.join(unknown)}; expected some of "
                         f"{', '.join(sorted(keys))}")
    return _build(cls, data, path)


def _build(cls: type, data: Mapping[str, Any], path: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    missing = sorted(f.name for f in fields if not _is_flat(f) and f.name not in data
                     and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)
    if missing:
        raise InputError(f"{path or 'config'}: missing key(s) {', '.join(missing)}")
    values = {}
    for f in fields:
        if _is_flat(f):
            sub = hints[f.name]
            values[f.name] = _build(sub, {k: v for k, v in data.items() if k in key_set(sub)}, path)
            continue
        if f.name not in data:
            continue
        value, sub = data[f.name], _optional_dataclass(hints[f.name])
        values[f.name] = build_dataclass(sub, value, f"{path}.{f.name}" if path else f.name) \
            if sub is not None and value is not None else value
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path or 'config'}: {exc}") from exc


def as_mapping(obj: Any) -> dict[str, Any]:
    """A typed config as the mapping it was built from (flat fields at their parent's level)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if _is_flat(f):
            out.update(as_mapping(value))
        elif dataclasses.is_dataclass(value) and not isinstance(value, type):
            out[f.name] = as_mapping(value)
        elif isinstance(value, tuple):
            out[f.name] = to_plain(value)
        else:
            out[f.name] = value
    return out



def preset_settings(cls: type, group: str, name: str, base: Any = None, changes: Mapping[str, Any] | None = None
                    ) -> Any:
    """A component's typed settings: `base` (None: md3d's preset conf/<group>/<name>.yaml) with `changes` laid
    over it, built as `cls`; InputError names a bad key as `<group>.<key>`. A component's constructor calls it
    once with the keys Hydra's `_target_` instantiation passes."""
    if base is None:
        from md3d.utils.registry import preset, settable_keys

        shipped = preset(group, name)
        base = build_dataclass(cls, {k: shipped[k] for k in settable_keys(group, name)}, group)
    if not changes:
        return base
    return build_dataclass(cls, {**as_mapping(base), **changes}, group)
