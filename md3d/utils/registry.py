"""md3d's component registry: the presets in conf/<group>/ (a point-map source, a segmenter, a planner, ...).

Where an untrusted source (a jobs file, the app) picks a component, it gives one of these names; the preset
file (md3d's own, with its `_target_`) says what is built, and only the preset's own keys may be set.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from md3d.errors import InputError

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"


@functools.cache
def names(group: str) -> tuple[str, ...]:
    """The preset names of a config group (the yaml files in conf/<group>/)."""
    return tuple(sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml")))


def choose(group: str, value: Any, where: str | None = None) -> str:
    """`value` when it names a preset of `group`; InputError otherwise (a path or dotted name included)."""
    options = names(group)
    if not isinstance(value, str) or value not in options:
        raise InputError(f"{where or group}: expected one of {', '.join(options)} (a preset of conf/{group}/), "
                         f"got {value!r}")
    return value


@functools.cache
def _preset(group: str, name: str) -> dict[str, Any]:
    from omegaconf import OmegaConf

    loaded = OmegaConf.to_container(OmegaConf.load(CONF_DIR / group / f"{name}.yaml"), resolve=False)
    loaded.pop("defaults", None)  # Hydra's defaults list (a schema, a base preset), not a setting
    return loaded


def preset(group: str, name: str) -> dict[str, Any]:
    """A copy of the preset `conf/<group>/<name>.yaml` (md3d's own file, `_target_` included)."""
    import copy

    return copy.deepcopy(_preset(group, choose(group, name)))


@functools.cache
def gripper_radius() -> float:
    """The gripper sphere's radius in metres: conf/gripper_radius.yaml, the one place it is set (sample.yaml and
    curate.yaml compose it; library code without a config takes it from here)."""
    from omegaconf import OmegaConf

    return float(OmegaConf.load(CONF_DIR / "gripper_radius.yaml").gripper_radius)


def settable_keys(group: str, name: str) -> tuple[str, ...]:
    """The keys of a preset an untrusted source may set (all but `_target_` and the other `_..._` keys)."""
    return tuple(k for k in preset(group, name) if not k.startswith("_"))
