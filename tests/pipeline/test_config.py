"""The typed run configuration (md3d.pipeline.config): its keys are the YAML's, every shipped combination a
user launches builds it, and a missing or unknown key is one `error:` line with exit code 2."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from md3d.errors import InputError
from md3d.utils.registry import names

from .sample_helpers import REPO, compose_cfg, compose_raw, user_overrides


def test_the_dataclass_keys_are_the_yaml_keys(hydra_compose):
    from md3d.perception import GridConfig
    from md3d.perception.config import PerceptionCommand
    from md3d.pipeline.config import SampleConfig
    from md3d.utils.limits import Limits
    from md3d.utils.typed import key_set

    sample = hydra_compose("sample")
    assert key_set(SampleConfig) == set(sample)
    perception = hydra_compose("perception", ["image=x.png", "object=[1,2]", "target=[3,4]"])
    assert key_set(PerceptionCommand) == set(perception)
    assert {f.name for f in dataclasses.fields(GridConfig)} == set(perception.grid)
    assert {f.name for f in dataclasses.fields(Limits)} == set(perception.limits)


def test_no_typed_config_holds_a_value_of_its_own():
    from md3d.perception import GridConfig
    from md3d.perception.config import PerceptionCommand, PerceptionConfig
    from md3d.perception.segmenters.convexity import ConvexitySettings
    from md3d.pipeline.config import BatchSettings, OutputConfig, RunSettings, SampleConfig
    from md3d.utils.limits import Limits

    for cls in (SampleConfig, PerceptionConfig, PerceptionCommand, OutputConfig, RunSettings, BatchSettings,
                GridConfig, Limits, ConvexitySettings):
        for f in dataclasses.fields(cls):
            assert f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING, (cls, f.name)


def _depth_overrides(user_scene: dict) -> list[str]:
    return user_overrides(user_scene)


SCENE_SETTINGS = {"synthetic": [], "depth": ["scene.depth=d.npy", "scene.intrinsics=[1,1,1,1]"],
                  "vggt": ["scene.checkpoint=w"], "depth_model": ["scene.model_dir=w"]}


@pytest.mark.parametrize("scene", sorted(SCENE_SETTINGS))
@pytest.mark.parametrize("segmenter", names("segmenter"))
def test_every_scene_and_segmenter_builds_the_typed_config(scene, segmenter):
    extra = ["segmenter.model_dir=w"] if segmenter == "sam" else []
    image = [] if scene == "synthetic" else ["image=a.png"]
    cfg = compose_cfg(*image, f"scene={scene}", *SCENE_SETTINGS[scene], f"segmenter={segmenter}", *extra)
    assert cfg.perception.scene["_target_"].startswith("md3d.perception.sources.")
    assert cfg.perception.segmenter["_target_"].startswith("md3d.perception.segmenters.")


@pytest.mark.parametrize("planner", names("planner"))
@pytest.mark.parametrize("velocity", names("velocity"))
def test_every_planner_and_velocity_builds_the_typed_config(planner, velocity):
    cfg = compose_cfg(f"planner={planner}", f"velocity={velocity}")
    assert cfg.plan.method == planner and cfg.plan.velocity == velocity


@pytest.mark.parametrize("backbone", names("backbone"))
def test_every_backbone_builds_the_typed_config(backbone):
    from md3d.models.config import CONFIG_CLASSES

    cfg = compose_cfg(f"backbone={backbone}")
    assert isinstance(cfg.backbone, CONFIG_CLASSES[cfg.backbone.name])
    assert cfg.backbone_dict["name"] == cfg.backbone.name


def test_the_launched_commands_build_the_typed_config(user_scene, tmp_path):
    """sample.py (the demo), an image with scene=depth, a batch, a jobs line, the perception CLI, the app."""
    from md3d.app.session import AppSession, Choices
    from md3d.perception.config import perception_command
    from md3d.pipeline.batch import job_config
    from md3d.pipeline.config import SampleConfig
    from tests.conftest import compose_config

    demo = compose_cfg()
    assert demo.perception.image is None and demo.run.gripper_radius > 0
    own = compose_cfg(*_depth_overrides(user_scene))
    assert own.perception.scene["depth"] == str(user_scene["depth"]) and own.perception.object is not None
    batch = compose_cfg("batch=jobs.jsonl", f"out_dir={tmp_path}")
    job = job_config(batch, {"image": "a.png", "depth": "d.npy", "intrinsics": [1, 1, 1, 1], "_line": 1}, tmp_path)
    assert isinstance(job, SampleConfig) and job.batch.batch is None
    assert job.perception.scene["depth"] == str(tmp_path / "d.npy") and job.run.seed == batch.run.seed
    command = perception_command(compose_config("perception", [*_depth_overrides(user_scene)[:1], "object=[1,2]",
                                                               "target=[3,4]", "scene.depth=d.npy",
                                                               "scene.intrinsics=[1,1,1,1]"]))
    assert command.perception.grid == demo.perception.grid and command.out_dir
    app, _ = AppSession(tmp_path).config(Choices(), tmp_path / "run")
    assert isinstance(app, SampleConfig) and app.output.out_dir == str(tmp_path / "run")


def test_the_typed_config_round_trips_through_its_mapping():
    cfg = compose_cfg("planner=linear", "backbone=cogvideox_tiny", "grid.shape=[32,32,32]")
    assert cfg.replace() == cfg
    assert cfg.replace(seed=5).run.seed == 5 and cfg.replace(seed=5).perception == cfg.perception


@pytest.mark.parametrize(("override", "match"), [
    ("+colour=red", "unknown key(s) colour"),
    ("~gripper_radius", "missing key(s) gripper_radius"),
    ("+grid.voxels=3", "grid: unknown key(s) voxels"),
    ("frame_fit=squash", "frame_fit: expected one of crop"),
])
def test_a_missing_or_unknown_key_is_one_error_line_and_exit_2(override, match, tmp_path, capsys):
    from md3d.pipeline.cli import main

    with pytest.raises(SystemExit) as exc:
        main(compose_raw(override, f"out_dir={tmp_path / 'out'}"))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and match in err[0], err
    assert not (tmp_path / "out").exists()


# Hydra composes conf/ against the typed configs' schemas (md3d.utils.schema): these fail before sample.py runs.
COMPOSE_REFUSALS = [
    ("planner.iterations=abc", "planner.iterations"),
    ("cpu_offload=maybe", "cpu_offload"),
    ("grid.clear_gripper=maybe", "grid.clear_gripper"),
    ("backbone.sampling.guidance_scale=high", "backbone.sampling.guidance_scale"),
    ("velocity=trapezoid velocity.ramp=steep", "velocity.ramp"),
    ("~limits.max_frames", "limits.max_frames"),
]


@pytest.mark.parametrize(("override", "key"), COMPOSE_REFUSALS)
def test_hydra_composes_against_the_typed_schema(override, key):
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match=key.replace(".", r"\.")):
        compose_raw(*override.split())


@pytest.mark.parametrize(("override", "key"), [COMPOSE_REFUSALS[0], COMPOSE_REFUSALS[1]])
def test_sample_py_refuses_a_mistyped_key_in_one_line_and_writes_nothing(override, key, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "sample.py", *override.split(), f"out_dir={out}"], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: config: ") and key in lines[0]
    assert not out.exists() and proc.stdout == ""


def test_every_shipped_group_option_names_its_schema():
    """Each backbone, planner and velocity preset extends its typed config's schema, so no option of these
    groups composes unchecked."""
    from omegaconf import OmegaConf

    for group in ("backbone", "planner", "velocity"):
        for name in names(group):
            cfg = compose_raw(f"{group}={name}")
            assert OmegaConf.get_type(cfg[group]).__name__.endswith("Schema"), (group, name)


def test_the_perception_cli_refuses_an_unknown_key_in_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "md3d.perception", "image=a.png", "object=[1,2]", "target=[3,4]",
                           "scene.depth=d.npy", "scene.intrinsics=[1,1,1,1]", "+grid.voxels=3",
                           f"out_dir={tmp_path / 'out'}"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: grid: unknown key(s) voxels; expected some of "
                                                + ", ".join(sorted(_grid_keys()))]


def _grid_keys() -> list[str]:
    from md3d.perception import GridConfig

    return [f.name for f in dataclasses.fields(GridConfig)]


def test_a_bad_planner_setting_fails_when_the_config_is_built():
    with pytest.raises(InputError, match="planner.lr"):
        compose_cfg("planner.lr=-1")
