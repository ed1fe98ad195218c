"""A jobs-file line as typed settings (README "Batch synthesis"): the keys it may hold and how each is read.

A jobs file is data that people pass around, so a line is never merged into the config as it stands: its
keys are the field list below (`JOB_FIELDS`; add a key by adding a `JobSpec` attribute and its `Field`), a
point-map source is a preset name of conf/scene/ with only that preset's own keys, and anything else
(`_target_` at any depth, an interpolation, an unknown key) refuses the whole file with one line.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from md3d.errors import InputError
from md3d.utils.registry import choose, settable_keys
from md3d.utils.trust import (
    CLICK_FIELDS,
    Field,
    either,
    integer,
    number,
    numbers,
    parse_fields,
    path,
    plain,
    refuse_code,
    text,
)

ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,100}$")


@dataclass(frozen=True)
class SceneChoice:
    """A job's point-map source: a conf/scene preset by name (None: the configured one) and its settings."""

    name: str | None = None
    params: Mapping[str, Any] = field(default_factory=dict)


def scene_choice(value: Any, where: str) -> SceneChoice:
    """`"vggt"`, or a mapping `{"name": "vggt", "checkpoint": ...}` (without `name`: settings of the
    configured source); only the preset's own keys are accepted."""
    if isinstance(value, str):
        return SceneChoice(choose("scene", value, where))
    if not isinstance(value, Mapping):
        raise InputError(f"{where}: expected a preset name of conf/scene/ or a mapping with its settings")
    params = {str(k): plain(v, f"{where}.{k}") for k, v in value.items() if k != "name"}
    name = value.get("name")
    if name is not None:
        name = choose("scene", name, f"{where}.name")
        unknown = sorted(set(params) - set(settable_keys("scene", name)))
        if unknown:
            raise InputError(f"{where}: unknown keys {unknown} for scene {name} "
                             f"(its settings: {', '.join(settable_keys('scene', name))})")
    return SceneChoice(name, params)


def _as_given(value: Any, where: str) -> Any:
    """The job id as written (md3d.pipeline.batch checks it per job, so a bad one fails only its job)."""
    return value


@dataclass(frozen=True)
class JobSpec:
    """One job of a jobs file, typed (every key optional here; the pipeline says what a job needs)."""

    line: int
    id: Any = None
    image: str | None = None
    prompt: str | None = None
    object: tuple[float, float] | None = None
    target: tuple[float, float] | None = None
    gripper: tuple[float, float] | None = None
    grasp: tuple[float, float] | None = None
    gripper_xyz: tuple[float, float, float] | None = None
    gripper_height: float | None = None
    box: tuple[float, float, float, float] | None = None
    object_points: tuple[tuple[int, int, int], ...] | None = None
    seed: int | None = None
    trajectory: str | None = None
    num_frames: int | None = None
    depth: str | None = None
    intrinsics: tuple[float, ...] | str | None = None
    depth_scale: float | None = None
    scene: SceneChoice | None = None


JOB_FIELDS: tuple[Field, ...] = (
    Field("id", _as_given), Field("image", path), Field("prompt", text), *CLICK_FIELDS,
    Field("seed", integer()), Field("trajectory", path), Field("num_frames", integer(2)),
    Field("depth", path), Field("intrinsics", either(numbers(4), path)), Field("depth_scale", number(positive=True)),
    Field("scene", scene_choice),
)
JOB_KEYS = tuple(f.name for f in JOB_FIELDS)
PATH_KEYS = ("image", "trajectory", "depth")  # relative to the jobs file
SCENE_KEYS = ("depth", "intrinsics", "depth_scale")  # shorthands for scene=depth's settings


def check_line(raw: Any, where: str) -> None:
    """The file-level check of one line (before any job runs): a JSON object with documented keys and no
    code; InputError (the whole file is refused) otherwise."""
    if not isinstance(raw, Mapping):
        raise InputError(f"{where}: expected a JSON object, got {type(raw).__name__}")
    refuse_code(raw, where)
    unknown = sorted(str(k) for k in raw if k not in JOB_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown keys {unknown} (a job's keys: {', '.join(JOB_KEYS)})")


def parse_job(raw: Mapping[str, Any], line: int, where: str = "job") -> JobSpec:
    """The typed job of a checked line; InputError (this job fails, the others go on) on a bad value."""
    values = parse_fields({k: v for k, v in raw.items() if k != "_line"}, JOB_FIELDS, where)
    return JobSpec(line=line, **values)


def job_folder_name(raw_id: Any, index: int) -> str:
    """The folder name of a job: its `id` (1-100 letters, digits, '-', '_'; an integer is written out),
    else its position, zero-padded; InputError for an id that is not one safe folder name."""
    if raw_id is None:
        return f"{index:05d}"
    if isinstance(raw_id, int) and not isinstance(raw_id, bool) and raw_id >= 0:
        raw_id = str(raw_id)
    if not isinstance(raw_id, str) or not ID_PATTERN.match(raw_id):
        raise InputError(f"id: {raw_id!r} is not a job id (1-100 letters, digits, '-' or '_'; it names the "
                         "job's folder)")
    return raw_id
