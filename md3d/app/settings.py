"""The app's fields as typed settings: what a browser client may set, parsed before it becomes config.

Anyone who can reach the page is a client, not the person who started the app, so nothing it sends is
passed to Hydra as it stands. The dropdowns are names from md3d's registry (conf/<group>/), the clicks are
md3d.utils.trust's click fields, and the "more settings" box takes `key=value` pairs whose keys are
`MORE_SETTINGS`, `grid.*` or a setting of the chosen preset (`scene.checkpoint`, `segmenter.model_dir`, ...);
`limits.*` stay the server's. Override syntax (`~key`, `+key`, `hydra.*`, `group/option`), `_target_` and
interpolations are refused with one line.
"""

from __future__ import annotations

import json
import re
import shlex
from typing import Any

from md3d.errors import InputError
from md3d.utils.registry import choose, settable_keys
from md3d.utils.trust import (
    CLICK_FIELDS,
    Field,
    boolean,
    box,
    choice,
    number,
    numbers,
    object_points,
    parse_fields,
    path,
    plain,
    refuse_code,
    text,
)

# Plain keys of the "more settings" box (a field list: add a key by adding its Field).
MORE_SETTINGS: tuple[Field, ...] = (
    Field("segmenter", lambda v, w: choose("segmenter", v, w)),
    Field("gripper_xyz", numbers(3)), Field("box", box), Field("object_points", object_points),
    Field("trajectory", path), Field("gripper_radius", number(positive=True)),
    Field("nominal_depth", number(positive=True)), Field("guidance_scale", number(low=0)),
    Field("fps", number(positive=True)), Field("device", text), Field("dtype", choice(("auto", "float32", "bf16", "fp16"))),
    Field("cpu_offload", boolean),
)
# Dotted keys: `<group>.<setting>` where the setting is one of the chosen preset's own keys.
PRESET_GROUPS = ("scene", "segmenter", "planner", "velocity")
GRID_KEYS = ("shape", "bounds", "fit", "margin", "workspace_margin", "workspace_min_margin", "percentile", "densify",
             "extrude", "edge_threshold", "min_confidence", "plane_band", "clear_gripper", "round_fit", "half_turn",
             "seed")
_SAFE_BARE = re.compile(r"^[A-Za-z0-9_./:@%+-]+$")


def _value(raw: str, where: str) -> Any:
    """A typed value from the box's text (YAML's plain scalars and lists; no tags, no anchors)."""
    import yaml

    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError as exc:
        raise InputError(f"{where}: cannot read the value {raw!r} ({str(exc).splitlines()[0]})") from None
    return plain(value, where)


def parse_more_settings(box_text: str, presets: dict[str, str]) -> dict[str, Any]:
    """The "more settings" box as {dotted key: typed value}; `presets` names the chosen preset of each of
    PRESET_GROUPS (a `segmenter=` in the box replaces the page's). InputError names the first bad entry."""
    try:
        tokens = shlex.split(box_text or "")
    except ValueError as exc:
        raise InputError(f"more settings: cannot split {box_text!r} ({exc})") from None
    plain_fields = {f.name: f for f in MORE_SETTINGS}
    pairs: list[tuple[str, str]] = []
    for token in tokens:
        key, eq, raw = token.partition("=")
        if token.startswith(("~", "+")):
            raise InputError(f"more settings: {token!r}: adding (+) or deleting (~) config keys is not allowed "
                             "here; give key=value for a documented key")
        if not eq or not key:
            raise InputError(f"more settings: {token!r} is not key=value")
        pairs.append((key, raw))
    out: dict[str, Any] = {}
    typed = {k: _value(raw, f"more settings: {k}") for k, raw in pairs}
    chosen = dict(presets)
    if "segmenter" in typed:
        chosen["segmenter"] = choose("segmenter", typed["segmenter"], "more settings: segmenter")
    for key, value in typed.items():
        where = f"more settings: {key}"
        refuse_code({key: value}, "more settings")
        group, _, setting = key.partition(".")
        if key in plain_fields:
            out[key] = parse_fields({key: value}, (plain_fields[key],), "more settings")[key]
        elif group in PRESET_GROUPS and setting in settable_keys(group, chosen[group]):
            out[key] = value
        elif group == "grid" and setting in GRID_KEYS:
            out[key] = value
        elif group in PRESET_GROUPS:
            raise InputError(f"{where}: not a setting of {group} {chosen[group]} (its settings: "
                             f"{', '.join(settable_keys(group, chosen[group])) or 'none'})")
        else:
            raise InputError(f"{where}: not a setting the app takes ({', '.join(plain_fields)}, grid.*, "
                             f"or a setting of the chosen {'/'.join(PRESET_GROUPS)} such as scene.checkpoint)")
    return out


def parse_clicks(clicks: Any) -> dict[str, Any]:
    """The clicks box's mapping, typed (md3d.utils.trust.CLICK_FIELDS); InputError names a bad entry."""
    if not isinstance(clicks, dict):
        raise InputError("clicks: expected a JSON object such as {\"object\": [120, 80]}")
    return {k: v for k, v in parse_fields(clicks, CLICK_FIELDS, "clicks").items() if v is not None}


def checked_text(value: Any, where: str) -> str:
    """A free-text field (prompt, file path, checkpoint folder): text without code."""
    value = text("" if value is None else value, where)
    refuse_code(value, where)
    return value


def literal(value: Any) -> str:
    """`value` written as a Hydra override value that means exactly it (strings quoted unless plainly safe)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if isinstance(value, float) else str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(literal(v) for v in value) + "]"
    s = str(value)
    if _SAFE_BARE.match(s) and s.lower() not in ("true", "false", "null", "none") and not _looks_numeric(s):
        return s
    return json.dumps(s, ensure_ascii=False)


def _looks_numeric(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True
