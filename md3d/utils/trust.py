"""The trust boundary: what a jobs file, an export, a shard or an app client gives is data, never code.

A person typing overrides into their own shell may run what they like; a file passed around or a browser
client is not that person. Values from those sources are parsed into typed fields (a `Field` list per
source) before they reach a config, and refused with one line naming the source and the key when they hold
Hydra's special keys (`_target_`, `_args_`, `_partial_`, ...), an interpolation (`${...}`, which can read the
environment), or a key the source does not document. A component is chosen by a name from md3d's own
registry (md3d.utils.registry), never a dotted path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from md3d.errors import InputError
from md3d.utils.typed import require_one_of

Parser = Callable[[Any, str], Any]  # (value, where) -> typed value; raises InputError naming `where`


@dataclass(frozen=True)
class Field:
    """One documented key of an untrusted source and how its value is parsed."""

    name: str
    parse: Parser


def _is_special(key: str) -> bool:
    """Hydra/OmegaConf's instantiate keys (`_target_`, `_args_`, `_partial_`, `_convert_`, `_recursive_`)."""
    return key.startswith("_") and key.endswith("_") and len(key) > 2


def refuse_code(value: Any, where: str, error: type[Exception] = InputError) -> None:
    """Raise `error` when `value` (nested mappings and lists too) holds a `_target_`-like key or an
    interpolation `${...}`; the message names the path to it."""
    stack: list[tuple[str, Any]] = [(where, value)]
    while stack:
        path, item = stack.pop()
        if isinstance(item, Mapping):
            for key, sub in item.items():
                name = str(key)
                if _is_special(name) or name == "_target_":
                    raise error(f"{path}: `{name}` is not allowed here (values from this source are data, never "
                                "code; choose a component by its name, e.g. scene=depth)")
                stack.append((f"{path}.{name}", sub))
        elif isinstance(item, (list, tuple)):
            stack.extend((f"{path}[{i}]", sub) for i, sub in enumerate(item))
        elif isinstance(item, str) and "${" in item:
            raise error(f"{path}: interpolations (`${{...}}`) are not allowed here, got {item[:60]!r}")


def parse_fields(raw: Mapping[str, Any], fields: Sequence[Field], where: str,
                 error: type[Exception] = InputError) -> dict[str, Any]:
    """The typed values of `raw` by `fields` (absent keys are left out, null stays null); unknown keys and
    code refused."""
    refuse_code(raw, where, error)
    known = {f.name: f for f in fields}
    unknown = sorted(str(k) for k in raw if k not in known)
    if unknown:
        raise error(f"{where}: unknown keys {unknown} (known: {', '.join(sorted(known))})")
    return {k: None if v is None else known[k].parse(v, f"{where}.{k}" if where else k) for k, v in raw.items()}


# ------------------------------------------------------------------------------------- value parsers
def _finite(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def number(low: float | None = None, positive: bool = False) -> Parser:
    """A finite number (>= low; > 0 with `positive`)."""

    def parse(value: Any, where: str) -> float:
        x = _finite(value, where)
        if (low is not None and x < low) or (positive and x <= 0):
            bound = "> 0" if positive else f">= {low:g}"
            raise InputError(f"{where}: expected a number {bound}, got {value!r}")
        return x

    return parse


def integer(low: int | None = None) -> Parser:
    """An integer (>= low); booleans and fractions refused."""

    def parse(value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or (low is not None and value < low):
            raise InputError(f"{where}: expected an integer{f' >= {low}' if low is not None else ''}, got {value!r}")
        return int(value)

    return parse


def numbers(n: int) -> Parser:
    """A list of `n` finite numbers, as a tuple."""

    def parse(value: Any, where: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise InputError(f"{where}: expected {n} numbers, got {value!r}")
        return tuple(_finite(v, where) for v in value)

    return parse


def text(value: Any, where: str) -> str:
    """A string (no NUL)."""
    if not isinstance(value, str) or "\x00" in value:
        raise InputError(f"{where}: expected text, got {value!r}")
    return value


def path(value: Any, where: str) -> str:
    """A non-empty file path (a string)."""
    if not text(value, where).strip():
        raise InputError(f"{where}: expected a file path, got an empty string")
    return value


def boolean(value: Any, where: str) -> bool:
    """true / false."""
    if not isinstance(value, bool):
        raise InputError(f"{where}: expected true or false, got {value!r}")
    return value


def choice(options: Sequence[str]) -> Parser:
    """One of `options` (a name, compared exactly)."""

    def parse(value: Any, where: str) -> str:
        require_one_of(where, value, options)  # options are names, so nothing but one of them passes
        return value

    return parse


def either(*parsers: Parser) -> Parser:
    """The first of `parsers` that accepts the value (the last one's message when none does)."""

    def parse(value: Any, where: str) -> Any:
        for p in parsers[:-1]:
            try:
                return p(value, where)
            except InputError:
                continue
        return parsers[-1](value, where)

    return parse


def plain(value: Any, where: str) -> Any:
    """A JSON-like scalar or a (nested) list of them: what a component's setting may be."""
    if value is None or isinstance(value, (bool, int, float, str)):
        if isinstance(value, float) and not math.isfinite(value):
            raise InputError(f"{where}: expected a finite number, got {value!r}")
        return value
    if isinstance(value, (list, tuple)):
        return [plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise InputError(f"{where}: expected a number, text, true/false or a list, got {type(value).__name__}")


# ------------------------------------------------------------------------------------- clicks and prompts
def _integral(value: Any, where: str) -> int:
    if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
        raise InputError(f"{where}: expected an integer, got {value!r}")
    return int(value)


def object_points(value: Any, where: str) -> tuple[tuple[int, int, int], ...]:
    """Prompt points on the object: a non-empty list of [u, v, label] integers, label 1 (on) or 0 (off)."""
    if not isinstance(value, (list, tuple)) or not value:
        raise InputError(f"{where}: expected a list of [u, v, label] points, got {value!r}")
    out = []
    for i, point in enumerate(value):
        here = f"{where}[{i}]"
        if not isinstance(point, (list, tuple)) or len(point) != 3:
            raise InputError(f"{here}: expected [u, v, label] (label 1 on the object, 0 off it), got {point!r}")
        u, v = _integral(point[0], here), _integral(point[1], here)
        label = point[2]
        if isinstance(label, bool) or label not in (0, 1):
            raise InputError(f"{here}: the label must be 1 (on the object) or 0 (off it), got {label!r}")
        if u < 0 or v < 0:
            raise InputError(f"{here}: pixel ({u}, {v}) is outside the image")
        out.append((u, v, int(label)))
    return tuple(out)


def box(value: Any, where: str) -> tuple[float, float, float, float]:
    """A box [u0, v0, u1, v1] around the object (u0 < u1, v0 < v1)."""
    u0, v0, u1, v1 = numbers(4)(value, where)
    if not (u0 < u1 and v0 < v1):
        raise InputError(f"{where}: expected [u0, v0, u1, v1] with u0 < u1 and v0 < v1, got {value!r}")
    return u0, v0, u1, v1


pixel = numbers(2)
# The click keys every untrusted source shares (md3d.perception Clicks, plus the prompt points and box).
CLICK_FIELDS: tuple[Field, ...] = (
    Field("object", pixel), Field("target", pixel), Field("gripper", pixel), Field("grasp", pixel),
    Field("gripper_xyz", numbers(3)), Field("gripper_height", number()), Field("box", box),
    Field("object_points", object_points),
)
