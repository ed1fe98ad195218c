"""Hydra ConfigStore schemas of md3d's typed configs, so Hydra composes conf/ against them.

A typed config (md3d.utils.typed) is a frozen dataclass with no values of its own, built once from the
composed YAML. `schema_of` writes the structured-config form OmegaConf takes: the same keys at the YAML's
levels (a `flat()` field's keys inlined), each field without a default MISSING, and types OmegaConf knows
(a tuple is a list, a Mapping a dict, a Path a str, a union of several types or a dataclass union `Any`).
Stored in Hydra's ConfigStore and named first in a config's defaults list, the schema makes a mistyped or
unknown key fail while Hydra composes, before any entry point runs; the typed build that follows checks
the values (ranges, choices) as before.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import pathlib
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from md3d.utils.typed import FLAT

SCALARS = (bool, int, float, str)


def _is_optional(tp: Any) -> tuple[bool, Any]:
    """(True, X) for `X | None`, (False, tp) otherwise."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        inner = [a for a in args if a is not type(None)]
        if len(inner) < len(args):
            return True, (inner[0] if len(inner) == 1 else Any)
    return False, tp


def schema_type(tp: Any) -> Any:
    """The OmegaConf annotation of a typed config's field annotation `tp`."""
    optional, tp = _is_optional(tp)
    out = _required_type(tp)
    return out | None if optional and out is not Any else out


def _required_type(tp: Any) -> Any:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp in SCALARS or (isinstance(tp, type) and issubclass(tp, enum.Enum)):
        return tp
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return schema_of(tp)
    if tp is pathlib.Path:
        return str
    if origin in (tuple, list, Sequence, typing.Sequence) or tp in (tuple, list):
        items = {a for a in args if a is not Ellipsis}
        return list[schema_type(items.pop())] if len(items) == 1 else list[Any]
    if origin in (dict, Mapping, typing.Mapping) or tp in (dict, Mapping):
        return dict[str, schema_type(args[1])] if len(args) == 2 else dict[str, Any]
    return Any  # a union of several types, a Literal, a numpy type: the typed build checks it


def _fields(cls: type) -> list[tuple[str, Any, Any]]:
    """(name, schema type, schema default) of `cls`'s keys, a flat field's keys inlined."""
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, Any, Any]] = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        if f.metadata.get(FLAT):
            out += _fields(hints[f.name])
            continue
        default = f.default if f.default is not dataclasses.MISSING and isinstance(f.default, (*SCALARS, type(None))) \
            else dataclasses.MISSING
        out.append((f.name, schema_type(hints[f.name]), default))
    return out


@functools.cache
def schema_of(cls: type, keys: tuple[str, ...] | None = None, rename: tuple[tuple[str, str], ...] = (),
              groups: tuple[str, ...] = (), base: type | None = None) -> type:
    """The structured-config dataclass of the typed config `cls` (only `keys` where given; `rename` maps a
    YAML key to the field it fills, e.g. the planner group's `name` to `method`; `groups`: keys filled by a
    config group, left `Any` here because each of the group's options names its own schema; `base`: a schema
    this one extends, so a config composed against `base` first may be merged with this one)."""
    from omegaconf import MISSING

    by_name = {name: (tp, default) for name, tp, default in _fields(cls)}
    renamed = dict(rename)
    wanted = keys if keys is not None else tuple(by_name)
    spec = []
    for key in wanted:
        tp, default = (Any, MISSING) if key in groups else by_name[renamed.get(key, key)]
        spec.append((key, tp, dataclasses.field(default=MISSING if default is dataclasses.MISSING else default)))
    return dataclasses.make_dataclass(f"{cls.__name__}Schema", spec, bases=(base,) if base else ())


def store(name: str, cls: type, group: str | None = None, **options: Any) -> None:
    """Put `schema_of(cls, ...)` in Hydra's ConfigStore as `name` (in `group`, `schema/<config group>` for a
    group option's): a YAML names it in its defaults list (`- /schema/backbone/svd@_here_` in a group option,
    `- sample_schema` in a primary config)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name=name, group=group, node=schema_of(cls, **options))

