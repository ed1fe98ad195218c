"""The gripper sphere's radius has one source, conf/gripper_radius.yaml: sample.py, curate.py (the synthetic world
and the Bridge labeller) and the library's own defaults all take it from there."""

from __future__ import annotations

import shutil

import pytest

from md3d.utils import registry


@pytest.fixture
def other_radius(tmp_path, monkeypatch):
    """A copy of conf/ whose gripper_radius.yaml says 0.047 m, as md3d.utils.registry's config folder."""
    conf = tmp_path / "conf"
    shutil.copytree(registry.CONF_DIR, conf)
    (conf / "gripper_radius.yaml").write_text("gripper_radius: 0.047\n")
    monkeypatch.setattr(registry, "CONF_DIR", conf)
    registry.gripper_radius.cache_clear()
    yield conf
    registry.gripper_radius.cache_clear()


def test_the_library_defaults_follow_the_yaml(other_radius):
    from md3d.data.curation.labelling.labeller import BridgeLabeller
    from md3d.data.synthetic.world import SyntheticConfig

    assert SyntheticConfig().gripper_radius == 0.047
    assert SyntheticConfig.from_any({"num_frames": 8}).gripper_radius == 0.047
    assert BridgeLabeller(None, None, None, None).gripper_radius == 0.047
    assert BridgeLabeller(None, None, None, None, gripper_radius=0.02).gripper_radius == 0.02


def test_sample_and_curate_compose_the_one_value(hydra_compose):
    radius = registry.gripper_radius()
    assert hydra_compose("sample").gripper_radius == radius
    curate = hydra_compose("curate", ["out_dir=x", "source=bridge_synthetic"])
    assert curate.gripper_radius == curate.source.labeller.gripper_radius == radius
    assert hydra_compose("curate", ["out_dir=x"]).source.world.gripper_radius == radius
    assert hydra_compose("sample", ["gripper_radius=0.05"]).gripper_radius == 0.05
