"""The planner's typed settings (`PlannerConfig`, built by `make_config` from the planner and velocity groups)
and their Hydra schemas; numba-free, so the typed run configuration imports without the planning kernels."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.planning.velocity import PROFILES, get_profile
from md3d.utils.plain import config_group
from md3d.utils.typed import require_one_of

METHODS = ("astar_chomp", "astar", "linear")
HEURISTICS = ("euclidean", "octile")  # md3d.planning.astar's


def _number(name: str, value: Any, positive: bool) -> float:
    """`value` as a finite float that is > 0 (`positive`) or >= 0, else an InputError naming `name`."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if ok and np.isfinite(value) and (value > 0 if positive else value >= 0):
        return float(value)
    raise InputError(f"{name}: expected a number {'> 0' if positive else '>= 0'}, got {value!r}")


@dataclass(frozen=True)
class PlannerConfig:
    """Every knob of the planner; sizes are in voxels. Its values are conf/planner/*.yaml and conf/velocity/*.yaml
    (`make_config`, `PlannerConfig.shipped()`: the paper's method, A* + CHOMP with the sine profile); none is
    written here.

    method: astar_chomp (A* then Eq. 1-5), astar (A* only), linear (straight lines, an ablation baseline).
    clearance_vox: A* keeps the gripper point more than this from occupied voxel centres (where it can).
    points_per_path: the A* path is resampled to this many points (fewer on paths shorter than that in
    voxels: about one per voxel) before optimisation.
    safe_distance_vox: d_safe of the collision hinge. object_radius_vox: the carried object's radius; the
    carried segment adds it to both (None: the bounding radius of `object_voxels`, or 0 without them).
    """

    method: str
    clearance_vox: float
    safe_distance_vox: float
    points_per_path: int
    iterations: int
    lr: float
    w_len: float
    w_acc: float
    w_cur: float
    w_col: float
    curvature_eps: float
    object_radius_vox: float | None
    velocity: str
    velocity_ramp: float
    astar_heuristic: str

    def __post_init__(self) -> None:
        require_one_of("planner.method", self.method, METHODS)
        require_one_of("velocity.name", self.velocity, PROFILES)
        require_one_of("planner.astar_heuristic", self.astar_heuristic, HEURISTICS)
        for name in ("clearance_vox", "safe_distance_vox", "w_len", "w_acc", "w_cur", "w_col", "curvature_eps"):
            object.__setattr__(self, name, _number(f"planner.{name}", getattr(self, name), positive=False))
        object.__setattr__(self, "lr", _number("planner.lr", self.lr, positive=True))
        object.__setattr__(self, "velocity_ramp", _number("velocity.ramp", self.velocity_ramp, positive=True))
        if self.object_radius_vox is not None:
            object.__setattr__(self, "object_radius_vox",
                               _number("planner.object_radius_vox", self.object_radius_vox, positive=False))
        for name, low in (("points_per_path", 3), ("iterations", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise InputError(f"planner.{name}: expected an integer >= {low}, got {value!r}")
            object.__setattr__(self, name, int(value))
        get_profile(self.velocity, self.velocity_ramp)  # validates the ramp

    @classmethod
    def shipped(cls, **changes: Any) -> PlannerConfig:
        """The paper's planner (conf/planner/astar_chomp.yaml, conf/velocity/sine.yaml) with `changes`."""
        return dataclasses.replace(make_config(None, None), **changes)


# Where a planner or velocity preset has no key for a setting its method does not use, the value comes from
# these presets (conf/planner/astar_chomp.yaml: the paper's; conf/velocity/trapezoid.yaml: the only ramp).
BASE_PLANNER, BASE_VELOCITY, RAMP_VELOCITY = "astar_chomp", "sine", "trapezoid"


def make_config(planner_cfg: Any = None, velocity_cfg: Any = None) -> PlannerConfig:
    """Build a PlannerConfig from the Hydra groups `planner/` and `velocity/` (dicts, DictConfigs or None:
    the paper's presets, conf/planner/astar_chomp.yaml and conf/velocity/sine.yaml).

    The planner group's `name` (or `method`) is the method; the velocity group has `name` (sine | trapezoid |
    minjerk | constant) and optionally `ramp`. A key a preset leaves out (a setting its method does not use)
    is conf/planner/astar_chomp.yaml's; the ramp, conf/velocity/trapezoid.yaml's.
    Keys starting with `_` (e.g. `_target_`) are ignored; unknown keys are an InputError.
    """
    from md3d.utils.registry import preset

    given = config_group(planner_cfg, "planner config") if planner_cfg is not None else preset("planner", BASE_PLANNER)
    velocity = config_group(velocity_cfg, "velocity config") if velocity_cfg is not None else \
        preset("velocity", BASE_VELOCITY)
    values = dict(given)
    if "name" in values:  # the group's name is the method
        name = values.pop("name")
        if values.setdefault("method", name) != name:
            raise InputError(f"planner config: name {name!r} and method {values['method']!r} disagree")
    known = {f.name for f in dataclasses.fields(PlannerConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InputError(f"planner config: unknown keys {unknown}; expected some of {sorted(known)}")
    v_unknown = sorted(set(velocity) - {"name", "ramp"})
    if v_unknown:
        raise InputError(f"velocity config: unknown keys {v_unknown}; expected name and optionally ramp")
    base = preset("planner", BASE_PLANNER)
    base["method"] = base.pop("name")
    values = {**base, **values}
    values["velocity"] = velocity.get("name", BASE_VELOCITY)
    values["velocity_ramp"] = velocity.get("ramp", preset("velocity", RAMP_VELOCITY)["ramp"])
    return PlannerConfig(**values)


def register_schemas() -> None:
    """Hydra's ConfigStore gets `schema/planner/<name>` and `schema/velocity/<name>` for every preset: its keys,
    typed as PlannerConfig's fields (each conf/planner/ and conf/velocity/ file names its schema first)."""
    from md3d.utils.registry import names, settable_keys
    from md3d.utils.schema import store

    for name in names("planner"):
        store(name, PlannerConfig, "schema/planner", keys=settable_keys("planner", name),
              rename=(("name", "method"),))
    for name in names("velocity"):
        store(name, PlannerConfig, "schema/velocity", keys=settable_keys("velocity", name),
              rename=(("name", "velocity"), ("ramp", "velocity_ramp")))
