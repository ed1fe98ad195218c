"""md3d.utils.schema: a typed config's structured-config schema has its keys (flat fields inlined), no values,
and refuses a mistyped value or an unknown key when YAML is merged into it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import pytest
from omegaconf import OmegaConf
from omegaconf.errors import ConfigKeyError, ValidationError

from md3d.utils.schema import schema_of
from md3d.utils.typed import flat


@dataclass(frozen=True)
class Inner:
    size: tuple[int, int]
    bounds: tuple[tuple[float, float], ...] | None


@dataclass(frozen=True)
class Part:
    ratio: float


@dataclass(frozen=True)
class Outer:
    part: Part = flat()
    inner: Inner
    name: str | None
    options: Mapping[str, float]
    either: int | str


def test_the_schema_has_the_yaml_keys_and_no_values():
    schema = OmegaConf.structured(schema_of(Outer))
    assert list(schema) == ["ratio", "inner", "name", "options", "either"]
    assert sorted(OmegaConf.missing_keys(schema)) == ["either", "inner", "name", "options", "ratio"]


def test_yaml_merged_into_the_schema_is_typed():
    merged = OmegaConf.merge(schema_of(Outer), {"ratio": 2, "inner": {"size": ["3", 4], "bounds": None},
                                                "name": None, "options": {"a": "1.5"}, "either": "x"})
    assert merged.ratio == 2.0 and list(merged.inner.size) == [3, 4] and merged.options.a == 1.5
    with pytest.raises(ValidationError, match="inner.size"):
        OmegaConf.merge(schema_of(Outer), {"inner": {"size": ["big", 4]}})
    with pytest.raises(ConfigKeyError, match="colour"):
        OmegaConf.merge(schema_of(Outer), {"colour": "red"})


def test_keys_rename_groups_and_base():
    only = OmegaConf.structured(schema_of(Outer, keys=("label", "ratio"), rename=(("label", "name"),),
                                          groups=("ratio",)))
    assert list(only) == ["label", "ratio"]
    only.ratio = "anything"  # a group's key: its options check it
    base = schema_of(Part)
    assert issubclass(schema_of(Outer, base=base), base)


def test_registering_the_schemas_imports_no_heavy_library():
    """Every entry point registers its schemas before Hydra composes (even for --help): no torch, numba or
    scipy for that."""
    import subprocess
    import sys
    from pathlib import Path

    code = ("import sys; from md3d.pipeline.config import register_schemas; register_schemas(); "
            "from md3d.eval.config import register_schemas as r; r(); "
            "print(sorted(m for m in ('torch', 'numba', 'scipy', 'open3d') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[2],
                          capture_output=True, text=True, timeout=300, check=True)
    assert proc.stdout.strip() == "[]"
