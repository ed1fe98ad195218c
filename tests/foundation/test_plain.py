"""md3d.utils.plain: one conversion of config values to plain containers, shared by every part."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf

from md3d.errors import InputError
from md3d.utils.plain import config_group, to_plain


def test_a_dictconfig_is_resolved_and_a_missing_value_kept():
    cfg = OmegaConf.create({"a": 2, "b": "${a}", "c": "???", "d": [1, {"e": "${a}"}]})
    assert to_plain(cfg) == {"a": 2, "b": 2, "c": "???", "d": [1, {"e": 2}]}
    assert to_plain(OmegaConf.create([1, "x"])) == [1, "x"]


def test_tuples_become_lists_at_every_depth_and_containers_are_copied():
    value = {"size": (64, 48), "scene": {"ranges": [(0.5, 0.6)]}}
    plain = to_plain(value)
    assert plain == {"size": [64, 48], "scene": {"ranges": [[0.5, 0.6]]}}
    assert json.loads(json.dumps(plain)) == plain  # what a manifest written and read back holds
    plain["scene"]["ranges"].append(1)
    assert value["scene"]["ranges"] == [(0.5, 0.6)]


def test_a_dictconfig_inside_a_dict_is_converted():
    assert to_plain({"backbone": OmegaConf.create({"name": "demo"})}) == {"backbone": {"name": "demo"}}


@pytest.mark.parametrize("value", [None, 3, 0.5, "a", b"x"])
def test_scalars_pass_through(value):
    assert to_plain(value) is value


def test_an_object_is_returned_as_it_is():
    thing = object()
    assert to_plain(thing) is thing


def test_config_group_drops_private_keys_and_reads_none_as_empty():
    cfg = OmegaConf.create({"_target_": "x.Y", "name": "astar", "clearance": 2})
    assert config_group(cfg, "planner config") == {"name": "astar", "clearance": 2}
    assert config_group(None, "planner config") == {}


def test_config_group_refuses_what_is_not_a_mapping():
    with pytest.raises(InputError, match="velocity config: expected a mapping or DictConfig, got list"):
        config_group([1, 2], "velocity config")
